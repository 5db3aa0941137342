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


def start_in_motion(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, seconds: float
                    ) -> np.ndarray:
    """The specific force at the first sample (sensor frame, m/s²) of a recording that starts
    in motion, from the samples after it: the accelerometer over the first ``seconds``
    rotated by the gyro (``gyro``: its bias removed) into the first sample's frame and
    averaged there, where linear accelerations average out as in a low-pass in the
    quasi-inertial frame; its norm the readings' mean norm. (The mean over a moving sensor's
    own frame is off by the motion: 11° at the sample flight's 10 s.)"""
    from imucal.algo.attitude import kernels
    from imucal.algo.attitude.gyro_integration import strapdown

    n = max(2, int(np.searchsorted(t, t[0] + seconds)))
    q_i = strapdown(gyro[:n], t[:n], np.array([1.0, 0.0, 0.0, 0.0]))
    a = np.asarray(accel[:n], float)
    m = kernels.rotate(q_i, a).mean(axis=0)
    return m * (float(np.linalg.norm(a, axis=1).mean()) / max(float(np.linalg.norm(m)), 1e-12))
