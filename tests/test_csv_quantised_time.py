"""A CSV whose t has the sample period as its resolution (``millis()`` at 1 kHz; session 6
finding T6-2): the rows are read as evenly spaced samples, their instants a straight line of
t against the row number, when the stamps are those of such rows — checked against the
simulator's sample instants, and the analyses against the same file with unquantised t —
and refused in one line naming the resolution when they are not."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import assert_one_line_error, make_session, run_here

from imucal.algo.timebase import NET_REPEATS_MIN, quantised_timebase
from imucal.analysis.drift import drift
from imucal.analysis.fuse import fuse, inclination_rmse_deg
from imucal.analysis.fuse_settings import fuse_settings
from imucal.errors import ImucalError
from imucal.io.imu_csv import read_imu_csv, write_imu_csv
from imucal.io.load import load_imu

Q = 1e-3  # millis()


def quantise(t: np.ndarray, how: str) -> np.ndarray:
    return (np.floor(t / Q + 1e-9) if how == "floor" else np.round(t / Q)) * Q


@pytest.mark.parametrize("how", ["floor", "round"])
@pytest.mark.parametrize("fast, n", [(3.5e-3, 2000), (3e-4, 12000), (0.05, 5000)])
def test_instants_of_quantised_stamps(how, fast, n):
    """A clock ``fast`` (relative) stamped at 1 ms: the instants within a quarter of a sample
    of the truth peak to peak (plus one offset under a quantum)."""
    period = Q * (1 - fast)
    true = 12.3456 + np.arange(n) * period
    qt = quantised_timebase(quantise(true, how))
    assert qt is not None and qt.t is not None, qt
    err = qt.t - true
    assert np.ptp(err) < 0.25 * period, np.ptp(err) / period
    assert np.abs(err).max() < Q
    assert abs(qt.period_s / period - 1) < 0.25 / n  # (what the quarter sample allows)
    assert qt.residual_max_s <= 1.5 * Q and qt.quantum_s == pytest.approx(Q)


def test_a_dropped_sample_or_too_few_repeats_is_not_reconstructed():
    period = Q * (1 - 3.5e-3)
    k = np.arange(6000)
    dropped = quantise(10.0 + (k + (k >= 3000)) * period, "round")
    qt = quantised_timebase(dropped)
    assert qt is not None and qt.t is None and qt.why_not == "stray"
    assert abs(qt.why_at - 3000) < 300  # the stamp farthest from a line: about the drop
    gap = quantise(10.0 + (k + 40 * (k >= 3000)) * period, "round")
    qt = quantised_timebase(gap)
    assert qt is not None and qt.t is None and qt.why_at == 3000 and qt.why_not == "gap"
    few = quantise(10.0 + k[:3000] * Q * (1 - 5e-4), "round")  # the clock 1.5 quanta behind
    qt = quantised_timebase(few)
    assert qt is not None and qt.t is None and qt.why_not == "few"
    assert qt.behind_quanta == 1 < NET_REPEATS_MIN
    assert quantised_timebase(np.arange(100) * 1e-3) is None  # no repeats: nothing to do


def write_quantised(src, dst, how: str = "floor") -> None:
    """``src`` with t as an Arduino's millis()/1000 printed with 3 decimals."""
    lines = src.read_text().splitlines()
    t = np.array([float(r.split(",", 1)[0]) for r in lines[1:]])
    tq = quantise(t, how)
    dst.write_text("\n".join([lines[0]] + [f"{v:.3f}," + r.split(",", 1)[1]
                                           for v, r in zip(tq, lines[1:], strict=True)]) + "\n")


@pytest.fixture(scope="module")
def flight_1k(tmp_path_factory):
    """A simulated flight at 1 kHz from a chip 0.35 % fast (seed 11), as a contract CSV with
    t in µs (imucal's own) and with t in ms (floor, as millis() counts), and its truth."""
    d = tmp_path_factory.mktemp("q")
    session = make_session(d, "flight1k", scenario="flight", seed=11, rate_hz=1000.0,
                           duration_s=12.0)
    data = load_imu(session)
    assert 3e-3 < data.truth_params["sample_clock_error"] < 4e-3  # the case at hand
    fine, coarse = d / "fine.csv", d / "ms.csv"
    write_imu_csv(fine, data)
    write_quantised(fine, coarse)
    return data, fine, coarse


