"""Samples that repeat the one before on all six axes in runs too short for a dead stretch (a
driver reading the data registers again before the next sample, a FIFO underrun, a link filling
a lost sample with the last): counted (`info`: `repeated_samples`, beside what the axes' own
quantised noise gives, `repeated_samples_expected`) and, beyond 1 % of the samples, warned by
drift, calibrate and fuse in the same words (docs/conventions.md §3.1). Before, nothing: drift's
noise densities came out biased up by the repeats' share (measured here) without a word. A real
sensor's quantised noise repeats all six axes legitimately (an MPU-6050 with the 5 Hz DLPF at
1 kHz, ±16 g: most of its samples); the rule counts only what the axes' own rates do not give,
and stays quiet on BROAD, imu_tk, Ferraris and the shared flight logs."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from conftest import ROOT, SHARED_DATA, run_here, static_csv_rows

from imucal.analysis.calibrate import calibrate
from imucal.analysis.drift import drift
from imucal.analysis.fuse import input_warnings
from imucal.analysis.fuse_settings import DEFAULT_FUSE
from imucal.io.load import REPEAT_WARN_FRACTION, load_imu, repeat_warning, repeated_samples
from imucal.sim.simulator import SimSettings, simulate

STATIC = ROOT / "sample_logs" / "static.mcap"


def _repeat(data, fraction: float, seed: int = 0):
    """``data`` with ``fraction`` of its samples (at random) replaced by the sample before's six
    values — a FIFO underrun: a sample lost, the last one read again — and how many repeat."""
    rng = np.random.default_rng(seed)
    n = data.n
    lost = rng.choice(np.arange(1, n), int(fraction * n), replace=False)
    src = np.arange(n)
    src[lost] = 0
    np.maximum.accumulate(src, out=src)  # each lost sample reads the last one read
    return dataclasses.replace(data, accel=data.accel[src], gyro=data.gyro[src],
                               temp=None if data.temp is None else data.temp[src]), len(lost)


@pytest.fixture(scope="module")
def still():
    return load_imu(STATIC)


def test_the_count_is_exact_and_the_noise_gives_next_to_none(still):
    assert repeated_samples(still.accel, still.gyro).samples == 0
    data, k = _repeat(still, 0.03)
    got = repeated_samples(data.accel, data.gyro)
    assert got.samples == k and got.expected < 0.001 * data.n
    assert got.excess == pytest.approx(k / data.n, rel=0.03)


def test_repeats_bias_drifts_noise_density_up_as_measured(still):
    """10 % of the samples repeated: drift's white-noise densities +5 … +13 % (the figure the
    warning and REPEAT_WARN_FRACTION's docstring give is +9 %), the per-sample σ unchanged;
    the warning is there, and not for the recording as it was."""
    base = drift(still)
    data, _ = _repeat(still, 0.10)
    hit = drift(data)
    for sensor in ("accel", "gyro"):
        nd0 = np.array(base.sensors[sensor].term("white"), float)
        nd = np.array(hit.sensors[sensor].term("white"), float)
        assert 1.05 < np.nanmean(nd / nd0) < 1.13, (sensor, nd / nd0)
        np.testing.assert_allclose(hit.sensors[sensor].std, base.sensors[sensor].std, rtol=0.01)
    said = [w for w in hit.warnings if "repeat the sample before" in w]
    assert len(said) == 1 and not any("repeat the sample before" in w for w in base.warnings)


def test_the_threshold_and_one_wording_for_every_command(still, tmp_path):
    below, _ = _repeat(still, REPEAT_WARN_FRACTION * 0.8)
    above, k = _repeat(still, REPEAT_WARN_FRACTION * 1.5)
    assert repeat_warning(below) is None
    said = repeat_warning(above)
    assert said is not None and said.startswith(f"{k:,} samples (1.5 %) repeat the sample "
                                                "before exactly on all six axes")
    assert said in drift(above).warnings
    assert said in input_warnings(above, DEFAULT_FUSE)
    six, _ = _repeat(load_imu(ROOT / "sample_logs" / "six_position.mcap"), 0.02)
    cal = calibrate(six)
    assert sum("repeat the sample before" in w for w in cal.warnings) == 1


def test_info_counts_them_and_drift_warns_on_a_csv(tmp_path_factory, tmp_path):
    rows, header = static_csv_rows(tmp_path_factory, 6000)
    rows = rows.copy()
    rows[1000:1180:3, 1:7] = rows[999:1179:3, 1:7]  # 60 single repeats
    rows[3001:3401:2, 1:7] = rows[3000:3400:2, 1:7]  # 200 more: every other sample read twice
    path = tmp_path / "rep.csv"
    np.savetxt(path, rows, delimiter=",", header=header, comments="",
               fmt=["%.6f"] + ["%.9g"] * (rows.shape[1] - 1))
    info = run_here("info", path, "--json")
    got = json.loads(info.stdout)
    # (the blocks read twice give each axis a 50 % repeat rate: 0.5⁶ of them "expected")
    assert got["repeated_samples"] == 260 and got["repeated_samples_expected"] < 0.05 * 260
    text = run_here("info", path)
    assert "260 samples repeat the one before on all six axes" in text.stdout
    proc = run_here("drift", path, "--json")
    assert any(w.startswith("260 samples (4.3 %) repeat the sample before")
               for w in json.loads(proc.stdout)["warnings"])


def test_a_session_counts_them_from_its_counts(tmp_path):
    """info reads a session's counts, not its values: the same count."""
    from imucal.session.reader import read_session
    from imucal.session.writer import write_session

    session = read_session(STATIC)
    raw = session.raw.copy()
    cols = [0, 1, 2, 4, 5, 6]
    raw[2001:2201:2, cols] = raw[2000:2200:2, cols]  # 100 samples each read twice
    path = tmp_path / "rep.mcap"
    write_session(path, dataclasses.replace(session, raw=raw, truth=None))
    data = load_imu(path)
    assert repeated_samples(data.accel, data.gyro).samples == 100
    got = json.loads(run_here("info", path, "--json").stdout)
    assert got["repeated_samples"] == 100


