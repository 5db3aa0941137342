"""The `gyro` method: rate integration only (it drifts; that is what it shows).

Quaternion integration, exact for a rate constant over each step: q_k = q_{k−1} ⊗ Exp(ω_k·dt_k)
with dt_k = t_k − t_{k−1} (the sample's reading covers the interval ending at it). The thesis'
Euler-angle kinematics is kept as an option:
    φ̇ = ωx + (ωy sinφ + ωz cosφ) tanθ,  θ̇ = ωy cosφ − ωz sinφ,  ψ̇ = (ωy sinφ + ωz cosφ)/cosθ
(singular at θ = ±90°, as the thesis notes). ``strapdown`` is compiled; ``strapdown_reference``
is the plain version kept equal to it by a test.
"""

from __future__ import annotations

import math

import numpy as np

from imucal._numba import njit
from imucal.algo import quaternion as quat
from imucal.algo.quaternion_kernels import q_exp, q_mul


@njit(cache=True, nogil=True)
def _strapdown(gyr, t, q0, out):
    qw, qx, qy, qz = q0[0], q0[1], q0[2], q0[3]
    for k in range(gyr.shape[0]):
        if k > 0:
            dt = t[k] - t[k - 1]
            dw, dx, dy, dz = q_exp(gyr[k, 0] * dt, gyr[k, 1] * dt, gyr[k, 2] * dt)
            nw, nx, ny, nz = q_mul(qw, qx, qy, qz, dw, dx, dy, dz)
            n = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
            qw, qx, qy, qz = nw / n, nx / n, ny / n, nz / n
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = qw, qx, qy, qz


def strapdown(gyro: np.ndarray, t: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """Attitude (N×4) from integrating the rates (N×3, rad/s) from ``q0``."""
    out = np.empty((len(t), 4))
    _strapdown(np.ascontiguousarray(gyro, float), np.ascontiguousarray(t, float),
               np.asarray(q0, float), out)
    return out


def strapdown_reference(gyro: np.ndarray, t: np.ndarray, q0: np.ndarray) -> np.ndarray:
    out = [quat.normalize(np.asarray(q0, float))]
    for k in range(1, len(t)):
        step = quat.from_rotvec(np.asarray(gyro[k]) * (t[k] - t[k - 1]))
        out.append(quat.normalize(quat.multiply(out[-1], step)))
    return np.array(out)


@njit(cache=True, nogil=True)
def _euler(gyr, t, r0, p0, y0, out):
    r, p, y = r0, p0, y0
    for k in range(gyr.shape[0]):
        if k > 0:
            dt = t[k] - t[k - 1]
            wx, wy, wz = gyr[k, 0], gyr[k, 1], gyr[k, 2]
            sr, cr = math.sin(r), math.cos(r)
            cp = math.cos(p)
            if abs(cp) < 1e-6:
                cp = 1e-6 if cp >= 0 else -1e-6
            tp = math.sin(p) / cp
            dr = wx + (wy * sr + wz * cr) * tp
            dp = wy * cr - wz * sr
            dy = (wy * sr + wz * cr) / cp
            r += dr * dt
            p += dp * dt
            y += dy * dt
        out[k, 0], out[k, 1], out[k, 2] = r, p, y


def euler_kinematics(gyro: np.ndarray, t: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """Attitude (N×4) from the thesis' Euler-angle kinematic equations (Euler steps)."""
    r0, p0, y0 = quat.to_euler(np.asarray(q0, float))
    out = np.empty((len(t), 3))
    _euler(np.ascontiguousarray(gyro, float), np.ascontiguousarray(t, float), float(r0),
           float(p0), float(y0), out)
    return quat.from_euler(out[:, 0], out[:, 1], out[:, 2])


def integrate(q0: np.ndarray, omega: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Integrate body rates: q[k+1] = q[k] ⊗ exp(ω[k]·dt[k]) (exact for a rate constant over
    each step). ``omega`` N×3 rad/s in the sensor frame, ``dt`` N-1 or scalar s; returns N×4.
    (The compiled strapdown kernel, with each step's rate at the step's start.)"""
    omega = np.asarray(omega, dtype=float)
    n = len(omega)
    dt = np.broadcast_to(np.asarray(dt, dtype=float), (n - 1,))
    t = np.concatenate([[0.0], np.cumsum(dt)])
    shifted = np.vstack([omega[:1], omega[:-1]])  # the reading covering the step ending at k
    return strapdown(shifted, t, quat.normalize(q0))
