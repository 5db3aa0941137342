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
from collections.abc import Callable, Iterator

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


def strapdown(gyro: np.ndarray, t: np.ndarray, q0: np.ndarray,
              bias: np.ndarray | Callable[[int, int], np.ndarray] | None = None
              ) -> np.ndarray:
    """Attitude (N×4) from integrating the rates ``gyro − bias`` (N×3, rad/s; ``bias``: 3
    values or N×3, or a function of (a, z) giving its rows a … z−1; None: the gyro as it
    is) from ``q0``. With a bias the difference is formed a block of
    :data:`quaternion.BLOCK` rows at a time (:func:`strapdown_blocks`), not as an N×3 copy
    (issue 19 item 5): the result is ``strapdown(gyro − bias, t, q0)`` to the bit."""
    n = len(t)
    out = np.empty((n, 4))
    if bias is None:
        _strapdown(np.ascontiguousarray(gyro, float), np.ascontiguousarray(t, float),
                   np.asarray(q0, float), out)
        return out
    for _rows in strapdown_blocks(gyro, t, q0, bias, out=out):
        pass  # each block integrated into its rows of out
    return out


def strapdown_blocks(gyro: np.ndarray, t: np.ndarray, q0: np.ndarray,
                     bias: np.ndarray | Callable[[int, int], np.ndarray] | None = None,
                     block: int = quat.BLOCK, out: np.ndarray | None = None
                     ) -> Iterator[tuple[int, int, np.ndarray]]:
    """:func:`strapdown` a block of ``block`` rows at a time: yields (s, e, the attitude's rows
    s … e−1), each block from the attitude the one before ended at (the kernel writes its
    start unchanged), so the rows are the whole integration's to the bit; the yielded array
    is reused by the next block (copy what is kept). For a caller that uses each row once: no
    N×4 (issue 19 item 5). ``out`` (N×4): the blocks are integrated into it instead, the
    rows yielded views of it."""
    n = len(t)
    t = np.ascontiguousarray(t, float)
    rows = bias if callable(bias) else None
    arr = None if rows is not None or bias is None else np.asarray(bias, float)
    q = np.asarray(q0, float)
    buf = np.empty((min(n, block + 1), 4)) if out is None else out
    for s in range(0, n, block):
        a, e = max(s - 1, 0), min(n, s + block)  # from the last row of the block before
        if rows is not None:
            g = gyro[a:e] - rows(a, e)
        elif arr is not None:
            g = gyro[a:e] - (arr[a:e] if arr.ndim == 2 else arr)
        else:
            g = gyro[a:e]
        q_rows = buf[:e - a] if out is None else out[a:e]
        _strapdown(np.ascontiguousarray(g, float), t[a:e], q, q_rows)
        q = q_rows[-1].copy()
        yield s, e, q_rows[s - a:]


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


def euler_kinematics(gyro: np.ndarray, t: np.ndarray, q0: np.ndarray,
                     bias: np.ndarray | None = None) -> np.ndarray:
    """Attitude (N×4) from the thesis' Euler-angle kinematic equations (Euler steps) of the
    rates ``gyro − bias`` (``bias``: 3 values, rad/s, or None). A block of
    :data:`quaternion.BLOCK` rows at a time, each from the angles the one before ended at
    (the kernel writes its start unchanged), each block's angles turned into quaternions at
    once: the whole-array result to the bit without the N×3 angles nor an N×3 ``gyro − bias``
    (issue 19 item 5; tests/test_memory.py)."""
    r0, p0, y0 = quat.to_euler(np.asarray(q0, float))
    start = (float(r0), float(p0), float(y0))
    n = len(t)
    t = np.ascontiguousarray(t, float)
    out = np.empty((n, 4))
    angles = np.empty((min(n, quat.BLOCK + 1), 3))
    for s in range(0, n, quat.BLOCK):
        a, e = max(s - 1, 0), min(n, s + quat.BLOCK)
        g = gyro[a:e] if bias is None else gyro[a:e] - np.asarray(bias, float)
        ang = angles[:e - a]
        _euler(np.ascontiguousarray(g, float), t[a:e], start[0], start[1], start[2], ang)
        start = (float(ang[-1, 0]), float(ang[-1, 1]), float(ang[-1, 2]))
        out[s:e] = quat._from_euler(ang[s - a:, 0], ang[s - a:, 1], ang[s - a:, 2])
    return out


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
