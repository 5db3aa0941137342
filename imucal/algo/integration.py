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
from imucal.algo.quaternion_kernels import q_exp, q_mul, q_normalize, q_rotate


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
        out[s, 0], out[s, 1], out[s, 2], out[s, 3] = q_normalize(qw, qx, qy, qz)


def integrate_segments(rates: np.ndarray, t: np.ndarray, starts: np.ndarray,
                       ends: np.ndarray) -> np.ndarray:
    """Rotation of the body from sample ``starts[s]`` to ``ends[s]`` (S×4): vectors at the end,
    rotated by it, are expressed in the start frame. ``rates`` N×3 rad/s, ``t`` N s."""
    out = np.empty((len(starts), 4))
    _integrate(np.ascontiguousarray(rates, dtype=np.float64),
               np.ascontiguousarray(t, dtype=np.float64),
               np.asarray(starts, dtype=np.int64), np.asarray(ends, dtype=np.int64), out)
    return out


def _left_jacobian_coefficients(ang2):
    """(a₁, a₂) of the exponential map's left Jacobian J_l(r) = I + a₁[r]× + a₂[r]×² at
    θ² = ``ang2``: a₁ = (1 − cos θ)/θ², a₂ = (θ − sin θ)/θ³, by their series below θ = 0.01
    (where the closed forms lose digits; the series' next terms are below 1e-16 there)."""
    ang = np.sqrt(ang2)
    small = ang < 1e-2
    safe = np.where(small, 1.0, ang)
    a1 = np.where(small, 0.5 - ang2 / 24.0 + ang2 * ang2 / 720.0,
                  (1.0 - np.cos(safe)) / (safe * safe))
    a2 = np.where(small, 1.0 / 6.0 - ang2 / 120.0 + ang2 * ang2 / 5040.0,
                  (safe - np.sin(safe)) / (safe * safe * safe))
    return a1, a2


