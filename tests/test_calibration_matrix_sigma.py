"""The calibration's own gyro matrix 1σ (the file's ``gyro.matrix_sigma``) reaches the
quaternion filter's tilt anchors: read from the file, carried by apply_calibration as
ImuData.gyro_matrix_sigma (zeros for a calibration with the simulator's true errors), and
taken by fuse for the gyro's remaining scale and cross-axis errors in place of the fixed
level_gyro_scale_calibrated_sigma (0.0015), which on an exactly calibrated simulated flight
cost the heading what VQF's holds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from imucal.algo.attitude.quaternion_filter import METHOD_QUATERNION, calibrated_anchors
from imucal.io.calibration_file import FORMAT, apply_calibration, from_json


def _cal_json(**gyro_extra) -> dict:
    return {"format": FORMAT, "gravity": 9.81,
            "accel": {"bias": [0.0, 0.0, 0.0], "matrix": np.eye(3).tolist()},
            "gyro": {"bias": [0.01, -0.02, 0.003], "matrix": np.eye(3).tolist(), **gyro_extra}}


def test_matrix_sigma_read_from_the_file_and_carried_by_the_samples():
    sg = np.array([[1e-4, 2e-5, 3e-5], [4e-5, 2e-4, 5e-5], [6e-5, 7e-5, 3e-4]])
    cal = from_json(_cal_json(matrix_sigma=sg.tolist()))
    assert cal.gyro_matrix_sigma is not None
    np.testing.assert_array_equal(cal.gyro_matrix_sigma, sg)
    from imucal.io.imu_data import ImuData

    n = 10
    d = ImuData(t=np.arange(n) * 0.01, accel=np.tile([0.0, 0.0, 9.81], (n, 1)),
                gyro=np.zeros((n, 3)), temp=None, rate_hz=100.0, source="test", name="x")
    assert d.gyro_matrix_sigma is None
    dc = apply_calibration(d, cal)
    np.testing.assert_array_equal(dc.gyro_matrix_sigma, sg)
    np.testing.assert_allclose(dc.gyro, -np.array([0.01, -0.02, 0.003])[None] * np.ones((n, 1)))


@pytest.mark.parametrize("bad", [None, [[1e-4, 0.0], [0.0, 1e-4]], [[-1e-4] * 3] * 3,
                                 [[float("nan")] * 3] * 3, "big"])
def test_matrix_sigma_absent_or_malformed_is_none(bad):
    """Absent, not 3×3, negative, NaN or not numbers: None (the calibration stays usable;
    fuse falls back to the fixed residual)."""
    extra = {} if bad is None else {"matrix_sigma": bad}
    assert from_json(_cal_json(**extra)).gyro_matrix_sigma is None


def test_calibrated_anchors_take_the_matrix_sigma():
    """RMS of the diagonal's σ for the scale errors, of the off-diagonal entries' for the
    cross-axis; the fixed value without one."""
    sg = np.array([[1e-4, 2e-5, 2e-5], [2e-5, 2e-4, 2e-5], [2e-5, 2e-5, 2e-4]])
    s = calibrated_anchors(METHOD_QUATERNION, sg)
    assert s.level_gyro_scale_sigma == pytest.approx(np.sqrt((1e-8 + 4e-8 + 4e-8) / 3))
    assert s.level_gyro_cross_axis_sigma == pytest.approx(2e-5)
    f = calibrated_anchors(METHOD_QUATERNION)
    assert f.level_gyro_scale_sigma == METHOD_QUATERNION.level_gyro_scale_calibrated_sigma
    assert f.level_gyro_cross_axis_sigma == METHOD_QUATERNION.level_gyro_scale_calibrated_sigma
    assert s.level_accel_tilt_sigma_rad == f.level_accel_tilt_sigma_rad \
        == METHOD_QUATERNION.level_accel_tilt_calibrated_sigma_rad


def test_exact_calibration_keeps_the_heading_below_vqf(tmp_path):
    """Flight seed 9 calibrated with its true errors (matrix σ 0): the quaternion method's
    yaw drift against the simulator's attitude is below VQF's run on the same samples
    (measured 1.42° against 2.49°) and below its own with the fixed 0.0015 residual (the
    same samples told no σ)."""
    from imucal.algo import quaternion as quat
    from imucal.analysis.fuse import fuse
    from imucal.analysis.fuse_settings import fuse_settings
    from imucal.sim.simulator import SimSettings, simulate
    from imucal.sim.truth import calibrated_with_truth

    def yaw_drift_deg(q, q_true):
        _, _, y = quat.to_euler(quat.multiply(q, quat.conjugate(q_true)))
        y = np.degrees(np.unwrap(y))
        return float(np.abs(y - y[0]).max())

    p = tmp_path / "f9.mcap"
    simulate(SimSettings(scenario="flight", seed=9)).write(p)
    d, _ = calibrated_with_truth(p)
    assert d.gyro_matrix_sigma is not None and not np.any(d.gyro_matrix_sigma)
    own = yaw_drift_deg(fuse(d, fuse_settings("quaternion")).q, d.truth_q)
    fixed = yaw_drift_deg(fuse(dataclasses.replace(d, gyro_matrix_sigma=None),
                               fuse_settings("quaternion")).q, d.truth_q)
    vqf = yaw_drift_deg(fuse(d, fuse_settings("vqf")).q, d.truth_q)
    assert own < 0.8 * vqf, (own, vqf)
    assert own < 0.8 * fixed, (own, fixed)
