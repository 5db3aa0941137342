"""Quaternion arithmetic on arrays. Convention (docs/conventions.md §2): q = (w, x, y, z), scalar first,
unit norm, rotating sensor-frame vectors into the world frame: v_world = q ⊗ v_sensor ⊗ q*.
Euler angles are ZYX (yaw ψ, pitch θ, roll φ), in radians.

All functions take (..., 4) / (..., 3) arrays and broadcast.
"""

from __future__ import annotations

import numpy as np


def multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p ⊗ q."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def conjugate(q: np.ndarray) -> np.ndarray:
    """q* (the inverse of a unit quaternion)."""
    return np.asarray(q, dtype=float) * np.array([1.0, -1.0, -1.0, -1.0])


def normalize(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices R (..., 3, 3) with v_world = R @ v_sensor."""
    w, x, y, z = np.moveaxis(normalize(q), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of float 3-vectors (..., 3, broadcast): the same products and differences
    in the same order, so the same bits (tests/test_rotations.py), without np.cross's copies
    of both inputs and its axis moves (half of :func:`rotate`'s time on long arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape), dtype=np.result_type(a, b))
    np.multiply(a1, b2, out=out[..., 0])
    out[..., 0] -= a2 * b1
    np.multiply(a2, b0, out=out[..., 1])
    out[..., 1] -= a0 * b2
    np.multiply(a0, b1, out=out[..., 2])
    out[..., 2] -= a1 * b0
    return out


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Sensor-frame vectors v → world frame: q ⊗ v ⊗ q*."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * cross(u, v)
    return v + w * t + cross(u, t)


def rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """World-frame vectors v → sensor frame: q* ⊗ v ⊗ q."""
    return rotate(conjugate(q), v)


def from_rotvec(r: np.ndarray) -> np.ndarray:
    """exp of a rotation vector r (axis·angle, rad) as a unit quaternion."""
    r = np.asarray(r, dtype=float)
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(half)/angle, with its series near zero
    k = np.where(angle > 1e-8, np.sin(half) / np.where(angle > 1e-8, angle, 1.0),
                 0.5 - angle**2 / 48.0)
    return np.concatenate([np.cos(half), k * r], axis=-1)


def to_rotvec(q: np.ndarray) -> np.ndarray:
    """log of a unit quaternion: rotation vector (rad), angle in [0, π]."""
    q = normalize(q)
    q = np.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    k = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return k * v


BLOCK = 1 << 16
"""Rows per block of the conversions below on long arrays: every value is its own row's, so a
block at a time is the whole-array result to the bit, with temporaries of a block instead of
a recording (issue 19 item 5)."""


def from_euler(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (rad) → q = Rz(yaw)·Ry(pitch)·Rx(roll)."""
    r, p, y = np.broadcast_arrays(np.asarray(roll), np.asarray(pitch), np.asarray(yaw))
    if r.ndim != 1 or len(r) <= BLOCK:
        return _from_euler(r, p, y)
    first = _from_euler(r[:BLOCK], p[:BLOCK], y[:BLOCK])
    out = np.empty((len(r), 4), first.dtype)
    out[:BLOCK] = first
    for a in range(BLOCK, len(r), BLOCK):
        b = min(a + BLOCK, len(r))
        out[a:b] = _from_euler(r[a:b], p[a:b], y[a:b])
    return out


def unwrap_corrections(dd: np.ndarray) -> np.ndarray:
    """``np.unwrap``'s corrections of the differences ``dd`` (period 2π), its operations one by
    one: ``np.unwrap(p)[k] = p[k] + cumsum(corrections)[k − 1]``."""
    period = 2 * np.pi
    high = period / 2
    ddmod = np.mod(dd + high, period) - high
    np.copyto(ddmod, high, where=(ddmod == -high) & (dd > 0))
    ph = ddmod - dd
    np.copyto(ph, 0, where=abs(dd) < high)
    return ph


class Unwrap:
    """``np.unwrap`` (period 2π) of a 1-D series fed a block at a time: ``next(block)``
    returns the block unwrapped, the differences taken across the blocks' edges and the
    corrections summed on in order (the additions of one cumsum), so the blocks joined are
    ``np.unwrap`` of the series joined, to the bit (issue 19 item 5)."""

    def __init__(self) -> None:
        self.last: float | None = None
        self.total: np.float64 | None = None

    def next(self, p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, float)
        if not len(p):
            return p.copy()
        up = p.copy()
        if self.last is None:
            ph = unwrap_corrections(np.diff(p))
            if len(ph):
                np.cumsum(ph, out=ph)
                up[1:] = p[1:] + ph
        else:
            ph = unwrap_corrections(np.diff(np.concatenate([[self.last], p])))
            if self.total is not None:
                ph[0] += self.total
            np.cumsum(ph, out=ph)
            np.add(p, ph, out=up)
        if len(ph):
            self.total = ph[-1]
        self.last = p[-1]
        return up


def _from_euler(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    cr, sr = np.cos(0.5 * np.asarray(roll)), np.sin(0.5 * np.asarray(roll))
    cp, sp = np.cos(0.5 * np.asarray(pitch)), np.sin(0.5 * np.asarray(pitch))
    cy, sy = np.cos(0.5 * np.asarray(yaw)), np.sin(0.5 * np.asarray(yaw))
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


def to_euler(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q → ZYX Euler angles (roll, pitch, yaw) in rad; pitch in [-π/2, π/2]."""
    q = np.asarray(q)
    if q.ndim != 2 or len(q) <= BLOCK:
        return _to_euler(q)
    first = _to_euler(q[:BLOCK])
    out = np.empty((3, len(q)), first[0].dtype)
    out[:, :BLOCK] = first
    for a in range(BLOCK, len(q), BLOCK):
        b = min(a + BLOCK, len(q))
        out[:, a:b] = _to_euler(q[a:b])
    return out[0], out[1], out[2]


def _to_euler(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    w, x, y, z = np.moveaxis(normalize(q), -1, 0)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def euler_rates_to_body(roll, pitch, droll, dpitch, dyaw) -> np.ndarray:
    """Body angular rate (rad/s, sensor frame) from ZYX Euler angle rates."""
    sr, cr = np.sin(roll), np.cos(roll)
    sp, cp = np.sin(pitch), np.cos(pitch)
    return np.stack(
        [droll - dyaw * sp, dpitch * cr + dyaw * sr * cp, -dpitch * sr + dyaw * cr * cp], axis=-1
    )


def slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Spherical interpolation from q0 (s=0) to q1 (s=1) along the shorter arc."""
    d = multiply(conjugate(q0), q1)
    d = np.where(d[..., :1] < 0, -d, d)
    r = to_rotvec(d)
    return multiply(q0, from_rotvec(np.asarray(s)[..., None] * r))


def inclination_error(q_est: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """Angle (rad) between estimated and true world vertical seen in the sensor frame
    (docs/conventions.md §2): acos(ẑ_S · z_S) with z_S = R(q)ᵀ·(0, 0, 1).

    Long N×4 arrays are done :data:`BLOCK` rows at a time (every value is its own row's, so
    the result is the whole arrays' to the bit), with a block's temporaries instead of ≈ 200 B
    per sample (tester2-5 R5)."""
    q_est = np.asarray(q_est)
    q_true = np.asarray(q_true)
    if q_est.ndim != 2 or q_true.shape != q_est.shape or len(q_est) <= BLOCK:
        return _inclination_error(q_est, q_true)
    out = np.empty(len(q_est), np.result_type(q_est.dtype, q_true.dtype, float))
    for a in range(0, len(q_est), BLOCK):
        b = min(a + BLOCK, len(q_est))
        out[a:b] = _inclination_error(q_est[a:b], q_true[a:b])
    return out


def _inclination_error(q_est: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    up = np.array([0.0, 0.0, 1.0])
    a = rotate_inverse(q_est, up)
    b = rotate_inverse(q_true, up)
    # atan2 form is accurate for small angles, unlike acos of the dot product
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))
