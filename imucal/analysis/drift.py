"""`imucal drift` as a library call: the thesis' clipped drift statistics and the Allan-deviation
noise characterisation, per axis, for a still recording (SI units, sensor frame)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imucal import mpu6050
from imucal._numba import plain_below
from imucal.algo import allan
from imucal.algo.clipped_stats import ClipSettings, clipped_window_means, column_mean_std
from imucal.algo.noise_model import (
    GAUSS_MARKOV,
    LOWPASS_HUMP_S,
    LOWPASS_PEAK_FACTOR,
    LOWPASS_SEARCH_MAX_S,
    WHITE_SLOPE,
    NoiseFit,
    NoiseFitSettings,
    fit_noise,
    lowpass_end,
    lowpass_peak,
)
from imucal.analysis.drift_settings import DEFAULT_DRIFT as DEFAULT_DRIFT
from imucal.analysis.drift_settings import DriftSettings as DriftSettings
from imucal.analysis.drift_settings import dlpf_bandwidth_hz
from imucal.analysis.stillness import STILL_FACTOR as STILL_FACTOR
from imucal.analysis.stillness import noise_floor_variance as noise_floor_variance
from imucal.analysis.stillness import window_ratios
from imucal.errors import ImucalError
from imucal.io.imu_data import ImuData

SENSORS = ("accel", "gyro")
UNITS = {"accel": ("m/s²", "m/s²/√Hz", "m/s³/√Hz"), "gyro": ("rad/s", "rad/s/√Hz", "rad/s²/√Hz")}
TERM_UNITS = {"accel": ("m/s", "m/s³"), "gyro": ("rad", "rad/s²")}
"""The quantisation Q (σ² = 3Q²/τ²: the sensor's unit × s) and rate ramp R (σ² = R²τ²/2: its
unit per s), per sensor (session 9 T9-3)."""


@dataclass(frozen=True)
class FitStart:
    """Where a sensor's noise fit starts (τ shorter than this are shaped by its low-pass)."""

    tau_min_s: float
    source: str
    """``dlpf_cfg`` (1/bandwidth of the DLPF_CFG the input records), ``--dlpf`` or
    ``--bandwidth-hz`` (1/bandwidth of the one given), ``adev_peak`` (the filter unknown:
    LOWPASS_PEAK_FACTOR × the Allan curve's low-pass peak, the latest of the three axes'),
    ``adev_slope`` (the filter unknown and the curve does not rise, but falls slower than
    τ^−½ at first: where its slope first reaches WHITE_SLOPE, the latest axis'), ``white``
    (the filter unknown and the curve falls as τ^−½ from one sample: no low-pass seen, the fit
    starts at the first τ), ``no_white`` (the filter unknown and some axis' curve neither
    peaks nor falls as τ^−½ within τ ≤ LOWPASS_SEARCH_MAX_S — no white part to start at —:
    the fit starts at the first τ)."""
    adev_peak_s: float | None
    """The low-pass peak of the Allan curve (the latest of the axes'), s; None: none seen."""
    bandwidth_hz: float | None = None
    """The bandwidth the start comes from (dlpf_cfg, --dlpf, --bandwidth-hz), Hz."""

    def text(self) -> str:
        """One line for the human output."""
        start = f"the noise fit starts at τ = {_ms(self.tau_min_s)}"
        if self.bandwidth_hz is not None:
            by = {"dlpf_cfg": "the recorded DLPF_CFG's", "--dlpf": "--dlpf's",
                  "--bandwidth-hz": "--bandwidth-hz"}[self.source]
            return f"{start} (1/bandwidth, {by} {self.bandwidth_hz:g} Hz)"
        if self.source == "adev_peak" and self.adev_peak_s is not None:
            return (f"{start}: the low-pass is not recorded and the Allan curve peaks at "
                    f"{_ms(self.adev_peak_s)} (a filtered signal), so the fit starts at "
                    f"{LOWPASS_PEAK_FACTOR:g}× that (give --dlpf or --bandwidth-hz if known)")
        if self.source == "adev_slope":
            return (f"{start}: the low-pass is not recorded and the Allan curve falls slower "
                    f"than τ^−½ until there (its slope first reaches {WHITE_SLOPE:g}; a filter "
                    "near the Nyquist frequency), so the fit starts there (give --dlpf or "
                    "--bandwidth-hz if known)")
        if self.source == "no_white":
            return (f"{start}: the low-pass is not recorded and the Allan curve shows no white "
                    "noise to start past it (no peak, and it does not fall as τ^−½ within "
                    f"{LOWPASS_SEARCH_MAX_S:g} s): the terms are read from the first τ")
        return (f"{start}: the low-pass is not recorded and the Allan curve falls as τ^−½ "
                "from one sample (the samples are white at their own spacing)")

    def short(self) -> str:
        """A few words for a file's comment."""
        if self.bandwidth_hz is not None:
            return f"τ ≥ {_ms(self.tau_min_s)} (1/{self.bandwidth_hz:g} Hz, {self.source})"
        if self.source == "adev_peak":
            return (f"τ ≥ {_ms(self.tau_min_s)} ({LOWPASS_PEAK_FACTOR:g}× the Allan curve's "
                    "low-pass peak; the filter is not recorded)")
        if self.source == "adev_slope":
            return (f"τ ≥ {_ms(self.tau_min_s)} (where the Allan curve first falls as τ^−½; "
                    "the filter is not recorded)")
        if self.source == "no_white":
            return "τ from one sample (no white noise seen within 1 s; the filter is not recorded)"
        return "τ from one sample (no low-pass seen; the filter is not recorded)"

    def to_json(self) -> dict:
        return {"tau_s": self.tau_min_s, "from": self.source, "adev_peak_s": self.adev_peak_s,
                "bandwidth_hz": self.bandwidth_hz}


