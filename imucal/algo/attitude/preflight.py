"""The thesis' pre-flight gyro calibration (§7): while the system stands aligned before take-off,
the roll/pitch gyro drift is read from the integral correction of the attitude loop instead of
waiting for a Kalman filter (which the thesis puts at about ten minutes).

The loop, on the world-frame tilt error e (the horizontal rotation vector that takes the
accelerometer's direction, seen through the estimated attitude q, to vertical):

    q ← Exp(u·dt) ⊗ q ⊗ exp(ω·dt),   u = k₁·e + (R·d)ₓᵧ,   d ← d + k₂·Rᵀ·(e, 0)·dt,

a second-order (type 2) loop: k₁ = 2ζ/T, k₂ = 1/T², its integral correction d kept in the
sensor frame (so that a turn about the vertical — the vertical axis' own drift — does not move
it). Standing still, the gyro's drift b turns q at R·b, which the loop can only hold with
(R·d)ₓᵧ = −(R·b)ₓᵧ: −d is the drift of the two horizontal gyro axes. The
loop's time constant T is widened as the data grow (T = clip(t/``gear``, T₀, T_max), "gear
shifting"): fast at first, then averaging longer as a mean would.

The vertical axis is not seen by the loop (turning about the vertical moves no tilt); its drift
is the mean of the gyro along the vertical. The gyro also senses the Earth's rotation: its
vertical part Ω·sin B is removed with the latitude, the horizontal part Ω·cos B (≈ 0.0027 deg/s
at 50°) only with the heading.

:func:`preflight_loop` (compiled) has the plain twin :func:`preflight_loop_reference`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imucal._numba import njit
from imucal.algo import quaternion as quat
from imucal.algo.quaternion_kernels import q_exp, q_mul, q_normalize, q_rotate


@dataclass(frozen=True)
class PreflightSettings:
    time_constant_s: float = 1.0
    """T₀: the loop's time constant at the start, s."""
    max_time_constant_s: float = 30.0
    """T_max, s."""
    gear: float = 4.0
    """T grows as t/gear (0: fixed T₀)."""
    damping: float = 1.0
    """ζ of the loop."""


DEFAULT_PREFLIGHT = PreflightSettings()


def _time_constants(t: np.ndarray, s: PreflightSettings) -> np.ndarray:
    tt = np.asarray(t, float) - float(t[0])
    if s.gear <= 0:
        return np.full(len(tt), s.time_constant_s)
    return np.clip(tt / s.gear, s.time_constant_s, s.max_time_constant_s)


@njit(cache=True, nogil=True)
def _loop(gyr, acc, t, tc, zeta, q0, out_q, out_d):
    """The loop over the samples: inputs gyr, acc (N×3), t, tc (N, the loop's T at each
    sample), zeta, q0 (4); outputs out_q (N×4), out_d (N×3, sensor frame)."""
    qw, qx, qy, qz = q0[0], q0[1], q0[2], q0[3]
    d0 = 0.0
    d1 = 0.0
    d2 = 0.0
    n = gyr.shape[0]
    for k in range(n):
        dt = t[k] - t[k - 1] if k > 0 else 0.0
        ew, ex, ey, ez = q_exp(gyr[k, 0] * dt, gyr[k, 1] * dt, gyr[k, 2] * dt)
        qw, qx, qy, qz = q_mul(qw, qx, qy, qz, ew, ex, ey, ez)
        vx, vy, vz = q_rotate(qw, qx, qy, qz, acc[k, 0], acc[k, 1], acc[k, 2])
        nv = math.sqrt(vx * vx + vy * vy + vz * vz)
        e0 = 0.0
        e1 = 0.0
        if nv > 0:
            vx, vy, vz = vx / nv, vy / nv, vz / nv
            s = math.sqrt(vx * vx + vy * vy)
            if s > 1e-12:
                ang = math.atan2(s, vz)
                e0, e1 = vy / s * ang, -vx / s * ang
        w = 1.0 / tc[k]
        # the error into the sensor frame (Rᵀ·(e, 0)) for the integral
        bx, by, bz = q_rotate(qw, -qx, -qy, -qz, e0, e1, 0.0)
        d0 += w * w * bx * dt
        d1 += w * w * by * dt
        d2 += w * w * bz * dt
        rx, ry, _ = q_rotate(qw, qx, qy, qz, d0, d1, d2)
        u0 = 2.0 * zeta * w * e0 + rx
        u1 = 2.0 * zeta * w * e1 + ry
        cw, cx, cy, cz = q_exp(u0 * dt, u1 * dt, 0.0)
        qw, qx, qy, qz = q_mul(cw, cx, cy, cz, qw, qx, qy, qz)
        qw, qx, qy, qz = q_normalize(qw, qx, qy, qz)
        out_q[k, 0], out_q[k, 1], out_q[k, 2], out_q[k, 3] = qw, qx, qy, qz
        out_d[k, 0], out_d[k, 1], out_d[k, 2] = d0, d1, d2


