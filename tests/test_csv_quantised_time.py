"""A CSV whose t has the sample period as its resolution (``millis()`` at 1 kHz; session 6
finding T6-2): the rows are read as evenly spaced samples, their instants a straight line of
t against the row number, when the stamps are those of such rows — checked against the
simulator's sample instants, and the analyses against the same file with unquantised t —
and refused in one line naming the resolution when they are not."""

from __future__ import annotations

import json
import re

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
    assert "a dropped sample (or a clock rate that drifts)?" in msg
    assert msg.startswith(f"{drop}: t repeats at line ")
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


def _with_t(src, dst, t: np.ndarray, fmt: str = "%.3f") -> None:
    """``src``'s rows with t replaced (printed ``fmt``): the first len(t), or as many again
    from the start as a longer t needs (neighbouring rows still differ)."""
    lines = src.read_text().splitlines()
    rows = [lines[1 + i % (len(lines) - 1)].split(",", 1)[1] for i in range(len(t))]
    dst.write_text("\n".join([lines[0]] + [fmt % v + "," + r
                                           for v, r in zip(t, rows, strict=True)]) + "\n")


def _millis(t: np.ndarray) -> np.ndarray:
    return np.floor(t * 1000 + 1e-9) / 1000


def test_a_slow_chip_stamped_when_read_is_read_as_evenly_spaced(flight_1k, tmp_path):
    """Findings R6-2, ms_jit_P1.0002_j0.3: a chip 0.02 % slow (period 1.0002 ms), each row
    stamped millis() when read (0–0.3 ms read latency): in order, nothing duplicated, every
    sample there — refused "sort the rows or remove duplicates" (its mean step is over the
    quantum, taken for duplicated rows). Read as evenly spaced samples with the warning, the
    instants within a quarter of a sample of the truth peak to peak."""
    _, fine, _ = flight_1k
    n = 19996  # the finding's rows (12 000 leave the clock only 2.4 ms ahead: too few)
    period = 1.0002e-3
    true = 0.0003 + np.arange(n) * period
    stamped = np.maximum.accumulate(true + np.random.default_rng(1).uniform(0, 0.3e-3, n))
    p = tmp_path / "ms_jit_P1.0002_j0.3.csv"
    _with_t(fine, p, _millis(stamped))
    d = read_imu_csv(p)
    err = (d.t + d.t0_s) - true
    assert np.ptp(err) < 0.25 * period, np.ptp(err) / period
    assert abs(d.rate_hz * period - 1) < 1e-4 and d.gaps.size == 0
    assert len(d.load_warnings) == 1 and "is the sample period" in d.load_warnings[0]


def test_a_chip_whose_rate_changes_once_is_read_on_two_stretches(flight_1k, tmp_path):
    """Findings R6-2, ms_rate0.3pct (its ms.py: P = 0.9993 ms, 0.3 % slower from the middle
    on, a warming oscillator): refused "remove duplicates"; read as evenly spaced samples on
    two stretches, a line each, within a quarter of a sample of the truth peak to peak, the
    warning naming the change."""
    _, fine, _ = flight_1k
    n, period = 19996, 0.9993e-3
    k = np.arange(n)
    half = n // 2
    true = 0.0003 + k * period
    true = np.where(k < half, true, true[half] + (k - half) * period * 1.003)
    p = tmp_path / "ms_rate0.3pct.csv"
    _with_t(fine, p, _millis(true))
    d = read_imu_csv(p)
    err = (d.t + d.t0_s) - true
    assert np.ptp(err) < 0.25 * period, np.ptp(err) / period
    w = d.load_warnings
    assert len(w) == 1 and re.search(r"the clock's rate changes \(at line \d+\), so the "
                                     r"rows were read as evenly spaced samples on 2 stretches",
                                     w[0]) and "(1000.7 Hz then 997.706 Hz" in w[0], w


