"""Scalar quaternion operations for compiled kernels (numba): the one copy of the Hamilton
product, the rotation of a vector, the normalisation and the exponential map that every compiled
recursion uses.

Quaternions are four floats (w, x, y, z), scalar first (docs/conventions.md §2). Each function
equals its array counterpart in :mod:`imucal.algo.quaternion` (``multiply``, ``rotate``,
``normalize``, ``from_rotvec``); a test keeps them equal. Array code uses that module, not this one.
"""

from __future__ import annotations

import math

from imucal._numba import njit


@njit(cache=True, nogil=True)
def q_mul(aw: float, ax: float, ay: float, az: float, bw: float, bx: float, by: float,
          bz: float) -> tuple[float, float, float, float]:
    """a ⊗ b (``quaternion.multiply``)."""
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


@njit(cache=True, nogil=True)
def q_rotate(qw: float, qx: float, qy: float, qz: float, vx: float, vy: float, vz: float,
             ) -> tuple[float, float, float]:
    """q ⊗ v ⊗ q* for a unit q (``quaternion.rotate``: sensor → world)."""
    tx = 2.0 * (qy * vz - qz * vy)
    ty = 2.0 * (qz * vx - qx * vz)
    tz = 2.0 * (qx * vy - qy * vx)
    return (vx + qw * tx + qy * tz - qz * ty, vy + qw * ty + qz * tx - qx * tz,
            vz + qw * tz + qx * ty - qy * tx)


@njit(cache=True, nogil=True)
def q_normalize(qw: float, qx: float, qy: float, qz: float) -> tuple[float, float, float, float]:
    """q / |q| (``quaternion.normalize``)."""
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    return qw / n, qx / n, qy / n, qz / n


@njit(cache=True, nogil=True)
def q_exp(rx: float, ry: float, rz: float) -> tuple[float, float, float, float]:
    """Exp of the rotation vector r, rad (``quaternion.from_rotvec``); a series near zero."""
    ang = math.sqrt(rx * rx + ry * ry + rz * rz)
    s = math.sin(0.5 * ang) / ang if ang > 1e-12 else 0.5 - ang * ang / 48.0
    return math.cos(0.5 * ang), s * rx, s * ry, s * rz