def _ms(tau_s: float) -> str:
    return f"{tau_s * 1e3:.3g} ms" if tau_s < 1 else f"{tau_s:.3g} s"


def fit_start(tau: np.ndarray, adev: np.ndarray, edf: np.ndarray, bandwidth_hz: float | None,
              source: str) -> FitStart:
    """The shortest τ of a sensor's noise fit: 1/bandwidth when the low-pass is known (the
    recorded DLPF_CFG, or given), else LOWPASS_PEAK_FACTOR × the Allan curve's low-pass peak
    (the latest of the columns', so that no axis is fitted inside its filter), else where
    the curve first falls as τ^−½ (the latest column's), else 0 — it does from one sample."""
    peaks = [p for c in range(adev.shape[1])
             if (p := lowpass_peak(tau, adev[:, c], edf[:, c])) is not None]
    peak = max(peaks) if peaks else None
    if bandwidth_hz is not None:
        return FitStart(1.0 / bandwidth_hz, source, peak, bandwidth_hz)
    if peak is not None:
        return FitStart(LOWPASS_PEAK_FACTOR * peak, "adev_peak", peak)
    ends = [lowpass_end(tau, adev[:, c]) for c in range(adev.shape[1])]
    if any(e is None for e in ends) or not len(tau):
        return FitStart(0.0, "no_white", None)
    end = max(e for e in ends if e is not None)
    if end > tau[0]:
        return FitStart(end, "adev_slope", None)
    return FitStart(0.0, "white", None)


@dataclass
class SensorDrift:
    mean: np.ndarray
    std: np.ndarray
    clipped_mean: np.ndarray
    clipped_sigma: np.ndarray
    series_t: np.ndarray
    series: np.ndarray
    series_temp: np.ndarray | None
    """Mean temperature of each (decimated) window estimate, °C."""
    trend_per_hour: np.ndarray
    temp_slope: np.ndarray | None
    temp_r2: np.ndarray | None
    allan: allan.AllanResult
    fits: list[NoiseFit]
    fit_start: FitStart
    """Where the noise fit starts and why."""
    trend_sigma_per_hour: np.ndarray | None = None
    """The trend's 1σ (:func:`trend_sigma`; NaN where not determined), per hour."""

    def term(self, name: str) -> list[float | None]:
        return [f.terms[name].value for f in self.fits]

    def upper_bounds(self, name: str) -> list[float | None]:
        """Per axis, the term's upper bound where the curve does not resolve it (from the
        longest τ), else None."""
        return [f.terms[name].upper_bound if f.terms[name].value is None else None
                for f in self.fits]

    def ranges(self, name: str) -> list:
        return [f.terms[name].tau_range for f in self.fits]

    def correlation_times(self) -> list[float | None]:
        """The Gauss–Markov term's correlation time T_c per axis, s (None: no hump)."""
        return [f.terms[GAUSS_MARKOV].correlation_time_s for f in self.fits]


