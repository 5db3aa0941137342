"""Bias as a function of temperature: a robust, temperature-binned polynomial fit per axis.

Samples of a still recording through a temperature change are grouped into temperature bins of
fixed width; each bin gives one robust location per axis (the mean of the samples within
±k·MAD of the bin's median) at the bin's mean temperature. Fitting bins, not samples, weights
every part of the temperature range alike: a slow warm-up that lingers near its final
temperature does not pull the fit towards that end. The polynomial is fitted to the bins by
iteratively reweighted least squares with Tukey's biweight (a bin disturbed by a knock or a
transient gets weight zero); its order, when not given, is the lowest whose leave-one-out
prediction error (PRESS) is within ``order_tolerance`` of the best order's.

Polynomials are in ascending powers of (T − center_c). Outside the valid range
[t_min_c, t_max_c] a model is evaluated at the nearest end of the range (clamped), as the
flight stacks do (docs/temperature-calibration.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MAX_ORDER = 5


@dataclass(frozen=True)
class TemperatureFitSettings:
    order: int | None = None
    """Polynomial order 1..5 for every axis; None: chosen per axis by the data."""
    max_order: int = MAX_ORDER
    """Highest order the automatic choice may take."""
    bin_width_c: float = 0.5
    min_bin_samples: int = 20
    """Bins with fewer samples are left out."""
    clip_mad: float = 4.0
    """Within a bin, samples further than this many (normalised) MADs from the median are
    left out of its mean."""
    tukey_c: float = 4.685
    """Tukey biweight tuning constant, in units of the residual scale."""
    iterations: int = 20
    order_tolerance: float = 0.05
    """Choose the lowest order whose PRESS is at most (1 + tolerance) × the lowest PRESS."""


DEFAULT_TEMPERATURE_FIT = TemperatureFitSettings()


@dataclass(frozen=True)
class PolynomialModel:
    """bias(T) for three axes: ``coefficients[axis][k]`` multiplies (T − center_c)**k."""

    center_c: float
    coefficients: np.ndarray
    """3 × (order + 1), ascending powers."""
    t_min_c: float
    t_max_c: float

    def clamp(self, temp_c: np.ndarray | float) -> np.ndarray:
        return np.clip(np.asarray(temp_c, dtype=float), self.t_min_c, self.t_max_c)

    def evaluate(self, temp_c: np.ndarray | float, clamp: bool = True) -> np.ndarray:
        """bias at each temperature: shape (…, 3)."""
        t = self.clamp(temp_c) if clamp else np.asarray(temp_c, dtype=float)
        x = t - self.center_c
        out = np.zeros((*x.shape, 3))
        for k in range(self.coefficients.shape[1] - 1, -1, -1):  # Horner
            out = out * x[..., None] + self.coefficients[:, k]
        return out

    def change(self, temp_c: np.ndarray | float, reference_c: float) -> np.ndarray:
        """bias(T) − bias(reference), both clamped to the valid range: shape (…, 3)."""
        return self.evaluate(temp_c) - self.evaluate(reference_c)

    def in_basis(self, center_c: float, order: int | None = None) -> np.ndarray:
        """The same polynomials in powers of (T − center_c) (exact re-expansion), padded with
        zeros to ``order`` + 1 coefficients."""
        c = shift_polynomial(self.coefficients, center_c - self.center_c)
        n = c.shape[1] if order is None else order + 1
        if n < c.shape[1] and np.any(c[:, n:] != 0):
            raise ValueError(f"the model has order {c.shape[1] - 1}, more than {order}")
        out = np.zeros((3, n))
        m = min(n, c.shape[1])
        out[:, :m] = c[:, :m]
        return out

    @property
    def order(self) -> int:
        nz = np.flatnonzero(np.any(self.coefficients != 0, axis=0))
        return int(nz[-1]) if nz.size else 0


def shift_polynomial(coefficients: np.ndarray, delta: float) -> np.ndarray:
    """Coefficients of p(x) in powers of y = x − delta, given p in powers of x (rows are
    polynomials, ascending powers): p(x) = Σ c_k x^k = Σ d_j y^j with x = y + delta."""
    c = np.atleast_2d(np.asarray(coefficients, dtype=float))
    n = c.shape[1]
    d = np.zeros_like(c)
    for k in range(n):
        for j in range(k + 1):
            d[:, j] += c[:, k] * math.comb(k, j) * delta ** (k - j)
    return d


@dataclass
class TemperatureBins:
    temp_c: np.ndarray
    """B: mean temperature of each bin's samples."""
    value: np.ndarray
    """B × k: robust mean per axis."""
    sem: np.ndarray
    """B × k: its standard error (normalised MAD / √n)."""
    count: np.ndarray
    """B: samples in the bin."""
    t_min_c: float
    t_max_c: float
    """Range of the temperatures of the samples in the bins kept."""


