"""A simulated session seen through a calibration made from its own true errors: what the attitude
tests and bench/bench_attitude.py score a filter's gyro-bias estimate against."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from imucal.errors import ImucalError

if TYPE_CHECKING:
    from imucal.io.imu_data import ImuData


def calibrated_with_truth(path: str | Path, offset_dps: float = 0.3
                          ) -> tuple[ImuData, np.ndarray]:
    """The session at ``path`` calibrated with its true errors but the gyro bias left
    ``offset_dps`` (deg/s) off on every axis (a realistic residual), and the residual bias'
    truth over time (N×3, rad/s, sensor frame): the drawn temperature coefficient at the
    sensor's temperature (5 s mean) minus the offset, through the gyro matrix."""
    from scipy.ndimage import uniform_filter1d

    from imucal.io.calibration_file import Calibration, apply_calibration
    from imucal.io.load import load_imu

    d0 = load_imu(path)
    tp = d0.truth_params
    if tp is None:
        raise ImucalError(f"{path}: holds no simulator truth (a simulated session is needed)")
    off = np.radians(offset_dps) * np.ones(3)
    m = np.array(tp["gyro_calibration"]["matrix"])
    d = apply_calibration(d0, Calibration(
        np.array(tp["accel_bias"]), np.array(tp["accel_calibration"]["matrix"]),
        np.array(tp["gyro_bias"]) + off, m, 9.81))
    temp = uniform_filter1d(d0.temp, max(1, int(5 * d0.rate_hz)), mode="nearest")
    truth = (np.array(tp["gyro_tempco"])[None] * (temp - tp["temp_ref_c"])[:, None] - off) @ m.T
    return d, truth
