"""A reference whose t is not in seconds is refused (it would score the whole session against
its first milliseconds), and a session's own ground truth that a damaged chunk cut short gets
the coverage warning a reference CSV gets (tester's F9 and F1)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import run_here

from imucal.analysis.fuse import check_reference_time_unit
from imucal.errors import ImucalError
from imucal.io.imu_csv import write_reference_csv
from imucal.io.load import load_imu
from imucal.sim.simulator import SimSettings, simulate


@pytest.fixture(scope="module")
def flight(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("refunits") / "flight.mcap"
    simulate(SimSettings(scenario="flight", seed=2, duration_s=30.0)).write(path)
    return path


def fuse_json(*args) -> tuple[int, dict | None, str]:
    r = run_here("fuse", *map(str, args), "--json", check=False)
    return r.returncode, (json.loads(r.stdout) if r.returncode == 0 else None), r.stderr


def test_reference_in_milliseconds_is_refused(flight, tmp_path):
    data = load_imu(flight)
    assert data.truth_q is not None
    ms = tmp_path / "ref_ms.csv"
    write_reference_csv(ms, data.t * 1000.0, data.truth_q)
    code, _, err = fuse_json(flight, "--reference", ms)
    assert code == 2 and "ref_ms.csv" in err and "milliseconds" in err and "Traceback" not in err
    s = tmp_path / "ref_s.csv"
    write_reference_csv(s, data.t, data.truth_q)
    code, out, err = fuse_json(flight, "--reference", s)
    assert code == 0, err
    assert out["inclination_rmse_deg"] < 10.0


def test_a_long_reference_at_its_full_rate_passes(flight):
    data = load_imu(flight)
    # motion capture at 100 Hz for 2 h around a 30 s recording: long, but in seconds
    t_ref = np.arange(-3600.0, 3600.0, 0.01)
    check_reference_time_unit(data, t_ref, "mocap.csv")
    with pytest.raises(ImucalError, match="milliseconds"):
        check_reference_time_unit(data, data.t * 1000.0, "ms.csv")
    with pytest.raises(ImucalError, match="milliseconds"):
        check_reference_time_unit(data, data.t * 1e6, "us.csv")


def test_damaged_session_truth_gets_the_coverage_warning(flight, tmp_path):
    from mcap.reader import make_reader

    with open(flight, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        truth = [c.id for c in summary.channels.values()
                 if c.topic in ("/imucal/truth", "/imucal/truth_block")]  # either layout
        chunks = [c for c in summary.chunk_indexes if truth[0] in c.message_index_offsets]
    assert chunks
    raw = bytearray(flight.read_bytes())
    # scramble the middle of the first truth chunk's compressed records: they fail their
    # checks and their messages are lost (the block layout's chunk whole, the per-sample
    # layout's damaged LZ4 blocks)
    c = chunks[0]
    a, z = c.chunk_start_offset, c.chunk_start_offset + c.chunk_length
    for i in range(a + (z - a) // 4, a + 3 * (z - a) // 4, 97):
        raw[i] ^= 0x5A
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(raw))
    code, out, err = fuse_json(damaged)
    assert code == 0, err
    lost = [w for w in out["warnings"] if "ground truth covers" in w]
    assert lost and "inclination RMSE is over that part only" in lost[0], out["warnings"]
    code, out, err = fuse_json(flight)
    assert code == 0 and not any("covers" in w for w in out["warnings"])


def test_reference_on_the_csv_inputs_own_clock(tmp_path):
    """Session 4, T9: a CSV whose t starts at 10.245 s is read from its first sample, and a
    reference on the same clock was compared 10 s out of phase (41.1° for offline VQF on the
    shipped flight's last 20 s, 2.23° in phase), with only a coverage note. Now read on the
    input's clock when its t range overlaps that clock's more than the re-zeroed one; a
    reference in seconds from the first sample still reads as before. Scored with the
    smoother: the cut starts in flight with the uncalibrated board's ≈19 deg/s bias and no
    rest for a pre-flight bias, which offline VQF (bias limit ±2 deg/s) cannot follow."""
    from conftest import run_here

    from imucal.io.imu_csv import write_imu_csv

    data = load_imu(Path(__file__).resolve().parents[1] / "sample_logs" / "flight.mcap")
    k = 2048  # the tester's cut (the first 2048 samples): t = 10.245 … 30.0 s
    late = tmp_path / "late.csv"
    write_imu_csv(late, dataclasses.replace(
        data, t=data.t[k:], accel=data.accel[k:], gyro=data.gyro[k:], temp=data.temp[k:]))
    same_clock, from_zero = tmp_path / "ref_clock.csv", tmp_path / "ref_zero.csv"
    write_reference_csv(same_clock, data.t[k:], data.truth_q[k:])
    write_reference_csv(from_zero, data.t[k:] - data.t[k], data.truth_q[k:])
    scores = []
    for ref in (same_clock, from_zero):
        r = run_here("fuse", str(late), "--reference", str(ref), "--method", "smoother",
                     "--json")
        out = json.loads(r.stdout)
        assert not any("covers" in w for w in out["warnings"]), out["warnings"]
        scores.append(out["inclination_rmse_deg"])
    assert scores[0] == pytest.approx(scores[1], abs=1e-3)  # t written to the µs
    assert scores[0] < 3.0, scores  # the smoother against truth, in phase (2.40°)
    # a reference on neither clock: refused, naming both
    off = tmp_path / "ref_off.csv"
    write_reference_csv(off, data.t[k:] + 1000.0, data.truth_q[k:])
    r = run_here("fuse", str(late), "--reference", str(off), check=False)
    assert r.returncode == 2 and "input's own clock (t = 10.245296" in r.stderr, r.stderr


def test_reference_clock_convention_is_the_default(tmp_path):
    """Session 4, T19: the T9 fix chose the reference's clock by overlap alone, so a reference
    following the documented convention (seconds from the first sample) that covers part of a
    CSV whose t starts at 5 s was read on the CSV's clock, 5 s out of phase: 34.3° instead of
    ≈ 2.9°, with only a coverage note. The convention is the default; the own clock is taken
    when it fits clearly better, and either choice between overlapping readings is warned."""
    from conftest import run_here

    from imucal.io.imu_csv import write_imu_csv

    data = load_imu(Path(__file__).resolve().parents[1] / "sample_logs" / "flight.mcap")
    off5 = tmp_path / "off5.csv"  # the tester's input: the shipped flight with t + 5 s
    write_imu_csv(off5, dataclasses.replace(data, t=data.t + 5.0))
    k = int(np.searchsorted(data.t, 5.0))
    zero_based, own_clock = tmp_path / "tie_ref.csv", tmp_path / "tie_ref_own.csv"
    write_reference_csv(zero_based, data.t[k:], data.truth_q[k:])  # covers 5 … 30 s of 0 … 30
    write_reference_csv(own_clock, data.t[k:] + 5.0, data.truth_q[k:])  # the same rows, CSV clock

    def score(ref: Path) -> tuple[float, list[str]]:
        r = run_here("fuse", str(off5), "--reference", str(ref), "--method", "quaternion",
                     "--json")
        out = json.loads(r.stdout)
        return out["inclination_rmse_deg"], out["warnings"]

    rmse, warnings = score(zero_based)
    assert rmse < 3.5, (rmse, warnings)  # in phase (34.3° when read on the CSV's clock)
    assert any("read as seconds from off5.csv's first sample (the documented convention"
               in w and "subtract 5 from it" in w for w in warnings), warnings
    rmse_own, warnings = score(own_clock)  # 83 % on the CSV's clock against 67 %: taken
    assert rmse_own == pytest.approx(rmse, abs=1e-3), (rmse_own, rmse)
    assert any("read on off5.csv's own clock" in w and "83.3 % that way, 66.7 %" in w
               for w in warnings), warnings
    # a full reference on either clock: no clock warning for the convention, one for the own
    full0, full_own = tmp_path / "full0.csv", tmp_path / "full_own.csv"
    write_reference_csv(full0, data.t, data.truth_q)
    write_reference_csv(full_own, data.t + 5.0, data.truth_q)
    (a, wa), (b, wb) = score(full0), score(full_own)
    assert a == pytest.approx(b, abs=1e-3) and a < 3.0, (a, b)
    assert not any("clock" in w or "convention" in w for w in wa), wa
    assert any("own clock" in w for w in wb), wb


def test_reference_rows_without_a_quaternion_are_unknown(tmp_path):
    """Session 4, T13: a reference CSV with rows whose quaternion is empty or NaN (a motion-
    capture tracker's dropouts: BROAD trial 01 has 162) was refused; they are read as unknown,
    the samples next to them are left out of the score, and a warning says how much is scored.
    A cell that is not a number at all is still refused with its line."""
    from conftest import run_here

    from imucal.analysis.fuse import inclination_rmse_deg, reference_on
    from imucal.api import fuse
    from imucal.io.imu_csv import read_reference_csv

    flight = Path(__file__).resolve().parents[1] / "sample_logs" / "flight.mcap"
    data = load_imu(flight)
    full = tmp_path / "full.csv"
    write_reference_csv(full, data.t, data.truth_q)
    lines = full.read_text().splitlines()
    drop = range(3001, 3163)  # 162 rows (lines 3002 … 3163), t ≈ 15 … 15.8 s
    for k in drop:
        lines[k] = lines[k].split(",")[0] + ",nan,,NaN,nan"
    holes = tmp_path / "holes.csv"
    holes.write_text("\n".join(lines) + "\n")
    from imucal.errors import ImucalWarning

    with pytest.warns(ImucalWarning, match="162 row"):
        t_ref, q_ref = read_reference_csv(holes)
    known = reference_on(data, t_ref, q_ref)
    assert np.isnan(known).any(axis=1).sum() == 162  # the samples at those rows (same times)
    ok = ~np.isnan(known).any(axis=1)
    np.testing.assert_allclose(known[ok], data.truth_q[ok], atol=1e-6)
    r = run_here("fuse", str(flight), "--reference", str(holes), "--method", "vqf-offline",
                 "--json")
    out = json.loads(r.stdout)
    expect = inclination_rmse_deg(fuse(data, "vqf-offline").q, data.truth_q, ok)
    assert out["inclination_rmse_deg"] == pytest.approx(expect, abs=1e-6)
    assert any("162 row(s) without a quaternion (empty or NaN; lines 3002, 3003" in w
               for w in out["warnings"]), out["warnings"]
    assert any("knows the attitude at 97.3 % of the session's samples" in w
               for w in out["warnings"]), out["warnings"]
    lines[3001] = lines[3001].split(",")[0] + ",abc,0,0,0"
    holes.write_text("\n".join(lines) + "\n")
    r = run_here("fuse", str(flight), "--reference", str(holes), check=False)
    assert r.returncode == 2 and "line 3002, column qw is not a number ('abc')" in r.stderr


def test_a_unix_clock_is_printed_to_the_microsecond(tmp_path):
    """Finding T9-22: a logger and a reference on the Unix clock (t ≈ 1.7e9 s) were read right
    but the note printed "t = 1.7e+09 … 1.7e+09 s, so 1.7e+09 s is taken off": start, end and
    offset the same. Now to the µs, trailing zeros dropped."""
    from imucal.analysis.fuse import clock_text
    from imucal.io.imu_csv import write_imu_csv

    assert clock_text(1700000000.123456) == "1700000000.123456"
    assert clock_text(10.2453) == "10.2453" and clock_text(5.0) == "5" and clock_text(0.0) == "0"
    data = load_imu(Path(__file__).resolve().parents[1] / "sample_logs" / "flight.mcap")
    epoch = 1700000000.123456
    csv, ref = tmp_path / "epoch.csv", tmp_path / "ref_epoch.csv"
    write_imu_csv(csv, dataclasses.replace(data, t=data.t + epoch))
    write_reference_csv(ref, data.t + epoch, data.truth_q)
    r = run_here("fuse", str(csv), "--reference", str(ref), "--method", "smoother")
    end = clock_text(epoch + float(data.t[-1]))
    assert (f"own clock (t = 1700000000.123456 … {end} s, so 1700000000.123456 s is taken "
            "off)") in r.stderr, r.stderr
    assert end.startswith("1700000030.") and "e+09" not in r.stderr
