"""Noise parameters from an Allan deviation curve (IEEE Std 952 terms), chosen by the data.

The Allan variance of independent noise processes adds up:

    σ²(τ) = 3Q²/τ² + N²/τ + (2 ln2/π)·B² + K²τ/3 + R²τ²/2

(quantisation Q, white noise N — slope −½, bias instability B — flat, random walk K — slope +½,
rate ramp R — slope +1). The model is linear in the squared coefficients θ = (Q², N², B², K², R²),
so each candidate model is a non-negative linear least squares (NNLS) in σ² space, weighted by
the estimates' own variance: an ADEV² with ν equivalent degrees of freedom has var = 2σ⁴/ν, so
the residuals are (σ̂² − m)/m·√(ν/2), iterated with the model m in the weights (IRLS; a few NNLS
solves of a T×5 matrix — milliseconds).

Which terms the data need is chosen over all 31 subsets by the Bayesian information criterion.
Neighbouring τ of an overlapping ADEV on a dense grid are strongly correlated, so the grid's χ²
overstates the evidence: it is divided by κ = (points on the grid) / (independent estimates, one
per two octaves spanned), and the parameter count is charged ln(independent estimates). The same κ
inflates the covariance (JᵀWJ)⁻¹ from which each kept term's confidence interval comes, but the
white noise's: its variance takes the points' correlation itself — that of white noise's
overlapping estimates, computed (:func:`white_correlation`) — in the sandwich A⁻¹(JᵀRJ)A⁻¹
(A = JᵀWJ) — the estimator's own spread measured on simulated truth, without the χ² factor
it once had (:func:`_white_variance`).
Past a low-pass (τ_min > 0) the chosen model is refitted with the band-limit nuisance (below)
always in and of either sign, so that N does not jump with whether the criterion took it
(finding T9-15: interval and value, :func:`_with_band_limit`).

Each term is one straight line on the log-log plot; N is that line read at τ = 1 s and K the +½
line read at τ = 3 s, as the standard prescribes. The bias-instability guard stays: B is reported
only where its flat region (B's term at least half the variance) spans ≥ 2.5× in τ within the
trusted τ range, so a white + random-walk sensor, whose minimum is a point, does not get an
invented B (a flat term without a flat region stays in the fit only when the criterion needs
it strongly, ΔBIC > 10, and is not reported as a bias instability). A rate
ramp must likewise show its own +1 slope, or the model without it is used (one random-walk path
looks like a ramp over a recording's length). A term the chosen
model leaves out has value None, and for the white noise and random walk an upper bound from the
longest τ (the term alone cannot exceed the 95 % upper confidence limit there) is given instead
(the white noise's from the shortest τ fitted, which must lie past the sensor's low-pass: inside
its correlation time the curve is far below the white line — :func:`lowpass_peak` finds where
that ends when the filter is not recorded).

A first-order Gauss–Markov bias (exponentially correlated noise: stationary σ, correlation
time T_c) makes a hump no IEEE-952 power law follows — it rises as τ^+½ (a random walk of
rate q_c = 2σ²/T_c) inside T_c, peaks at 1.89·T_c and falls as white noise of density
√(q_c)·T_c past it. Its Allan variance (IEEE Std 952, annex C; El-Sheimy et al. 2008)

    σ²(τ) = (q_c·T_c²/τ)·[1 − (T_c/2τ)(3 − 4e^{−τ/T_c} + e^{−2τ/T_c})]

is linear in q_c for a fixed T_c, so it joins the NNLS as one more column; T_c is found by a
1-D search (a log-spaced scan, then a bounded refinement) and costs the criterion one
parameter more. Without it a hump is fitted as quantisation + white + bias instability, and
the white noise density read under it came out 33–44 % low (τ_c 0.05 s on white samples; 0.2 s
behind a 184 Hz DLPF). It is kept only where the curve shows it — the term dominates over
``min_flat_span`` in τ and the criterion needs it strongly (ΔBIC > ``STRONG_EVIDENCE`` against
the best model without it) —, and reported as σ and T_c with 68 % intervals (σ from the fit's
covariance at the fitted T_c, T_c from the profile of the criterion's χ²).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

TERMS = ("quantization", "white", "bias_instability", "random_walk", "rate_ramp")
_FLICKER = 2 * math.log(2) / math.pi  # σ² of flicker FM = (2 ln2/π)·B²; √ = 0.664
OCTAVES_PER_INDEPENDENT = 2.0
"""Overlapping ADEVs at τ and 2τ share most of their data; at τ and 4τ little: one independent
estimate per two octaves (the coverage of the intervals is measured in bench/bench_noise.py)."""
STRONG_EVIDENCE = 10.0
"""ΔBIC above which a flat term the curve has no flat region for is still kept in the fit."""
_B = TERMS.index("bias_instability")
_K, _R = TERMS.index("random_walk"), TERMS.index("rate_ramp")
_W, _Q, _D = TERMS.index("white"), TERMS.index("quantization"), 5
GAUSS_MARKOV = "gauss_markov"
"""The correlated-noise term's name (it is not one of the power laws of ``TERMS``)."""
_G = 6
"""θ's index of the Gauss–Markov term (q_c; after the five terms and the band-limit nuisance)."""
GM_PEAK_FACTOR = 1.89
"""A first-order Gauss–Markov process' ADEV peaks at this × its correlation time (IEEE Std
952, annex C)."""
GM_PER_DECADE = 6
"""Correlation times scanned per decade before the refinement."""
GM_EDGE = 2.0
"""The hump's peak must lie this factor inside both ends of the fitted τ (the upper one within
the trusted range): a peak at an end is a random walk's rise or a white tail, not a hump."""
_SUBSETS = [np.array(m, bool) for m in itertools.product((False, True), repeat=6)
            if any(m[:5]) and (m[_K] or not m[_R]) and (m[_W] or not m[_D])
            and not (m[_Q] and m[_D])]
