"""Tilt from the accelerometer alone (docs/conventions.md §2): roll = atan2(ay, az),
pitch = atan2(−ax, √(ay² + az²)); yaw is unknown (0)."""

from __future__ import annotations

import numpy as np

from imucal.algo import quaternion as quat


def tilt_angles(accel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(roll, pitch) in rad from the specific force (N×3, sensor frame)."""
    a = np.asarray(accel, float)
    return np.arctan2(a[..., 1], a[..., 2]), np.arctan2(-a[..., 0], np.hypot(a[..., 1], a[..., 2]))


def tilt_quaternion(accel: np.ndarray, yaw: np.ndarray | float = 0.0) -> np.ndarray:
    roll, pitch = tilt_angles(accel)
    return quat.from_euler(roll, pitch, np.broadcast_to(yaw, np.shape(roll)))


def initial_attitude(accel: np.ndarray, rate_hz: float, seconds: float = 0.5) -> np.ndarray:
    """Start attitude from the mean accelerometer reading over the first ``seconds``."""
    n = max(1, int(round(seconds * rate_hz)))
    return tilt_quaternion(np.mean(np.asarray(accel)[:n], axis=0))