@dataclass
class DriftResult:
    sensors: dict[str, SensorDrift]
    samples: int
    duration_s: float
    rate_hz: float
    dropped: int
    segments: int
    dlpf_cfg: int | None
    temperature: dict | None
    warnings: list[str]
    settings: DriftSettings
    source: str

    def fit_start_lines(self) -> list[str]:
        """Where each sensor's noise fit starts and why: one line when both start alike."""
        starts = {name: self.sensors[name].fit_start.text() for name in ("gyro", "accel")}
        if starts["gyro"] == starts["accel"]:
            return [starts["gyro"][0].upper() + starts["gyro"][1:]]
        return [f"{name}: {text}" for name, text in starts.items()]

    def kalibr(self) -> dict:
        """Kalibr's IMU noise values: the worst axis of each sensor (continuous time). Never
        None: where the curve does not resolve a term on some axis, the largest of the fitted
        values and the upper bounds (from the longest τ) is written, and ``notes`` says so."""
        out: dict = {}
        notes = []
        for name, key in (("accel", "accelerometer"), ("gyro", "gyroscope")):
            s = self.sensors[name]
            for term, field_ in (("white", "noise_density"), ("random_walk", "random_walk")):
                vals, bounded = [], []
                for axis, f in zip("xyz", s.fits, strict=True):
                    t = f.terms[term]
                    if t.value is not None:
                        vals.append(t.value)
                    elif t.upper_bound is not None:
                        vals.append(t.upper_bound)
                        bounded.append(axis)
                out[f"{key}_{field_}"] = max(vals) if vals else None
                if bounded:  # too short for a random walk; white left out for another term
                    why = ("record longer" if term == "random_walk" else "the chosen noise "
                           "model leaves it out: another term describes the short τ")
                    notes.append(f"{key}_{field_}: an upper bound — the curve does not resolve "
                                 f"it on {', '.join(bounded)} ({why})")
            hump = gauss_markov_text(name, s)
            if hump:
                notes.append(f"{key}: {hump}, which Kalibr's model (white noise and random "
                             "walk) does not hold: the noise density is the white term alone")
        out["update_rate"] = self.rate_hz
        out["notes"] = notes
        return out

    def to_json(self) -> dict:
        out: dict = {}
        for name, s in self.sensors.items():
            u, ud, ur = UNITS[name]
            nd = s.term("white")
            rw = s.term("random_walk")
            out[name] = {
                "units": {"mean": u, "noise_density": ud, "random_walk": ur,
                          "bias_instability": u, "quantization": TERM_UNITS[name][0],
                          "rate_ramp": TERM_UNITS[name][1], "gauss_markov_sigma": u,
                          "gauss_markov_tau_c_s": "s"},
                "mean": s.mean.tolist(),
                "std": s.std.tolist(),
                "clipped_mean": s.clipped_mean.tolist(),
                "clipped_mean_sigma": s.clipped_sigma.tolist(),
                "noise_density": nd,
                "random_walk": rw,
                "bias_instability": s.term("bias_instability"),
                "quantization": s.term("quantization"),
                "rate_ramp": s.term("rate_ramp"),
                "gauss_markov_sigma": s.term(GAUSS_MARKOV),
                "gauss_markov_tau_c_s": s.correlation_times(),
                "tau_ranges_s": {k: s.ranges(k) for k in
                                 ("white", "random_walk", "bias_instability", "quantization")},
                "noise_terms": [_terms_json(f) for f in s.fits],
                "fit_tau_min": s.fit_start.to_json(),
                "discrete": {
                    "noise_sigma_per_sample": [None if v is None else v * math.sqrt(self.rate_hz)
                                               for v in nd],
                    "random_walk_sigma_per_sample": [None if v is None else
                                                     v / math.sqrt(self.rate_hz) for v in rw],
                },
                "drift_trend_per_hour": s.trend_per_hour.tolist(),
                "drift_trend_sigma_per_hour": _finite_or_none(s.trend_sigma_per_hour),
                "temperature_slope_per_c": None if s.temp_slope is None else s.temp_slope.tolist(),
                "temperature_fit_r2": None if s.temp_r2 is None else s.temp_r2.tolist(),
                "window_estimates": {"t_s": s.series_t.tolist(), "values": s.series.tolist(),
                                     "temp_c": None if s.series_temp is None
                                     else s.series_temp.tolist()},
                "allan": {
                    "tau_s": s.allan.tau.tolist(),
                    "adev": s.allan.adev.tolist(),
                    "ci_low": s.allan.ci_low.tolist(),
                    "ci_high": s.allan.ci_high.tolist(),
                    "edf": s.allan.edf.tolist(),
                },
            }
        c = self.settings.clip
        out.update(
            samples=self.samples, duration_s=self.duration_s, rate_hz=self.rate_hz,
            dropped=self.dropped, segments=self.segments, dlpf_cfg=self.dlpf_cfg,
            temperature_c=self.temperature, warnings=self.warnings, source=self.source,
            settings={"window": c.window, "k": c.k, "basic": c.basic,
                      "tau_spacing": self.settings.tau_spacing},
            kalibr=self.kalibr(),
        )
        return out