"""Every subset of the five terms (with or without the band-limit nuisance, which needs white
noise and excludes quantisation), except a rate ramp without a random walk: over a recording's
length one random-walk path looks like a ramp, so the ramp is only a term on top of it."""


def _basis(tau: np.ndarray) -> np.ndarray:
    return np.stack([3 / tau**2, 1 / tau, np.full_like(tau, _FLICKER), tau / 3, tau**2 / 2],
                    axis=1)


def gauss_markov_avar(tau: np.ndarray, corr_s: float) -> np.ndarray:
    """Allan variance of a first-order Gauss–Markov process of unit q_c (its driving white
    noise's density squared; stationary σ² = q_c·T_c/2) and correlation time ``corr_s`` (T_c):
    (T_c²/τ)·[1 − (T_c/2τ)(3 − 4e^{−τ/T_c} + e^{−2τ/T_c})] (IEEE Std 952, annex C). For
    τ ≪ T_c the bracket cancels to (τ/T_c)²/3 − …, taken from its series there."""
    tau = np.asarray(tau, float)
    x = tau / corr_s
    small = x < 0.05
    bracket = np.empty_like(x)
    xl = x[~small]
    bracket[~small] = 1.0 - (3.0 - 4.0 * np.exp(-xl) + np.exp(-2.0 * xl)) / (2.0 * xl)
    xs = x[small]
    series = np.zeros_like(xs)
    for n in range(12, 2, -1):  # −Σ_{n≥3} (−1)ⁿ (2ⁿ − 4) xⁿ⁻¹ / (2·n!)
        series -= (-1) ** n * (2**n - 4) * xs ** (n - 1) / (2 * math.factorial(n))
    bracket[small] = series
    return corr_s**2 / tau * bracket


def _design(tau: np.ndarray) -> np.ndarray:
    """The five terms and the band-limit nuisance −1/τ²: white noise through the sensor's
    low-pass filter (correlation time T) has σ² = N²/τ − c·N²T/τ² + O(e^(−τ/T)) for τ ≫ T, a
    deficit the non-negative terms cannot express (it would be taken for a flat term)."""
    return np.concatenate([_basis(tau), -1.0 / tau[:, None] ** 2], axis=1)


@dataclass(frozen=True)
class NoiseFitSettings:
    """How the noise terms are chosen. τ in s."""

    tau_min_s: float = 0.0
    """Shortest τ used (shorter τ are shaped by the DLPF)."""
    tau_trust_s: float | None = None
    """Bias instability only within τ ≤ this (e.g. a tenth of the recording)."""
    min_flat_span: float = 2.5
    """The bias-instability flat region must span this ratio in τ."""
    ci: float = 0.683
    """Confidence level of the reported intervals."""
    bound_confidence: float = 0.95
    """Confidence of the upper bound given for a term the curve does not resolve."""
    gauss_markov: bool = True
    """Look for a Gauss–Markov hump (False: the power laws alone, as before that term;
    bench/bench_noise.py compares the two)."""


DEFAULT_NOISE_FIT = NoiseFitSettings()


@dataclass
class NoiseTerm:
    value: float | None
    """Q (units·s), N (units/√Hz = units·√s), B (units), K (units/s/√Hz), R (units/s²)."""
    tau_range: tuple[float, float] | None
    """τ range (s) over which the term dominates the fitted curve."""
    ci: tuple[float, float] | None = None
    """Confidence interval of the value (settings.ci), from the EDF-weighted fit."""
    upper_bound: float | None = None
    """For a term the curve does not resolve: the largest value the longest τ allows."""
    note: str = ""
    """Why the value is None (or how it was read)."""
    correlation_time_s: float | None = None
    """The Gauss–Markov term's correlation time T_c (s); None for the other terms."""
    correlation_time_ci: tuple[float, float] | None = None
    """Its confidence interval (settings.ci) from the profile of the fit's χ² over T_c; None
    where the profile does not close within a factor ``GM_PROFILE_SPAN`` of T_c."""


@dataclass
class NoiseFit:
    terms: dict[str, NoiseTerm]
    coefficients: np.ndarray
    """Fitted Q, N, B, K, R of the chosen model (non-negative; left-out terms are 0)."""
    tau_min: float
    """Shortest τ used (shorter τ are shaped by the DLPF)."""
    chosen: tuple[str, ...] = ()
    """The terms of the model the information criterion chose."""
    criterion: float = math.nan
    """BIC of the chosen model (χ²/κ + k·ln n_eff)."""
    kappa: float = 1.0
    """τ-correlation factor: grid points per independent estimate."""
    band_limit: float = 0.0
    """Coefficient of the −1/τ² band-limit nuisance term (units²·s²)."""
    gm_q: float = 0.0
    """The Gauss–Markov term's q_c (units²/s; 0 when the model has none)."""
    gm_corr_s: float | None = None
    """Its correlation time T_c, s (None when the model has none)."""

    def model(self, tau: np.ndarray) -> np.ndarray:
        """The fitted ADEV; NaN below the shortest τ used (the band-limit term's expansion
        does not hold there)."""
        tau = np.asarray(tau, float)
        theta = np.append(self.coefficients**2, self.band_limit)
        var = _design(tau) @ theta
        if self.gm_corr_s is not None and self.gm_q > 0:
            var = var + self.gm_q * gauss_markov_avar(tau, self.gm_corr_s)
        out = np.sqrt(np.maximum(var, 0.0))
        out[(tau < self.tau_min) | (var <= 0)] = np.nan
        return out