def preflight_loop(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, q0: np.ndarray,
                   settings: PreflightSettings = DEFAULT_PREFLIGHT
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Attitude (N×4) and the integral correction d (N×3, sensor frame, rad/s) of the loop."""
    n = len(t)
    out_q = np.empty((n, 4))
    out_d = np.empty((n, 3))
    if n:
        _loop(np.ascontiguousarray(gyro, float), np.ascontiguousarray(accel, float),
              np.ascontiguousarray(t, float), _time_constants(t, settings),
              float(settings.damping), np.asarray(q0, float), out_q, out_d)
    return out_q, out_d


def preflight_loop_reference(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray,
                             q0: np.ndarray, settings: PreflightSettings = DEFAULT_PREFLIGHT
                             ) -> tuple[np.ndarray, np.ndarray]:
    """The plain version of :func:`preflight_loop` (numpy quaternion helpers)."""
    tc = _time_constants(t, settings)
    q = np.asarray(q0, float).copy()
    d = np.zeros(3)
    out_q, out_d = np.empty((len(t), 4)), np.empty((len(t), 3))
    for k in range(len(t)):
        dt = t[k] - t[k - 1] if k > 0 else 0.0
        q = quat.multiply(q, quat.from_rotvec(gyro[k] * dt))
        v = quat.rotate(q, accel[k])
        v = v / np.linalg.norm(v)
        axis = np.cross(v, [0.0, 0.0, 1.0])  # rotation taking v to +z
        s = np.linalg.norm(axis)
        e = axis[:2] / s * math.atan2(s, v[2]) if s > 1e-12 else np.zeros(2)
        w = 1.0 / tc[k]
        d = d + w * w * quat.rotate_inverse(q, np.array([e[0], e[1], 0.0])) * dt
        u = 2.0 * settings.damping * w * e + quat.rotate(q, d)[:2]
        q = quat.normalize(quat.multiply(quat.from_rotvec(np.array([u[0], u[1], 0.0]) * dt), q))
        out_q[k], out_d[k] = q, d
    return out_q, out_d


def sensor_drift(q: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The integral correction as the drift of the horizontal gyro axes (sensor frame, N×3,
    rad/s): −d without its part along the vertical, which the loop does not see."""
    up = quat.rotate_inverse(q, np.array([0.0, 0.0, 1.0]))
    d = np.asarray(d, float)
    return -(d - up * np.sum(up * d, axis=1, keepdims=True))


def running_mean(x: np.ndarray) -> np.ndarray:
    """The mean of the first k+1 samples at every k (plain averaging as data come in)."""
    return np.cumsum(x, axis=0) / np.arange(1, len(x) + 1)[:, None]


def loop_response(t: np.ndarray, accel_mean: np.ndarray, x: np.ndarray,
                  settings: PreflightSettings = DEFAULT_PREFLIGHT) -> np.ndarray:
    """How the loop's drift at the last sample weighs a horizontal gyro input over time: the
    loop run without noise on a still board (``accel_mean`` constant) whose horizontal gyro
    input is each column of ``x`` (N×2, rad/s, small: the loop is linear there), one column per
    horizontal axis (the loop is the same about both). Returns the drift at the end along
    each: Σₖ hₖ·xₖ for the loop's weights h (Σ h = 1)."""
    from imucal.algo.attitude.tilt import tilt_quaternion

    q0 = tilt_quaternion(np.asarray(accel_mean, float))
    up = quat.rotate_inverse(q0, np.array([0.0, 0.0, 1.0]))
    h1 = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    h1 /= np.linalg.norm(h1)
    h2 = np.cross(up, h1)
    x = np.asarray(x, float)
    gyro = x[:, :1] * h1 + x[:, 1:2] * h2
    accel = np.broadcast_to(np.asarray(accel_mean, float), gyro.shape)
    q, d = preflight_loop(gyro, accel, t, q0, settings)
    dr = sensor_drift(q[-1:], d[-1:])[0]
    return np.array([dr @ h1, dr @ h2])

