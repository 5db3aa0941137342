"""A CSV whose sample rate changes mid-way is refused with the times of the change; dropped
samples (random or in bursts) and a jittering clock still read as before (tester2-5 R4)."""

import math

import numpy as np
import pytest
from conftest import SHARED_DATA, run_cli

from imucal.algo.timebase import rate_changes
from imucal.errors import ImucalError
from imucal.io.imu_csv import read_imu_csv


def _csv(path, t):
    rows = "\n".join(f"{x:.6f},0,0,9.8,0.01,0,0" for x in t)
    path.write_text("t,ax,ay,az,gx,gy,gz\n" + rows + "\n")
    return path


def _two_rate(t0=3.0):
    """200 Hz for 20 s, then 100 Hz for 20 s, from t0; the change at t0 + 20."""
    fast = t0 + np.arange(4001) * 0.005
    return np.r_[fast, fast[-1] + np.arange(1, 2001) * 0.01]


def test_two_rate_csv_refused_naming_the_change(tmp_path):
    p = _csv(tmp_path / "two.csv", _two_rate())
    with pytest.raises(ImucalError) as e:
        read_imu_csv(p)
    msg = str(e.value)
    assert "200 Hz then 100 Hz" in msg and "t = 23 s" in msg and "split the file" in msg
    proc = run_cli("info", p, check=False)  # one line on stderr, exit 2, no traceback
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "t = 23 s" in proc.stderr


def test_the_change_is_placed_to_the_sample():
    t = _two_rate(0.0)
    (c,) = rate_changes(t)
    assert (c.start, c.stop) == (4000, t.size - 1) and t[c.start] == pytest.approx(20.0)
    assert c.period_s == pytest.approx(0.005) and c.stretch_period_s == pytest.approx(0.01)
    # faster then slower then faster again: both edges, in the file's own t
    t = np.r_[np.arange(3000) * 0.005, 15.0 + np.arange(1500) * 0.01,
              30.0 + np.arange(3000) * 0.005]
    (c,) = rate_changes(t)
    assert (t[c.start], t[c.stop]) == (pytest.approx(15.0), pytest.approx(30.0))


def test_a_change_that_is_no_multiple_is_refused_too(tmp_path):
    """200 → 150 Hz: every step is under 1.5 periods, so no gap is counted at all and the rate
    read was the mean of both (before: silently 175 Hz)."""
    fast = np.arange(4001) * 0.005
    t = np.r_[fast, fast[-1] + np.arange(1, 3001) / 150.0]
    with pytest.raises(ImucalError, match=r"200 Hz then 150 Hz; at t = 20 s"):
        read_imu_csv(_csv(tmp_path / "r.csv", t))


@pytest.mark.parametrize("lost", [0.05, 0.3, 0.45])
def test_random_dropped_samples_still_read_as_gaps(tmp_path, lost):
    rng = np.random.default_rng(7)
    t = np.arange(12000) * 0.005
    keep = rng.random(t.size) >= lost
    keep[0] = keep[-1] = True
    d = read_imu_csv(_csv(tmp_path / "g.csv", t[keep]))
    idx = np.flatnonzero(keep)  # truth: the samples missing before each kept one
    missing = np.diff(idx) - 1
    at = np.flatnonzero(missing) + 1
    assert d.gaps.tolist() == np.stack([at, missing[at - 1]], axis=-1).tolist()
    assert d.dropped == int((~keep).sum()) and math.isclose(d.rate_hz, 200.0, rel_tol=1e-6)


def test_bursts_of_loss_and_a_jittering_clock_are_no_rate_change():
    rng = np.random.default_rng(3)
    t = np.arange(20000) * 0.005
    keep = np.ones(t.size, bool)
    keep[5000:5300:2] = False  # every other sample lost for 1.5 s (one block's worth)
    keep[9000:9400] = False  # 2 s lost at once
    assert rate_changes(t[keep]) == []
    jitter = np.cumsum(np.where(rng.random(20000) < 0.5, 0.004, 0.0048))  # PX4's 4.0 / 4.8 ms
    assert rate_changes(jitter) == []


def _log(t):
    from imucal.logs.common import LogImu, Source

    n = t.size
    src = Source("IMU", 0, n, 0.0, True, True, False, float(t[-1] - t[0]), 0)
    return LogImu(t, np.tile([0.0, 0.0, 9.8], (n, 1)), np.zeros((n, 3)), None, src, [src],
                  "ardupilot dataflash", "sensor", "since boot")