def _allclose_rel(a: np.ndarray, b: np.ndarray, rtol: float) -> bool:
    """``np.allclose(a, b, rtol=rtol, atol=0.0)``, its test written out for finite values
    (|a − b| ≤ rtol·|b|; np.allclose itself where any is not): the same answer without
    isclose's dispatch, which took half of :func:`nnls_irls`' time on the few parameters it
    compares."""
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        return bool(np.allclose(a, b, rtol=rtol, atol=0.0))
    return bool((np.abs(a - b) <= rtol * np.abs(b)).all())  # finite: a == b is within it


def nnls_irls(basis: np.ndarray, var: np.ndarray, edf: np.ndarray,
              iterations: int = 6) -> tuple[np.ndarray, float, np.ndarray]:
    """θ ≥ 0 minimising Σ (var − Bθ)²·ν/(2m²) with m = Bθ (iterated), and its χ² and the
    weighted design matrix of the last solve (for the covariance)."""
    from scipy.optimize import nnls

    half = np.sqrt(np.maximum(edf, 1.0) / 2.0)
    m = var.copy()
    theta = np.zeros(basis.shape[1])
    jw = basis
    for _ in range(iterations):
        w = half / m
        jw = basis * w[:, None]
        norm = np.sqrt(np.add.reduce(jw * jw, axis=0))  # np.linalg.norm(jw, axis=0)'s sum
        norm[norm == 0] = 1.0
        sol, _ = nnls(jw / norm, var * w, maxiter=50 * basis.shape[1])
        new = sol / norm
        m_new = basis @ new
        done = _allclose_rel(new, theta, 1e-6)
        theta = new
        if not np.all(m_new > 0):  # the band-limit term overshoots: a poor model, no weights
            m = np.maximum(m_new, 1e-6 * var)
            break
        m = m_new
        if done:
            break
    r = (var - m) / m * half
    return theta, float(r @ r), jw


def nnls_irls_reference(basis: np.ndarray, var: np.ndarray, edf: np.ndarray,
                        iterations: int = 6) -> np.ndarray:
    """The same estimate by a bounded nonlinear solver (scipy ``least_squares`` on the
    relative residuals with the weights frozen per iteration) — the slow path kept beside the
    NNLS one and equal to it by a test."""
    from scipy.optimize import least_squares

    half = np.sqrt(np.maximum(edf, 1.0) / 2.0)
    m = var.copy()
    scale = np.linalg.norm(basis / var[:, None], axis=0)
    scale[scale == 0] = 1.0
    x = np.zeros(basis.shape[1])
    for _ in range(iterations):
        w = half / m

        def resid(z, w=w):
            return (basis @ (z / scale) - var) * w

        sol = least_squares(resid, x, bounds=(0, np.inf), method="trf", xtol=1e-14,
                            ftol=1e-14, gtol=1e-14, max_nfev=20000)
        x = sol.x
        m_new = basis @ (x / scale)
        if not np.all(m_new > 0):
            break
        m = m_new
    return x / scale


LOWPASS_SEARCH_MAX_S = 1.0
"""The low-pass peak is looked for at τ ≤ this: the slowest DLPF of the MPU-6050 (5 Hz) peaks
at 0.1 s, and a sensor's anti-alias filter below ≈ 0.5 Hz would be no anti-alias filter; longer
τ belong to the bias instability and random walk, whose rise is not a filter's."""
LOWPASS_PEAK_FACTOR = 2.0
"""The fit starts at this × the τ of the low-pass peak. The MPU-6050's DLPF (a second-order
low-pass, simulated as a Butterworth) peaks at τ ≈ 0.5/bandwidth, so this is 1/bandwidth, the
start the known-DLPF path uses; a first-order low-pass (correlation time T) peaks at 1.89·T
(IEEE Std 952, annex C, exponentially correlated noise), so this is 3.8·T, past which its
deficit below the white line is under 3·T/τ."""


QUANTISATION_SLOPE = -0.75
"""A fall before the low-pass rise is quantisation when the curve's first step is at least this
steep: quantisation noise falls as τ^−1, white noise as τ^−½ (this is midway)."""
LOWPASS_HUMP_S = 0.1
"""A low-pass peak beyond this is suspect: the slowest DLPF of the MPU-6050 (5 Hz) peaks at
0.5/5 Hz = 0.1 s; a later peak is more likely a bias process (a Gauss-Markov bias's hump)."""


