"""Offline VQF (Laidig & Seel 2023: the ``vqf`` package's ``offlineVQF``, 6D) a block at a time,
the package's own result to the bit with its outputs and a block's temporaries (≈ 45 MB
whatever the length) instead of ≈ 170 bytes per sample more (issue 19 item 5;
``bench/bench_vqf_offline.py``).

``offlineVQF`` runs the online filter forward and, from a reset, backward over the gyro
negated; at every sample it averages the two bias estimates by their covariances,
``(P₁⁻¹ + P₂⁻¹)⁻¹ (P₁⁻¹ b₁ − P₂⁻¹ b₂)``; integrates the gyro less that bias; turns the
accelerometer into the integration's frame and low-passes it there forwards and backwards
(the filter's second-order Butterworth, ``tauAcc``); and corrects the integration's inclination
by it, sample by sample. It keeps about 20 numbers per sample for that (the forward pass's
covariance inverses, the integration, the rotated accelerometer, outputs nobody asked for).

Here the package's online class (``vqf.VQF``) runs both passes, block by block, its state
carried from block to block, so its estimates are the package's own. What it does not return
per sample is the bias covariance P; P does not depend on the data but through the filter's
6D attitude and its rest flag, which it does return, so :func:`bias_covariance` recomputes it
from them (the class's own recursion: the low-passed rotation matrix, the Kalman gain and
update), from the state the class reports at the block's start; and the class's state at the
block's end checks the recomputation to the bit (else :func:`offline_vqf` runs the package's
``offlineVQF`` itself). The forward pass leaves its attitudes, biases and rest flags in the
output arrays; the backward pass goes over the blocks from the last, recomputes the forward
P of each from them, runs the online filter backward over it and writes the combined bias in
their place. The integration then fills the attitude array, and the accelerometer's forward
low-pass, its backward one and the correction go over it block by block, the low-pass
recomputed from its state at the block's start instead of kept for every sample.

Every kernel is the package's arithmetic in its order (its C++ source, MIT), so the result is
``offlineVQF``'s to the bit (``tests/test_offline_vqf.py`` compares them). Default parameters
only (6D: no magnetometer), as imucal runs it."""

from __future__ import annotations

import math

import numpy as np

from imucal._numba import njit
from imucal.algo import quaternion as quat

BLOCK = quat.BLOCK
"""Samples per block: the passes' temporaries are a block's (≈ 200 B per sample of it)."""

WHOLE_BELOW = 4 * BLOCK
"""Up to this many samples :func:`offline_vqf` calls the package's ``offlineVQF`` on whole
arrays (the same bits): its ≈ 170 B per sample are then no more than the blocks' temporaries
(≈ 45 MB), and a short recording does not load the kernels (≈ 1.5 s the first time in a
process; issue 19 item 3)."""

EPS = 2.220446049250313e-16
"""The double epsilon, VQF's threshold of a zero norm and of a singular matrix."""


@njit(cache=True)
def _mat_mul(a, b, out):
    """out = a b (3×3, row-major 9-vectors), VQF's matrix3Multiply (out may be a or b)."""
    t0 = a[0] * b[0] + a[1] * b[3] + a[2] * b[6]
    t1 = a[0] * b[1] + a[1] * b[4] + a[2] * b[7]
    t2 = a[0] * b[2] + a[1] * b[5] + a[2] * b[8]
    t3 = a[3] * b[0] + a[4] * b[3] + a[5] * b[6]
    t4 = a[3] * b[1] + a[4] * b[4] + a[5] * b[7]
    t5 = a[3] * b[2] + a[4] * b[5] + a[5] * b[8]
    t6 = a[6] * b[0] + a[7] * b[3] + a[8] * b[6]
    t7 = a[6] * b[1] + a[7] * b[4] + a[8] * b[7]
    t8 = a[6] * b[2] + a[7] * b[5] + a[8] * b[8]
    out[0], out[1], out[2], out[3], out[4] = t0, t1, t2, t3, t4
    out[5], out[6], out[7], out[8] = t5, t6, t7, t8


