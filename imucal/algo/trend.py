"""The 1σ of a linear trend fitted to a noisy sensor's window means, from its noise model.

Drift's "trend per hour" is the least-squares slope of its window estimates (means over windows
of ``window_s``) against their centre times t_i: slope = Σ wᵢ yᵢ with wᵢ = (tᵢ − t̄) / Sxx. With
no true trend its variance is wᵀ C w, C the covariance of the window means under the noise the
Allan fit found. White noise gives each window mean its own variance v on the diagonal (N² /
window_s for a density N; drift passes half the mean squared difference of adjacent window
means, which holds the clipping's efficiency and the quantization as well); a bias random
walk of K (the Allan curve's +½ slope, unit/s/√Hz) gives K² · min(tᵢ, tⱼ) (the walk from the
first sample; its start value cancels since Σ wᵢ = 0). With the tᵢ in order,
wᵀ [min(tᵢ, tⱼ)] w = Σₖ (tₖ − tₖ₋₁) Sₖ², Sₖ = Σ_{i ≥ k} wᵢ: O(M). The residuals' own scatter
cannot give it: a random walk leaves them correlated over the whole record (an ordinary
least-squares σ, or one with a lag-1 correction, puts 26 % of trendless simulated records within
1σ, not 68 %: tests/test_trend.py). Bias instability (flicker) and a Gauss–Markov bias are not
included: where the Allan curve shows them the σ is a lower bound."""

from __future__ import annotations

import numpy as np


def slope_sigma(t_s: np.ndarray, window_var: np.ndarray, random_walk: np.ndarray,
                regressor: np.ndarray | None = None) -> np.ndarray:
    """The 1σ (per second of ``t_s``, one per axis) of the least-squares slope of window means
    at centre times ``t_s`` (M, s, ascending) whose white noise gives each the variance
    ``window_var`` (K axes, unit²), under a bias random walk ``random_walk`` (unit/s/√Hz; 0
    where there is none). NaN for fewer than 3 windows. ``regressor`` (M): the slope against
    it instead of against the time (drift's per-°C slope against the windows' temperatures,
    wᵢ = (xᵢ − x̄) / Sxx); the walk stays a walk in time, so the O(M) sum is the same, over
    the windows in time order: then per unit of the regressor."""
    t = np.asarray(t_s, float)
    white = np.asarray(window_var, float)
    random_walk = np.asarray(random_walk, float)
    if len(t) < 3:
        return np.full(white.shape, np.nan)
    x = t if regressor is None else np.asarray(regressor, float)
    xm = x - x.mean()
    sxx = float(xm @ xm)
    if sxx <= 0:
        return np.full(white.shape, np.nan)
    w = xm / sxx
    white_part = float(w @ w)  # × v
    s = np.cumsum(w[::-1])[::-1]  # S_k = Σ_{i ≥ k} w_i
    walk_part = float(np.sum(np.diff(t) * s[1:] ** 2))  # × K²; S_0 = Σ w = 0
    return np.sqrt(white * white_part + random_walk ** 2 * walk_part)