def lowpass_peak(tau: np.ndarray, adev: np.ndarray, edf: np.ndarray) -> float | None:
    """τ (s) of the Allan deviation's low-pass peak, or None when the curve shows none.

    White noise through a low-pass filter sampled well above the filter's bandwidth has an
    ADEV that rises over the first τ (the samples are smooth: σ ∝ τ while τ is inside the
    filter's correlation time), peaks, and only then falls as τ^−½; fitted from one sample,
    the white term cannot follow it and a flat term is taken instead. The peak is the first
    local maximum that follows a rise, within τ ≤ ``LOWPASS_SEARCH_MAX_S``, whose rise is
    beyond the curve's own scatter: the peak's lower 95 % confidence limit (from ``edf``, the
    curve's degrees of freedom) above the value where the rise began — a short recording's
    long τ have a few degrees of freedom and wobble; a filter's peak, at short τ, has
    thousands. (The start's own interval is not used: the degrees of freedom of a rising
    stretch are a random walk's, about one at one sample.) A fall first —
    quantisation, its first step at least as steep as ``QUANTISATION_SLOPE`` — or a flatter
    one, and then a rise is passed over to the rise; a curve still rising at the last τ
    searched gives that τ. A curve whose first step falls as white noise does (slope between
    ``QUANTISATION_SLOPE`` and ``WHITE_SLOPE``, ≈ −½: samples white at their own spacing — a
    filter near or above the Nyquist frequency, or averaging decimation) gives None, also when
    it rises later: that hump is a bias process (a Gauss-Markov bias peaks at
    1.89 correlation times), not a filter, which shapes the shortest τ (findings R6-3: a white
    1 kHz CSV with a 0.5 s Gauss-Markov bias had its fit started past the hump, at 1.9 s, and a
    noise density 18–26× the truth)."""
    from imucal.algo.allan import confidence_interval

    tau = np.asarray(tau, float)
    adev = np.asarray(adev, float)
    ok = np.isfinite(adev) & (adev > 0) & (tau <= LOWPASS_SEARCH_MAX_S)
    t, a, nu = tau[ok], adev[ok], np.maximum(np.asarray(edf, float)[ok], 1.0)
    if len(t) < 2:
        return None
    lo = confidence_interval(a, nu, 0.95)[0]
    up = np.diff(a) > 0
    if QUANTISATION_SLOPE < math.log(a[1] / a[0]) / math.log(t[1] / t[0]) <= WHITE_SLOPE:
        return None  # white from its first τ (slope ≈ −½): no filter shapes it
    k = 0
    while k < len(up):
        if not up[k]:
            k += 1
            continue
        begin = k  # the rise starts at point k and runs while it goes up
        while k < len(up) and up[k]:
            k += 1
        if lo[k] > a[begin]:
            return float(t[k])
    return None


WHITE_SLOPE = -0.4
"""A curve that does not rise is white noise from where its log-log slope first reaches this
(τ^−½ is −0.5): σ²·τ then grows by less than 20 % per e-fold of τ. A filter near the Nyquist
frequency (DLPF_CFG 2, 94 Hz, sampled at 250 Hz) does not make the ADEV rise but flattens its
first step (−0.27, σ²·τ at 65 % of N²); the second-order DLPF reaches this slope at
τ ≈ 1/bandwidth, the known-DLPF start (the deficit left, ≈ 0.2·N²/(τ·bandwidth), is the fit's
band-limit term)."""


def lowpass_end(tau: np.ndarray, adev: np.ndarray) -> float | None:
    """For a curve without a low-pass peak: the first τ (s) from which its slope to the next
    τ is at most ``WHITE_SLOPE``, within τ ≤ ``LOWPASS_SEARCH_MAX_S`` — the first τ when the
    samples are white at their own spacing; None when no τ there is (no white part)."""
    tau = np.asarray(tau, float)
    adev = np.asarray(adev, float)
    ok = np.isfinite(adev) & (adev > 0) & (tau <= LOWPASS_SEARCH_MAX_S)
    t, a = tau[ok], adev[ok]
    if len(t) < 2:
        return None
    slope = np.diff(np.log(a)) / np.diff(np.log(t))
    steep = np.flatnonzero(slope <= WHITE_SLOPE)
    return float(t[steep[0]]) if steep.size else None