@njit(cache=True)
def _mat_mul_ta(a, b, out):
    """out = aᵀ b, VQF's matrix3MultiplyTpsFirst."""
    t0 = a[0] * b[0] + a[3] * b[3] + a[6] * b[6]
    t1 = a[0] * b[1] + a[3] * b[4] + a[6] * b[7]
    t2 = a[0] * b[2] + a[3] * b[5] + a[6] * b[8]
    t3 = a[1] * b[0] + a[4] * b[3] + a[7] * b[6]
    t4 = a[1] * b[1] + a[4] * b[4] + a[7] * b[7]
    t5 = a[1] * b[2] + a[4] * b[5] + a[7] * b[8]
    t6 = a[2] * b[0] + a[5] * b[3] + a[8] * b[6]
    t7 = a[2] * b[1] + a[5] * b[4] + a[8] * b[7]
    t8 = a[2] * b[2] + a[5] * b[5] + a[8] * b[8]
    out[0], out[1], out[2], out[3], out[4] = t0, t1, t2, t3, t4
    out[5], out[6], out[7], out[8] = t5, t6, t7, t8


@njit(cache=True)
def _mat_mul_tb(a, b, out):
    """out = a bᵀ, VQF's matrix3MultiplyTpsSecond."""
    t0 = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    t1 = a[0] * b[3] + a[1] * b[4] + a[2] * b[5]
    t2 = a[0] * b[6] + a[1] * b[7] + a[2] * b[8]
    t3 = a[3] * b[0] + a[4] * b[1] + a[5] * b[2]
    t4 = a[3] * b[3] + a[4] * b[4] + a[5] * b[5]
    t5 = a[3] * b[6] + a[4] * b[7] + a[5] * b[8]
    t6 = a[6] * b[0] + a[7] * b[1] + a[8] * b[2]
    t7 = a[6] * b[3] + a[7] * b[4] + a[8] * b[5]
    t8 = a[6] * b[6] + a[7] * b[7] + a[8] * b[8]
    out[0], out[1], out[2], out[3], out[4] = t0, t1, t2, t3, t4
    out[5], out[6], out[7], out[8] = t5, t6, t7, t8


@njit(cache=True)
def _mat_inv(m, out):
    """out = m⁻¹ by the adjugate, zeros when |det| ≤ EPS: VQF's matrix3Inv (out may be m)."""
    a_ = m[4] * m[8] - m[5] * m[7]
    d_ = m[2] * m[7] - m[1] * m[8]
    g_ = m[1] * m[5] - m[2] * m[4]
    b_ = m[5] * m[6] - m[3] * m[8]
    e_ = m[0] * m[8] - m[2] * m[6]
    h_ = m[2] * m[3] - m[0] * m[5]
    c_ = m[3] * m[7] - m[4] * m[6]
    f_ = m[1] * m[6] - m[0] * m[7]
    i_ = m[0] * m[4] - m[1] * m[3]
    det = m[0] * a_ + m[1] * b_ + m[2] * c_
    if det >= -EPS and det <= EPS:
        for k in range(9):
            out[k] = 0.0
        return
    out[0], out[1], out[2] = a_ / det, d_ / det, g_ / det
    out[3], out[4], out[5] = b_ / det, e_ / det, h_ / det
    out[6], out[7], out[8] = c_ / det, f_ / det, i_ / det


@njit(cache=True)
def _mat_vec(m, v, out):
    """out = m v (out may be v)."""
    t0 = m[0] * v[0] + m[1] * v[1] + m[2] * v[2]
    t1 = m[3] * v[0] + m[4] * v[1] + m[5] * v[2]
    t2 = m[6] * v[0] + m[7] * v[1] + m[8] * v[2]
    out[0], out[1], out[2] = t0, t1, t2


