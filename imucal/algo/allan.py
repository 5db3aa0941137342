"""Overlapping Allan deviation of rate data (gyro rad/s, accelerometer m/s²), with confidence
intervals from equivalent degrees of freedom.

Same definition as allantools' ``oadev(data_type='freq')`` (NIST SP 1065 eq. 11): with the
"phase" x = [0, cumsum(y − ȳ)·τ₀], σ²(mτ₀) = Σᵢ (x[i+2m] − 2x[i+m] + x[i])² / (2 (N−2m) m²τ₀²)
over the N+1 phase points. Data with gaps are split into contiguous segments; each contributes
its own terms and counts, so a gap neither poisons the result nor joins unrelated samples.

``oadev_sums`` runs the compiled kernel (one pass per τ over all columns together, no
temporaries, τ values in parallel); ``_sums_reference`` is its plain twin, kept equal to it to
the last bit by a test, and ``oadev_reference`` the plain numpy ADEV as allantools computes it.
Under ``imucal._numba.plain_below`` (``analysis/drift.py``, a recording of moderate length)
the kernels' numpy twins run instead, ``_sums_plain`` and ``_phase_columns_plain``: the same
sums in the same order (``np.add.accumulate`` adds one row after another), so the same bits,
without compiling the parallel kernel (≈ 7 s the first time, issue 19 item 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imucal._numba import njit, prange


@njit(cache=True, nogil=True)
def _six(phase, m, c, out):
    """out[c:c+6] = Σᵢ (x[i+2m] − 2x[i+m] + x[i])² of columns c … c+5, in one pass over the rows:
    the six running sums are independent, so they overlap in the pipeline (a single sum waits
    for its previous addition), and each row's values are read together. The three row ranges
    are cut before the loop, so its indices are known not to wrap (the compiler unrolls it)."""
    n = phase.shape[0] - 2 * m
    p, q, r = phase[:n], phase[m:m + n], phase[2 * m:2 * m + n]
    a0 = a1 = a2 = a3 = a4 = a5 = 0.0
    for i in range(n):
        v0 = r[i, c] - 2.0 * q[i, c] + p[i, c]
        v1 = r[i, c + 1] - 2.0 * q[i, c + 1] + p[i, c + 1]
        v2 = r[i, c + 2] - 2.0 * q[i, c + 2] + p[i, c + 2]
        v3 = r[i, c + 3] - 2.0 * q[i, c + 3] + p[i, c + 3]
        v4 = r[i, c + 4] - 2.0 * q[i, c + 4] + p[i, c + 4]
        v5 = r[i, c + 5] - 2.0 * q[i, c + 5] + p[i, c + 5]
        a0 += v0 * v0
        a1 += v1 * v1
        a2 += v2 * v2
        a3 += v3 * v3
        a4 += v4 * v4
        a5 += v5 * v5
    out[c], out[c + 1], out[c + 2] = a0, a1, a2
    out[c + 3], out[c + 4], out[c + 5] = a3, a4, a5


@njit(cache=True, nogil=True)
def _three(phase, m, c, out):
    """As :func:`_six` for columns c … c+2."""
    n = phase.shape[0] - 2 * m
    p, q, r = phase[:n], phase[m:m + n], phase[2 * m:2 * m + n]
    a0 = a1 = a2 = 0.0
    for i in range(n):
        v0 = r[i, c] - 2.0 * q[i, c] + p[i, c]
        v1 = r[i, c + 1] - 2.0 * q[i, c + 1] + p[i, c + 1]
        v2 = r[i, c + 2] - 2.0 * q[i, c + 2] + p[i, c + 2]
        a0 += v0 * v0
        a1 += v1 * v1
        a2 += v2 * v2
    out[c], out[c + 1], out[c + 2] = a0, a1, a2


@njit(cache=True, nogil=True)
def _one(phase, m, c, out):
    """As :func:`_six` for column c alone."""
    n = phase.shape[0] - 2 * m
    p, q, r = phase[:n], phase[m:m + n], phase[2 * m:2 * m + n]
    a = 0.0
    for i in range(n):
        v = r[i, c] - 2.0 * q[i, c] + p[i, c]
        a += v * v
    out[c] = a


@njit(cache=True, nogil=True)
def _three_pair(phase, m1, m2, out1, out2):
    """As :func:`_three` for columns 0 … 2 and two τ at once (m1 ≤ m2): six independent running
    sums again (as :func:`_six`) from half the columns — three-column phases (one sensor at a
    time) take half the memory of six-column ones at the same speed."""
    n1 = phase.shape[0] - 2 * m1
    n2 = phase.shape[0] - 2 * m2
    p, q1, r1 = phase[:n1], phase[m1:m1 + n1], phase[2 * m1:2 * m1 + n1]
    q2, r2 = phase[m2:m2 + n2], phase[2 * m2:2 * m2 + n2]
    a0 = a1 = a2 = b0 = b1 = b2 = 0.0
    for i in range(n2):
        v0 = r1[i, 0] - 2.0 * q1[i, 0] + p[i, 0]
        v1 = r1[i, 1] - 2.0 * q1[i, 1] + p[i, 1]
        v2 = r1[i, 2] - 2.0 * q1[i, 2] + p[i, 2]
        w0 = r2[i, 0] - 2.0 * q2[i, 0] + p[i, 0]
        w1 = r2[i, 1] - 2.0 * q2[i, 1] + p[i, 1]
        w2 = r2[i, 2] - 2.0 * q2[i, 2] + p[i, 2]
        a0 += v0 * v0
        a1 += v1 * v1
        a2 += v2 * v2
        b0 += w0 * w0
        b1 += w1 * w1
        b2 += w2 * w2
    for i in range(n2, n1):  # the shorter τ's remaining terms, still in order of i
        v0 = r1[i, 0] - 2.0 * q1[i, 0] + p[i, 0]
        v1 = r1[i, 1] - 2.0 * q1[i, 1] + p[i, 1]
        v2 = r1[i, 2] - 2.0 * q1[i, 2] + p[i, 2]
        a0 += v0 * v0
        a1 += v1 * v1
        a2 += v2 * v2
    out1[0], out1[1], out1[2] = a0, a1, a2
    out2[0], out2[1], out2[2] = b0, b1, b2


PLAIN_BLOCK_ROWS = 16384
"""Rows per numpy pass of the twins (their temporaries stay this small)."""


def _sums_plain(phase: np.ndarray, ms: np.ndarray) -> np.ndarray:
    """:func:`_sums` by numpy a block of rows at a time: v = x[i+2m] − 2·x[i+m] + x[i] as the
    kernel evaluates it, v², then the running sum down the rows (``np.add.accumulate``, in
    order of i, the previous block's total added to the block's first row: a + b = b + a), so
    every sum is the kernel's to the last bit (a test keeps them so)."""
    n, d = phase.shape
    out = np.zeros((ms.shape[0], d))
    buf = np.empty((min(PLAIN_BLOCK_ROWS, n), d))
    for j in range(ms.shape[0]):
        m = int(ms[j])
        k = n - 2 * m
        acc = np.zeros(d)
        for s in range(0, k, PLAIN_BLOCK_ROWS):
            e = min(k, s + PLAIN_BLOCK_ROWS)
            b = buf[:e - s]
            np.multiply(phase[m + s:m + e], 2.0, out=b)
            np.subtract(phase[2 * m + s:2 * m + e], b, out=b)
            b += phase[s:e]
            b *= b
            b[0] += acc
            np.add.accumulate(b, axis=0, out=b)
            acc = b[-1].copy()
        out[j] = acc
    return out