def _terms_json(f: NoiseFit) -> dict:
    """One axis' noise model: the chosen terms, and each term's value, confidence interval,
    τ range, upper bound (when not resolved) and a note; the Gauss–Markov term also its
    correlation time and that one's interval."""
    terms = {}
    for k, t in f.terms.items():
        terms[k] = {"value": t.value, "ci68": None if t.ci is None else list(t.ci),
                    "tau_range_s": None if t.tau_range is None else list(t.tau_range),
                    "upper_bound": t.upper_bound, "note": t.note}
        if k == GAUSS_MARKOV:
            terms[k].update(tau_c_s=t.correlation_time_s,
                            tau_c_ci68=None if t.correlation_time_ci is None
                            else list(t.correlation_time_ci))
    return {
        "chosen": list(f.chosen),
        "criterion_bic": f.criterion,
        "tau_correlation_factor": f.kappa,
        "terms": terms,
    }


def gauss_markov_text(name: str, s: SensorDrift) -> str:
    """A few words naming a sensor's Gauss–Markov hump per axis ("" when no axis has one):
    its σ and correlation time."""
    unit = UNITS[name][0]
    parts = [f"{axis} σ {f.terms[GAUSS_MARKOV].value:.3g} {unit}, τc "
             f"{f.terms[GAUSS_MARKOV].correlation_time_s:.3g} s"
             for axis, f in zip("xyz", s.fits, strict=True)
             if f.terms[GAUSS_MARKOV].value is not None]
    return ("a Gauss–Markov bias (" + "; ".join(parts) + ")") if parts else ""


def _series(data: ImuData, x: np.ndarray, clip: ClipSettings):
    """Window estimates and their centre times, window by window inside each segment."""
    ts, vs, temps = [], [], []
    c = clip.window
    for seg in data.segments():
        n = (seg.stop - seg.start) // c
        if n == 0:
            continue
        est = clipped_window_means(x[seg], clip)
        tt = data.t[seg][: n * c].reshape(n, c).mean(axis=1)
        ts.append(tt)
        vs.append(est)
        if data.temp is not None:
            temps.append(data.temp[seg][: n * c].reshape(n, c).mean(axis=1))
    if not ts:
        return np.zeros(0), np.zeros((0, 3)), None
    return np.concatenate(ts), np.concatenate(vs), (np.concatenate(temps) if temps else None)


def _finite_or_none(v: np.ndarray | None) -> list[float | None] | None:
    """A JSON list: NaN (not determined) as null."""
    return None if v is None else [float(x) if math.isfinite(x) else None for x in v]


