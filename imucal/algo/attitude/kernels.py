"""Compiled per-sample quaternion operations used by the attitude methods (each equals the
numpy expression in its docstring; tests keep them equal)."""

from __future__ import annotations

import math

import numpy as np

from imucal._numba import njit
from imucal.algo.quaternion_kernels import q_exp as _exp
from imucal.algo.quaternion_kernels import q_mul as _mul
from imucal.algo.quaternion_kernels import q_rotate as _rot


@njit(cache=True, nogil=True)
def rotate(q, v):
    """quat.rotate(q, v): sensor → world, row by row."""
    out = np.empty((q.shape[0], 3))
    for k in range(q.shape[0]):
        out[k, 0], out[k, 1], out[k, 2] = _rot(q[k, 0], q[k, 1], q[k, 2], q[k, 3],
                                               v[k, 0], v[k, 1], v[k, 2])
    return out


@njit(cache=True, nogil=True)
def up_in_sensor(q):
    """quat.rotate_inverse(q, (0, 0, 1)): the world's up seen in the sensor frame."""
    out = np.empty((q.shape[0], 3))
    for k in range(q.shape[0]):
        w, x, y, z = q[k, 0], q[k, 1], q[k, 2], q[k, 3]
        out[k, 0] = 2.0 * (x * z - w * y)
        out[k, 1] = 2.0 * (y * z + w * x)
        out[k, 2] = w * w - x * x - y * y + z * z
    return out


@njit(cache=True, nogil=True)
def _to_z(ux, uy, uz):
    """Rotation vector (x, y) of the smallest rotation taking the unit vector u to +z."""
    s = math.sqrt(ux * ux + uy * uy)  # |u × z|
    if s < 1e-12:
        return 0.0, 0.0
    ang = math.atan2(s, uz)
    return uy / s * ang, -ux / s * ang


@njit(cache=True, nogil=True)
def tilt_error(q, acc):
    """ε (N×2): world-frame rotation vector taking the accelerometer's direction, rotated by
    q into the world, to vertical (its z component is 0)."""
    out = np.zeros((q.shape[0], 2))
    for k in range(q.shape[0]):
        ax, ay, az = _rot(q[k, 0], q[k, 1], q[k, 2], q[k, 3], acc[k, 0], acc[k, 1], acc[k, 2])
        n = math.sqrt(ax * ax + ay * ay + az * az)
        if n > 0:
            out[k, 0], out[k, 1] = _to_z(ax / n, ay / n, az / n)
    return out


@njit(cache=True, nogil=True)
def world_correct(rv, q):
    """Exp(rv) ⊗ q for world-frame rotation vectors rv (N×2: x, y)."""
    out = np.empty_like(q)
    for k in range(q.shape[0]):
        dw, dx, dy, dz = _exp(rv[k, 0], rv[k, 1], 0.0)
        w, x, y, z = _mul(dw, dx, dy, dz, q[k, 0], q[k, 1], q[k, 2], q[k, 3])
        n = math.sqrt(w * w + x * x + y * y + z * z)
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = w / n, x / n, y / n, z / n
    return out


@njit(cache=True, nogil=True)
def align_vertical(q, v_world):
    """c ⊗ q with c the smallest world-frame rotation taking v_world (N×3) to +z."""
    out = np.empty_like(q)
    for k in range(q.shape[0]):
        vx, vy, vz = v_world[k, 0], v_world[k, 1], v_world[k, 2]
        n = math.sqrt(vx * vx + vy * vy + vz * vz)
        rx, ry = _to_z(vx / n, vy / n, vz / n) if n > 0 else (0.0, 0.0)
        dw, dx, dy, dz = _exp(rx, ry, 0.0)
        w, x, y, z = _mul(dw, dx, dy, dz, q[k, 0], q[k, 1], q[k, 2], q[k, 3])
        m = math.sqrt(w * w + x * x + y * y + z * z)
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = w / m, x / m, y / m, z / m
    return out


@njit(cache=True, nogil=True)
def turn_vertical(q, u_target):
    """q ⊗ δ, δ the smallest sensor-frame rotation making q's vertical u_target (unit, N×3)."""
    out = np.empty_like(q)
    for k in range(q.shape[0]):
        w, x, y, z = q[k, 0], q[k, 1], q[k, 2], q[k, 3]
        ux, uy, uz = 2.0 * (x * z - w * y), 2.0 * (y * z + w * x), w * w - x * x - y * y + z * z
        tx, ty, tz = u_target[k, 0], u_target[k, 1], u_target[k, 2]
        ax, ay, az = ty * uz - tz * uy, tz * ux - tx * uz, tx * uy - ty * ux  # target × u
        s = math.sqrt(ax * ax + ay * ay + az * az)
        c = tx * ux + ty * uy + tz * uz
        if s > 1e-12:
            ang = math.atan2(s, c)
            dw, dx, dy, dz = _exp(ax / s * ang, ay / s * ang, az / s * ang)
            w, x, y, z = _mul(w, x, y, z, dw, dx, dy, dz)
        m = math.sqrt(w * w + x * x + y * y + z * z)
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = w / m, x / m, y / m, z / m
    return out