def test_a_flight_log_whose_rate_changes_is_warned_in_log_time():
    """A flight log cannot be split by the user before reading it: it is read as before (one
    rate, the rest gaps), with one warning naming the change on the log's clock."""
    from imucal.logs.common import to_imu_data

    t = _two_rate(100.0)
    d = to_imu_data(_log(t), "x.bin")
    (w,) = d.log_info["warnings"]
    assert "200 Hz then 100 Hz; at log time 120 s" in w and "split the CSV" in w
    assert d.dropped == 2000 and math.isclose(d.rate_hz, 200.0, rel_tol=1e-6)  # as before
    steady = 100.0 + np.arange(8000) * 0.005  # one rate, 20 % of its samples lost at random
    keep = np.random.default_rng(2).random(steady.size) >= 0.2
    assert to_imu_data(_log(steady[keep]), "y.bin").log_info["warnings"] == []


def _change_at(frac, n=4000, jitter_s=0.0, quantum_s=None, seed=0):
    """100 Hz for n samples, then 100·(1 + frac) Hz for n more; the change at t = n / 100."""
    t = np.r_[np.arange(n) * 0.01, n * 0.01 + np.arange(n) * 0.01 / (1 + frac)]
    if jitter_s:  # each stamp off its instant by a normal error of σ jitter_s (in order)
        t = np.sort(t + np.random.default_rng(seed).normal(0, jitter_s, t.size))
    if quantum_s:
        t = np.floor(t / quantum_s) * quantum_s
    return t


@pytest.mark.parametrize("frac", [0.2, 0.111, 0.05, -0.1, -0.05])
def test_a_change_under_25_percent_is_found_where_the_stamps_resolve_it(tmp_path, frac):
    """One step of SMPLRT_DIV at 100 Hz (9 → 8: 100 → 111 Hz) and smaller changes: with exact
    stamps and with micros() stamps (4 µs, 30 µs jitter: the simulator's board) the
    change is found and placed within a sample of where it is; the CSV is refused naming it."""
    for kw in ({}, {"jitter_s": 30e-6, "quantum_s": 4e-6}):
        t = _change_at(frac, **kw)
        (c,) = rate_changes(t)
        assert abs(c.start - 4000) <= 1 and c.stop == t.size - 1, (kw, c)
        assert c.stretch_period_s == pytest.approx(0.01 / (1 + frac), rel=1e-3)
        assert c.period_s == pytest.approx(0.01, rel=1e-3)
    with pytest.raises(ImucalError, match=rf"100 Hz then {100 * (1 + frac):.4g} Hz; at t = 40 s"):
        read_imu_csv(_csv(tmp_path / "r.csv", _change_at(frac)))


def test_a_small_change_through_a_jittering_clock():
    """PX4's 4.0 / 4.8 ms steps (a median that jumps between the two) still show a 10 %
    change, read from the blocks' spans; the clock alone, and with 20 % of its samples lost at
    random, shows none."""
    rng = np.random.default_rng(5)
    step = np.where(rng.random(16000) < 0.5, 0.004, 0.0048)
    step[10000:] /= 1.1
    t = np.r_[0.0, np.cumsum(step)]
    (c,) = rate_changes(t)
    assert abs(c.start - 10000) < 200 and c.stop == t.size - 1
    assert c.stretch_period_s / c.period_s == pytest.approx(1 / 1.1, rel=0.1)
    assert rate_changes(np.cumsum(step[:8000])) == []
    keep = rng.random(8000) >= 0.2
    assert rate_changes(np.cumsum(step[:8000])[keep]) == []


def test_what_the_stamps_do_not_resolve_is_no_change():
    """Below 3 %, or a change within 10 standard errors of what the stamps' jitter leaves
    (10 % under 1 ms of random latency at 100 Hz), a slow drift of the clock (5 % over the
    file), and dropped samples with a 10 % change (both found, the change alone): nothing is
    made of what the timestamps cannot tell."""
    assert rate_changes(_change_at(0.02)) == []
    assert rate_changes(_change_at(0.1, jitter_s=1e-3)) == []
    assert rate_changes(np.cumsum(0.01 * (1 + 0.05 * np.linspace(0, 1, 20000)))) == []
    t = _change_at(0.1, n=6000)
    keep = np.random.default_rng(1).random(t.size) >= 0.05
    keep[0] = keep[-1] = True
    (c,) = rate_changes(t[keep])
    assert abs(t[keep][c.start] - 60.0) < 0.05


@pytest.mark.skipif(not SHARED_DATA.exists(), reason="../shared/data not present")
def test_real_recordings_show_no_rate_change():
    """No false alarm on real timestamps: imu_tk's Xsens capture (its own t column) and the
    PX4 / ArduPilot flight logs (their IMU's log times) hold one rate each."""
    from imucal.io.load import load_imu

    acc = np.loadtxt(SHARED_DATA / "imu_tk_xsens" / "xsens_acc.mat")
    assert rate_changes(acc[:, 0]) == []
    logs = SHARED_DATA / "flight_logs"
    for log in sorted(logs.glob("*.ulg")) + [logs / "test.BIN"]:
        d = load_imu(log)
        assert not any("sample rate changes" in w for w in d.log_info["warnings"]), log
        assert rate_changes(d.t) == []
