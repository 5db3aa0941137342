"""An attitude or reference CSV's span is that of its times as written (session 12 T12-9):
imucal writes t as ``%.6f`` (docs/conventions.md §3.1), so a file `fuse -o` or `export
--reference` wrote from a session stands for instants up to 0.5 µs either side of its first
and last t, and covers every sample of that session whether its last t rounded down or up.
Was: `simulate flight --seed 3` (last sample at 120.0524051353762 s, written 120.052405):
`report --attitude` refused the file fuse had just written ("it covers 0.0 … 120.1 s of 0 …
120.1 s"), and the same file as `--reference` lost its last sample (NaN) without a word;
seed 4 at 30 s (30.00550950 → 30.005510, rounded up) passed."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import run_here, run_in_process


@pytest.fixture(scope="module", params=[("3", None), ("4", "30")], ids=["rounds-down",
                                                                         "rounds-up"])
def fused(request, tmp_path_factory):
    """A simulated flight, its quaternion attitude (fuse -o) and its reference (export
    --reference), and its last sample's t; seed 3 (120 s) ends at a t that %.6f rounds down,
    seed 4 at 30 s one it rounds up."""
    seed, duration = request.param
    d = tmp_path_factory.mktemp(f"span{seed}")

    flight = d / "flight.mcap"
    run_here("simulate", "flight", "-o", flight, "--seed", seed,
             *(["--duration", duration] if duration else []))
    att, ref = d / "att.csv", d / "ref.csv"
    run_here("fuse", flight, "--method", "quaternion", "-o", att)
    run_here("export", flight, "-o", d / "x.csv", "--reference", ref)
    from imucal.io.load import load_imu

    data = load_imu(flight)
    return flight, att, ref, data, float(f"{data.t[-1]:.6f}") - float(data.t[-1])


def test_the_last_t_is_rounded_the_way_each_case_says(fused):
    _, _, _, _, rounded = fused
    assert 0 < abs(rounded) <= 0.5e-6
    assert fused[0].parent.name.startswith("span3") == (rounded < 0)


def test_report_reads_back_the_attitude_fuse_wrote(capsys, fused, tmp_path):
    """The report's per-sample attitude is the file's, at every sample, the last included."""
    from imucal.io.attitude_csv import read_attitude_csv
    from imucal.io.imu_csv import read_reference_csv

    flight, att, _, data, _ = fused
    out = tmp_path / "r.csv"
    code, _, err = run_in_process(capsys, "report", flight, "--attitude", att, "-o", out)
    assert code == 0, err
    _, q_att = read_attitude_csv(att)
    _, q_rep = read_reference_csv(out)
    assert len(q_rep) == data.n == len(q_att)
    assert np.isfinite(q_rep).all() and np.allclose(q_rep, q_att, atol=1e-6)


def test_a_reference_csv_keeps_the_session_s_last_sample(fused):
    from imucal.analysis.fuse import reference_on
    from imucal.io.imu_csv import read_reference_csv

    _, _, ref, data, _ = fused
    t_ref, q_ref = read_reference_csv(ref)
    q = reference_on(data, t_ref, q_ref, str(ref))
    assert np.isfinite(q).all()  # was: the last row NaN where the last t rounded down
    assert np.allclose(q[-1], q_ref[-1], atol=1e-6)
    assert np.allclose(q, data.truth_q, atol=1e-6)  # the reference is the session's truth


def test_a_file_short_by_one_row_is_still_refused_with_the_spans_to_the_us(capsys, fused,
                                                                          tmp_path):
    """The allowance is the format's half-µs, not a sample period: one row short is refused,
    and spans that a tenth of a second would print alike are printed to the µs."""
    flight, att, _, data, _ = fused
    short = tmp_path / "short.csv"
    short.write_text("\n".join(att.read_text().splitlines()[:-1]) + "\n")
    code, _, err = run_in_process(capsys, "report", flight, "--attitude", short, "-o",
                                  tmp_path / "r.csv")
    last = float(short.read_text().splitlines()[-1].split(",")[0])
    end = data.duration_s
    d = 6 if f"{last:.1f}" == f"{end:.1f}" else 1  # seed 4: 30.0005 of 30.0055 s
    assert d == (6 if fused[0].parent.name.startswith("span4") else 1)
    assert code == 2
    assert err == (f"imucal: error: {short}: its times do not cover {flight}'s: it covers "
                   f"{0:.{d}f} … {last:.{d}f} s of 0 … {end:.{d}f} s; write it with "
                   f"`imucal fuse {flight} -o {short}`\n")


@pytest.mark.parametrize(("times", "tol"), [
    (np.arange(5999) * 0.0050009182 + 1e-7, 0.5e-6),  # %.6f-like or finer: the format's own
    (np.round(np.arange(5999) * 0.0050009182, 6), 0.5e-6),
    (np.round(np.arange(5999) * 0.0050009182, 3), 0.5e-3),  # written to the ms
    (np.arange(3001) * 0.01, 0.005),  # multiples of 0.01 s at 100 Hz: half a row's time
    (np.arange(61) * 1.0, 0.5),  # whole seconds at 1 Hz
])
def test_the_allowance_is_half_the_last_digit_written(times, tol):
    from imucal.analysis.fuse import written_time_tolerance_s

    assert written_time_tolerance_s(times) == pytest.approx(tol, rel=1e-9)