def fit_noise(tau: np.ndarray, adev: np.ndarray, edf: np.ndarray,
              settings: NoiseFitSettings = DEFAULT_NOISE_FIT) -> NoiseFit:
    """Choose and fit the IEEE-952 terms and a Gauss–Markov hump for one axis' ADEV
    (τ ≥ settings.tau_min_s)."""
    from imucal.algo.allan import confidence_interval

    sel = (tau >= settings.tau_min_s) & np.isfinite(adev) & (adev > 0)
    t, a, nu = tau[sel], adev[sel], np.maximum(edf[sel], 1.0)
    empty = {k: NoiseTerm(None, None, note="too few τ values to fit")
             for k in (*TERMS, GAUSS_MARKOV)}
    if len(t) < 3:
        return NoiseFit(empty, np.zeros(5), settings.tau_min_s)
    basis = _design(t)
    var = a**2
    octaves = max(math.log2(t[-1] / t[0]), 1.0)
    n_eff = octaves / OCTAVES_PER_INDEPENDENT + 1.0
    kappa = max(len(t) / n_eff, 1.0)

    def candidate(mask: np.ndarray, corr_s: float | None = None) -> _Candidate:
        b = basis if corr_s is None else np.column_stack([basis, gauss_markov_avar(t, corr_s)])
        theta_m, chi2, jw = nnls_irls(b[:, mask[:b.shape[1]]], var, nu)
        theta = np.zeros(7)
        theta[mask] = theta_m
        # T_c is a parameter of the model too, when its term is in it
        k = int(np.count_nonzero(theta_m > 0)) + int(theta[_G] > 0)
        return _Candidate(chi2 / kappa + k * math.log(n_eff), theta, jw, mask, corr_s, chi2)

    base = [candidate(np.append(m, False)) for m in _SUBSETS]
    best_base = min(f.ic for f in base)
    grid = np.exp(np.linspace(math.log(t[0]), math.log(t[-1]), 400))
    guard_note: dict[int, str] = {}
    # a hump must be one: out of the white noise, dominating over min_flat_span, into its
    # own tail, and strongly needed; the others are no candidates at all
    humps = []
    found = _gauss_markov_candidates(t, settings, candidate) if settings.gauss_markov else []
    for cand in sorted(found, key=lambda f: f.ic):
        why = _hump_doubt(grid, cand.theta, cand.corr_s, settings, best_base - cand.ic,
                          (t, var, nu, kappa))
        if why:
            guard_note.setdefault(_G, why)
        else:
            humps.append(cand)
    fits = sorted(base + humps, key=lambda f: f.ic)
    chosen_fit = fits[0]
    for cand in fits:
        ic, theta = cand.ic, cand.theta
        chosen_fit = cand
        # a rate ramp must show its own +1 slope, not one random-walk path's trend
        if theta[_R] > 0 and not _resolved(grid, theta, _R, settings, cand.corr_s):
            guard_note[_R] = _guard_text(settings)
            continue
        # a flat term without a flat region: keep it only if the curve strongly needs it
        if theta[_B] > 0 and not _resolved(grid, theta, _B, settings, cand.corr_s):
            without = next(f.ic for f in fits if f.theta[_B] == 0)
            if without - ic < STRONG_EVIDENCE:
                continue
        break
    ic, theta, jw, mask, corr_s = (chosen_fit.ic, chosen_fit.theta, chosen_fit.jw,
                                   chosen_fit.mask, chosen_fit.corr_s)
    keep = theta > 0
    if settings.tau_min_s > 0 and keep[_W] and not keep[_Q]:
        refit = _with_band_limit(basis, var, nu, theta, corr_s, t)
        if refit is not None:
            theta, jw = refit
            keep = theta > 0
            keep[_D] = True
            mask = keep.copy()
    c = np.sqrt(np.maximum(theta[:5], 0.0))
    # covariance of θ on the kept terms, inflated by the τ correlation
    cov = np.full((7, 7), np.nan)
    if keep.any():
        jk = jw[:, keep[mask]]
        try:
            a_inv = np.linalg.inv(jk.T @ jk)
            cov[np.ix_(keep, keep)] = kappa * a_inv
            if keep[_W]:
                # the white noise's variance with the τ points' correlation (white noise's,
                # computed) in place of κ (finding T9-15); no misfit factor: see
                # _white_variance
                w = int(np.count_nonzero(keep[:_W]))
                cov[_W, _W] = _white_variance(jk, a_inv, t)[w, w]
        except np.linalg.LinAlgError:
            pass
    keep[_D] = theta[_D] > 0
    z = _normal_quantile(0.5 + settings.ci / 2)
    hi95 = confidence_interval(a, nu, 2 * settings.bound_confidence - 1)[1]
    terms = {}
    for k, name in enumerate(TERMS):
        if not keep[k]:
            note = guard_note.get(k, "the curve does not show this term (the chosen model "
                                  "leaves it out)")
            ub = None
            if name in ("white", "random_walk"):
                # the term alone may not exceed the upper confidence limit at the longest τ
                # (white noise: at the shortest τ, where it would be largest)
                j = -1 if name == "random_walk" else 0
                ub = float(hi95[j] / math.sqrt(basis[j, k]))
                note += (f"; upper bound {ub:.3g} from the {settings.bound_confidence:.0%} limit "
                         f"at τ = {t[j]:.3g} s")
            terms[name] = NoiseTerm(None, None, None, ub, note)
            continue
        rng = _dominant(grid, theta, k, corr_s)
        value = float(c[k])
        s = math.sqrt(cov[k, k]) if np.isfinite(cov[k, k]) else math.nan
        ci = None
        if np.isfinite(s):
            ci = (math.sqrt(max(theta[k] - z * s, 0.0)), math.sqrt(theta[k] + z * s))
        note = "fitted"
        if name == "bias_instability" and not _resolved(grid, theta, k, settings, corr_s):
            # in the fit (the curve bends there) but no flat region: not a bias instability
            terms[name] = NoiseTerm(None, None, None, None,
                                    "the fit needs a flat term but the curve has no flat region: "
                                    + _guard_text(settings))
            continue
        if name == "bias_instability" and settings.tau_trust_s is not None and rng is not None:
            rng = (rng[0], min(rng[1], settings.tau_trust_s))
        terms[name] = NoiseTerm(value, rng, ci, None, note)
    gm_q = float(theta[_G])
    if gm_q > 0 and corr_s is not None:
        terms[GAUSS_MARKOV] = _hump_term(chosen_fit, cov[_G, _G], z, kappa, grid, candidate)
    else:
        corr_s = None
        terms[GAUSS_MARKOV] = NoiseTerm(None, None, note=guard_note.get(
            _G, "the curve shows no Gauss–Markov hump (the chosen model leaves it out)"))
    chosen = tuple(n for k, n in enumerate((*TERMS, "", GAUSS_MARKOV)) if keep[k] and n)
    return NoiseFit(terms, c, settings.tau_min_s, chosen, float(ic), float(kappa),
                    float(theta[_D]), gm_q if corr_s is not None else 0.0, corr_s)