@njit(cache=True)
def _filter_vec(x, c, state):
    """VQF's filterVec in place on x (n values): the second-order low-pass ``c[0:3]`` (b),
    ``c[3:5]`` (a₁, a₂), each value's state two entries of ``state`` (2n). Until it has run
    ``tau`` (``c[6]``) at the period ``c[5]``, its output is the mean of what it saw (state[0]
    NaN, state[1] the count, state[2:2+n] the sums), from which its state then starts."""
    n = x.shape[0]
    b0, b1, b2, a1, a2, ts, tau = c[0], c[1], c[2], c[3], c[4], c[5], c[6]
    if math.isnan(state[0]):
        if math.isnan(state[1]):
            state[1] = 0.0
            for k in range(n):
                state[2 + k] = 0.0
        state[1] += 1.0
        for k in range(n):
            state[2 + k] += x[k]
            x[k] = state[2 + k] / state[1]
        if state[1] * ts >= tau:
            for k in range(n):
                state[2 * k] = x[k] * (1.0 - b0)
                state[2 * k + 1] = x[k] * (b2 - a2)
        return
    for k in range(n):
        xk = x[k]
        y = b0 * xk + state[2 * k]
        state[2 * k] = b1 * xk - a1 * y + state[2 * k + 1]
        state[2 * k + 1] = b2 * xk - a2 * y
        x[k] = y


@njit(cache=True)
def bias_covariance(q6, rest, acc, p, r_state, c, out):
    """The online filter's bias covariance P (9, row-major) after each sample, from its 6D
    attitude ``q6`` (n×4) and rest flags ``rest`` (n) after it, the accelerometer ``acc``
    (n×3: a sample reading exactly zero is skipped, as the filter does): VQF's updateAcc,
    its covariance part. ``p`` (9) and ``r_state`` (18, the rotation matrix's low-pass) are
    its state, carried on in place; ``out`` (n×9, or 0 rows: not kept) receives P.
    ``c``: the low-pass (:func:`_filter_vec`), then P₀, V, the motion, vertical and rest
    measurement variances."""
    p0, v, w_motion, w_vertical, w_rest = c[7], c[8], c[9], c[10], c[11]
    keep = out.shape[0] > 0
    r = np.empty(9)
    k = np.empty(9)
    for i in range(q6.shape[0]):
        if acc[i, 0] == 0.0 and acc[i, 1] == 0.0 and acc[i, 2] == 0.0:
            if keep:
                out[i, :] = p
            continue
        w, x, y, z = q6[i, 0], q6[i, 1], q6[i, 2], q6[i, 3]
        r[0] = 1 - 2 * (y * y) - 2 * (z * z)
        r[1] = 2 * (y * x - w * z)
        r[2] = 2 * (w * y + z * x)
        r[3] = 2 * (w * z + y * x)
        r[4] = 1 - 2 * (x * x) - 2 * (z * z)
        r[5] = 2 * (y * z - x * w)
        r[6] = 2 * (z * x - w * y)
        r[7] = 2 * (w * x + z * y)
        r[8] = 1 - 2 * (x * x) - 2 * (y * y)
        _filter_vec(r, c, r_state)
        if rest[i]:
            for j in range(9):
                r[j] = 0.0
            r[0] = r[4] = r[8] = 1.0
            w0 = w1 = w2 = w_rest
        else:
            w0 = w1 = w_motion
            w2 = w_vertical
        if p[0] < p0:
            p[0] += v
        if p[4] < p0:
            p[4] += v
        if p[8] < p0:
            p[8] += v
        _mat_mul_tb(p, r, k)  # P Rᵀ
        _mat_mul(r, k, k)  # R P Rᵀ
        k[0] += w0
        k[4] += w1
        k[8] += w2
        _mat_inv(k, k)
        _mat_mul_ta(r, k, k)
        _mat_mul(p, k, k)  # K = P Rᵀ (W + R P Rᵀ)⁻¹
        _mat_mul(k, r, k)
        _mat_mul(k, p, k)
        for j in range(9):
            p[j] -= k[j]
        if keep:
            out[i, :] = p


