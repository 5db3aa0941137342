"""A gyro read with the wrong full-scale range (session 6, T6-5): ±2000 deg/s counts read as
±500 turn the attitude 4× too little and gave 16–19° of inclination RMSE with no word, while a
wrong accelerometer range is refused. The gyro's tilt against the accelerometer's
(imucal/algo/attitude/gyro_scale.py) says so — and says nothing on correct data: the sample
logs, simulated flights and hand-held sessions, the BROAD trials, imu_tk's and the Ferraris
recordings (a multirotor in flight, whose accelerometer shows no tilt, gets no verdict)."""

from __future__ import annotations

import dataclasses
import glob
import json
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_DATA, broad_trial, run_here

from imucal.algo.attitude.gyro_scale import gyro_scale_fit, tilt_misfit_deg
from imucal.analysis.fuse import fuse, inclination_rmse_deg
from imucal.analysis.fuse_settings import fuse_settings
from imucal.analysis.gyro_range_check import gyro_range_warning, range_ratio
from imucal.io.imu_csv import CsvUnits
from imucal.io.imu_data import ImuData
from imucal.io.load import load_imu
from imucal.sim.simulator import SimSettings, simulate

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_LOGS = sorted((ROOT / "sample_logs").glob("*.mcap"))
COUNTS = ["--accel-unit", "counts", "--accel-range", "16", "--gyro-unit", "counts"]


@pytest.fixture(scope="module")
def flight() -> ImuData:
    return load_imu(ROOT / "sample_logs" / "flight.mcap")


def counts_csv(data: ImuData, path: Path, gyro_range: int) -> Path:
    """``data`` as an Arduino sketch prints it: counts at ±16 g and ±``gyro_range`` deg/s."""
    lsb = 32768 / gyro_range
    a = np.round(data.accel / 9.80665 * 2048)
    g = np.clip(np.round(np.degrees(data.gyro) * lsb), -32768, 32767)
    np.savetxt(path, np.c_[data.t, a, g], delimiter=",", header="t,ax,ay,az,gx,gy,gz",
               comments="", fmt=["%.6f"] + ["%d"] * 6)
    return path


def read_counts(path: Path, gyro_range: int) -> ImuData:
    return load_imu(path, CsvUnits(accel_unit="counts", accel_range=16, gyro_unit="counts",
                                   gyro_range=gyro_range))


@pytest.mark.parametrize("read_as", [1000, 500, 250])
def test_a_gyro_read_with_too_small_a_range_is_named(flight, tmp_path, read_as):
    path = counts_csv(flight, tmp_path / "c2000.csv", 2000)
    assert gyro_range_warning(read_counts(path, 2000)) is None
    data = dataclasses.replace(read_counts(path, read_as), truth_q=flight.truth_q)
    w = gyro_range_warning(data)
    assert w is not None and "is --gyro-range 2000?" in w and f"±{read_as} deg/s" in w, w
    turns = float(re.search(r"turns ([0-9.]+)×", w).group(1))  # type: ignore[union-attr]
    assert turns == pytest.approx(read_as / 2000, rel=0.15)
    r = fuse(data, fuse_settings("vqf-offline"))
    assert w in r.warnings
    assert flight.truth_q is not None
    assert inclination_rmse_deg(r.q, flight.truth_q) > 10  # what the warning is about


def test_a_gyro_read_with_too_large_a_range_is_named(flight, tmp_path):
    """±500 deg/s counts read as ±2000: the gyro 4× too fast (the flight stays within
    ±500 deg/s)."""
    assert np.degrees(np.abs(flight.gyro)).max() < 500
    path = counts_csv(flight, tmp_path / "c500.csv", 500)
    assert gyro_range_warning(read_counts(path, 500)) is None
    w = gyro_range_warning(read_counts(path, 2000))
    assert w is not None and "is --gyro-range 500?" in w and "turns 4" in w, w


def test_the_warning_reaches_stderr_and_json(flight, tmp_path):
    path = counts_csv(flight, tmp_path / "c2000.csv", 2000)
    p = run_here("fuse", str(path), *COUNTS, "--gyro-range", "500", "--method", "smoother",
                 "--json")
    obj = json.loads(p.stdout)
    assert any("is --gyro-range 2000?" in w for w in obj["warnings"])
    assert "is --gyro-range 2000?" in p.stderr
    p = run_here("fuse", str(path), *COUNTS, "--gyro-range", "2000", "--json")
    assert not any("gyro-range" in w for w in json.loads(p.stdout)["warnings"])


def test_the_fit_finds_the_scale_against_truth(tmp_path):
    """A simulated flight (an uncalibrated board) with its gyro ×¼: the fitted scale is 4
    within 15 %, and at the true scale the tilt misfit is a few degrees."""
    path = tmp_path / "f.mcap"
    simulate(SimSettings(scenario="flight", seed=3, duration_s=60.0)).write(path)
    d = load_imu(path)
    b = d.gyro[:200].mean(axis=0)  # the simulated flight starts still
    whole = [slice(0, d.n)]
    m1, pairs = tilt_misfit_deg(d.gyro, d.accel, d.t, d.rate_hz, b, 1.0, whole)
    assert pairs > 50 and m1 < 8.0
    fit = gyro_scale_fit(d.gyro / 4, d.accel, d.t, d.rate_hz, b / 4, whole)
    assert fit is not None and fit.clear and range_ratio(fit.scale) == 4.0, fit
    assert gyro_range_warning(d) is None
    w = gyro_range_warning(dataclasses.replace(d, gyro=d.gyro / 4))
    assert w is not None and "the recording's gyro range (±500 deg/s)" in w, w


