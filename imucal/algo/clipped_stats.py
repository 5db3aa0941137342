"""The thesis' drift estimate with outlier clipping (fig. 7.12 and its C fragment).

In windows of C samples: take the window mean and the population standard deviation σ (÷C),
clip every sample to [basic − k·σ, basic + k·σ], and take the mean of the clipped samples as the
window's estimate. ``basic`` is the window mean by default, or a running estimate (the previous
window's clipped mean), or the window median.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np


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


def clipped_window_means(x: np.ndarray, settings: ClipSettings = DEFAULT_CLIP) -> np.ndarray:
    """Window estimates (M×d) for x (N×d, or N): the thesis' clipped mean per whole window.

    Trailing samples that do not fill a window are left out."""
    x = np.asarray(x, dtype=np.float64)
    squeeze = x.ndim == 1
    if squeeze:
        x = x[:, None]
    c = int(settings.window)
    m = len(x) // c
    if m == 0:
        return np.empty((0, x.shape[1])) if not squeeze else np.empty(0)
    w = x[: m * c].reshape(m, c, -1)
    mean = w.mean(axis=1)
    sigma = w.std(axis=1)  # population σ, as the thesis' fragment divides by C
    if settings.basic == "mean":
        basic = mean
    elif settings.basic == "median":
        basic = np.median(w, axis=1)
    elif settings.basic == "running":
        basic = _running_basic(w, sigma, settings.k)
    else:
        raise ValueError(f"basic must be one of {BASIC_VALUES}")
    lo = basic - settings.k * sigma
    hi = basic + settings.k * sigma
    est = np.clip(w, lo[:, None, :], hi[:, None, :]).mean(axis=1)
    return est[:, 0] if squeeze else est


def _running_basic(w: np.ndarray, sigma: np.ndarray, k: float) -> np.ndarray:
    """basic value of each window = the previous window's clipped estimate (first: its mean)."""
    basic = np.empty_like(sigma)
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
