"""The `smoother` method: an offline estimator that uses the whole recording.

Two zero-lag estimates of the vertical, averaged:

  * zero-phase: the gyro is integrated with the offline bias trajectory (rest periods,
    interpolated in time) into a quasi-inertial frame I; the accelerometer, rotated into I, is
    low-passed forward and backward (``sosfiltfilt``, second-order Butterworth at √2/(2πτ)), and
    the low-passed vector is turned to vertical at every sample. Linear accelerations average out
    in I; the two-way filter has no lag.
  * forward–backward: the causal quaternion filter run forward, and backward in time, with the
    same bias trajectory; their verticals averaged, so each pass's low-pass lag cancels the
    other's.

The output keeps the heading of the zero-phase estimate (yaw from 6 axes drifts) and turns its
vertical onto the average by the smallest rotation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from imucal.algo.attitude import kernels
from imucal.algo.attitude.gyro_integration import strapdown
from imucal.algo.attitude.offline_bias import bias_trajectory, rest_mask
from imucal.algo.attitude.quaternion_filter import QuaternionFilterSettings, quaternion_filter
from imucal.algo.attitude.tilt import initial_attitude


@dataclass(frozen=True)
class SmootherSettings:
    tau_s: float = 3.0
    """Accelerometer low-pass time constant of both estimates, s."""
    weight_fb: float = 0.5
    """Weight of the forward–backward estimate in the average (the rest: zero-phase)."""
    rest_s: float = 1.5
    rest_gyro_dps: float = 2.0
    rest_acc: float = 0.5


DEFAULT_SMOOTHER = SmootherSettings()


def _unit_mean(a: np.ndarray, b: np.ndarray, w: float) -> np.ndarray:
    u = (1 - w) * a + w * b
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def offline_bias(gyro, accel, t, rate_hz, s: SmootherSettings = DEFAULT_SMOOTHER):
    """Rest-period bias trajectory; without rests, the online filter's final estimate."""
    rest = rest_mask(gyro, accel, rate_hz, s.rest_s, s.rest_gyro_dps, s.rest_acc)
    fallback = None
    if not rest.any():
        _, b_online, _ = quaternion_filter(gyro, accel, t, initial_attitude(accel, rate_hz))
        fallback = b_online[-1]
    return bias_trajectory(t, gyro, rest, fallback=fallback), rest


def zero_phase(gyro, accel, t, rate_hz, bias, tau_s: float) -> np.ndarray:
    """The zero-phase estimate (module docstring); needs regular sampling for the filter."""
    q_i = strapdown(gyro - bias, t, np.array([1.0, 0.0, 0.0, 0.0]))
    a_i = kernels.rotate(q_i, accel)
    fc = math.sqrt(2.0) / (2.0 * math.pi * tau_s)
    sos = signal.butter(2, min(fc, 0.45 * rate_hz), fs=rate_hz, output="sos")
    lp = signal.sosfiltfilt(sos, a_i, axis=0) if len(t) > 12 else a_i
    return kernels.align_vertical(q_i, np.ascontiguousarray(lp))


def forward_backward(gyro, accel, t, rate_hz, bias, tau_s: float) -> np.ndarray:
    """Average vertical of the quaternion filter run forward and backward in time."""
    qs = QuaternionFilterSettings(tau_s=tau_s)
    qf, _, _ = quaternion_filter(gyro, accel, t, initial_attitude(accel, rate_hz), qs, bias=bias)
    rev = slice(None, None, -1)
    # in reversed time the step that ends at sample k starts at k+1, whose reading covers it
    g_next = np.vstack([gyro[1:], gyro[-1:]])
    b_next = np.vstack([bias[1:], bias[-1:]])
    qb, _, _ = quaternion_filter(-g_next[rev], accel[rev], (t[-1] - t)[rev],
                                 initial_attitude(accel[rev], rate_hz), qs, bias=-b_next[rev])
    u = _unit_mean(kernels.up_in_sensor(qf), kernels.up_in_sensor(qb[rev]), 0.5)
    return kernels.turn_vertical(qf, u)


def smooth(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, rate_hz: float,
           settings: SmootherSettings = DEFAULT_SMOOTHER) -> tuple[np.ndarray, np.ndarray]:
    """Offline attitude (N×4) and the gyro bias trajectory used (N×3, rad/s)."""
    gyro = np.asarray(gyro, float)
    accel = np.asarray(accel, float)
    t = np.asarray(t, float)
    bias, _ = offline_bias(gyro, accel, t, rate_hz, settings)
    q_zp = zero_phase(gyro, accel, t, rate_hz, bias, settings.tau_s)
    if settings.weight_fb <= 0:
        return q_zp, bias
    q_fb = forward_backward(gyro, accel, t, rate_hz, bias, settings.tau_s)
    u = _unit_mean(kernels.up_in_sensor(q_zp), kernels.up_in_sensor(q_fb), settings.weight_fb)
    return kernels.turn_vertical(q_zp, u), bias
