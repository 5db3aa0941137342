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
inflates the covariance (JᵀWJ)⁻¹ from which each kept term's confidence interval comes.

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
"""

from __future__ import annotations

import itertools
import math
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
_SUBSETS = [np.array(m, bool) for m in itertools.product((False, True), repeat=6)
            if any(m[:5]) and (m[_K] or not m[_R]) and (m[_W] or not m[_D])
            and not (m[_Q] and m[_D])]
"""Every subset of the five terms (with or without the band-limit nuisance, which needs white
noise and excludes quantisation), except a rate ramp without a random walk: over a recording's
length one random-walk path looks like a ramp, so the ramp is only a term on top of it."""


def _basis(tau: np.ndarray) -> np.ndarray:
    return np.stack([3 / tau**2, 1 / tau, np.full_like(tau, _FLICKER), tau / 3, tau**2 / 2],
                    axis=1)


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

    def model(self, tau: np.ndarray) -> np.ndarray:
        """The fitted ADEV; NaN below the shortest τ used (the band-limit term's expansion
        does not hold there)."""
        tau = np.asarray(tau, float)
        theta = np.append(self.coefficients**2, self.band_limit)
        var = _design(tau) @ theta
        out = np.sqrt(np.maximum(var, 0.0))
        out[(tau < self.tau_min) | (var <= 0)] = np.nan
        return out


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
        norm = np.linalg.norm(jw, axis=0)
        norm[norm == 0] = 1.0
        sol, _ = nnls(jw / norm, var * w, maxiter=50 * basis.shape[1])
        new = sol / norm
        m_new = basis @ new
        done = np.allclose(new, theta, rtol=1e-6, atol=0.0)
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
    """Choose and fit the IEEE-952 terms for one axis' ADEV (τ ≥ settings.tau_min_s)."""
    from imucal.algo.allan import confidence_interval

    sel = (tau >= settings.tau_min_s) & np.isfinite(adev) & (adev > 0)
    t, a, nu = tau[sel], adev[sel], np.maximum(edf[sel], 1.0)
    empty = {k: NoiseTerm(None, None, note="too few τ values to fit") for k in TERMS}
    if len(t) < 3:
        return NoiseFit(empty, np.zeros(5), settings.tau_min_s)
    basis = _design(t)
    var = a**2
    octaves = max(math.log2(t[-1] / t[0]), 1.0)
    n_eff = octaves / OCTAVES_PER_INDEPENDENT + 1.0
    kappa = max(len(t) / n_eff, 1.0)

    def candidate(mask: np.ndarray):
        theta_m, chi2, jw = nnls_irls(basis[:, mask], var, nu)
        theta = np.zeros(6)
        theta[mask] = theta_m
        k = int(np.count_nonzero(theta_m > 0))
        return chi2 / kappa + k * math.log(n_eff), theta, jw, mask

    fits = sorted((candidate(m) for m in _SUBSETS), key=lambda f: f[0])
    grid = np.exp(np.linspace(math.log(t[0]), math.log(t[-1]), 400))
    guard_note: dict[int, str] = {}
    chosen_fit = fits[0]
    for cand in fits:
        ic, theta = cand[0], cand[1]
        chosen_fit = cand
        # a rate ramp must show its own +1 slope, not one random-walk path's trend
        if theta[_R] > 0 and not _resolved(grid, theta, _R, settings):
            guard_note[_R] = _guard_text(settings)
            continue
        # a flat term without a flat region: keep it only if the curve strongly needs it
        if theta[_B] > 0 and not _resolved(grid, theta, _B, settings):
            without = next(f[0] for f in fits if f[1][_B] == 0)
            if without - ic < STRONG_EVIDENCE:
                continue
        break
    ic, theta, jw, mask = chosen_fit
    c = np.sqrt(theta[:5])
    # covariance of θ on the kept terms, inflated by the τ correlation
    keep = theta > 0
    cov = np.full((6, 6), np.nan)
    if keep.any():
        jk = jw[:, theta[mask] > 0]
        try:
            cov_k = kappa * np.linalg.inv(jk.T @ jk)
            cov[np.ix_(keep, keep)] = cov_k
        except np.linalg.LinAlgError:
            pass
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
        rng = _dominant(grid, theta, k)
        value = float(c[k])
        s = math.sqrt(cov[k, k]) if np.isfinite(cov[k, k]) else math.nan
        ci = None
        if np.isfinite(s):
            ci = (math.sqrt(max(theta[k] - z * s, 0.0)), math.sqrt(theta[k] + z * s))
        note = "fitted"
        if name == "bias_instability" and not _resolved(grid, theta, k, settings):
            # in the fit (the curve bends there) but no flat region: not a bias instability
            terms[name] = NoiseTerm(None, None, None, None,
                                    "the fit needs a flat term but the curve has no flat region: "
                                    + _guard_text(settings))
            continue
        if name == "bias_instability" and settings.tau_trust_s is not None and rng is not None:
            rng = (rng[0], min(rng[1], settings.tau_trust_s))
        terms[name] = NoiseTerm(value, rng, ci, None, note)
    chosen = tuple(n for k, n in enumerate(TERMS) if keep[k])
    return NoiseFit(terms, c, settings.tau_min_s, chosen, float(ic), float(kappa),
                    float(theta[_D]))


def _guard_text(settings: NoiseFitSettings) -> str:
    return (f"a term must dominate the curve over ≥ {settings.min_flat_span:g}× in τ"
            + (f" within τ ≤ {settings.tau_trust_s:.3g} s" if settings.tau_trust_s else "")
            + " to be told apart")


def _resolved(grid: np.ndarray, theta: np.ndarray, k: int, settings: NoiseFitSettings) -> bool:
    """The guard for bias instability and rate ramp: the term dominates over
    ``min_flat_span`` in τ within the trusted range."""
    rng = _dominant(grid, theta, k)
    trust = settings.tau_trust_s
    if rng is not None and trust is not None:
        rng = (rng[0], min(rng[1], trust)) if rng[0] < trust else None
    return rng is not None and rng[1] / rng[0] >= settings.min_flat_span


def _dominant(grid: np.ndarray, theta: np.ndarray, k: int) -> tuple[float, float] | None:
    parts = _basis(grid) * theta[:5]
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
