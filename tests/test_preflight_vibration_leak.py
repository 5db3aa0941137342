"""The pre-flight bias of the horizontal gyro axes does not take in the vertical axis' bias
through the idling motors' vibration (finding T9-13).

The loop aligns with the accelerometer's direction sample by sample; under rotor vibration the
mean of those directions is not the direction of the mean and wanders by several mrad as the
motors beat (simulated seed 6: 0.5 s means of the directions 2–15 mrad apart, of the vectors
within 1.5 mrad). The loop splits the gyro into horizontal and vertical about that wandering up,
so the vertical bias (up to 20 deg/s uncalibrated) turns into the horizontal axes by the tilt
wander, lagged by the loop: seed 6 (vertical bias −11.7 deg/s) had its y axis 0.77 mrad/s
(6.9σ) off at take-off, with or without the board warming (without the vibration 0.005).
The method's own error is now taken from the loop run on the gyro model with the recorded
accelerometer (was: its mean), which has the same wander and cancels it."""

from __future__ import annotations

import numpy as np
import pytest

from imucal.algo import quaternion as quat
from imucal.analysis.preflight import preflight_calibration
from imucal.io.load import load_imu
from imucal.sim.simulator import SimSettings, simulate


def _end_truth(d) -> np.ndarray:
    """The simulator's gyro error over the last 5 s (bias, random walk, temperature; the
    vertical Earth rate taken out as --latitude does), rad/s."""
    tp = d.truth_params
    ev = np.array([0.0, 0.0, tp["earth_rate_enu"][2]])
    w = d.truth_omega + quat.rotate_inverse(d.truth_q, ev)
    err = d.gyro - w @ np.array(tp["gyro_T"]).T
    return err[-int(5 * d.rate_hz):].mean(axis=0)


@pytest.mark.parametrize(("seed", "before"), [(6, 0.775e-3), (30, 0.435e-3)])
def test_the_vertical_bias_does_not_leak_into_the_horizontal_axes(tmp_path, seed, before):
    """Seeds 1–30 (120 s, warming 1.9 °C, idling): worst horizontal error 0.78 → 0.23 mrad/s,
    worst |z| 6.9 → 1.9 (seed 30: 0.44 mrad/s, 3.0σ → 0.09)."""
    p = tmp_path / "g.mcap"
    simulate(SimSettings(scenario="preflight", seed=seed, duration_s=120.0)).write(p)
    d = load_imu(p)
    r = preflight_calibration(d, latitude_deg=50.45)
    err = r.residual_bias - _end_truth(d)
    horizontal = err - r.up * float(r.up @ err)
    assert np.linalg.norm(horizontal) < 0.3 * before, (horizontal, before)
    assert np.all(np.abs(err / r.sigma) < 2.5), err / r.sigma
