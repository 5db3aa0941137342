"""The thesis' drift estimate with outlier clipping (fig. 7.12 and its C fragment).

In windows of C samples: take the window mean and the population standard deviation σ (÷C),
clip every sample to [basic − k·σ, basic + k·σ], and take the mean of the clipped samples as the
window's estimate. ``basic`` is the window mean by default, or a running estimate (the previous
window's clipped mean), or the window median.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from imucal._numba import njit


class Basic(str, Enum):
    """The value clipping is centred on: the window mean, its median, or the running estimate."""

    MEAN = "mean"
    MEDIAN = "median"
    RUNNING = "running"


BASIC_VALUES = tuple(b.value for b in Basic)


@dataclass(frozen=True)
class ClipSettings:
    window: int = 100
    """C, samples per window."""
    k: float = 1.0
    """Clip half-width in σ."""
    basic: str = "mean"
    """The value clipping is centred on: mean, median or running."""


DEFAULT_CLIP = ClipSettings()


CHUNK_SAMPLES = 1 << 16
"""Samples per pass of :func:`clipped_window_means` (whole windows, at least two): its
temporaries stay in the cache instead of being as large as the recording (issue 19 item 5)."""


def clipped_window_means(x: np.ndarray, settings: ClipSettings = DEFAULT_CLIP) -> np.ndarray:
    """Window estimates (M×d) for x (N×d, or N): the thesis' clipped mean per whole window.

    Trailing samples that do not fill a window are left out. Computed a chunk of whole windows
    at a time; every window's figures are its own, so the result does not depend on the chunk
    (:func:`clipped_window_means_reference` computes all windows at once; a test keeps them
    equal to the last bit)."""
    x = np.asarray(x)
    squeeze = x.ndim == 1
    if squeeze:
        x = x[:, None]
    c = int(settings.window)
    m = len(x) // c
    if m == 0:
        return np.empty((0, x.shape[1])) if not squeeze else np.empty(0)
    est = np.empty((m, x.shape[1]))
    if settings.basic == "mean" and x.shape[1] > 1:
        _clipped_means_kernel(x, c, float(settings.k), est)
        return est
    per = max(2, CHUNK_SAMPLES // c)
    prev = None
    a = 0
    while a < m:
        b = m if m - a < 2 * per else a + per  # never a chunk of one window (numpy drops
        # a length-1 axis, which may change its order of summation)
        w = np.asarray(x[a * c: b * c], dtype=np.float64).reshape(b - a, c, -1)
        est[a:b], prev = _window_estimates(w, settings, prev)
        a = b
    return est[:, 0] if squeeze else est


def _clipped_means_plain(x: np.ndarray, c: int, k: float, out: np.ndarray) -> None:
    """:func:`_clipped_means_kernel` by numpy, a chunk of whole windows at a time (its twin
    under ``imucal._numba.plain_below``): numpy's own reduction, which the kernel follows to
    the last bit."""
    m = out.shape[0]
    per = max(2, CHUNK_SAMPLES // c)
    settings = ClipSettings(window=c, k=k)
    a = 0
    while a < m:
        b = m if m - a < 2 * per else a + per  # never a chunk of one window
        w = np.asarray(x[a * c: b * c], dtype=np.float64).reshape(b - a, c, -1)
        out[a:b] = _window_estimates(w, settings, None)[0]
        a = b


@njit(cache=True, nogil=True, plain=_clipped_means_plain)
def _clipped_means_kernel(x, c, k, out):
    """The default estimate (basic = the window mean) of every whole window, window by window
    and column by column: the sum, mean, population σ, clip and clipped mean of numpy's
    reduction of an M×C×d array (d > 1: numpy then adds along C one value after another, in
    order), so the values are the reference's to the last bit."""
    d = x.shape[1]
    for j in range(out.shape[0]):
        base = j * c
        for col in range(d):
            s = 0.0
            for i in range(c):
                s += x[base + i, col]
            mean = s / c
            v = 0.0
            for i in range(c):
                t = x[base + i, col] - mean
                v += t * t
            sigma = math.sqrt(v / c)
            lo = mean - k * sigma
            hi = mean + k * sigma
            s = 0.0
            for i in range(c):
                t = x[base + i, col]
                if t < lo:
                    t = lo
                elif t > hi:
                    t = hi
                s += t
            out[j, col] = s / c