@njit(cache=True)
def combine_bias(b1, p1, b2r, p2r, c, out, sigma):
    """The bias of both passes at each sample, ``(P₁⁻¹ + P₂⁻¹)⁻¹ (P₁⁻¹ b₁ − P₂⁻¹ b₂)``:
    forward ``b1`` (n×3), ``p1`` (n×9); backward ``b2r``, ``p2r`` in its own order (row
    n−1−i is sample i). ``out`` (n×3) may be ``b1``. ``sigma`` (n): its 1σ, rad/s, from the
    largest absolute row sum of that covariance (an upper bound of its largest eigenvalue),
    at most ``c[12]`` (VQF's biasSigmaInit), as offline VQF gives it."""
    n = b1.shape[0]
    sigma_max = c[12]
    s = np.empty(9)
    s2 = np.empty(9)
    u = np.empty(3)
    u2 = np.empty(3)
    for i in range(n):
        j = n - 1 - i
        _mat_inv(p1[i], s)
        u[0], u[1], u[2] = b1[i, 0], b1[i, 1], b1[i, 2]
        _mat_vec(s, u, u)
        _mat_inv(p2r[j], s2)
        u2[0], u2[1], u2[2] = b2r[j, 0], b2r[j, 1], b2r[j, 2]
        _mat_vec(s2, u2, u2)
        for m in range(3):
            u[m] -= u2[m]
        for m in range(9):
            s[m] += s2[m]
        _mat_inv(s, s)
        _mat_vec(s, u, u)
        out[i, 0], out[i, 1], out[i, 2] = u[0], u[1], u[2]
        r0 = abs(s[0]) + abs(s[1]) + abs(s[2])
        r1 = abs(s[3]) + abs(s[4]) + abs(s[5])
        r2 = abs(s[6]) + abs(s[7]) + abs(s[8])
        sigma[i] = min(math.sqrt(max(max(r0, r1), r2)) * (math.pi / 100.0 / 180.0), sigma_max)


@njit(cache=True)
def _quat_mul(a, b, out):
    """out = a ⊗ b, VQF's quatMultiply (out may be a or b)."""
    w = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    x = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    y = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    z = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]
    out[0], out[1], out[2], out[3] = w, x, y, z


@njit(cache=True)
def _normalize(v):
    """v /= |v| unless |v| < EPS, VQF's normalize."""
    s = 0.0
    for k in range(v.shape[0]):
        s += v[k] * v[k]
    nrm = math.sqrt(s)
    if nrm < EPS:
        return
    for k in range(v.shape[0]):
        v[k] /= nrm


@njit(cache=True)
def integrate_gyro(gyr, bias, ts, cur, q):
    """q (n×4): the gyro ``gyr − bias`` (n×3 each) integrated at the period ``ts`` from ``cur``
    (4, carried on in place; identity at the start), VQF's offline integrateGyr."""
    step = np.empty(4)
    for i in range(gyr.shape[0]):
        gx = gyr[i, 0] - bias[i, 0]
        gy = gyr[i, 1] - bias[i, 1]
        gz = gyr[i, 2] - bias[i, 2]
        nrm = math.sqrt(gx * gx + gy * gy + gz * gz)
        angle = nrm * ts
        if nrm > EPS:
            s = math.sin(angle / 2) / nrm
            step[0], step[1], step[2], step[3] = math.cos(angle / 2), s * gx, s * gy, s * gz
            _quat_mul(cur, step, cur)
            _normalize(cur)
        q[i, 0], q[i, 1], q[i, 2], q[i, 3] = cur[0], cur[1], cur[2], cur[3]