def test_a_quantised_sensor_at_low_noise_repeats_legitimately(tmp_path):
    """The simulated MPU-6050 at ±16 g, ±2000 deg/s with the 5 Hz DLPF at 1 kHz: most samples
    repeat on all six axes, as often as each axis' own rate gives — no warning."""
    path = tmp_path / "quiet.mcap"
    simulate(SimSettings(scenario="static", seed=2, duration_s=15, dlpf_cfg=6, rate_hz=1000,
                         accel_range_g=16, gyro_range_dps=2000)).write(path)
    data = load_imu(path)
    got = repeated_samples(data.accel, data.gyro)
    assert got.samples > 0.5 * data.n
    assert got.excess < 0.3 * REPEAT_WARN_FRACTION
    assert repeat_warning(data) is None


FLIGHT = SHARED_DATA / "flight_logs"


@pytest.mark.skipif(not (SHARED_DATA / "broad").exists(), reason="no shared data")
def test_no_real_recording_is_warned():
    """BROAD repeats at most 0.50 % of a trial's samples on all six axes (trial 26, the phone
    vibrating), imu_tk, Ferraris and the flight logs none: every one under the threshold."""
    import scipy.io as sio

    worst = 0.0
    for mat in sorted((SHARED_DATA / "broad").glob("*.mat")):
        m = sio.loadmat(mat)
        worst = max(worst, repeated_samples(m["imu_acc"], m["imu_gyr"]).excess)
    assert 0.004 < worst < 0.006 < REPEAT_WARN_FRACTION
    acc = np.loadtxt(SHARED_DATA / "imu_tk_xsens" / "xsens_acc.mat")[:, 1:]
    gyr = np.loadtxt(SHARED_DATA / "imu_tk_xsens" / "xsens_gyro.mat")[:, 1:]
    n = min(len(acc), len(gyr))
    assert repeated_samples(acc[:n], gyr[:n]).samples == 0
    ferraris = np.genfromtxt(SHARED_DATA / "madlab_ferraris" / "example_ferraris_session.csv",
                             delimiter=",", names=True)
    cols = ferraris.dtype.names
    a = np.stack([ferraris[c] for c in cols if c.startswith("acc")], axis=1)
    g = np.stack([ferraris[c] for c in cols if c.startswith("gyr")], axis=1)
    assert repeated_samples(a, g).samples == 0
    from imucal.logs import read_log

    for log in sorted(p for p in FLIGHT.glob("*") if p.suffix.lower() in (".ulg", ".bin")):
        data = read_log(log)
        assert repeated_samples(data.accel, data.gyro).samples == 0, log.name
