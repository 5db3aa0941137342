"""fuse --method quaternion after a temperature model (imucal tempcal) has corrected the
samples: the filter narrows its prior of the gyro's remaining temperature coefficient
(QuaternionFilterSettings.bias_tempco_tempcal_dps_per_c), scored against the simulator's
truth."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import yaw_drift_deg

from imucal.algo.temperature_model import PolynomialModel
from imucal.analysis.fuse import fuse
from imucal.analysis.fuse_settings import fuse_settings
from imucal.io.calibration_file import (
    TEMPERATURE_MODEL_APPLIED,
    Calibration,
    TemperatureCorrection,
    apply_calibration,
)
from imucal.io.load import load_imu
from imucal.sim.simulator import SimSettings, simulate

OFFSET_DPS = 0.3
"""The static gyro bias left off, as imucal.sim.truth.calibrated_with_truth leaves it."""


def _with_tempcal(path, slope_error_dps_per_c: float, seed: int):
    """The session calibrated with its true static errors (the gyro bias OFFSET_DPS off) and a
    linear temperature model whose gyro slopes are the simulator's drawn ones off by up to
    ``slope_error_dps_per_c`` per axis (a tempcal's error); and the residual gyro bias's truth
    (N×3, rad/s): the offset and the slope error at the sample's temperature, through the
    calibration's matrix."""
    d0 = load_imu(path)
    tp = d0.truth_params
    assert tp is not None and d0.temp is not None
    m = np.array(tp["gyro_calibration"]["matrix"])
    t_ref = float(tp["temp_ref_c"])
    err = np.radians(slope_error_dps_per_c) * np.random.default_rng(seed).uniform(-1, 1, 3)
    slope = np.array(tp["gyro_tempco"]) + err
    lo, hi = float(d0.temp.min()) - 1.0, float(d0.temp.max()) + 1.0
    zero = PolynomialModel(t_ref, np.zeros((3, 2)), lo, hi)
    model = TemperatureCorrection(zero, PolynomialModel(t_ref, np.column_stack(
        [np.zeros(3), slope]), lo, hi), t_ref)
    off = np.radians(OFFSET_DPS) * np.ones(3)
    cal = Calibration(np.array(tp["accel_bias"]), np.array(tp["accel_calibration"]["matrix"]),
                      np.array(tp["gyro_bias"]) + off, m, 9.81, temperature=model,
                      reference_temperature_c=t_ref)
    d = apply_calibration(d0, cal)
    truth = ((np.array(tp["gyro_tempco"]) - slope)[None] * (d0.temp - t_ref)[:, None] - off) @ m.T
    return d, truth


@pytest.mark.parametrize("seed", [0, 5])
def test_quaternion_filter_after_a_tempcal_learns_no_slope_from_noise(tmp_path, seed):
    """Simulated drones (180 s, 1.5 g of rotor vibration; the IMU warms by 6 °C after
    power-up) calibrated with a tempcal whose gyro slopes are off by up to 0.01 deg/s/°C: the
    note says the model was applied, and against the truth the bias estimate's worst error
    after 10 s is below 0.6 mrad/s and below half of what the datasheet's bound on the
    coefficient gives (its c took the rests' noise as a slope: seeds 0 / 5 1.21 / 2.50 mrad/s,
    now 0.44 / 0.51; yaw drift 2.52 / 4.45 → 0.40 / 2.29°, VQF 18.5 / 34.2°); the yaw drift is
    VQF's or less and the inclination RMSE within 2 % of the datasheet bound's (2.10 / 2.13 →
    2.04 / 2.08°)."""
    from imucal.analysis.fuse import inclination_rmse_deg

    p = tmp_path / "drone.mcap"
    simulate(SimSettings(scenario="drone", seed=seed, vibration_g=1.5)).write(p)
    d, truth = _with_tempcal(p, 0.01, seed)
    assert TEMPERATURE_MODEL_APPLIED in d.notes and d.truth_q is not None
    wide = dataclasses.replace(d, notes=[n for n in d.notes if n != TEMPERATURE_MODEL_APPLIED])
    new = fuse(d, fuse_settings("quaternion"))
    old = fuse(wide, fuse_settings("quaternion"))
    vqf = fuse(d, fuse_settings("vqf"))
    assert any("remaining temperature coefficient" in n for n in new.notes)
    assert not any("remaining temperature coefficient" in n for n in old.notes)
    sel = d.t > d.t[0] + 10.0
    e_new = float(np.abs(new.bias[sel] - truth[sel]).max())
    e_old = float(np.abs(old.bias[sel] - truth[sel]).max())
    assert e_new < 6e-4 and e_new < 0.5 * e_old, (e_new, e_old)
    assert yaw_drift_deg(new.q, d.truth_q) <= yaw_drift_deg(vqf.q, d.truth_q)
    assert inclination_rmse_deg(new.q, d.truth_q) <= 1.02 * inclination_rmse_deg(old.q,
                                                                                 d.truth_q)


@pytest.mark.parametrize("seed", [0, 5])
def test_smoother_after_a_tempcal_learns_no_slope_from_noise(tmp_path, seed):
    """The smoother (its passes run the quaternion filter, its offline bias the same prior
    of c) on the drones of the test above: against the truth its worst bias error after
    10 s is below 0.6 mrad/s and the datasheet bound's (0.53 / 0.58 → 0.45 / 0.56 mrad/s),
    its yaw drift below half the datasheet bound's (4.46 / 5.11 → 0.30 / 2.06°) and offline
    VQF's or less (13.2 / 33.2°)."""
    p = tmp_path / "drone.mcap"
    simulate(SimSettings(scenario="drone", seed=seed, vibration_g=1.5)).write(p)
    d, truth = _with_tempcal(p, 0.01, seed)
    assert d.truth_q is not None
    wide = dataclasses.replace(d, notes=[n for n in d.notes if n != TEMPERATURE_MODEL_APPLIED])
    new = fuse(d, fuse_settings("smoother"))
    old = fuse(wide, fuse_settings("smoother"))
    off = fuse(d, fuse_settings("vqf-offline"))
    sel = d.t > d.t[0] + 10.0
    e_new = float(np.abs(new.bias[sel] - truth[sel]).max())
    e_old = float(np.abs(old.bias[sel] - truth[sel]).max())
    y_new, y_old = yaw_drift_deg(new.q, d.truth_q), yaw_drift_deg(old.q, d.truth_q)
    assert e_new < min(e_old, 6e-4) and y_new < 0.5 * y_old, (e_new, e_old, y_new, y_old)
    assert y_new <= yaw_drift_deg(off.q, d.truth_q)