def _integrate_jacobian_plain(rates, t, starts, ends, m, q_out, jac_out):
    """:func:`_integrate_jacobian` vectorised: the steps' quaternions as in
    :func:`_integrate_plain`, their product by pairs with every round kept, then the exclusive
    prefix products (the attitude before each step) down the same tree — a prefix at one
    round gives its left child that prefix and its right child the prefix times the left
    child — and each step's term R(prefix)·J_l(r)·∂r/∂M summed per segment."""
    n_seg = len(starts)
    jac_out[:] = 0.0
    q_out[:] = 0.0
    q_out[:, 0] = 1.0
    steps = np.maximum(ends - starts, 0)
    if n_seg == 0 or int(steps.max()) == 0:
        return
    width = 1 << max(int(steps.max()) - 1, 0).bit_length()
    j = np.arange(width)
    used = j[None, :] < steps[:, None]
    k = (starts[:, None] + j[None, :])[used]
    v = (0.5 * (rates[1:] + rates[:-1]) * np.diff(t)[:, None])[k]
    # r = v @ m.T column by column (a BLAS call swings by 100× on a busy machine)
    r = v[:, 0:1] * m[:, 0] + v[:, 1:2] * m[:, 1] + v[:, 2:3] * m[:, 2]
    ang2 = r[:, 0] * r[:, 0] + r[:, 1] * r[:, 1] + r[:, 2] * r[:, 2]
    ang = np.sqrt(ang2)
    big = ang > 1e-12
    s = np.where(big, np.sin(0.5 * ang) / np.where(big, ang, 1.0), 0.5 - ang2 / 48.0)
    al = np.ones((n_seg, width), complex)
    be = np.zeros((n_seg, width), complex)
    al[used] = np.cos(0.5 * ang) + 1j * (s * r[:, 0])
    be[used] = s * r[:, 1] + 1j * (s * r[:, 2])
    rounds = [(al, be)]
    while al.shape[1] > 1:
        a1, a2, b1, b2 = al[:, 0::2], al[:, 1::2], be[:, 0::2], be[:, 1::2]
        al, be = a1 * a2 - b1 * b2.conj(), a1 * b2 + b1 * a2.conj()
        rounds.append((al, be))
    tot_a, tot_b = al[:, 0], be[:, 0]
    norm = np.sqrt(tot_a.real ** 2 + tot_a.imag ** 2 + tot_b.real ** 2 + tot_b.imag ** 2)
    q_out[:, 0], q_out[:, 1], q_out[:, 2], q_out[:, 3] = (tot_a.real / norm, tot_a.imag / norm,
                                                          tot_b.real / norm, tot_b.imag / norm)
    pa = np.ones((n_seg, 1), complex)
    pb = np.zeros((n_seg, 1), complex)
    for la_all, lb_all in reversed(rounds[:-1]):
        la, lb = la_all[:, 0::2], lb_all[:, 0::2]
        na = np.empty((n_seg, 2 * pa.shape[1]), complex)
        nb = np.empty_like(na)
        na[:, 0::2], nb[:, 0::2] = pa, pb
        na[:, 1::2], nb[:, 1::2] = pa * la - pb * lb.conj(), pa * lb + pb * la.conj()
        pa, pb = na, nb
    pa, pb = pa[used], pb[used]
    w, x, y, z = pa.real, pa.imag, pb.real, pb.imag
    rot = np.empty((len(w), 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), \
        2 * (x * z + w * y)
    rot[:, 1, 0], rot[:, 1, 1], rot[:, 1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), \
        2 * (y * z - w * x)
    rot[:, 2, 0], rot[:, 2, 1], rot[:, 2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), \
        1 - 2 * (x * x + y * y)
    c1, c2 = _left_jacobian_coefficients(ang2)
    # J_l = (1 − a₂θ²)·I + a₁[r]× + a₂·r rᵀ
    jl = (c2[:, None, None] * r[:, :, None]) * r[:, None, :]
    diag = 1.0 - c2 * ang2
    jl[:, 0, 0] += diag
    jl[:, 1, 1] += diag
    jl[:, 2, 2] += diag
    jl[:, 0, 1] -= c1 * r[:, 2]
    jl[:, 0, 2] += c1 * r[:, 1]
    jl[:, 1, 0] += c1 * r[:, 2]
    jl[:, 1, 2] -= c1 * r[:, 0]
    jl[:, 2, 0] -= c1 * r[:, 1]
    jl[:, 2, 1] += c1 * r[:, 0]
    # R·J_l per step, its three products summed in order (as einsum did, at half its time)
    c = rot[:, :, 0:1] * jl[:, 0:1, :] + rot[:, :, 1:2] * jl[:, 1:2, :] + rot[:, :, 2:3] * jl[:, 2:3, :]
    terms = (c[:, :, :, None] * v[:, None, None, :]).reshape(len(v), 3, 9)
    offsets = np.concatenate([[0], np.cumsum(steps)[:-1]])
    some = steps > 0
    jac_out[some] = np.add.reduceat(terms, offsets[some], axis=0)


@njit(cache=True, nogil=True, plain=_integrate_jacobian_plain)
def _integrate_jacobian(rates, t, starts, ends, m, q_out, jac_out):
    for s in range(starts.shape[0]):
        qw, qx, qy, qz = 1.0, 0.0, 0.0, 0.0
        for a in range(3):
            for b in range(9):
                jac_out[s, a, b] = 0.0
        for k in range(starts[s], ends[s]):
            dt = t[k + 1] - t[k]
            vx = 0.5 * (rates[k, 0] + rates[k + 1, 0]) * dt
            vy = 0.5 * (rates[k, 1] + rates[k + 1, 1]) * dt
            vz = 0.5 * (rates[k, 2] + rates[k + 1, 2]) * dt
            rx = m[0, 0] * vx + m[0, 1] * vy + m[0, 2] * vz
            ry = m[1, 0] * vx + m[1, 1] * vy + m[1, 2] * vz
            rz = m[2, 0] * vx + m[2, 1] * vy + m[2, 2] * vz
            ang2 = rx * rx + ry * ry + rz * rz
            ang = math.sqrt(ang2)
            if ang < 1e-2:
                c1 = 0.5 - ang2 / 24.0 + ang2 * ang2 / 720.0
                c2 = 1.0 / 6.0 - ang2 / 120.0 + ang2 * ang2 / 5040.0
            else:
                c1 = (1.0 - math.cos(ang)) / ang2
                c2 = (ang - math.sin(ang)) / (ang2 * ang)
            diag = 1.0 - c2 * ang2
            for b in range(3):  # column b of J_l(r), rotated by the attitude before the step
                rb = rx if b == 0 else (ry if b == 1 else rz)
                ex, ey, ez = c2 * rx * rb, c2 * ry * rb, c2 * rz * rb
                if b == 0:
                    ex += diag
                    ey += c1 * rz
                    ez -= c1 * ry
                elif b == 1:
                    ey += diag
                    ex -= c1 * rz
                    ez += c1 * rx
                else:
                    ez += diag
                    ex += c1 * ry
                    ey -= c1 * rx
                cx, cy, cz = q_rotate(qw, qx, qy, qz, ex, ey, ez)
                jac_out[s, 0, 3 * b] += cx * vx
                jac_out[s, 0, 3 * b + 1] += cx * vy
                jac_out[s, 0, 3 * b + 2] += cx * vz
                jac_out[s, 1, 3 * b] += cy * vx
                jac_out[s, 1, 3 * b + 1] += cy * vy
                jac_out[s, 1, 3 * b + 2] += cy * vz
                jac_out[s, 2, 3 * b] += cz * vx
                jac_out[s, 2, 3 * b + 1] += cz * vy
                jac_out[s, 2, 3 * b + 2] += cz * vz
            dw, dx, dy, dz = q_exp(rx, ry, rz)
            qw, qx, qy, qz = q_mul(qw, qx, qy, qz, dw, dx, dy, dz)
        q_out[s, 0], q_out[s, 1], q_out[s, 2], q_out[s, 3] = q_normalize(qw, qx, qy, qz)


def integrate_segments_jacobian(rates: np.ndarray, t: np.ndarray, starts: np.ndarray,
                                ends: np.ndarray, m: np.ndarray
                                ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`integrate_segments` of the rates ``m @ rates`` (the gyro fit's corrected rates,
    M 3×3) and its derivative with respect to M, in one pass: (q S×4, D S×3×9). D[s] is the
    Jacobian of the segment's rotation R with respect to M's entries (row-major), as the
    small rotation δθ in the start frame that changes R to exp([δθ]×)·R:
    δθ = Σₖ R(q before step k)·J_l(rₖ)·dM·vₖ, with vₖ the step's trapezoid of ``rates`` and
    J_l the exponential map's left Jacobian. An analytic Jacobian in one integration's time
    instead of the 18 a central difference takes (issue 19 item 3)."""
    q = np.empty((len(starts), 4))
    jac = np.empty((len(starts), 3, 9))
    _integrate_jacobian(np.ascontiguousarray(rates, dtype=np.float64),
                        np.ascontiguousarray(t, dtype=np.float64),
                        np.asarray(starts, dtype=np.int64), np.asarray(ends, dtype=np.int64),
                        np.ascontiguousarray(m, dtype=np.float64), q, jac)
    return q, jac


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
