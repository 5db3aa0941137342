"""`imucal calibrate --method preflight` as a library call: the thesis' pre-flight gyro bias
calibration (:mod:`imucal.algo.attitude.preflight`) on a session of the system standing still
before take-off (motors idling allowed), giving a calibration file whose gyro bias is replaced.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from imucal.algo import gravity as grav
from imucal.algo import quaternion as quat
from imucal.algo.attitude.offline_bias import rest_mask
from imucal.algo.attitude.preflight import (
    DEFAULT_PREFLIGHT,
    PreflightSettings,
    preflight_loop,
    sensor_drift,
)
from imucal.algo.attitude.tilt import initial_attitude
from imucal.analysis.calibrate_settings import check_latitude
from imucal.errors import ImucalError
from imucal.io.calibration_file import Calibration, to_json
from imucal.io.imu_data import ImuData
from imucal.mpu6050 import G0

MIN_STILL_FRACTION = 0.9
MIN_SECONDS = 10.0


@dataclass
class PreflightResult:
    residual_bias: np.ndarray
    """Gyro bias of the samples as given (after the base calibration), sensor frame, rad/s."""
    sigma: np.ndarray
    """1σ of residual_bias, rad/s."""
    bias: np.ndarray
    """The calibration file's new gyro bias (in the measured units' frame), rad/s."""
    up: np.ndarray
    """World up in the sensor frame while standing."""
    seconds: float
    still_fraction: float
    t: np.ndarray
    """Times of the loop's drift estimate over time (decimated), s."""
    drift: np.ndarray
    """The loop's horizontal drift estimate over time (sensor frame, rad/s, decimated)."""
    earth_rate: str
    base: Calibration | None
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    """What the user should act on (no base calibration given …), worded; stderr and --json
    "warnings" (docs/conventions.md §3)."""

    def calibration(self) -> Calibration:
        b = self.base
        if b is None:
            return Calibration(np.zeros(3), np.eye(3), self.bias, np.eye(3), G0)
        # the base's temperature model (and its reference temperature) stay: the samples were
        # corrected with it, so the new bias holds at that reference temperature
        return replace(b, gyro_bias=self.bias, details=None)

    def to_json(self) -> dict[str, Any]:
        obj = to_json(self.calibration())
        m_inv = np.linalg.inv(self.calibration().gyro_matrix)
        obj["gyro"]["bias_sigma"] = np.sqrt((m_inv ** 2) @ self.sigma ** 2).tolist()
        obj["preflight"] = {
            "residual_bias": self.residual_bias.tolist(), "sigma": self.sigma.tolist(),
            "units": "rad/s", "seconds": self.seconds, "still_fraction": self.still_fraction,
            "up_in_sensor": self.up.tolist(), "earth_rate": self.earth_rate,
            "horizontal_axes": "the loop's integral correction",
            "vertical_axis": "mean of the gyro along the vertical",
            "drift_over_time": {"t_s": self.t.tolist(), "drift": self.drift.tolist()},
            "notes": self.notes,
        }
        return obj


def preflight_calibration(data: ImuData, settings: PreflightSettings = DEFAULT_PREFLIGHT,
                          base: Calibration | None = None,
                          latitude_deg: float | None = None) -> PreflightResult:
    """The gyro bias from a still (or idling) pre-flight session. ``data`` are the samples
    with ``base`` applied already (when given); the result's ``bias`` is base's gyro bias
    corrected by what the loop found."""
    if latitude_deg is not None:
        check_latitude(latitude_deg)
    if data.n < 3 or data.duration_s < MIN_SECONDS:
        raise ImucalError(f"preflight calibration needs at least {MIN_SECONDS:g} s of the system "
                          f"standing still; this session has {data.duration_s:.1f} s")
    # still, allowing motor vibration: the rest test on 50 ms averages
    from scipy.ndimage import uniform_filter1d

    w = max(1, int(round(0.05 * data.rate_hz)))
    still = rest_mask(uniform_filter1d(data.gyro, w, axis=0, mode="nearest"),
                      uniform_filter1d(data.accel, w, axis=0, mode="nearest"), data.rate_hz,
                      window_s=1.0, gyro_dps=2.0, acc=0.5)
    frac = float(still.mean())
    if frac < MIN_STILL_FRACTION:
        raise ImucalError(f"preflight calibration needs the system standing still (vibration is "
                          f"fine): only {frac:.0%} of the session is still; record it standing, "
                          f"before take-off, or use --method multi on a pose capture")
    g, a, t = data.gyro, data.accel, data.t
    q, d = preflight_loop(g, a, t, initial_attitude(a, data.rate_hz), settings)
    drift = sensor_drift(q, d)
    up = quat.rotate_inverse(q[-1], np.array([0.0, 0.0, 1.0]))
    # horizontal: the loop's reading at the end, its σ the spread over the last T_max
    tail = t >= t[-1] - min(settings.max_time_constant_s, 0.5 * data.duration_s)
    horiz = drift[-1] - up * float(up @ drift[-1])
    h_sigma = drift[tail].std(axis=0)
    # vertical: the mean gyro along up (its σ with a 0.1 s correlation time)
    along = g @ up
    n_eff = max(1.0, len(g) / max(1.0, 0.1 * data.rate_hz))
    v_mean = float(along.mean())
    v_sigma = float(along.std() / math.sqrt(n_eff))
    notes = []
    earth = "not removed (give --latitude)"
    if latitude_deg is not None:
        omega = grav.earth_rate_enu(latitude_deg)
        v_mean -= float(omega[2])
        h = float(math.hypot(omega[0], omega[1]))
        earth = "vertical part removed; horizontal part not (no heading in 6 axes)"
        notes.append(f"the horizontal Earth rate Ω·cos B = {math.degrees(h):.4f} deg/s is in the "
                     "horizontal axes' estimate (its direction needs the heading)")
    residual = horiz + up * v_mean
    sigma = np.sqrt(h_sigma ** 2 * (1 - up ** 2) + (v_sigma * up) ** 2 + math.radians(0.005) ** 2)
    m = np.eye(3) if base is None else base.gyro_matrix
    b0 = np.zeros(3) if base is None else base.gyro_bias
    warnings = []
    if base is None:
        warnings.append("no --calibration given: the accelerometer and gyro matrices written are "
                     "the identity; give the calibration file to keep them")
    else:
        from imucal.analysis.fuse import calibrated_bias_warning

        other = calibrated_bias_warning(data, residual)
        if other is not None:  # the file written would keep that board's matrices (session 4 T14)
            warnings.append(other + "; the file written keeps its accelerometer part and gyro "
                            "matrix under the new bias")
    k = max(1, int(math.ceil(len(t) / 200)))
    return PreflightResult(residual, sigma, b0 + np.linalg.solve(m, residual), up,
                           data.duration_s, frac, t[::k], drift[::k], earth, base, notes,
                           warnings)
