"""The `quaternion` method: a quaternion complementary filter with gyro-bias estimation
(Mahony-style PI correction on the gravity direction), correct at any attitude.

Per step (dt from the timestamps):
  1. the accelerometer is checked: samples whose norm differs from g by more than
     ``reject_g``·g, or whose direction is more than ``reject_deg`` from the predicted
     vertical, are disturbed by linear acceleration and do not correct;
  2. e = â × v̂ (measured vs predicted up, sensor frame); the correction rate is Kp·e, and the
     bias integrates −Ki·e;
  3. at rest (gyro and accelerometer steady for ``rest_s``) the bias also follows the gyro
     reading directly (time constant ``rest_tau_s``), which is far faster than the PI loop;
  4. q ← q ⊗ exp((ω − b + Kp·e)·dt).
Gains come from time constants: Kp = 1/τ, Ki = Kp²/4 (a critically damped PI loop).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imucal.algo.attitude._numba import njit


@dataclass(frozen=True)
class MahonySettings:
    tau_s: float = 2.0
    """Correction time constant, s (Kp = 1/τ)."""
    bias_tau_s: float | None = None
    """PI integral time constant, s (default: critically damped, Ki = Kp²/4)."""
    reject_g: float = 0.1
    """Reject accelerometer samples with | |a| − g | > reject_g·g."""
    reject_deg: float = 20.0
    """… or more than this far from the predicted vertical."""
    rest_s: float = 1.5
    rest_gyro_dps: float = 2.0
    rest_acc: float = 0.5
    """m/s²: accelerometer deviation from its low-pass allowed at rest."""
    rest_tau_s: float = 1.0
    gravity: float = 9.81


DEFAULT_MAHONY = MahonySettings()


@njit(cache=True, nogil=True)
def _mahony(gyr, acc, t, q0, b0, kp, ki, rej_norm, rej_cos, g, rest_n_s, rest_gyr, rest_acc,
            rest_tau, out_q, out_b, out_rest):
    qw, qx, qy, qz = q0[0], q0[1], q0[2], q0[3]
    bx, by, bz = b0[0], b0[1], b0[2]
    n = gyr.shape[0]
    # low-passed signals for rest detection (first order, τ = rest_n_s / 3)
    lg0, lg1, lg2 = gyr[0, 0], gyr[0, 1], gyr[0, 2]
    la0, la1, la2 = acc[0, 0], acc[0, 1], acc[0, 2]
    rest_time = 0.0
    for k in range(n):
        dt = t[k + 1] - t[k] if k + 1 < n else (t[k] - t[k - 1] if k > 0 else 0.0)
        wx, wy, wz = gyr[k, 0], gyr[k, 1], gyr[k, 2]
        ax, ay, az = acc[k, 0], acc[k, 1], acc[k, 2]
        # rest detection
        alpha = dt / (rest_n_s / 3.0 + dt) if rest_n_s > 0 else 1.0
        lg0 += alpha * (wx - lg0)
        lg1 += alpha * (wy - lg1)
        lg2 += alpha * (wz - lg2)
        la0 += alpha * (ax - la0)
        la1 += alpha * (ay - la1)
        la2 += alpha * (az - la2)
        dg = math.sqrt((wx - lg0) ** 2 + (wy - lg1) ** 2 + (wz - lg2) ** 2)
        da = math.sqrt((ax - la0) ** 2 + (ay - la1) ** 2 + (az - la2) ** 2)
        if dg < rest_gyr and da < rest_acc:
            rest_time += dt
        else:
            rest_time = 0.0
        at_rest = rest_time >= rest_n_s
        out_rest[k] = at_rest
        if at_rest and rest_tau > 0:
            beta = dt / (rest_tau + dt)
            bx += beta * (lg0 - bx)
            by += beta * (lg1 - by)
            bz += beta * (lg2 - bz)
        # predicted up in the sensor frame: R(q)ᵀ·(0, 0, 1)
        vx = 2.0 * (qx * qz - qw * qy)
        vy = 2.0 * (qy * qz + qw * qx)
        vz = qw * qw - qx * qx - qy * qy + qz * qz
        ex = ey = ez = 0.0
        na = math.sqrt(ax * ax + ay * ay + az * az)
        if na > 0.0 and abs(na - g) <= rej_norm:
            ux, uy, uz = ax / na, ay / na, az / na
            if ux * vx + uy * vy + uz * vz >= rej_cos:
                ex = uy * vz - uz * vy
                ey = uz * vx - ux * vz
                ez = ux * vy - uy * vx
        bx -= ki * ex * dt
        by -= ki * ey * dt
        bz -= ki * ez * dt
        rx = (wx - bx + kp * ex) * dt
        ry = (wy - by + kp * ey) * dt
        rz = (wz - bz + kp * ez) * dt
        ang = math.sqrt(rx * rx + ry * ry + rz * rz)
        if ang > 1e-12:
            s = math.sin(0.5 * ang) / ang
        else:
            s = 0.5 - ang * ang / 48.0
        dw, dx, dy, dz = math.cos(0.5 * ang), s * rx, s * ry, s * rz
        out_q[k, 0] = qw
        out_q[k, 1] = qx
        out_q[k, 2] = qy
        out_q[k, 3] = qz
        out_b[k, 0] = bx
        out_b[k, 1] = by
        out_b[k, 2] = bz
        nw = qw * dw - qx * dx - qy * dy - qz * dz
        nx = qw * dx + qx * dw + qy * dz - qz * dy
        ny = qw * dy - qx * dz + qy * dw + qz * dx
        nz = qw * dz + qx * dy - qy * dx + qz * dw
        nrm = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        qw, qx, qy, qz = nw / nrm, nx / nrm, ny / nrm, nz / nrm


def mahony(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, q0: np.ndarray,
           settings: MahonySettings = DEFAULT_MAHONY, b0: np.ndarray | None = None):
    """Attitude (N×4), gyro bias estimate (N×3, rad/s) and rest flags (N) at every sample.

    The attitude at sample k uses the samples before it; ``q0`` is the start attitude (e.g.
    from the accelerometer tilt)."""
    n = len(t)
    kp = 1.0 / settings.tau_s
    ki = kp * kp / 4.0 if settings.bias_tau_s is None else 1.0 / settings.bias_tau_s**2
    out_q = np.empty((n, 4))
    out_b = np.empty((n, 3))
    out_rest = np.zeros(n, np.bool_)
    _mahony(np.ascontiguousarray(gyro, float), np.ascontiguousarray(accel, float),
            np.ascontiguousarray(t, float), np.asarray(q0, float),
            np.zeros(3) if b0 is None else np.asarray(b0, float), kp, ki,
            settings.reject_g * settings.gravity, math.cos(math.radians(settings.reject_deg)),
            settings.gravity, settings.rest_s, math.radians(settings.rest_gyro_dps),
            settings.rest_acc, settings.rest_tau_s, out_q, out_b, out_rest)
    return out_q, out_b, out_rest