@pytest.mark.parametrize("path", SAMPLE_LOGS, ids=lambda p: p.name)
def test_no_false_alarm_on_the_sample_logs(path):
    assert gyro_range_warning(load_imu(path)) is None


@pytest.mark.parametrize("scenario,seed", [("flight", 1), ("flight", 4), ("hand-held", 2),
                                           ("drone", 1), ("multi-position", 3)])
def test_no_false_alarm_on_simulations(tmp_path, scenario, seed):
    path = tmp_path / "s.mcap"
    gaps = 3 if scenario == "flight" else 0
    simulate(SimSettings(scenario=scenario, seed=seed, gaps=gaps)).write(path)
    assert gyro_range_warning(load_imu(path)) is None


BROAD = sorted(glob.glob(str(SHARED_DATA / "broad" / "*.mat")))


@pytest.mark.skipif(not BROAD, reason="../shared/data/broad not present")
def test_broad_trials_no_false_alarm_and_scaled_ones_named():
    for f in BROAD:
        d, _ = broad_trial(f)
        assert gyro_range_warning(d) is None, f
        if "rotation" in f:  # the accelerometer shows the rotation: a scale error is named
            for k in (0.125, 4.0):
                w = gyro_range_warning(dataclasses.replace(d, gyro=d.gyro * k))
                assert w is not None and f"a factor of {max(k, 1 / k):g}" in w, (f, k)


@pytest.mark.skipif(not (SHARED_DATA / "imu_tk_xsens").exists(), reason="no shared data")
def test_imu_tk_and_ferraris_no_false_alarm():
    import pandas as pd

    acc = np.loadtxt(SHARED_DATA / "imu_tk_xsens" / "xsens_acc.mat")
    gyr = np.loadtxt(SHARED_DATA / "imu_tk_xsens" / "xsens_gyro.mat")
    # the counts by imu_tk's published bias and scales (../shared/data/README.md)
    a = (acc[:, 1:] - [33124.18, 33275.18, 32364.42]) / [414.5, 412.0, 414.6]
    g = (gyr[:, 1:] - [32777.14, 32459.81, 32511.84]) / [4778, 4764, 4774]
    d = ImuData(t=acc[:, 0] - acc[0, 0], accel=a, gyro=g, temp=None, rate_hz=100.0,
                source="csv", name="xsens")
    assert gyro_range_warning(d) is None
    assert gyro_range_warning(dataclasses.replace(d, gyro=g * 2)) is not None
    df = pd.read_csv(SHARED_DATA / "madlab_ferraris" / "example_ferraris_session.csv")
    n = len(df)
    d = ImuData(t=np.arange(n) / 102.4, accel=df[["acc_x", "acc_y", "acc_z"]].to_numpy(),
                gyro=np.radians(df[["gyr_x", "gyr_y", "gyr_z"]].to_numpy()), temp=None,
                rate_hz=102.4, source="csv", name="ferraris")
    assert gyro_range_warning(d) is None
    assert gyro_range_warning(dataclasses.replace(d, gyro=d.gyro / 8)) is not None


def test_range_ratio():
    assert range_ratio(3.68) == 4.0 and range_ratio(0.132) == 0.125 and range_ratio(1.0) is None
    assert range_ratio(3.0) is None


def test_the_scan_integration_is_strapdowns(flight):
    from imucal.algo.attitude.gyro_integration import strapdown
    from imucal.algo.attitude.gyro_scale import integrated_blocks

    want = strapdown(flight.gyro, flight.t, np.array([1.0, 0.0, 0.0, 0.0]))
    for block in (1000, 1 << 14):
        got = np.concatenate([q for _, _, q in integrated_blocks(flight.gyro, flight.t, block)])
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def _si_csv(data: ImuData, path: Path) -> Path:
    np.savetxt(path, np.c_[data.t, data.accel, data.gyro], delimiter=",",
               header="t,ax,ay,az,gx,gy,gz", comments="", fmt="%.9g")
    return path


def test_a_rad_per_s_csv_read_as_deg_per_s_is_named(flight, tmp_path):
    """Finding T8-8: rad/s read with --gyro-unit dps (57.3× too slow) got no word — the check
    knew the range ratios 2, 4, 8 only — and a 70° attitude error on BROAD trial 01."""
    path = _si_csv(flight, tmp_path / "rads.csv")
    assert gyro_range_warning(load_imu(path, CsvUnits(gyro_unit="rads"))) is None
    data = load_imu(path, CsvUnits(gyro_unit="dps"))
    w = gyro_range_warning(data)
    assert w is not None and "is --gyro-unit rads?" in w and "--gyro-unit dps" in w, w
    turns = float(re.search(r"turns ([0-9.]+)×", w).group(1))  # type: ignore[union-attr]
    assert turns == pytest.approx(np.pi / 180, rel=0.15)
    proc = run_here("fuse", path, "--gyro-unit", "dps", "--method", "quaternion")
    assert "is --gyro-unit rads?" in proc.stderr


@pytest.mark.skipif(not BROAD, reason="../shared/data/broad not present")
def test_broad_trial_01_in_rad_per_s_read_as_deg_per_s(tmp_path):
    trial = next(f for f in BROAD if "01_" in Path(f).name)
    d, _ = broad_trial(trial)
    path = _si_csv(d, tmp_path / "01.csv")
    w = gyro_range_warning(load_imu(path, CsvUnits(gyro_unit="dps")))
    assert w is not None and "is --gyro-unit rads?" in w, w
    # (deg/s read as rad/s is refused by the CSV's range check: 320 "rad/s")