def _column_mean_std_plain(x: np.ndarray, out: np.ndarray) -> None:
    """:func:`_column_mean_std_kernel` by numpy's ``mean`` and ``std`` (its twin under
    ``imucal._numba.plain_below``; temporaries as large as x)."""
    out[0] = x.mean(axis=0)
    out[1] = x.std(axis=0)


@njit(cache=True, nogil=True, plain=_column_mean_std_plain)
def _column_mean_std_kernel(x, out):
    """out[0] = the column means, out[1] = the population σ of x (N×d), the sums in order of
    the rows as numpy's reduction along axis 0 of a C-order array adds them."""
    n, d = x.shape
    for col in range(d):
        s = 0.0
        for i in range(n):
            s += x[i, col]
        mean = s / n
        v = 0.0
        for i in range(n):
            t = x[i, col] - mean
            v += t * t
        out[0, col] = mean
        out[1, col] = math.sqrt(v / n)


def column_mean_std(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``x.mean(axis=0), x.std(axis=0)`` of an N×d (d > 1) float64 array in two passes and no
    temporary as large as x; equal to numpy's to the last bit (a test keeps them so)."""
    x = np.asarray(x)
    if x.ndim != 2 or x.shape[1] < 2 or x.dtype != np.float64 or len(x) == 0:
        return x.mean(axis=0), x.std(axis=0)
    out = np.empty((2, x.shape[1]))
    _column_mean_std_kernel(x, out)
    return out[0], out[1]


def clipped_window_means_reference(x: np.ndarray,
                                   settings: ClipSettings = DEFAULT_CLIP) -> np.ndarray:
    """:func:`clipped_window_means` with all windows in one pass (session-sized temporaries)."""
    x = np.asarray(x, dtype=np.float64)
    squeeze = x.ndim == 1
    if squeeze:
        x = x[:, None]
    c = int(settings.window)
    m = len(x) // c
    if m == 0:
        return np.empty((0, x.shape[1])) if not squeeze else np.empty(0)
    est = _window_estimates(x[: m * c].reshape(m, c, -1), settings, None)[0]
    return est[:, 0] if squeeze else est


def _window_estimates(w: np.ndarray, settings: ClipSettings, prev: np.ndarray | None,
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Clipped estimates of windows w (M×C×d), and the last one (the running basic's next)."""
    mean = w.mean(axis=1)
    sigma = w.std(axis=1)  # population σ, as the thesis' fragment divides by C
    if settings.basic == "mean":
        basic = mean
    elif settings.basic == "median":
        basic = np.median(w, axis=1)
    elif settings.basic == "running":
        basic = _running_basic(w, sigma, settings.k, prev)
    else:
        raise ValueError(f"basic must be one of {BASIC_VALUES}")
    lo = basic - settings.k * sigma
    hi = basic + settings.k * sigma
    est = np.clip(w, lo[:, None, :], hi[:, None, :]).mean(axis=1)
    return est, est[-1]


def _running_basic(w: np.ndarray, sigma: np.ndarray, k: float,
                   prev: np.ndarray | None = None) -> np.ndarray:
    """basic value of each window = the previous window's clipped estimate (first of all: its
    mean; ``prev`` carries the estimate before ``w`` from the previous chunk)."""
    basic = np.empty_like(sigma)
    if prev is None:
        prev = w[0].mean(axis=0)
    for i in range(len(w)):  # one step per window of C samples: M = N/C iterations
        basic[i] = prev
        prev = np.clip(w[i], prev - k * sigma[i], prev + k * sigma[i]).mean(axis=0)
    return basic


def clipped_mean(x: np.ndarray, settings: ClipSettings = DEFAULT_CLIP) -> tuple[np.ndarray, np.ndarray]:
    """The session estimate (mean of window estimates) and its 1σ (spread of the window
    estimates / √windows). Falls back to the plain mean for fewer than C samples."""
    est = clipped_window_means(x, settings)
    x = np.asarray(x, float)
    if len(est) == 0:
        return x.mean(axis=0), x.std(axis=0) / max(np.sqrt(len(x)), 1.0)
    sd = est.std(axis=0, ddof=1) / np.sqrt(len(est)) if len(est) > 1 else np.zeros_like(est[0])
    return est.mean(axis=0), sd