def bin_by_temperature(temp_c: np.ndarray, values: np.ndarray, width_c: float = 0.5,
                       min_samples: int = 20, clip_mad: float = 4.0,
                       reorder_values: bool = False) -> TemperatureBins:
    """Robust per-bin location of ``values`` (N × k) in temperature bins of ``width_c``.
    ``reorder_values``: ``values`` (a float64 array of the caller's own, not needed after) may
    be sorted by bin in place instead of copied (the same result; one N × k array less)."""
    temp_c = np.asarray(temp_c, dtype=float)
    values = np.asarray(values, dtype=float)
    ok = np.isfinite(temp_c) & np.all(np.isfinite(values), axis=1)
    if not ok.all():  # (a copy of values only when something is left out)
        temp_c, values = temp_c[ok], values[ok]
    k = values.shape[1]
    if temp_c.size == 0:
        z = np.zeros((0, k))
        return TemperatureBins(np.zeros(0), z, z.copy(), np.zeros(0, np.int64), math.nan,
                               math.nan)
    idx = np.floor((temp_c - temp_c.min()) / width_c).astype(np.int64)
    order = np.argsort(idx, kind="stable")
    idx, t_sorted = idx[order], temp_c[order]
    own = reorder_values and values.dtype == np.float64 and values.flags.c_contiguous
    v_sorted = values if own else np.empty_like(values)  # = values[order], a column at a time
    for j in range(k):  # (issue 19 item 5)
        v_sorted[:, j] = values[:, j][order]
    starts = np.flatnonzero(np.r_[True, idx[1:] != idx[:-1]])
    stops = np.r_[starts[1:], idx.size]
    keep = (stops - starts) >= min_samples
    starts, stops = starts[keep], stops[keep]
    nb = starts.size
    tb = np.empty(nb)
    vb = np.empty((nb, k))
    sb = np.empty((nb, k))
    cb = (stops - starts).astype(np.int64)
    lo, hi = math.inf, -math.inf
    for i, (a, b) in enumerate(zip(starts, stops, strict=True)):  # one pass per bin (≤ ~200)
        v = v_sorted[a:b]
        med = np.median(v, axis=0)
        mad = 1.4826 * np.median(np.abs(v - med), axis=0)
        inside = np.abs(v - med) <= clip_mad * np.maximum(mad, 1e-300)
        n_in = inside.sum(axis=0)
        vb[i] = np.where(n_in > 0, (v * inside).sum(axis=0) / np.maximum(n_in, 1), med)
        sb[i] = np.maximum(mad, 1e-300) / np.sqrt(np.maximum(n_in, 1))
        tb[i] = t_sorted[a:b].mean()
        lo, hi = min(lo, t_sorted[a:b].min()), max(hi, t_sorted[a:b].max())
    return TemperatureBins(tb, vb, sb, cb, lo if nb else math.nan, hi if nb else math.nan)


@dataclass
class AxisFit:
    coefficients: np.ndarray
    """order + 1, ascending powers of (T − center_c)."""
    order: int
    weights: np.ndarray
    """B: final robust weight of each bin (0 = rejected)."""
    residual_rms: float
    """RMS of the inlier bins' residuals."""
    press: dict[int, float]
    """Leave-one-out prediction error (mean square) by order, when the order was chosen."""


def _design(x: np.ndarray, order: int) -> np.ndarray:
    return x[:, None] ** np.arange(order + 1)