def test_flight_in_millis_reads_as_the_unquantised_file(flight_1k):
    """The instants against the simulator's (its fitted timebase), and the attitude of every
    fuse method against ground truth, as from the file with t in µs."""
    truth, fine, coarse = flight_1k
    a, b = read_imu_csv(fine), read_imu_csv(coarse)
    assert b.n == a.n and np.array_equal(b.accel, a.accel) and b.gaps.size == 0
    period = 1.0 / truth.rate_hz
    err = (b.t + b.t0_s) - (truth.t + a.t0_s)
    assert np.ptp(err) < 0.25 * period, np.ptp(err) / period
    assert np.abs(err).max() < Q
    assert abs(b.rate_hz / truth.rate_hz - 1) < 2e-5
    assert len(b.load_warnings) == 1 and "its resolution (1 ms) is the sample period" in \
        b.load_warnings[0] and "log micros() or more decimals" in b.load_warnings[0]
    for method in ("complementary", "quaternion", "smoother"):
        ra, rb = (fuse(x, fuse_settings(method)) for x in (a, b))
        ea, eb = (inclination_rmse_deg(r.q, truth.truth_q) for r in (ra, rb))
        assert abs(eb - ea) < 0.01 * max(ea, 0.1), (method, ea, eb)


def test_drift_of_millis_stamps_agrees(flight_1k):
    _, fine, coarse = flight_1k
    da, db = (drift(read_imu_csv(p)) for p in (fine, coarse))
    for s in ("accel", "gyro"):
        ja, jb = da.to_json()[s], db.to_json()[s]
        assert np.allclose(jb["allan"]["adev"], ja["allan"]["adev"], rtol=2e-3)
        assert np.allclose(jb["std"], ja["std"], rtol=1e-9)


def test_cli_warns_in_stderr_and_json(flight_1k):
    _, _, coarse = flight_1k
    proc = run_here("fuse", str(coarse), "--json", check=False)
    assert proc.returncode == 0, proc.stderr
    w = json.loads(proc.stdout)["warnings"][0]
    assert "t repeats at" in w and "straight-line fit of t against the row number" in w
    assert proc.stderr.count(w) == 1
    info = json.loads(run_here("info", str(coarse), "--json").stdout)
    assert info["truncated"] is False and info["gap_count"] == 0
    assert abs(info["rate_hz"] / 1000.0 - 1.0035) < 1e-3


def test_refusals_name_the_resolution(flight_1k, tmp_path):
    """One line each: a dropped sample in the millis() file, a resolution coarser than the
    period (%.2f at 200 Hz), and duplicated rows as before."""
    _, fine, coarse = flight_1k
    rows = coarse.read_text().splitlines()
    drop = tmp_path / "drop.csv"
    drop.write_text("\n".join(rows[:6001] + rows[6002:]) + "\n")
    with pytest.raises(ImucalError) as e:
        read_imu_csv(drop)
    msg = str(e.value)
    assert "its resolution (1 ms) is the sample period; log micros() or more decimals" in msg
    assert "a dropped sample?" in msg and msg.startswith(f"{drop}: t repeats at line ")
    assert_one_line_error(run_here("info", str(drop), check=False), "sample period")
    lines = fine.read_text().splitlines()
    t = np.array([float(r.split(",", 1)[0]) for r in lines[1:1001]])
    coarse200 = tmp_path / "cs.csv"
    coarse200.write_text("\n".join([lines[0]] + [f"{v:.2f}," + r.split(",", 1)[1] for v, r in
                                                 zip(t[::5], lines[1:1001:5], strict=True)])
                         + "\n")
    with pytest.raises(ImucalError, match=r"t repeats at line \d+ \([\d.]+ twice\): its "
                                          r"resolution \(10 ms\) is coarser than the sample "
                                          r"period \(≈ 4\.9\d* ms\); write t with more decimals"):
        read_imu_csv(coarse200)
    dup = tmp_path / "dup.csv"
    dup.write_text("\n".join(lines[:50] + [lines[49]] + lines[50:400]) + "\n")
    with pytest.raises(ImucalError, match="time goes nowhere at line 51.*remove duplicates"):
        read_imu_csv(dup)
    twice = tmp_path / "twice.csv"  # %.2f at 100 Hz, every row written twice: duplicates, as
    body = [f"{v:.2f}," + r.split(",", 1)[1] for v, r in  # the stamps alone would be 200 Hz
            zip(t[::10], lines[1:1001:10], strict=True)]  # at 10 ms resolution
    twice.write_text("\n".join([lines[0]] + [r for r in body for _ in (0, 1)]) + "\n")
    with pytest.raises(ImucalError, match="time goes nowhere at line 3 .*remove duplicates"):
        read_imu_csv(twice)
