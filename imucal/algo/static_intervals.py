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


def variance_norm(x: np.ndarray, window: int) -> np.ndarray:
    """‖var(x[i−h : i+h+1])‖ (sample variance, n−1) for each centre i in [h, N−h); NaN elsewhere.

    ``x`` N×3. Computed with cumulative sums of the globally centred data (float64), O(N)."""
    window = _odd_window(window)
    h = window // 2
    n = len(x)
    out = np.full(n, np.nan)
    if n <= window:
        return out
    xc = np.asarray(x, dtype=np.float64) - np.mean(x, axis=0)
    c1 = np.zeros((n + 1, 3))
    c2 = np.zeros((n + 1, 3))
    np.cumsum(xc, axis=0, out=c1[1:])
    xc *= xc  # in place: the same products as xc * xc, without another N×3 array
    np.cumsum(xc, axis=0, out=c2[1:])
    del xc
    m = n + 1 - window  # centres; the rest row by row, a block of rows at a time (every value
    for a in range(0, m, 1 << 16):  # is its row's own: the whole-array result, to the bit)
        b = min(a + (1 << 16), m)
        s1 = c1[a + window:b + window] - c1[a:b]
        s2 = c2[a + window:b + window] - c2[a:b]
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
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return 0
    ref = float(np.median(v[: _odd_window(window)]))
    above = np.flatnonzero(v > factor * ref)
    return int(len(v) + 2 * h if len(above) == 0 else above[0] + h)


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
