"""Gyro integration over segments: q ← q ⊗ exp(ω̄·dt) with the step's mean rate ω̄ = (ωₖ+ωₖ₊₁)/2
(body rates, sensor frame, rad/s; quaternions scalar first).

``integrate_segments`` is compiled with numba (the recursion cannot be vectorised);
``integrate_segments_reference`` is the plain version a test keeps equal to it.
"""

from __future__ import annotations

import math

import numpy as np

from imucal._numba import njit
from imucal.algo.quaternion_kernels import q_exp, q_mul


@njit(cache=True, nogil=True)
def _integrate(rates, t, starts, ends, out):
    for s in range(starts.shape[0]):
        qw, qx, qy, qz = 1.0, 0.0, 0.0, 0.0
        for k in range(starts[s], ends[s]):
            dt = t[k + 1] - t[k]
            wx = 0.5 * (rates[k, 0] + rates[k + 1, 0]) * dt
            wy = 0.5 * (rates[k, 1] + rates[k + 1, 1]) * dt
            wz = 0.5 * (rates[k, 2] + rates[k + 1, 2]) * dt
            dw, dx, dy, dz = q_exp(wx, wy, wz)
            qw, qx, qy, qz = q_mul(qw, qx, qy, qz, dw, dx, dy, dz)
        n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        out[s, 0] = qw / n
        out[s, 1] = qx / n
        out[s, 2] = qy / n
        out[s, 3] = qz / n


def integrate_segments(rates: np.ndarray, t: np.ndarray, starts: np.ndarray,
                       ends: np.ndarray) -> np.ndarray:
    """Rotation of the body from sample ``starts[s]`` to ``ends[s]`` (S×4): vectors at the end,
    rotated by it, are expressed in the start frame. ``rates`` N×3 rad/s, ``t`` N s."""
    out = np.empty((len(starts), 4))
    _integrate(np.ascontiguousarray(rates, dtype=np.float64),
               np.ascontiguousarray(t, dtype=np.float64),
               np.asarray(starts, dtype=np.int64), np.asarray(ends, dtype=np.int64), out)
    return out


def integrate_segments_reference(rates, t, starts, ends) -> np.ndarray:
    """The plain version of :func:`integrate_segments` (quaternion module, one step at a time)."""
    from imucal.algo import quaternion as quat

    out = []
    for a, b in zip(starts, ends, strict=True):
        q = np.array([1.0, 0.0, 0.0, 0.0])
        for k in range(a, b):
            w = 0.5 * (rates[k] + rates[k + 1]) * (t[k + 1] - t[k])
            q = quat.multiply(q, quat.from_rotvec(w))
        out.append(quat.normalize(q))
    return np.array(out).reshape(-1, 4)