def trend_sigma_per_hour(t_w: np.ndarray, est: np.ndarray, fits: list[NoiseFit]) -> np.ndarray:
    """The 1σ of the trend (per hour) of the window estimates ``est`` (M×3) at ``t_w``
    (imucal/algo/trend.slope_sigma, session 8 T8-13): their white noise from adjacent windows
    (half the mean squared difference within a segment's run; the clipping and quantization
    included), the bias random walk K from each axis' Allan fit (its upper bound where the
    curve does not resolve it: σ then errs large; 0 where neither). Bias instability and a
    Gauss–Markov bias are not counted."""
    from imucal.algo.trend import slope_sigma

    if len(est) < 3:
        return np.full(3, np.nan)
    d = np.diff(est, axis=0)
    dt = np.diff(t_w)
    adjacent = dt <= 1.5 * float(np.median(dt))  # not across a gap
    if not adjacent.any():
        return np.full(3, np.nan)
    window_var = 0.5 * np.mean(d[adjacent] ** 2, axis=0)
    k = []
    for f in fits:
        term = f.terms["random_walk"]
        k.append(term.value if term.value is not None else term.upper_bound or 0.0)
    return slope_sigma(t_w, window_var, np.asarray(k, float)) * 3600.0


def _linfit(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slope and R² of y (M×3) against x (M)."""
    xm = x - x.mean()
    sxx = xm @ xm
    if sxx <= 0:
        return np.zeros(y.shape[1]), np.zeros(y.shape[1])
    ym = y - y.mean(axis=0)
    slope = xm @ ym / sxx
    ss_res = np.sum((ym - np.outer(xm, slope)) ** 2, axis=0)
    ss_tot = np.sum(ym**2, axis=0)
    r2 = np.where(ss_tot > 0, 1 - ss_res / np.where(ss_tot > 0, ss_tot, 1), 0.0)
    return slope, r2


def _decimate(t: np.ndarray, v: np.ndarray, n: int):
    if len(t) <= n:
        return t, v
    k = int(math.ceil(len(t) / n))
    m = len(t) // k
    return (t[: m * k].reshape(m, k).mean(axis=1),
            v[: m * k].reshape(m, k, -1).mean(axis=1))


def motion_warning(data: ImuData, factor: float = STILL_FACTOR,
                   dlpf_cfg: int | None = None) -> str | None:
    """A warning when the recording is not still: some 1 s window's accelerometer or gyro
    variance (the norm over the axes) above ``factor`` × the noise floor expected for the
    sensor (:func:`noise_floor_variance`), not × the recording's own median, so motion
    throughout is caught too. ``dlpf_cfg``: the DLPF of an input that does not record one
    (drift's --dlpf; otherwise such an input counts as DLPF 0, the widest floor)."""
    dlpf = data.config.dlpf_cfg if data.config else None
    if dlpf not in mpu6050.DLPF_TABLE:
        dlpf = dlpf_cfg
    worst = None
    moving = np.zeros(0, bool)
    for ratio, centres in window_ratios(data.accel, data.gyro, data.rate_hz, dlpf):
        if not ratio.size:
            return None
        moving = ratio > factor if not moving.size else moving | (ratio > factor)
        k = int(np.argmax(ratio))
        if ratio[k] > factor and (worst is None or ratio[k] > worst[0]):
            worst = (float(ratio[k]), int(centres[k]))
    if worst is None:
        return None
    return (f"the sensor moved (e.g. at t = {data.t[worst[1]]:.1f} s; "
            f"{100 * moving.mean():.0f} % of the 1 s windows are above {factor:g}× the "
            "MPU-6050's noise floor): drift and noise figures assume a still recording")


def _too_short_past_the_filter(name: str, start: FitStart, tau: np.ndarray) -> str:
    longest = f"{_ms(float(tau[-1]))}" if len(tau) else "no τ"
    why = ("1/the bandwidth" if start.bandwidth_hz is not None
           else f"{LOWPASS_PEAK_FACTOR:g}× the τ where its Allan curve peaks, the low-pass"
           if start.source == "adev_peak" else "where its Allan curve first falls as τ^−½")
    sensor = "accelerometer" if name == "accel" else name
    return (f"the {sensor}'s noise terms are not fitted: its fit starts at τ = "
            f"{_ms(start.tau_min_s)} ({why}) and the longest gap-free stretch reaches only "
            f"τ = {longest}; record longer without gaps")


def _given_start_inside_the_filter(name: str, start: FitStart) -> str | None:
    """A warning when a --dlpf / --bandwidth-hz starts the fit at less than half the start the
    Allan curve's own low-pass peak gives: the value is likely wrong (the white noise read
    inside the filter comes out too low). A recorded DLPF_CFG is a fact and is not checked."""
    if start.source not in ("--dlpf", "--bandwidth-hz") or start.adev_peak_s is None:
        return None
    own = LOWPASS_PEAK_FACTOR * start.adev_peak_s
    if own <= 2 * start.tau_min_s:
        return None
    sensor = "accelerometer" if name == "accel" else name
    return (f"{start.source} ({start.bandwidth_hz:g} Hz) starts the {sensor}'s noise fit at "
            f"τ = {_ms(start.tau_min_s)}, inside the low-pass its Allan curve shows (it peaks at "
            f"{_ms(start.adev_peak_s)}, as a second-order low-pass near "
            f"{0.5 / start.adev_peak_s:.3g} Hz does): the noise density read there is too low; "
            "check the value, or leave it out to start past the peak")


PLAIN_ROWS = 250_000
"""A recording of at most this many samples (42 min at 100 Hz) is analysed by the numpy twins
of the Allan, clipped-mean and mean/σ kernels (``imucal/_numba.py`` ``plain_below``; the same
bits): the parallel Allan kernel alone takes ≈ 7 s to compile on a first run, the twins
≈ 0.3 s per sensor at 180 k samples (issue 19 item 3). Longer ones run the compiled kernels."""


def drift(data: ImuData, settings: DriftSettings = DEFAULT_DRIFT) -> DriftResult:
    """Drift statistics and noise parameters of a still recording. Samples repeating the one
    before on all six axes (a driver polling faster than the output data rate, a FIFO underrun:
    imucal.io.load.repeated_samples) are kept and, beyond 1 % of the samples beyond what the
    sensor's quantised noise gives, warned: they bias the noise densities up (simulated: +0.8 %
    at 1 % repeated, +9 % at 10 %), but which of them the driver made cannot be told from the
    noise's, a stream polled too fast has no missing sample to leave a gap for (its time base is
    the reads'), and as gaps 10 % of them would leave no window to average (io.load
    ``repeat_warning``)."""
    with plain_below(PLAIN_ROWS):
        return _drift(data, settings)


def _drift(data: ImuData, settings: DriftSettings) -> DriftResult:
    clip = settings.clip
    segs = data.segments()
    if data.n < 10 * clip.window:
        smaller = (f", or give a --window of at most {data.n // 10:,}" if data.n >= 20
                   else "")
        raise ImucalError(f"{data.shown}: {data.n:,} samples is too short for drift statistics "
                          f"in windows of {clip.window:,} samples; record at least "
                          f"{10 * clip.window:,} samples (10 windows){smaller}")
    warnings: list[str] = []
    moved = motion_warning(data, dlpf_cfg=settings.dlpf_cfg)
    if moved:
        warnings.append(moved)
    from imucal.io.load import repeat_warning

    repeated = repeat_warning(data)  # kept, not dropped: imucal.io.load.repeat_warning says why
    if repeated:
        warnings.append(repeated)
    temperature = None
    if data.temp is not None:
        trange = float(np.ptp(data.temp))
        temperature = {"min": float(data.temp.min()), "max": float(data.temp.max()),
                       "mean": float(data.temp.mean())}
        if trange > 1.0:
            warnings.append(f"temperature varied by {trange:.1f} °C during the recording: biases "
                            "follow it (see the per-°C slopes); let the sensor warm up for a "
                            "steady measurement")
    dlpf = data.config.dlpf_cfg if data.config else None
    dlpf = dlpf if dlpf in mpu6050.DLPF_TABLE else None  # unknown (imported, damaged): null
    bandwidth, source = settings.lowpass_hz(), "--bandwidth-hz"
    if settings.dlpf_cfg is not None:
        source = "--dlpf"
    if dlpf is not None:
        if bandwidth is not None and bandwidth != dlpf_bandwidth_hz(dlpf):
            # the same filter is no contradiction (a batch over sessions and CSVs of one board)
            given = "--dlpf" if settings.dlpf_cfg is not None else "--bandwidth-hz"
            raise ImucalError(f"{data.shown} records DLPF_CFG {dlpf} "
                              f"({dlpf_bandwidth_hz(dlpf):g} Hz), not the {bandwidth:g} Hz of "
                              f"{given}: that option is for an input that does not record its "
                              "filter (a CSV, an imported flight log); leave it out")
        bandwidth, source = dlpf_bandwidth_hz(dlpf), "dlpf_cfg"
    n_long = max(s.stop - s.start for s in segs)
    grid = allan.tau_grid(n_long, data.rate_hz, settings.tau_spacing, settings.per_decade)
    grids = [grid] if settings.tau_spacing == "log" else \
        [grid, allan.tau_grid(n_long, data.rate_hz, "log", 10)]
    sensors = {}
    for name in SENSORS:
        x = data.accel if name == "accel" else data.gyro
        t_w, est, temp_w = _series(data, x, clip)
        if len(est) == 0:
            longest = max((sl.stop - sl.start for sl in data.segments()), default=0)
            pieces = len(data.segments())
            raise ImucalError(f"no gap-free stretch holds a whole window of {clip.window:,} "
                              f"samples ({data.n:,} samples in {pieces:,} gap-free stretches, "
                              f"{len(data.gaps):,} gaps): the longest holds {longest:,}; give "
                              f"--window {max(2, longest):,} or less, or record without gaps")
        hours = t_w / 3600.0
        trend, _ = _linfit(hours, est) if len(est) > 2 else (np.zeros(3), None)
        tslope = tr2 = None
        if temp_w is not None and np.ptp(temp_w) > 0.5:
            tslope, tr2 = _linfit(temp_w, est)
        # one sensor at a time: a three-column phase (half the memory of six columns, the
        # kernel as fast: two τ per pass); the display and fitting grids from one pass
        res = allan.oadev_grids([x[s] for s in segs if s.stop - s.start > 2], data.rate_hz,
                                grids)
        result, fit_res = res[0], res[-1]
        trust = (max(s.stop - s.start for s in segs) / data.rate_hz) / 10.0
        start = fit_start(fit_res.tau, fit_res.adev, fit_res.edf, bandwidth, source)
        nfs = NoiseFitSettings(tau_min_s=start.tau_min_s, tau_trust_s=trust)
        fits = [fit_noise(fit_res.tau, fit_res.adev[:, c], fit_res.edf[:, c], nfs)
                for c in range(3)]
        if start.tau_min_s > 0 and not any(f.chosen for f in fits):
            warnings.append(_too_short_past_the_filter(name, start, fit_res.tau))
        inside = _given_start_inside_the_filter(name, start)
        if inside:
            warnings.append(inside)
        if start.source == "adev_peak" and start.adev_peak_s is not None \
                and start.adev_peak_s > LOWPASS_HUMP_S:
            sensor = "accelerometer" if name == "accel" else name
            warnings.append(f"the {sensor}'s Allan curve peaks at {_ms(start.adev_peak_s)}, "
                            f"and its noise fit starts at {_ms(start.tau_min_s)}: a bias "
                            "process, not the low-pass? pass --dlpf/--bandwidth-hz")
        trend_sigma = trend_sigma_per_hour(t_w, est, fits)
        st, sv = _decimate(t_w, est, settings.max_series_points)
        stemp = None if temp_w is None else _decimate(t_w, temp_w[:, None],
                                                      settings.max_series_points)[1][:, 0]
        mean, std = column_mean_std(x)
        sensors[name] = SensorDrift(
            mean=mean, std=std, clipped_mean=est.mean(axis=0),
            clipped_sigma=est.std(axis=0, ddof=1) / math.sqrt(len(est)) if len(est) > 1
            else np.zeros(3),
            series_t=st, series=sv, series_temp=stemp, trend_per_hour=trend, temp_slope=tslope, temp_r2=tr2,
            allan=result, fits=fits, fit_start=start, trend_sigma_per_hour=trend_sigma,
        )
    if moved is None:  # a still recording's mean gyro is its bias: as fuse and preflight warn
        from imucal.analysis.board_check import calibrated_bias_warning

        other = calibrated_bias_warning(data, sensors["gyro"].mean)
        if other:
            warnings.append(other)
    return DriftResult(sensors, data.n, data.duration_s, data.rate_hz, data.dropped, len(segs),
                       dlpf, temperature, warnings, settings, data.name)