@njit(cache=True)
def _rotate(q, v, out):
    """out = q v q*, VQF's quatRotate (out may be v)."""
    x = ((1 - 2 * q[2] * q[2] - 2 * q[3] * q[3]) * v[0] + 2 * v[1] * (q[2] * q[1] - q[0] * q[3])
         + 2 * v[2] * (q[0] * q[2] + q[3] * q[1]))
    y = (2 * v[0] * (q[0] * q[3] + q[2] * q[1]) + v[1] * (1 - 2 * q[1] * q[1] - 2 * q[3] * q[3])
         + 2 * v[2] * (q[2] * q[3] - q[1] * q[0]))
    z = (2 * v[0] * (q[3] * q[1] - q[0] * q[2]) + 2 * v[1] * (q[0] * q[1] + q[3] * q[2])
         + v[2] * (1 - 2 * q[1] * q[1] - 2 * q[2] * q[2]))
    out[0], out[1], out[2] = x, y, z


@njit(cache=True)
def accel_forward(q3, acc, c, state, out):
    """out (n×3): the accelerometer ``acc`` turned by the integration ``q3`` (n×4) into its
    frame and low-passed forwards (:func:`_filter_vec`, ``state`` (6) carried on)."""
    for i in range(q3.shape[0]):
        _rotate(q3[i], acc[i], out[i])
        _filter_vec(out[i], c, state)


@njit(cache=True)
def lowpass_backward(x, c, state):
    """x (n×3) low-passed in place from its last row to its first, ``state`` (6) carried on."""
    for i in range(x.shape[0] - 1, -1, -1):
        _filter_vec(x[i], c, state)


@njit(cache=True)
def inclination_correction(q, acc_lp, acc_q):
    """q (n×4, the integration) ← acc_q ⊗ q, ``acc_q`` (4, carried on) corrected at each
    sample towards the low-passed accelerometer ``acc_lp`` (n×3, in the integration's frame):
    VQF's offline accCorrection."""
    e = np.empty(3)
    cq = np.empty(4)
    for i in range(q.shape[0]):
        _rotate(acc_q, acc_lp[i], e)
        _normalize(e)
        qw = math.sqrt((e[2] + 1) / 2)
        if qw > 1e-6:
            cq[0], cq[1], cq[2], cq[3] = qw, 0.5 * e[1] / qw, -0.5 * e[0] / qw, 0.0
        else:
            cq[0], cq[1], cq[2], cq[3] = 0.0, 1.0, 0.0, 0.0
        _quat_mul(cq, acc_q, acc_q)
        _normalize(acc_q)
        _quat_mul(acc_q, q[i], q[i])


def warm_up(gyro: np.ndarray, accel: np.ndarray, ts: float) -> None:
    """Every kernel called once on the argument types :func:`offline_vqf` passes them
    (C-contiguous float64 rows, bool flags), on ``gyro``/``accel`` (n×3) standing in for the
    online filter's outputs: ``imucal._warmup`` compiles them without the vqf package (the
    package build has numba, numpy and scipy only). The numbers are not used."""
    n = len(gyro)
    g = np.ascontiguousarray(gyro, dtype=np.float64)
    a = np.ascontiguousarray(accel, dtype=np.float64)
    c = np.array([1e-4, 2e-4, 1e-4, -1.9, 0.9, ts, 3.0, 2500.0, 1e-3, 1e7, 1e11, 8e4, 0.5])
    q6 = np.zeros((n, 4))
    q6[:, 0] = 1.0
    rest = np.zeros(n, bool)
    p1, p2 = np.empty((n, 9)), np.empty((n, 9))
    for out in (p1, p2):
        bias_covariance(q6, rest, a, np.eye(3).ravel() * 2500.0, np.full(18, np.nan), c, out)
    bq = np.zeros((n, 3))
    combine_bias(bq, p1, g, p2, c, bq, np.empty(n))
    integrate_gyro(g, bq, float(ts), np.array([1.0, 0.0, 0.0, 0.0]), q6)
    buf = np.empty((n, 3))
    accel_forward(q6, a, c, np.full(6, np.nan), buf)
    lowpass_backward(buf, c, np.zeros(6))
    inclination_correction(q6, buf, np.array([1.0, 0.0, 0.0, 0.0]))


