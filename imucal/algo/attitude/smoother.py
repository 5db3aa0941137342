"""The `smoother` method: an offline estimator that uses the whole recording.

Two zero-lag estimates of the vertical, averaged:

  * zero-phase: the gyro is integrated with the offline bias trajectory into a quasi-inertial
    frame I; the accelerometer, rotated into I, is
    low-passed forward and backward (``sosfiltfilt``, second-order Butterworth at √2/(2πτ)), and
    the low-passed vector is turned to vertical at every sample. Linear accelerations average out
    in I; the two-way filter has no lag.
  * forward–backward: the causal quaternion filter run forward, and backward in time, with the
    same bias trajectory; their verticals averaged, so each pass's low-pass lag cancels the
    other's.

The offline bias trajectory is a two-filter smoother of the quaternion filter's Kalman bias
estimate: the filter run forward, and backward in time (each starting from an alignment when
its end of the recording is still), their estimates combined with inverse-variance weights, so
the bias at every sample uses the whole recording and has a σ.

Coordinated turns (as the quaternion filter detects them, forward or backward) are left out of
both estimates' accelerometer.

The output keeps the heading of the zero-phase estimate (yaw from 6 axes drifts) and turns its
vertical onto the average by the smallest rotation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imucal.algo.attitude import kernels
from imucal.algo.attitude.gyro_integration import strapdown
from imucal.algo.attitude.offline_bias import still_start
from imucal.algo.attitude.quaternion_filter import (
    QuaternionFilterSettings,
    quaternion_filter,
    run_quaternion_filter,
    turn_mask,
)
from imucal.algo.attitude.tilt import initial_attitude


@dataclass(frozen=True)
class SmootherSettings:
    tau_s: float = 3.0
    """Accelerometer low-pass time constant of both estimates, s."""
    weight_fb: float = 0.3
    """Weight of the forward–backward estimate in the average (the rest: zero-phase); 0.3
    from BROAD and three simulated flights (bench/bench_attitude.py), where 0.5 was within
    2 % in the mean."""
    bias: QuaternionFilterSettings = QuaternionFilterSettings()
    """The filter whose Kalman bias estimate, run both ways, gives the bias trajectory."""


DEFAULT_SMOOTHER = SmootherSettings()


def _unit_mean(a: np.ndarray, b: np.ndarray, w: float) -> np.ndarray:
    u = (1 - w) * a + w * b
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def _reverse(gyro: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gyro and times for a pass backward in time: in reversed time the step that ends at
    sample k starts at k+1, whose reading covers it, and turns the other way."""
    g_next = np.vstack([gyro[1:], gyro[-1:]])
    return -g_next[::-1], (t[-1] - t)[::-1]


def offline_bias(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, rate_hz: float,
                 s: SmootherSettings = DEFAULT_SMOOTHER, temp: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bias trajectory (N×3) and its 1σ (N×3), rad/s: the forward and backward Kalman bias
    estimates combined by inverse variance; and the turns to leave out (N, either pass)."""
    if len(t) < 3:
        return np.zeros((len(t), 3)), np.full((len(t), 3), np.inf), np.zeros(len(t), bool)
    b0, s0 = still_start(gyro, accel, rate_hz) or (None, None)
    fwd = run_quaternion_filter(gyro, accel, t, initial_attitude(accel, rate_hz), s.bias, b0,
                                s0, temp=temp)
    gr, tr = _reverse(gyro, t)
    ar = accel[::-1]
    b1, s1 = still_start(gr, ar, rate_hz) or (None, None)
    bwd = run_quaternion_filter(gr, ar, tr, initial_attitude(ar, rate_hz), s.bias, b1, s1,
                                temp=None if temp is None else np.asarray(temp)[::-1])
    # the backward pass's bias at reversed sample j belongs to the step that ends at k = N−1−j,
    # whose reading is sample k+1: shift back by one, and turn the sign
    bb = -np.vstack([bwd.bias[::-1][1:], bwd.bias[:1]])
    sb = np.vstack([bwd.bias_sigma[::-1][1:], bwd.bias_sigma[:1]])
    wf, wb = 1.0 / fwd.bias_sigma ** 2, 1.0 / sb ** 2
    bias = (wf * fwd.bias + wb * bb) / (wf + wb)
    turns = turn_mask(fwd.turning, t, s.bias) | turn_mask(bwd.turning, tr, s.bias)[::-1]
    return bias, 1.0 / np.sqrt(wf + wb), turns


def zero_phase(gyro, accel, t, rate_hz, bias, tau_s: float,
               leave_out: np.ndarray | None = None) -> np.ndarray:
    """The zero-phase estimate (module docstring); needs regular sampling for the filter.
    ``leave_out`` (N): samples whose accelerometer is replaced, in frame I, by the
    interpolation between its neighbours (coordinated turns)."""
    q_i = strapdown(gyro - bias, t, np.array([1.0, 0.0, 0.0, 0.0]))
    a_i = kernels.rotate(q_i, accel)
    if leave_out is not None and leave_out.any() and not leave_out.all():
        keep = ~leave_out
        a_i = np.stack([np.interp(t, t[keep], a_i[keep, c]) for c in range(3)], axis=1)
    fc = math.sqrt(2.0) / (2.0 * math.pi * tau_s)
    from scipy import signal  # only when the smoother runs (issue 19 item 3)

    sos = signal.butter(2, min(fc, 0.45 * rate_hz), fs=rate_hz, output="sos")
    lp = signal.sosfiltfilt(sos, a_i, axis=0) if len(t) > 12 else a_i
    return kernels.align_vertical(q_i, np.ascontiguousarray(lp))


def forward_backward(gyro, accel, t, rate_hz, bias, tau_s: float) -> np.ndarray:
    """Average vertical of the quaternion filter run forward and backward in time."""
    qs = QuaternionFilterSettings(tau_s=tau_s)
    qf, _, _ = quaternion_filter(gyro, accel, t, initial_attitude(accel, rate_hz), qs, bias=bias)
    rev = slice(None, None, -1)
    gr, tr = _reverse(gyro, t)
    br, _ = _reverse(bias, t)
    qb, _, _ = quaternion_filter(gr, accel[rev], tr, initial_attitude(accel[rev], rate_hz), qs,
                                 bias=br)
    u = _unit_mean(kernels.up_in_sensor(qf), kernels.up_in_sensor(qb[rev]), 0.5)
    return kernels.turn_vertical(qf, u)


def smooth(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, rate_hz: float,
           settings: SmootherSettings = DEFAULT_SMOOTHER,
           with_sigma: bool = False, temp: np.ndarray | None = None):
    """Offline attitude (N×4) and the gyro bias trajectory used (N×3, rad/s); with
    ``with_sigma`` also the bias' 1σ (N×3, rad/s). ``temp`` (N, °C): the sensor's
    temperature (its changes open the bias estimate)."""
    gyro = np.asarray(gyro, float)
    accel = np.asarray(accel, float)
    t = np.asarray(t, float)
    bias, sigma, turns = offline_bias(gyro, accel, t, rate_hz, settings, temp)
    q = zero_phase(gyro, accel, t, rate_hz, bias, settings.tau_s, turns)
    if settings.weight_fb > 0:
        q_fb = forward_backward(gyro, accel, t, rate_hz, bias, settings.tau_s)
        u = _unit_mean(kernels.up_in_sensor(q), kernels.up_in_sensor(q_fb), settings.weight_fb)
        q = kernels.turn_vertical(q, u)
    return (q, bias, sigma) if with_sigma else (q, bias)