def robust_polyfit(x: np.ndarray, y: np.ndarray, order: int, floor: float,
                   tukey_c: float = 4.685, iterations: int = 20):
    """IRLS with Tukey's biweight. ``floor`` is the smallest residual scale (the bins' own
    noise), so that a near-perfect fit does not reject bins for differences at noise level.
    Returns (coefficients in powers of x, weights, PRESS mean square over the inliers)."""
    a = _design(x, order)
    w = np.ones_like(y)
    coef = np.zeros(order + 1)
    for _ in range(iterations):
        sw = np.sqrt(w)
        coef = np.linalg.lstsq(a * sw[:, None], y * sw, rcond=None)[0]
        r = y - a @ coef
        inl = w > 0
        scale = max(1.4826 * float(np.median(np.abs(r[inl]))) if inl.any() else 0.0, floor)
        u = r / (tukey_c * scale)
        w_new = np.where(np.abs(u) < 1, (1 - u ** 2) ** 2, 0.0)
        if np.count_nonzero(w_new) < order + 2:
            break
        if np.allclose(w_new, w, atol=1e-6):
            w = w_new
            break
        w = w_new
    sw = np.sqrt(w)
    aw = a * sw[:, None]
    coef = np.linalg.lstsq(aw, y * sw, rcond=None)[0]
    r = y - a @ coef
    inl = w > 0
    # leverage of each inlier in the weighted fit: PRESS residual r / (1 − h)
    q, _ = np.linalg.qr(aw[inl])
    h = np.sum(q ** 2, axis=1)
    press = float(np.mean((r[inl] / np.maximum(1 - h, 1e-9)) ** 2)) if inl.any() else math.inf
    return coef, w, press


def fit_axis(t: np.ndarray, y: np.ndarray, sem: np.ndarray, center_c: float, half_c: float,
             settings: TemperatureFitSettings = DEFAULT_TEMPERATURE_FIT) -> AxisFit:
    """One axis: bins (t, y) with standard errors ``sem`` → polynomial in (T − center_c)."""
    x = (t - center_c) / half_c  # scaled to about [−1, 1] for conditioning
    floor = float(np.median(sem)) if sem.size else 0.0
    orders = [settings.order] if settings.order is not None else \
        list(range(1, min(settings.max_order, t.size - 3) + 1))
    if not orders or orders[0] < 1:
        orders = [1]
    fits = {p: robust_polyfit(x, y, p, floor, settings.tukey_c, settings.iterations)
            for p in orders}
    press = {p: f[2] for p, f in fits.items()}
    if settings.order is not None:
        best = settings.order
    else:
        lowest = min(press.values())
        best = min(p for p in orders if press[p] <= (1 + settings.order_tolerance) * lowest)
    coef, w, _ = fits[best]
    r = y - _design(x, best) @ coef
    rms = float(np.sqrt(np.mean(r[w > 0] ** 2))) if np.any(w > 0) else math.nan
    return AxisFit(coef / half_c ** np.arange(best + 1), best, w, rms,
                   press if settings.order is None else {})


@dataclass
class TemperatureFit:
    model: PolynomialModel
    bins: TemperatureBins
    axes: list[AxisFit]

    @property
    def orders(self) -> list[int]:
        return [a.order for a in self.axes]

    @property
    def residual_rms(self) -> np.ndarray:
        return np.array([a.residual_rms for a in self.axes])

    def bin_residuals(self) -> np.ndarray:
        """B × 3: bin value − model at the bin's temperature."""
        return self.bins.value - self.model.evaluate(self.bins.temp_c)


def fit_temperature_model(temp_c: np.ndarray, values: np.ndarray,
                          settings: TemperatureFitSettings = DEFAULT_TEMPERATURE_FIT,
                          bins: TemperatureBins | None = None) -> TemperatureFit:
    """bias(T) per axis of ``values`` (N × 3) from still samples at temperatures ``temp_c``.
    The caller checks there are enough bins (at least max order + 3)."""
    if bins is None:
        bins = bin_by_temperature(temp_c, values, settings.bin_width_c, settings.min_bin_samples,
                                  settings.clip_mad)
    return fit_temperature_bins(bins, settings)


def fit_temperature_bins(bins: TemperatureBins,
                         settings: TemperatureFitSettings = DEFAULT_TEMPERATURE_FIT
                         ) -> TemperatureFit:
    """bias(T) per axis from temperature bins made already (by :func:`bin_by_temperature`, or
    learnt on the device). The caller checks there are enough bins (at least max order + 3)."""
    center = 0.5 * (bins.t_min_c + bins.t_max_c)
    half = max(0.5 * (bins.t_max_c - bins.t_min_c), 1e-6)
    axes = [fit_axis(bins.temp_c, bins.value[:, i], bins.sem[:, i], center, half, settings)
            for i in range(bins.value.shape[1])]
    n = max(a.order for a in axes) + 1
    coef = np.zeros((len(axes), n))
    for i, a in enumerate(axes):
        coef[i, : a.order + 1] = a.coefficients
    return TemperatureFit(PolynomialModel(center, coef, bins.t_min_c, bins.t_max_c), bins, axes)
