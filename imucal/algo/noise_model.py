"""Noise parameters from an Allan deviation curve (IEEE Std 952 terms).

The Allan variance of independent noise processes adds up:

    σ²(τ) = 3Q²/τ² + N²/τ + (2 ln2/π)·B² + K²τ/3 + R²τ²/2

(quantisation Q, white noise N — slope −½, bias instability B — flat, random walk K — slope +½,
rate ramp R — slope +1). The coefficients are fitted jointly, non-negative, by weighted least
squares on the relative error of σ² (weights from the equivalent degrees of freedom). Each term
is one straight line on the log-log plot; N is that line read at τ = 1 s and K the +½ line read
at τ = 3 s, as the standard prescribes. A term is reported only where it dominates the curve:
bias instability needs a flat region (B's term at least half the variance) spanning ≥ 2.5× in τ,
so a white + random-walk sensor, whose minimum is a point, does not get an invented B, and the
fit must need the term (a χ² test against the fit without it). The
flat-region value is σ_min/0.664 — the same as B for a pure flicker floor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

TERMS = ("quantization", "white", "bias_instability", "random_walk", "rate_ramp")
_FLICKER = 2 * math.log(2) / math.pi  # σ² of flicker FM = (2 ln2/π)·B²; √ = 0.664


def _basis(tau: np.ndarray) -> np.ndarray:
    return np.stack([3 / tau**2, 1 / tau, np.full_like(tau, _FLICKER), tau / 3, tau**2 / 2],
                    axis=1)


@dataclass
class NoiseTerm:
    value: float | None
    """Q (units·s), N (units/√Hz = units·√s), B (units), K (units/s/√Hz), R (units/s²)."""
    tau_range: tuple[float, float] | None
    """τ range (s) over which the term dominates the fitted curve."""


@dataclass
class NoiseFit:
    terms: dict[str, NoiseTerm]
    coefficients: np.ndarray
    """Fitted Q, N, B, K, R (non-negative; unreported terms included)."""
    tau_min: float
    """Shortest τ used (shorter τ are shaped by the DLPF)."""

    def model(self, tau: np.ndarray) -> np.ndarray:
        return np.sqrt(_basis(np.asarray(tau, float)) @ (self.coefficients**2))


def fit_noise(tau: np.ndarray, adev: np.ndarray, edf: np.ndarray, tau_min: float = 0.0,
              min_flat_span: float = 2.5, min_delta_chi2: float = 25.0,
              tau_trust: float | None = None) -> NoiseFit:
    """Fit the five-term model to one axis' ADEV (τ ≥ ``tau_min``) and report the terms.

    Bias instability is reported only when its flat region spans ``min_flat_span`` in τ and
    the fit without it is worse by ``min_delta_chi2`` (a conservative threshold: neighbouring
    τ of an overlapping ADEV are correlated), within τ ≤ ``tau_trust`` (e.g. a tenth of the
    recording, where at least ten independent clusters support the curve)."""
    sel = (tau >= tau_min) & np.isfinite(adev) & (adev > 0)
    t, a, w = tau[sel], adev[sel], np.sqrt(np.maximum(edf[sel], 1.0) / 2.0)
    if len(t) < 3:
        empty = {k: NoiseTerm(None, None) for k in TERMS}
        return NoiseFit(empty, np.zeros(5), tau_min)
    basis = _basis(t)
    var = a**2
    # start: each term alone through the curve's point where it would matter most
    c0 = np.sqrt(np.maximum(np.min(var[:, None] / basis, axis=0), 1e-300)) * 0.3

    def resid(c):
        return w * (var / np.maximum(basis @ (c**2), 1e-300) - 1.0)

    def solve(mask):
        lo = np.zeros(5)
        hi = np.where(mask, np.inf, 1e-300)
        start = np.where(mask, c0, 0.0)
        return least_squares(resid, start, bounds=(lo, hi), x_scale=np.maximum(c0, 1e-30),
                             method="trf", xtol=1e-12, ftol=1e-12, max_nfev=5000)

    sol = solve(np.ones(5, bool))
    c = np.abs(sol.x)
    grid = np.exp(np.linspace(math.log(t[0]), math.log(t[-1]), 400))
    parts = _basis(grid) * c**2
    share = parts / parts.sum(axis=1, keepdims=True)
    terms = {}
    for k, name in enumerate(TERMS):
        dom = share[:, k] >= 0.5
        rng = _longest_run(grid, dom)
        value = None
        if rng is not None:
            if name == "bias_instability":
                if tau_trust is not None:
                    rng = (rng[0], min(rng[1], tau_trust)) if rng[0] < tau_trust else None
            if name == "bias_instability" and rng is not None:
                without = solve(np.array([True, True, False, True, True]))
                delta_chi2 = 2.0 * (without.cost - sol.cost)
                if rng[1] / rng[0] >= min_flat_span and delta_chi2 > min_delta_chi2:
                    inside = (t >= rng[0]) & (t <= rng[1])
                    value = float(np.min(a[inside]) / math.sqrt(_FLICKER)) if inside.any() \
                        else float(c[k])
                else:
                    rng = None
            elif name != "bias_instability":
                value = float(c[k])
        terms[name] = NoiseTerm(value, rng)
    return NoiseFit(terms, c, tau_min)


def _longest_run(grid: np.ndarray, mask: np.ndarray) -> tuple[float, float] | None:
    if not mask.any():
        return None
    d = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    k = int(np.argmax(ends - starts))
    return float(grid[starts[k]]), float(grid[ends[k]])