def white_correlation(tau: np.ndarray) -> np.ndarray:
    """Correlation of overlapping Allan variance estimates at each pair of ``tau`` for white
    noise (long records): ∫c_ij(s)² ds / √(∫c_ii² ∫c_jj²), c_ij the cross-correlation of the two
    Allan filters (difference of adjacent means over τ_i, τ_j), piecewise linear between the
    differences of their breakpoints, so each integral is exact."""
    tau = np.asarray(tau, float)
    n = len(tau)
    a = tau[:, None, None]
    b = tau[None, :, None]
    p = np.concatenate([0 * a, a, 2 * a], axis=2)
    q = np.concatenate([0 * b, b, 2 * b], axis=2)
    s = np.sort((q[:, :, :, None] - p[:, :, None, :]).reshape(n, n, 9), axis=2)
    c = np.zeros_like(s)
    for u0, u1, v in ((0 * a, a, -1 / a), (a, 2 * a, 1 / a)):
        for w0, w1, x in ((-s, b - s, -1 / b), (b - s, 2 * b - s, 1 / b)):
            c += v * x * np.clip(np.minimum(u1, w1) - np.maximum(u0, w0), 0.0, None)
    ds = np.diff(s, axis=2)
    integral = np.sum(ds / 3 * (c[..., :-1] ** 2 + c[..., :-1] * c[..., 1:] + c[..., 1:] ** 2),
                      axis=2)
    d = np.sqrt(np.diag(integral))
    return integral / d[:, None] / d[None, :]


