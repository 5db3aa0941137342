"""Static-interval detection: a sliding-window variance detector (as imu_tk's, Tedaldi et al.
2014): the norm of the per-axis sample variance over a centred window of ``window`` samples is
compared with a threshold; runs below it are still.

``variance_norm`` is the fast version (cumulative sums); ``variance_norm_reference`` the obvious
one (a variance per window), kept equal by a test.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Interval:
    """Samples ``start`` .. ``end`` (inclusive indices) detected as still."""

    start: int
    end: int

    @property
    def samples(self) -> int:
        return self.end - self.start + 1


def _odd_window(window: int) -> int:
    window = max(int(window), 11)
    return window if window % 2 else window + 1


VARIANCE_BLOCK = 1 << 14
"""Centres per block of :func:`variance_norm` (and rows per block of :func:`still_start`)."""


def variance_norm(x: np.ndarray, window: int, block: int = VARIANCE_BLOCK) -> np.ndarray:
    """‖var(x[i−h : i+h+1])‖ (sample variance, n−1) for each centre i in [h, N−h); NaN elsewhere.

    ``x`` N×3. Computed with cumulative sums of the globally centred data (float64), O(N), a
    block of ``block`` centres at a time: the prefix sums of the block and its window's rows
    only (the running sum carried on from block to block adds the rows in order, as one
    ``np.cumsum`` does), so the whole arrays' values to the bit with 8 bytes per sample (the
    result) instead of 80 (``report -o x.csv`` of a recording that moves tries a
    calibration; issue 19 item 1; tests/test_memory.py)."""
    window = _odd_window(window)
    h = window // 2
    n = len(x)
    out = np.full(n, np.nan)
    if n <= window:
        return out
    mean = np.mean(x, axis=0)
    m = n + 1 - window  # centres
    lo = 0  # c1, c2: the prefix sums c[lo], c[lo + 1], … (c[0] = 0, c[i] = xc[0] + … + xc[i−1])
    c1 = np.zeros((1, 3))
    c2 = np.zeros((1, 3))
    for a in range(0, m, block):
        b = min(a + block, m)
        hi = lo + len(c1)  # c[lo … hi − 1] known; the block needs c[a … b + window − 1]
        keep = slice(a - lo, None)
        rows = np.asarray(x[hi - 1:b + window - 1], dtype=np.float64) - mean  # xc[hi−1 …]
        squares = rows * rows  # the same products as xc * xc
        if hi > 1:  # the running sums go on from c[hi − 1]
            rows[0] += c1[-1]
            squares[0] += c2[-1]
        k = hi - a
        n1 = np.empty((k + len(rows), 3))
        n2 = np.empty_like(n1)
        n1[:k], n2[:k] = c1[keep], c2[keep]
        np.cumsum(rows, axis=0, out=n1[k:])
        np.cumsum(squares, axis=0, out=n2[k:])
        c1, c2, lo = n1, n2, a
        del rows, squares
        s1 = c1[window:window + b - a] - c1[:b - a]
        s2 = c2[window:window + b - a] - c2[:b - a]
        var = (s2 - s1 * s1 / window) / (window - 1)
        np.maximum(var, 0.0, out=var)
        out[h + a:h + b] = np.linalg.norm(var, axis=1)
    return out


def variance_norm_reference(x: np.ndarray, window: int) -> np.ndarray:
    """The obvious version of :func:`variance_norm`: one two-pass variance per window."""
    window = _odd_window(window)
    h = window // 2
    n = len(x)
    out = np.full(n, np.nan)
    if n <= window:
        return out
    w = np.lib.stride_tricks.sliding_window_view(np.asarray(x, float), window, axis=0)
    out[h : n - h] = np.linalg.norm(np.var(w, axis=2, ddof=1), axis=1)
    return out


def detect(vnorm: np.ndarray, threshold: float, window: int) -> list[Interval]:
    """Still intervals where ``vnorm`` < ``threshold``: an interval starts at the first centre
    below the threshold and ends at the first centre at or above it (imu_tk's convention); an
    interval still open at the end closes at N−h−1."""
    h = _odd_window(window) // 2
    n = len(vnorm)
    if n <= 2 * h + 1:
        return []
    still = np.zeros(n, bool)
    still[h : n - h] = vnorm[h : n - h] < threshold
    d = np.diff(still.astype(np.int8))
    starts = np.flatnonzero(d == 1) + 1
    ends = np.flatnonzero(d == -1) + 1  # the first centre that is not still
    ends[ends == n - h] = n - h - 1  # still up to the last centre: closes there
    return [Interval(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


def initial_variance_norm(x: np.ndarray, n_init: int) -> float:
    """‖var‖ (n−1) of the first ``n_init`` + 1 samples (the initial still period, as imu_tk)."""
    seg = np.asarray(x[: n_init + 1], float)
    return float(np.linalg.norm(np.var(seg, axis=0, ddof=1)))


def still_start(vnorm: np.ndarray, window: int, factor: float = 4.0) -> int:
    """How many samples from the start are still: up to the first centre whose variance norm
    exceeds ``factor`` × the median over the first window's worth of centres (the recording's
    own still start), or the whole recording."""
    h = _odd_window(window) // 2
    v = vnorm[h:]
    first: list[np.ndarray] = []  # the first window's worth of finite values (for the median)
    need = _odd_window(window)
    for a in range(0, len(v), VARIANCE_BLOCK):  # a block at a time: no copy of vnorm
        if need <= 0:
            break
        f = v[a:a + VARIANCE_BLOCK]
        f = f[np.isfinite(f)][:need]
        first.append(f)
        need -= len(f)
    if not first or not sum(len(f) for f in first):
        return 0
    ref = float(np.median(np.concatenate(first)))
    count = 0  # finite values before the block: the index into vnorm[h:]'s finite values
    for a in range(0, len(v), VARIANCE_BLOCK):
        f = v[a:a + VARIANCE_BLOCK]
        f = f[np.isfinite(f)]
        above = np.flatnonzero(f > factor * ref)
        if len(above):
            return int(count + above[0] + h)
        count += len(f)
    return int(count + 2 * h)


def extend(x: np.ndarray, intervals: list[Interval], max_samples: int, k: float = 4.0,
           limits: tuple[int, int] | None = None) -> list[Interval]:
    """Grow each still interval outward by up to ``max_samples`` on each side while every new
    sample stays within ``k``·σ (per axis, σ of the interval's samples) of the interval's mean
    — the detector's centred window stops half a window short of a hold's real ends. Intervals
    use :func:`detect`'s convention (``end`` is the first sample not still) and never grow into
    each other nor beyond ``limits`` = (first, stop) samples."""
    x = np.asarray(x)
    lo_lim, hi_lim = limits if limits is not None else (0, len(x))
    out = []
    for j, iv in enumerate(intervals):
        seg = np.asarray(x[iv.start:iv.end], float)
        if len(seg) < 2:
            out.append(iv)
            continue
        m = seg.mean(axis=0)
        s = seg.std(axis=0) * k + 1e-12
        left_floor = out[-1].end if out else lo_lim
        right_ceil = intervals[j + 1].start if j + 1 < len(intervals) else hi_lim
        a0 = max(iv.start - max_samples, left_floor)
        before = np.all(np.abs(x[a0:iv.start] - m) < s, axis=1)[::-1]
        a = iv.start - (int(np.argmin(before)) if not before.all() else len(before))
        b0 = min(iv.end + max_samples, right_ceil)
        after = np.all(np.abs(x[iv.end:b0] - m) < s, axis=1)
        b = iv.end + (int(np.argmin(after)) if not after.all() else len(after))
        out.append(Interval(int(a), int(b)))
    return out


def block_variance_norm(x: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """‖var‖ (n−1) of consecutive non-overlapping windows of ``window`` samples and each
    window's centre index: :func:`variance_norm` at every window-th centre, in one pass with
    no session-sized temporaries (a still-recording check on hours of data)."""
    window = _odd_window(window)
    n = len(x) // window
    if n == 0:
        return np.zeros(0), np.zeros(0, np.int64)
    v = np.empty(n)
    per = max(2, (1 << 16) // window)  # windows per pass: temporaries of a chunk, not of x
    a = 0
    while a < n:
        b = n if n - a < 2 * per else a + per  # never one window alone (numpy would drop the
        # length-1 axis, which may change its order of summation)
        blocks = np.asarray(x[a * window: b * window], np.float64).reshape(b - a, window, -1)
        v[a:b] = np.linalg.norm(blocks.var(axis=1, ddof=1), axis=1)
        a = b
    return v, np.arange(n, dtype=np.int64) * window + window // 2
