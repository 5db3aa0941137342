"""Gyro integration over segments: q ← q ⊗ exp(ω̄·dt) with the step's mean rate ω̄ = (ωₖ+ωₖ₊₁)/2
(body rates, sensor frame, rad/s; quaternions scalar first).

``integrate_segments`` is compiled with numba (one step after another); its vectorised twin
``_integrate_plain`` runs instead for a short recording (``imucal/_numba.py`` ``plain_below``:
``calibrate`` of a sample log then needs no numba); ``integrate_segments_reference`` is the
plain, obvious version. Tests keep the three equal.
"""

from __future__ import annotations

import math

import numpy as np

from imucal._numba import njit
from imucal.algo.quaternion_kernels import q_exp, q_mul


def _integrate_plain(rates, t, starts, ends, out):
    """:func:`_integrate` vectorised: every step's exp at once, then each segment's product by
    pairs — (q₀q₁)(q₂q₃)…, the Hamilton product being associative — in log₂(steps) rounds over
    all segments together, each padded with identities to a power of two. A quaternion
    w + x·i + y·j + z·k is held as the pair of complex numbers (w + x·i, y + z·i) (its SU(2)
    matrix's first row), so a ⊗ b is (αa·αb − βa·conj(βb), αa·βb + βa·conj(αb)): six array
    operations a round. Equal to the kernel to rounding (≈ 1e-16, not to the bit: the products
    are grouped otherwise)."""
    n_seg = len(starts)
    if n_seg == 0:
        return
    steps = np.maximum(ends - starts, 0)
    width = 1 << max(int(steps.max()) - 1, 0).bit_length()
    j = np.arange(width)
    used = j[None, :] < steps[:, None]
    k = (starts[:, None] + j[None, :])[used]
    r = (0.5 * (rates[1:] + rates[:-1]) * np.diff(t)[:, None])[k]
    ang = np.sqrt(r[:, 0] * r[:, 0] + r[:, 1] * r[:, 1] + r[:, 2] * r[:, 2])
    big = ang > 1e-12
    s = np.where(big, np.sin(0.5 * ang) / np.where(big, ang, 1.0), 0.5 - ang * ang / 48.0)
    al = np.ones((n_seg, width), complex)
    be = np.zeros((n_seg, width), complex)
    al[used] = np.cos(0.5 * ang) + 1j * (s * r[:, 0])
    be[used] = s * r[:, 1] + 1j * (s * r[:, 2])
    while al.shape[1] > 1:
        a1, a2, b1, b2 = al[:, 0::2], al[:, 1::2], be[:, 0::2], be[:, 1::2]
        al, be = a1 * a2 - b1 * b2.conj(), a1 * b2 + b1 * a2.conj()
    al, be = al[:, 0], be[:, 0]
    norm = np.sqrt(al.real * al.real + al.imag * al.imag + be.real * be.real + be.imag * be.imag)
    out[:, 0], out[:, 1], out[:, 2], out[:, 3] = (al.real / norm, al.imag / norm, be.real / norm,
                                                  be.imag / norm)


@njit(cache=True, nogil=True, plain=_integrate_plain)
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