@pytest.mark.parametrize("case, needle", [
    ("smooth", "the clock's rate changes, 1.001 ms per row over the first third of the rows "
               "and 1.004 ms over the last (+0.27 %), and no two straight lines hold it"),
    ("to500", "the sample rate changes mid-way (1000 Hz then 500 Hz; at t = "),
    ("dropevery1000", "a dropped sample (or a clock rate that drifts)?"),
])
def test_millis_stamps_that_are_no_one_rate_are_refused_for_what_they_are(flight_1k, tmp_path,
                                                                          case, needle):
    """Findings R6-2 (its ms.py, P = 0.9993 ms): the logger switched to 500 Hz mid-way, one
    sample lost every 1000 rows — each refused "sort the rows or remove duplicates" — and a
    chip whose rate drifts smoothly as it warms (no two lines hold it): one line naming the
    cause."""
    _, fine, _ = flight_1k
    n = 19996
    period = 0.9993e-3
    k = np.arange(n)
    t = 0.0003 + k * period
    half = n // 2
    if case == "smooth":  # warming: the period 0.5 % longer, with a time constant of n/3 rows
        steps = period * (1 + 5e-3 * (1 - np.exp(-k / (n / 3))))
        t = 0.0003 + np.concatenate([[0.0], np.cumsum(steps[:-1])])
    elif case == "to500":
        t = np.where(k < half, t, t[half] + (k - half) * 2 * period)
    else:
        t = np.delete(t, np.arange(500, n, 1000))
    p = tmp_path / f"ms_{case}.csv"
    _with_t(fine, p, _millis(t))
    proc = run_here("info", str(p), check=False)
    assert_one_line_error(proc, needle)
    assert "duplicates" not in proc.stderr


def test_repeats_of_rows_that_differ_are_no_duplicates(flight_1k, tmp_path):
    """Samples read from the FIFO four at a time, each burst stamped once when read (its
    latency 0–0.3 ms): a stamp repeated on rows that differ, its steps no clock's near the
    stamps' resolution — refused naming that, not as duplicates."""
    _, fine, _ = flight_1k
    k = np.arange(4000)
    t = (k // 4) * 4e-3 + np.random.default_rng(2).uniform(0, 3e-4, 1000)[k // 4]
    p = tmp_path / "burst.csv"
    _with_t(fine, p, t, "%.6f")
    proc = run_here("info", str(p), check=False)
    assert_one_line_error(proc, "on rows that differ (no duplicates), on 3000 rows",
                          "several samples share a stamp")
    assert "remove duplicates" not in proc.stderr


def test_two_stretches_never_hide_a_dropped_sample():
    """piecewise_line on millis() stamps (floor; read latency 0, 0.2 or 0.3 ms) of clocks
    within −1 … +0.5 % of 1 kHz whose period changes once by up to ±1 % at a random row:
    read, the instants are within 0.3 of a sample peak to peak; with one sample dropped
    anywhere (the change beside it or not) or a rate that drifts smoothly instead, the
    stamps are never read as two stretches."""
    rng = np.random.default_rng(5)
    read = hidden = 0
    for trial in range(60):
        n = int(rng.integers(5000, 30000))
        p0 = Q * (1 + rng.uniform(-0.01, 0.005))
        k = np.arange(n)
        kind = ("step", "step+drop", "smooth")[trial % 3]
        dp = rng.uniform(-0.01, 0.01) * p0
        if kind == "smooth":
            per = p0 + dp * (1 - np.exp(-k / (n / 3)))
        else:
            per = np.where(k < int(rng.integers(n // 10, 9 * n // 10)), p0, p0 + dp)
        true = 3e-4 + np.concatenate([[0.0], np.cumsum(per[:-1])])
        stamp = true + rng.uniform(0, rng.choice([0.0, 2e-4, 3e-4]), n)
        keep = np.ones(n, bool)
        if kind == "step+drop":
            keep[int(rng.integers(n // 20, 19 * n // 20))] = False
        qt = quantised_timebase(quantise(np.maximum.accumulate(stamp[keep]), "floor") + 0.0)
        if qt is None or qt.t is None:
            continue
        if kind != "step":
            hidden += bool(qt.pieces)
            continue
        read += 1
        err = qt.t - true[keep]
        assert np.ptp(err) < 0.3 * p0, (trial, np.ptp(err) / p0, qt.pieces, dp / p0)
    assert hidden == 0 and read >= 5, (hidden, read)