def _white_variance(jw: np.ndarray, a_inv: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The covariance of θ (the kept columns of the weighted design ``jw``, A⁻¹ = (JᵀJ)⁻¹)
    with the τ points' correlation that of white noise's overlapping estimates
    (:func:`white_correlation`): the sandwich A⁻¹(JᵀRJ)A⁻¹ — what the white term's interval
    takes. Against the simulator's truth (still sessions at 100 Hz, DLPF_CFG 3) the 68 %
    interval holds the true density on 0.677 ± 0.011 of 1,800 axes of 300 s (seeds
    1000–1299; (N̂² − N²)/σ of standard deviation 1.03) and 0.678 ± 0.011 of 1,800 of 60 s
    (2100–2399; 95 %: 0.947 ± 0.005); on 1,200 s (600 axes, 5000–5099) 0.650 ± 0.019, the
    gyro's 0.63 ± 0.027 (its random walk's τ points are more correlated than R says).

    It was scaled by the fit's χ² per degree of freedom under R where above 1 (a curve the
    model misses known less well), which is no test of the fit: on curves the model follows
    exactly (white noise through the DLPF) that χ² averages 1.21, not 1 — 1.07 of it because
    the fit weighs the points by their own variance, not by R⁻¹ (the residuals of that fit
    are not the generalised least squares' that n − p counts), the rest from R and the
    degrees of freedom being those of long white records — and on random-walk-dominated ones
    0.87 (their τ points are more correlated than white noise's). max(1, ·) then widened
    white-dominated intervals by ≈ 12 % (300 s: accel 0.728, gyro 0.687 ± 0.016; finding
    T9-15's 'too wide on synthetic noise') and left random-walk-dominated ones as they were."""
    corr = white_correlation(t)
    return a_inv @ (jw.T @ corr @ jw) @ a_inv


def _with_band_limit(basis: np.ndarray, var: np.ndarray, nu: np.ndarray, theta: np.ndarray,
                     corr_s: float | None, t: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """θ of the chosen model's terms refitted with the band-limit nuisance −D/τ² always in and
    D of either sign (an NNLS over ±its column), and the weighted design matrix of the kept
    columns in θ's order; None where the refit drops a term the model keeps. Past a low-pass
    the criterion takes D on some axes and not on others, and a D held at ≥ 0 is held at 0
    where the scatter of a few short τ puts it below: N then reads about 1 % low where D is
    left out and 1.5 % high where it is taken (300 s at 100 Hz), two modes whose spread no
    interval of either fit holds (finding T9-15)."""
    kept = np.flatnonzero(theta[:5] > 0)
    cols = [basis[:, k] for k in kept]
    if corr_s is not None and theta[_G] > 0:
        cols.append(gauss_markov_avar(t, corr_s))
    b = np.column_stack([*cols, basis[:, _D], -basis[:, _D]])
    sol, _chi2, jw = nnls_irls(b, var, nu)
    if not np.all(sol[:-2] > 0):
        return None
    out = np.zeros(7)
    out[kept] = sol[:len(kept)]
    if corr_s is not None and theta[_G] > 0:
        out[_G] = sol[len(kept)]
    out[_D] = sol[-2] - sol[-1]
    # jw's columns in θ's order (kept terms, D, then G) for the covariance
    jcols = [jw[:, i] for i in range(len(kept))] + [jw[:, -2]]
    if corr_s is not None and theta[_G] > 0:
        jcols.append(jw[:, len(kept)])
    return out, np.column_stack(jcols)


@dataclass
class _Candidate:
    """One candidate model of :func:`fit_noise`."""

    ic: float
    """Its criterion (BIC)."""
    theta: np.ndarray
    """θ of the five terms, the band-limit nuisance and the Gauss–Markov q_c (7)."""
    jw: np.ndarray
    """The weighted design matrix of its last NNLS solve (the columns of ``mask``)."""
    mask: np.ndarray
    """The columns in the model (7)."""
    corr_s: float | None
    """The Gauss–Markov term's T_c (s), None for a model without that column."""
    chi2: float
    """Its χ² (not divided by κ)."""


GM_PROFILE_SPAN = 30.0
"""T_c's interval is looked for within this factor of the fitted T_c."""


def _gauss_markov_candidates(t: np.ndarray, settings: NoiseFitSettings,
                             candidate: Callable[..., _Candidate]) -> list[_Candidate]:
    """The models with a Gauss–Markov term: T_c from the scan of the fullest model with it
    (white, bias instability, random walk, rate ramp, band limit) over log-spaced T_c whose
    peak lies inside the fitted τ, refined; every subset with white noise at that T_c; and
    the best of them refined again on its own T_c."""
    top = t[-1] if settings.tau_trust_s is None else min(t[-1], settings.tau_trust_s)
    lo, hi = GM_EDGE * t[0] / GM_PEAK_FACTOR, top / (GM_EDGE * GM_PEAK_FACTOR)
    if len(t) < 8 or hi <= 2 * lo:
        return []
    corr = np.exp(np.linspace(math.log(lo), math.log(hi),
                              int(math.ceil(GM_PER_DECADE * math.log10(hi / lo))) + 1))
    full = np.array([False, True, True, True, True, True, True])
    scan = [candidate(full, c) for c in corr]
    with_hump = [j for j, f in enumerate(scan) if f.theta[_G] > 0]
    if not with_hump:
        return []
    j = min(with_hump, key=lambda i: scan[i].chi2)
    c0 = _refine(candidate, full, corr[max(j - 1, 0)], corr[min(j + 1, len(corr) - 1)])
    out = [candidate(np.append(m, True), c0) for m in _SUBSETS if m[_W]]
    out = [f for f in out if f.theta[_G] > 0]
    if not out:
        return []
    k = min(range(len(out)), key=lambda i: out[i].ic)
    step = corr[1] / corr[0]
    c1 = _refine(candidate, out[k].mask, max(c0 / step, lo), min(c0 * step, hi))
    refined = candidate(out[k].mask, c1)
    if refined.theta[_G] > 0 and refined.ic <= out[k].ic:
        out[k] = refined
    return out


def _refine(candidate: Callable[..., _Candidate], mask: np.ndarray, lo: float,
            hi: float) -> float:
    """The T_c within [lo, hi] of least χ² for the model of ``mask`` (bounded 1-D search)."""
    from scipy.optimize import minimize_scalar

    if hi <= lo:
        return lo
    r = minimize_scalar(lambda u: candidate(mask, math.exp(u)).chi2,
                        bounds=(math.log(lo), math.log(hi)), method="bounded",
                        options={"xatol": 0.005})
    return float(math.exp(r.x))


GM_TAIL = 5.0
"""The hump's tail, where its term is white noise of density √(q_c)·T_c, starts at this × T_c
(the ADEV there is within 30 % of that white line's)."""
GM_TAIL_SE = 3.0
"""The curve past the hump may lie this many standard errors (of the edf-weighted mean log
ratio of the variances, the τ correlation κ counted) from the model at most."""


def _hump_doubt(grid: np.ndarray, theta: np.ndarray, corr_s: float | None,
                settings: NoiseFitSettings, evidence: float,
                curve: tuple[np.ndarray, np.ndarray, np.ndarray, float]) -> str:
    """Why a fitted Gauss–Markov term is not a hump the curve shows ("" when it is). A hump
    rises out of a white floor and falls into its own white tail: the white noise must
    dominate the curve somewhere before the term does (a correlated term dominant from the
    first τ is the white noise's own low-pass; one rising out of quantisation leaves the
    white density to its tail), the term must dominate over ``min_flat_span`` in τ within
    the trusted range, the curve past the hump (τ ≥ ``GM_TAIL``·T_c, ``curve`` = τ, σ², ν,
    κ of the fit) must follow the model's tail (a curve that falls back faster than τ^−½ —
    a vibration's peak, which falls as τ^−1 — is no Gauss–Markov process, whose σ²·τ never
    falls), and it must be strongly needed (ΔBIC against the best model without it >
    ``STRONG_EVIDENCE``)."""
    assert corr_s is not None
    parts = _parts(grid, theta, corr_s)
    total = parts.sum(axis=1)
    hump = np.flatnonzero(parts[:, -1] >= 0.5 * total)
    white = np.flatnonzero(parts[:, _W] >= 0.5 * total)
    if not hump.size or not white.size or white[0] > hump[0]:
        return ("no Gauss–Markov hump: the correlated term does not rise out of the white "
                "noise (the white noise does not dominate the curve before it)")
    if not _resolved(grid, theta, _G, settings, corr_s):
        return "no Gauss–Markov hump: " + _guard_text(settings)
    t, var, nu, kappa = curve
    tail = t >= GM_TAIL * corr_s
    if settings.tau_trust_s is not None:
        tail &= t <= settings.tau_trust_s
    if tail.any():
        model = _design(t[tail]) @ theta[:6] + theta[_G] * gauss_markov_avar(t[tail], corr_s)
        w = nu[tail] / 2
        off = float(np.sum(w * np.log(var[tail] / np.maximum(model, 1e-300))) / w.sum())
        se = math.sqrt(kappa / w.sum())
        if abs(off) > GM_TAIL_SE * se:
            return (f"no Gauss–Markov hump: the curve past it lies {math.exp(off / 2):.2f}× "
                    "the tail of one (a vibration's peak falls faster than τ^−½)")
    if evidence < STRONG_EVIDENCE:
        return (f"no Gauss–Markov hump: the curve needs it weakly (ΔBIC {evidence:.3g} ≤ "
                f"{STRONG_EVIDENCE:g})")
    return ""


def _hump_term(fit: _Candidate, var_q: float, z: float, kappa: float, grid: np.ndarray,
               candidate: Callable[..., _Candidate]) -> NoiseTerm:
    """The Gauss–Markov term of the chosen model: σ = √(q_c·T_c/2), T_c's interval from the
    profile, and σ's interval from q_c's variance at the fitted T_c widened (in quadrature) by
    how far σ moves when the model is refitted at either end of T_c's interval (q_c and T_c
    trade against each other along the hump's tail, q_c·T_c² its white level)."""
    corr_s = fit.corr_s
    assert corr_s is not None
    q = float(fit.theta[_G])
    sigma = math.sqrt(q * corr_s / 2)
    corr_ci = _profile_interval(fit, z, kappa, candidate)
    ci = None
    if np.isfinite(var_q):
        s = math.sqrt(var_q)
        lo = sigma - math.sqrt(max(q - z * s, 0.0) * corr_s / 2)
        hi = math.sqrt((q + z * s) * corr_s / 2) - sigma
        if corr_ci is not None:
            ends = [math.sqrt(candidate(fit.mask, c).theta[_G] * c / 2) for c in corr_ci]
            lo = math.hypot(lo, max(0.0, sigma - min(ends)))
            hi = math.hypot(hi, max(0.0, max(ends) - sigma))
        ci = (max(sigma - lo, 0.0), sigma + hi)
    return NoiseTerm(sigma, _dominant(grid, fit.theta, _G, corr_s), ci, None, "fitted", corr_s,
                     corr_ci)


def _profile_interval(fit: _Candidate, z: float, kappa: float,
                      candidate: Callable[..., _Candidate]) -> tuple[float, float] | None:
    """T_c's interval: where the profile χ²/κ of the chosen model (its other θ refitted at
    each T_c) rises z² above its minimum, looked for an octave at a time up to
    ``GM_PROFILE_SPAN``× either side; None when it does not close there."""
    from scipy.optimize import brentq

    assert fit.corr_s is not None
    u0 = math.log(fit.corr_s)
    target = fit.chi2 / kappa + z * z

    def rise(u: float) -> float:
        return candidate(fit.mask, math.exp(u)).chi2 / kappa - target

    span = math.log(GM_PROFILE_SPAN)
    ends = []
    for sign in (-1.0, 1.0):
        prev, end = 0.0, None
        while prev < span:
            step = min(prev + math.log(2.0), span)
            if rise(u0 + sign * step) > 0:
                a, b = sorted((u0 + sign * prev, u0 + sign * step))
                end = math.exp(brentq(rise, a, b, xtol=0.005))
                break
            prev = step
        if end is None:
            return None
        ends.append(end)
    return ends[0], ends[1]


def _guard_text(settings: NoiseFitSettings) -> str:
    return (f"a term must dominate the curve over ≥ {settings.min_flat_span:g}× in τ"
            + (f" within τ ≤ {settings.tau_trust_s:.3g} s" if settings.tau_trust_s else "")
            + " to be told apart")


def _resolved(grid: np.ndarray, theta: np.ndarray, k: int, settings: NoiseFitSettings,
              corr_s: float | None = None) -> bool:
    """The guard for bias instability, rate ramp and the Gauss–Markov term: the term
    dominates over ``min_flat_span`` in τ within the trusted range."""
    rng = _dominant(grid, theta, k, corr_s)
    trust = settings.tau_trust_s
    if rng is not None and trust is not None:
        rng = (rng[0], min(rng[1], trust)) if rng[0] < trust else None
    return rng is not None and rng[1] / rng[0] >= settings.min_flat_span


def _parts(grid: np.ndarray, theta: np.ndarray, corr_s: float | None) -> np.ndarray:
    """Each term's Allan variance on ``grid``: the five terms, and the Gauss–Markov term as
    a sixth column when the model has one."""
    parts = _basis(grid) * theta[:5]
    if corr_s is not None and theta[_G] > 0:
        parts = np.column_stack([parts, theta[_G] * gauss_markov_avar(grid, corr_s)])
    return parts


def _dominant(grid: np.ndarray, theta: np.ndarray, k: int,
              corr_s: float | None = None) -> tuple[float, float] | None:
    parts = _parts(grid, theta, corr_s)
    k = parts.shape[1] - 1 if k == _G else k
    total = parts.sum(axis=1)
    share = np.divide(parts[:, k], total, out=np.zeros(len(grid)), where=total > 0)
    return _longest_run(grid, share >= 0.5)


def _normal_quantile(p: float) -> float:
    from statistics import NormalDist

    return NormalDist().inv_cdf(p)


def _longest_run(grid: np.ndarray, mask: np.ndarray) -> tuple[float, float] | None:
    if not mask.any():
        return None
    d = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    k = int(np.argmax(ends - starts))
    return float(grid[starts[k]]), float(grid[ends[k]])