def _coefficients(f) -> np.ndarray:
    """The kernels' ``c`` from a ``vqf.VQF``: its accelerometer low-pass (b, a), period,
    ``tauAcc``, its bias filter's P₀, V and measurement variances, and biasSigmaInit."""
    co, pa = f.coeffs, f.params
    return np.array([*co["accLpB"], *co["accLpA"], co["accTs"], pa["tauAcc"], co["biasP0"],
                     co["biasV"], co["biasMotionW"], co["biasVerticalW"], co["biasRestW"],
                     pa["biasSigmaInit"]],
                    np.float64)


class _NotReproduced(Exception):
    """The covariance recomputed from the online filter's outputs is not its own."""


def _state(f) -> tuple[np.ndarray, np.ndarray]:
    """The online filter's bias covariance and rotation low-pass state (copies)."""
    st = f.state
    try:
        out = (np.array(st["biasP"], np.float64),
               np.array(st["motionBiasEstRLpState"], np.float64))
    except (KeyError, TypeError, ValueError):  # a build without motion bias estimation
        raise _NotReproduced from None
    if out[0].shape != (9,) or out[1].shape != (18,):
        raise _NotReproduced
    return out


def _same(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> bool:
    return all(np.array_equal(x, y, equal_nan=True) for x, y in zip(a, b, strict=True))


def offline_vqf(gyro: np.ndarray, accel: np.ndarray, ts: float,
                bias: np.ndarray | None = None, sigma_rows: np.ndarray | None = None,
                block: int = BLOCK, whole_below: int = WHOLE_BELOW
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``vqf.offlineVQF(gyro − bias, accel, None, ts)``'s 6D attitude (n×4), bias (n×3, rad/s,
    of ``gyro − bias``), rest flags (n) and bias σ (``biasSigma``, rad/s) at ``sigma_rows``
    (ascending sample indices; None: every sample), to the bit, ``block`` samples at a time
    (see the module's docstring). ``bias``: 3 values removed first (None: none). The package's
    ``offlineVQF`` on whole arrays gives them up to ``whole_below`` samples, and if its online
    class's covariance cannot be reproduced (another version of the package)."""
    if len(gyro) > whole_below:
        try:
            return _blocked(gyro, accel, ts, bias, sigma_rows, block)
        except _NotReproduced:
            pass  # (outside the handler: its traceback would keep the blocks' arrays alive)
    from vqf import offlineVQF

    g = np.ascontiguousarray(gyro if bias is None else gyro - np.asarray(bias, np.float64),
                             dtype=np.float64)
    out = offlineVQF(g, np.ascontiguousarray(accel, dtype=np.float64), None, ts)
    sig = np.asarray(out["biasSigma"])
    return np.asarray(out["quat6D"]), np.asarray(out["bias"]), \
        np.asarray(out["restDetected"], bool), sig if sigma_rows is None else sig[sigma_rows]


def _blocked(gyro: np.ndarray, accel: np.ndarray, ts: float, bias: np.ndarray | None,
             sigma_rows: np.ndarray | None, block: int
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    from vqf import VQF

    n = len(gyro)
    b0 = np.zeros(3) if bias is None else np.asarray(bias, np.float64).reshape(3)
    q = np.empty((n, 4))
    bq = np.empty((n, 3))
    rest = np.empty(n, bool)
    rows = np.arange(n) if sigma_rows is None else np.asarray(sigma_rows, np.int64)
    sigma = np.empty(len(rows))
    if n == 0:
        return q, bq, rest, sigma
    starts = list(range(0, n, block))
    spans = [(s, min(s + block, n)) for s in starts]

    def gyr(s: int, e: int, sign: float = 1.0) -> np.ndarray:
        g = gyro[s:e] - b0 if sign > 0 else -(gyro[s:e] - b0)[::-1]
        return np.ascontiguousarray(g, dtype=np.float64)

    def acc(s: int, e: int, reverse: bool = False) -> np.ndarray:
        a = accel[s:e]
        return np.ascontiguousarray(a[::-1] if reverse else a, dtype=np.float64)

    # forward: the online filter's attitude, bias and rest, in the outputs for now
    f = VQF(ts)
    c = _coefficients(f)
    states = []
    for s, e in spans:
        states.append(_state(f))
        r = f.updateBatch(gyr(s, e), acc(s, e))
        q[s:e], bq[s:e], rest[s:e] = r["quat6D"], r["bias"], r["restDetected"]
    states.append(_state(f))
    # backward, a block at a time from the last: the forward covariance recomputed, the
    # online filter over the block reversed, the two biases combined in place
    back = VQF(ts)
    p1 = np.empty((min(block, n), 9))
    p2 = np.empty_like(p1)
    sig = np.empty(len(p1))
    for k in range(len(spans) - 1, -1, -1):
        s, e = spans[k]
        m = e - s
        a = acc(s, e)
        ar = np.ascontiguousarray(a[::-1])
        p, r_state = (x.copy() for x in states[k])
        bias_covariance(q[s:e], rest[s:e], a, p, r_state, c, p1[:m])
        if not _same((p, r_state), states[k + 1]):
            raise _NotReproduced
        before = _state(back)
        r = back.updateBatch(gyr(s, e, -1.0), ar)
        q2, b2, rest2 = (np.ascontiguousarray(r[k]) for k in ("quat6D", "bias", "restDetected"))
        p, r_state = before
        bias_covariance(q2, rest2, ar, p, r_state, c, p2[:m])
        if not _same((p, r_state), _state(back)):
            raise _NotReproduced
        combine_bias(bq[s:e], p1[:m], b2, p2[:m], c, bq[s:e], sig[:m])
        rest[s:e] |= rest2[::-1]
        i, j = np.searchsorted(rows, [s, e])
        sigma[i:j] = sig[rows[i:j] - s]
    del p1, p2, sig
    # the integration of the gyro less the combined bias, then the accelerometer's
    # low-pass forwards (its state kept at each block's start), backwards (its state kept at
    # each block's end), and the inclination correction, the low-pass recomputed each time
    cur = np.array([1.0, 0.0, 0.0, 0.0])
    for s, e in spans:
        integrate_gyro(gyr(s, e), bq[s:e], float(ts), cur, q[s:e])
    buf = np.empty((min(block, n), 3))
    fwd = []
    state = np.full(6, np.nan)
    for s, e in spans:
        fwd.append(state.copy())
        accel_forward(q[s:e], acc(s, e), c, state, buf[:e - s])
    last = buf[spans[-1][1] - spans[-1][0] - 1]
    state = np.empty(6)
    state[0::2] = last * (1 - c[0])
    state[1::2] = last * (c[2] - c[4])
    bwd: list[np.ndarray] = [state] * len(spans)
    for k in range(len(spans) - 1, -1, -1):
        s, e = spans[k]
        accel_forward(q[s:e], acc(s, e), c, fwd[k].copy(), buf[:e - s])
        bwd[k] = state.copy()
        lowpass_backward(buf[:e - s], c, state)
    acc_q = np.array([1.0, 0.0, 0.0, 0.0])
    for k, (s, e) in enumerate(spans):
        accel_forward(q[s:e], acc(s, e), c, fwd[k].copy(), buf[:e - s])
        lowpass_backward(buf[:e - s], c, bwd[k].copy())
        inclination_correction(q[s:e], buf[:e - s], acc_q)
    return q, bq, rest, sigma