SUMS_COMPILED_ROWS = 32768
"""From this many rows :func:`_sums` runs compiled inside ``plain_below`` when numba is loaded
already (its twin is its bits; ``imucal/_numba.py``): above ≈ 30,000 rows loading the kernel
from numba's cache and running it costs less than the twin (100,000 rows × 6 columns, 40 τ:
0.06 s against 0.14 s)."""


@njit(cache=True, parallel=True, nogil=True, plain=_sums_plain, exact_above=SUMS_COMPILED_ROWS)
def _sums(phase, ms):
    """Σ (x[i+2m] − 2x[i+m] + x[i])² for each m and column (phase N×d, C order); returns
    len(ms)×d. τ values in parallel; per τ one pass over the rows for six columns at a time
    (then three, then one); three columns (one sensor) two τ per pass, the shortest with the
    longest (even work per pass). Every column's sum is added in order of i, as
    :func:`_sums_reference` adds it: the results are the same to the last bit."""
    d = phase.shape[1]
    out = np.zeros((ms.shape[0], d))
    t = ms.shape[0]
    if d == 3:
        for k in prange((t + 1) // 2):
            j1, j2 = k, t - 1 - k
            if j1 == j2:
                _three(phase, ms[j1], 0, out[j1])
            elif ms[j1] <= ms[j2]:
                _three_pair(phase, ms[j1], ms[j2], out[j1], out[j2])
            else:
                _three_pair(phase, ms[j2], ms[j1], out[j2], out[j1])
        return out
    for j in prange(t):
        m = ms[j]
        row = out[j]
        c = 0
        while c + 6 <= d:
            _six(phase, m, c, row)
            c += 6
        while c + 3 <= d:
            _three(phase, m, c, row)
            c += 3
        while c < d:
            _one(phase, m, c, row)
            c += 1
    return out


def _sums_reference(phase: np.ndarray, ms: np.ndarray) -> np.ndarray:
    """:func:`_sums` in plain Python, one column and one τ at a time, each sum in order of i
    (slow: for the test that keeps the kernel equal to it)."""
    n, d = phase.shape
    out = np.zeros((len(ms), d))
    for j, m in enumerate(ms):
        m = int(m)
        for c in range(d):
            x = phase[:, c].tolist()
            acc = 0.0
            for i in range(n - 2 * m):
                v = x[i + 2 * m] - 2.0 * x[i + m] + x[i]
                acc += v * v
            out[j, c] = acc
    return out


Columns = np.ndarray | tuple[np.ndarray, ...]
"""Rate data of one segment: an N×d (or N) array, or several N×dₖ arrays whose columns are
taken side by side (e.g. (accel, gyro): all six axes in one pass, without stacking a copy)."""


def _blocks(y: Columns) -> list[np.ndarray]:
    out = []
    for a in (y if isinstance(y, tuple) else (y,)):
        a = np.asarray(a)
        out.append(a[:, None] if a.ndim == 1 else a)
    return out


def _phase_columns_plain(y: np.ndarray, mean: np.ndarray, rate_inv: float, out: np.ndarray,
                         c0: int) -> None:
    """:func:`_phase_columns` by numpy a block of rows at a time (y − mean, the running sum
    down the rows with the previous block's last value added to the first row, scaled): the
    kernel's operations in its order, so its bits."""
    n, d = y.shape
    carry = np.zeros(d)
    for s in range(0, n, PLAIN_BLOCK_ROWS):
        e = min(n, s + PLAIN_BLOCK_ROWS)
        b = y[s:e] - mean
        b[0] += carry
        np.add.accumulate(b, axis=0, out=b)
        carry = b[-1].copy()
        np.multiply(b, rate_inv, out=out[s + 1:e + 1, c0:c0 + d])


@njit(cache=True, nogil=True, plain=_phase_columns_plain)
def _phase_columns(y, mean, rate_inv, out, c0):
    """out[1:, c0:c0+d] = cumsum(y − mean)·rate_inv, column by column in one pass over y: the
    running sum in order of i, each cumulative value then scaled — the same operations, in the
    same order, as numpy's subtract, cumsum and multiply in :func:`_to_phase_reference`."""
    n, d = y.shape
    for c in range(d):
        s = 0.0
        mc = mean[c]
        for i in range(n):
            s += y[i, c] - mc
            out[i + 1, c0 + c] = s * rate_inv


def to_phase(y: Columns, rate: float) -> np.ndarray:
    """[0, cumsum(y − mean)·τ₀] per column (allantools' frequency2phase), float64, C order;
    written straight into the result (no temporary as large as the input)."""
    blocks = _blocks(y)
    phase = np.empty((len(blocks[0]) + 1, sum(b.shape[1] for b in blocks)))
    phase[0] = 0.0
    c = 0
    for b in blocks:
        mean = b.mean(axis=0, dtype=np.float64)
        _phase_columns(b.astype(np.float64, copy=False), mean, 1.0 / rate, phase, c)
        c += b.shape[1]
    return phase


def _to_phase_reference(y: Columns, rate: float) -> np.ndarray:
    """:func:`to_phase` by numpy's whole-array operations (the test keeps them equal)."""
    blocks = _blocks(y)
    phase = np.empty((len(blocks[0]) + 1, sum(b.shape[1] for b in blocks)))
    phase[0] = 0.0
    body = phase[1:]
    c = 0
    for b in blocks:
        part = body[:, c:c + b.shape[1]]
        part[:] = b
        part -= b.mean(axis=0, dtype=np.float64)
        c += b.shape[1]
    np.cumsum(body, axis=0, out=body)
    body *= 1.0 / rate
    return phase


def oadev_sums(y: Columns, rate: float, ms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Σv² per m and column, term count per m) for one contiguous segment of rate data."""
    phase = to_phase(y, rate)
    ms = np.asarray(ms, dtype=np.int64)
    counts = np.maximum(len(phase) - 2 * ms, 0)
    ok = counts > 0
    sums = np.zeros((len(ms), phase.shape[1]))
    if ok.any():
        sums[ok] = _sums(phase, ms[ok])
    return sums, counts


def oadev_reference(y: np.ndarray, rate: float, ms: np.ndarray) -> np.ndarray:
    """Plain numpy overlapping ADEV for one segment (one column), as allantools computes it."""
    x = to_phase(y, rate)[:, 0]
    out = []
    for m in ms:
        m = int(m)
        v = x[2 * m:] - 2 * x[m:-m] + x[: -2 * m]
        out.append(math.sqrt(np.sum(v * v) / (2.0 * len(v))) / m * rate)
    return np.array(out)


def tau_grid(n: int, rate: float, spacing: str = "octave", per_decade: int = 10,
             stop_ratio: int = 4) -> np.ndarray:
    """Averaging factors m: octave (1, 2, 4, …) or log-spaced (``per_decade`` per decade),
    up to N / stop_ratio."""
    m_max = max(1, n // stop_ratio)
    if spacing == "octave":
        ms = 2 ** np.arange(int(math.floor(math.log2(m_max))) + 1)
    elif spacing == "log":
        k = int(math.ceil(per_decade * math.log10(m_max))) + 1
        ms = np.unique(np.round(np.logspace(0, math.log10(m_max), max(k, 2))).astype(np.int64))
    else:
        raise ValueError("spacing must be octave or log")
    return ms.astype(np.int64)


@dataclass
class AllanResult:
    tau: np.ndarray
    """s, T."""
    adev: np.ndarray
    """T×d."""
    n_terms: np.ndarray
    """Terms summed at each τ (over all segments)."""
    edf: np.ndarray
    """T×d equivalent degrees of freedom."""
    ci_low: np.ndarray
    ci_high: np.ndarray
    """T×d bounds of the 68.3 % confidence interval."""

    def columns(self, cols: slice) -> AllanResult:
        """The result for some of the columns (every column's figures are its own)."""
        return AllanResult(self.tau, self.adev[:, cols], self.n_terms, self.edf[:, cols],
                           self.ci_low[:, cols], self.ci_high[:, cols])


def oadev(segments: list[Columns], rate: float, ms: np.ndarray) -> AllanResult:
    """Overlapping ADEV over contiguous ``segments`` (each N_k×d rate data, or a tuple of
    arrays whose columns are taken side by side)."""
    return oadev_grids(segments, rate, [ms])[0]


def oadev_grids(segments: list[Columns], rate: float,
                grids: list[np.ndarray]) -> list[AllanResult]:
    """The ADEV on several τ grids from one pass over the data: the sums are computed once
    for the union of the grids, and each grid gets its own result (its own local slopes,
    degrees of freedom and confidence intervals)."""
    union = np.unique(np.concatenate([np.asarray(g, np.int64) for g in grids]))
    d = sum(b.shape[1] for b in _blocks(segments[0]))
    total = np.zeros((len(union), d))
    count = np.zeros(len(union))
    lengths = np.zeros(len(segments))
    counts = np.zeros((len(segments), len(union)))
    for k, seg in enumerate(segments):
        s, c = oadev_sums(seg, rate, union)
        total += s
        count += c
        lengths[k] = len(_blocks(seg)[0])
        counts[k] = c
    out = []
    for g in grids:
        idx = np.searchsorted(union, np.asarray(g, np.int64))
        out.append(_result(np.asarray(g, np.int64), total[idx], count[idx], rate, lengths,
                           counts[:, idx], d))
    return out


def _result(ms, total, count, rate, lengths, counts, d) -> AllanResult:
    with np.errstate(invalid="ignore", divide="ignore"):
        adev = np.sqrt(total / (2.0 * count[:, None])) / ms[:, None] * rate
    keep = count > 1
    ms, adev, count, counts = ms[keep], adev[keep], count[keep], counts[:, keep]
    tau = ms / rate
    alpha = noise_alpha(tau, adev)
    edf = np.stack([pooled_edf(lengths, counts, ms, alpha[:, c]) for c in range(d)], axis=1)
    lo, hi = confidence_interval(adev, edf)
    return AllanResult(tau, adev, count, edf, lo, hi)


def pooled_edf(lengths: np.ndarray, counts: np.ndarray, m: np.ndarray,
               alpha: np.ndarray) -> np.ndarray:
    """Degrees of freedom of the overlapping ADEV pooled over gap-free segments (session 9
    T9-6): each segment k of ``lengths[k]`` samples that has terms at m (``counts[k]`` of them,
    K×T) is an independent estimate with :func:`edf_simple` degrees of freedom e_k, and the
    pooled variance weighs them by their terms, so by Satterthwaite
    EDF = (Σ c_k)² / Σ (c_k² / e_k) — the sum of the e_k for equal segments, one segment's own
    where only it reaches m (a segment too short for m adds nothing). One segment: its
    :func:`edf_simple`."""
    c = np.asarray(counts, float)
    n = np.asarray(lengths, float)[:, None]
    e = edf_simple_array(np.broadcast_to(n, c.shape), np.broadcast_to(np.asarray(m, float),
                                                                      c.shape),
                         np.broadcast_to(np.asarray(alpha), c.shape))
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = np.where(c > 0, c * c / e, 0.0).sum(axis=0)
        out = c.sum(axis=0) ** 2 / inv
    return np.where(np.isfinite(out) & (out >= 1.0), out, 1.0)


def edf_simple_array(n: np.ndarray, m: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """:func:`edf_simple` element by element over arrays of equal shape (n, m and α each
    per element; the test keeps the two equal): at least 1, and 1 where the formula fails (a
    segment of 3 samples for α = −2)."""
    n = np.asarray(n, float)
    m = np.asarray(m, float)
    a = np.asarray(alpha)
    with np.errstate(invalid="ignore", divide="ignore"):
        e2 = (n + 1) * (n - 2 * m) / (2 * (n - m))
        e1 = np.exp(np.sqrt(np.log((n - 1) / (2 * m)) * np.log((2 * m + 1) * (n - 1) / 4)))
        e0 = (3 * (n - 1) / (2 * m) - 2 * (n - 2) / n) * (4 * m**2 / (4 * m**2 + 5))
        em1 = np.where(m == 1, 2 * (n - 2) / (2.3 * n - 4.9), 5 * n**2 / (4 * m * (n + 3 * m)))
        em2 = (n - 2) / (m * (n - 3) ** 2) * ((n - 1) ** 2 - 3 * m * (n - 1) + 4 * m**2)
        e = np.select([a == 2, a == 1, a == 0, a == -1], [e2, e1, e0, em1], em2)
    return np.where(np.isfinite(e), np.maximum(e, 1.0), 1.0)


def noise_alpha(tau: np.ndarray, adev: np.ndarray) -> np.ndarray:
    """Dominant FM noise exponent α at each τ from the local log-log slope μ of the ADEV
    (smoothed over neighbouring τ): μ = −½ → α = 0 (white noise), 0 → −1 (flicker, bias
    instability), +½ → −2 (random walk). Steeper slopes (quantisation) are taken as white noise,
    whose degrees of freedom are the conservative choice there; noisy long-τ slopes cannot
    claim the large EDF of phase noise."""
    lt = np.log(tau)
    la = np.log(np.maximum(adev, 1e-300))
    if len(tau) < 2:
        return np.zeros_like(adev, dtype=int)
    mu = np.gradient(la, lt, axis=0)
    if len(tau) >= 5:
        kernel = np.ones(3) / 3
        mu = np.apply_along_axis(lambda v: np.convolve(np.pad(v, 1, mode="edge"), kernel,
                                                       mode="valid"), 0, mu)
    return np.clip(np.rint(-2.0 * mu - 1.0), -2, 0).astype(int)


def edf_simple(n: float, m: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Equivalent degrees of freedom of the overlapping ADEV (NIST SP 1065, table 5)."""
    n = float(n)
    m = np.asarray(m, float)
    out = np.empty(len(m))
    for i, (mi, a) in enumerate(zip(m, alpha, strict=True)):
        if a == 2:
            e = (n + 1) * (n - 2 * mi) / (2 * (n - mi))
        elif a == 1:
            e = math.exp(math.sqrt(math.log((n - 1) / (2 * mi)) * math.log((2 * mi + 1) * (n - 1) / 4)))
        elif a == 0:
            e = (3 * (n - 1) / (2 * mi) - 2 * (n - 2) / n) * (4 * mi**2 / (4 * mi**2 + 5))
        elif a == -1:
            e = 2 * (n - 2) / (2.3 * n - 4.9) if mi == 1 else 5 * n**2 / (4 * mi * (n + 3 * mi))
        else:
            e = (n - 2) / (mi * (n - 3) ** 2) * ((n - 1) ** 2 - 3 * mi * (n - 1) + 4 * mi**2)
        out[i] = max(e, 1.0)
    return out


def confidence_interval(dev: np.ndarray, edf: np.ndarray, ci: float = 0.683):
    """χ² confidence interval of a deviation with ``edf`` degrees of freedom."""
    lo_q = chi2_ppf(0.5 + ci / 2, edf)
    hi_q = chi2_ppf(0.5 - ci / 2, edf)
    return dev * np.sqrt(edf / lo_q), dev * np.sqrt(edf / hi_q)


def chi2_ppf(q: float, df: np.ndarray) -> np.ndarray:
    """The χ² quantile, as ``scipy.stats.chi2.ppf`` computes it (2·P⁻¹(df/2, q), the inverse
    regularised lower incomplete gamma function) for 0 < q < 1 and df > 0, from scipy.special
    alone: scipy.stats costs ≈ 0.5–1 s to import (issue 19 item 4); a test keeps them equal."""
    from scipy.special import gammaincinv

    return 2 * gammaincinv(np.asarray(df, np.float64) / 2, q)
