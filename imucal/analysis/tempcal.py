"""`imucal tempcal` as a library call: a still recording through a temperature change →
bias(T) per axis for the gyro and the accelerometer (docs/temperature-calibration.md).

Checks (each a one-line refusal saying what to record): the input has a temperature channel,
its temperature spans at least ``min_span_c``, and the sensor stayed still. The numerics are
in :mod:`imucal.algo.temperature_model`; this module decides, checks and packages the result
(with the calibration file's temperature model and the flight-stack exports).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone

import numpy as np

from imucal import __version__, mpu6050
from imucal.algo.temperature_model import (
    MAX_ORDER,
    TemperatureFit,
    TemperatureFitSettings,
    bin_by_temperature,
    fit_temperature_bins,
)
from imucal.errors import ImucalError
from imucal.io.calibration_file import (
    FORMAT,
    Calibration,
    TemperatureCorrection,
    with_units,
)
from imucal.io.calibration_file import to_json as calibration_to_json
from imucal.io.imu_data import ImuData

EXPORT_MAX_ORDER = 3
"""ArduPilot's INS_TCAL and PX4's TC_* hold cubics."""


BIN_WIDTH_RANGE_C = (0.05, 5.0)
"""Accepted temperature bin widths, °C (ArduPilot learns in 0.5 °C steps)."""
SENSOR_TEMPERATURE_RANGE_C = mpu6050.OPERATING_TEMPERATURE_C
MIN_SPAN_RANGE_C = (1.0, SENSOR_TEMPERATURE_RANGE_C[1] - SENSOR_TEMPERATURE_RANGE_C[0])
"""Accepted smallest spans, °C: up to the whole operating range."""


@dataclass(frozen=True)
class TempcalSettings:
    """How to fit bias(T). Temperatures in °C, times in s."""

    order: int | None = None
    """1..5 for every axis; None: chosen per axis by the data (at most ``max_order``)."""
    max_order: int = MAX_ORDER
    min_span_c: float = 10.0
    """Refuse a recording whose temperature changes by less (ArduPilot's minimum too)."""
    bin_width_c: float = 0.5
    min_bin_samples: int = 20
    smooth_s: float = 1.0
    """Moving-average length applied to the temperature before binning (its noise)."""
    reference_temperature_c: float | None = None
    """T_ref without an input calibration: default the middle of the valid range."""
    motion_window_s: float = 1.0
    max_motion_fraction: float = 0.01
    """Refuse when more of the recording than this moves; less is left out with a warning."""

    def __post_init__(self) -> None:
        validate(self)


def validate(s: TempcalSettings) -> None:
    if s.order is not None and not 1 <= s.order <= MAX_ORDER:
        raise ImucalError(f"--order must be 1 to {MAX_ORDER}")
    if not 1 <= s.max_order <= MAX_ORDER:
        raise ImucalError(f"the highest order must be 1 to {MAX_ORDER}")
    lo, hi = BIN_WIDTH_RANGE_C
    if not lo <= s.bin_width_c <= hi:  # also refuses NaN
        raise ImucalError(f"--bin-width must be within {lo:g}..{hi:g} °C (got {s.bin_width_c:g})")
    lo, hi = MIN_SPAN_RANGE_C
    if not lo <= s.min_span_c <= hi:
        raise ImucalError(f"--min-span must be within {lo:g}..{hi:g} °C, the sensor's operating "
                          f"range (got {s.min_span_c:g})")
    lo, hi = SENSOR_TEMPERATURE_RANGE_C
    if s.reference_temperature_c is not None and not lo <= s.reference_temperature_c <= hi:
        raise ImucalError(f"--reference-temperature must be a temperature within the sensor's "
                          f"operating range {lo:g}..{hi:g} °C (got {s.reference_temperature_c:g})")


def check_reference(ref: float, lo: float, hi: float) -> None:
    """Refuse a chosen reference temperature outside the fitted range ``lo``..``hi`` (°C): the
    fit says nothing there, so a correction relative to it would be extrapolated."""
    if not lo <= ref <= hi:
        raise ImucalError(f"--reference-temperature {ref:g} °C is outside the fitted range "
                          f"{lo:.1f} … {hi:.1f} °C: give one within it, or drop it (default: "
                          "the middle of the range)")


DEFAULT_TEMPCAL = TempcalSettings()


@dataclass
class TempcalResult:
    source: str
    settings: TempcalSettings
    accel: TemperatureFit
    gyro: TemperatureFit
    reference_temperature_c: float
    span_c: float
    temperature_range_c: tuple[float, float]
    rise_rate_c_per_min: float
    """Mean rate of temperature change over the recording."""
    samples_used: int
    motion_s: float
    """Moving time left out."""
    static: Calibration | None
    """The input (static) calibration this model extends, if any."""
    static_json: dict | None = None
    warnings: list[str] = field(default_factory=list)
    truth: dict | None = None
    """Simulated sessions: errors of the fitted change against the simulator's bias(T)."""
    export_frame: tuple[np.ndarray, np.ndarray] | None = None
    """(accelerometer, gyro) 3×3 matrices, imucal's sensor frame of the input → of the flight
    controller's board, where both flight stacks apply their temperature correction; None:
    the input is in the board frame (see :func:`board_frame`)."""
    export_refusal: str | None = None
    """Why the input cannot be brought into the board frame: exports are refused with it."""

    @property
    def correction(self) -> TemperatureCorrection:
        return TemperatureCorrection(self.accel.model, self.gyro.model,
                                     self.reference_temperature_c)

    @property
    def valid_range_c(self) -> tuple[float, float]:
        return self.correction.valid_range_c

    def export_correction(self) -> TemperatureCorrection:
        """The correction for the flight stacks' exports: :attr:`correction` (in the input's
        frame, as every imucal command reads the input) turned into the board frame."""
        if self.export_refusal is not None:
            raise ImucalError(self.export_refusal)
        tc = self.correction
        if self.export_frame is None:
            return tc
        m_a, m_g = self.export_frame
        return TemperatureCorrection(replace(tc.accel, coefficients=m_a @ tc.accel.coefficients),
                                     replace(tc.gyro, coefficients=m_g @ tc.gyro.coefficients),
                                     tc.reference_temperature_c)

    def calibration(self) -> Calibration:
        """The calibration this result makes: the input's static part (or, without one, the
        gyro's fitted bias at T_ref and an identity accelerometer) plus the temperature model."""
        if self.static is not None:
            return replace(self.static, temperature=self.correction,
                           reference_temperature_c=self.reference_temperature_c)
        gb = self.gyro.model.evaluate(self.reference_temperature_c)
        return Calibration(np.zeros(3), np.eye(3), gb, np.eye(3), mpu6050.G0,
                           temperature=self.correction,
                           reference_temperature_c=self.reference_temperature_c)

    def spread(self) -> dict:
        """Spread (max − min over the temperature bins) of the bias before and after the
        correction, per sensor and axis, in SI units."""
        out = {}
        for name, fit in (("accel", self.accel), ("gyro", self.gyro)):
            before = np.ptp(fit.bins.value, axis=0)
            after = np.ptp(fit.bin_residuals(), axis=0)
            out[name] = {"before": before, "after": after}
        return out

    def curves(self, points: int = 200) -> dict:
        """What a report draws, per sensor (SI units): the bins' bias change relative to the
        reference temperature, the fitted change on a grid over the valid range, and the bins'
        residual after the correction."""
        lo, hi = self.valid_range_c
        grid = np.linspace(lo, hi, points)
        ref = self.reference_temperature_c
        out = {}
        for name, fit in (("accel", self.accel), ("gyro", self.gyro)):
            base = fit.model.evaluate(ref)
            out[name] = {"bin_temp_c": fit.bins.temp_c, "bin_change": fit.bins.value - base,
                         "grid_temp_c": grid, "fit_change": fit.model.change(grid, ref),
                         "residual": fit.bin_residuals(),
                         "rejected": np.stack([a.weights == 0 for a in fit.axes], axis=1)}
        return out

    def to_json(self) -> dict:
        """The calibration file (docs/conventions.md §3.3, format /2)."""
        sp = self.spread()
        tm = self.correction.to_json(
            **{"bin_width_c": self.settings.bin_width_c,
               "span_c": self.span_c, "samples": self.samples_used, "source": self.source})
        for name, fit in (("accel", self.accel), ("gyro", self.gyro)):
            tm[name].update({"order": fit.orders, "residual_rms": fit.residual_rms.tolist(),
                             "bins": int(fit.bins.temp_c.size),
                             "rejected_bins": [int(np.count_nonzero(a.weights == 0))
                                               for a in fit.axes],
                             "spread_before": sp[name]["before"].tolist(),
                             "spread_after": sp[name]["after"].tolist()})
        if self.static_json is not None:
            obj = dict(self.static_json)
        elif self.static is not None:
            obj = calibration_to_json(self.static)
        else:
            obj = calibration_to_json(self.calibration())
            obj["accel"]["note"] = ("no static calibration: bias and scale are not known from one "
                                    "still recording; combine with `imucal calibrate` (tempcal "
                                    "--calibration)")
            obj["gyro"]["method"] = ("temperature model at the reference temperature (the "
                                     "Earth's rotation not removed)")
            obj["source"] = self.source
        obj["format"] = FORMAT
        obj["reference_temperature_c"] = self.reference_temperature_c
        obj["temperature_model"] = tm
        obj["temperature_model"]["created"] = datetime.now(timezone.utc).isoformat(
            timespec="seconds")
        obj["temperature_model"]["imucal_version"] = __version__
        if self.warnings:
            obj["temperature_model"]["warnings"] = list(self.warnings)
        return with_units(obj)


def smooth(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average over n samples (shorter at the ends)."""
    if n <= 1 or x.size < 3:
        return x.astype(float)
    c = np.concatenate([[0.0], np.cumsum(x, dtype=float)])
    i = np.arange(x.size)
    lo = np.clip(i - n // 2, 0, x.size)
    hi = np.clip(i + n // 2 + 1, 0, x.size)
    return (c[hi] - c[lo]) / (hi - lo)


def motion_mask(data: ImuData, window_s: float = 1.0) -> np.ndarray:
    """True for the samples in windows where the sensor moved: a window's accelerometer or gyro
    spread above 5× the recording's typical one (and above the noise floor of the widest DLPF),
    or its mean jumped from the previous window's by more than 5 mg or 0.5 deg/s (a turn or a
    knock; warming changes the bias by far less in a second), or the accelerometer points more
    than 5° away from the recording's median direction (turned over; the offset's drift over the
    MPU-6050's whole temperature range tilts it by less than 4°)."""
    n = max(10, int(round(window_s * data.rate_hz)))
    m = data.n // n
    moving = np.zeros(data.n, bool)
    if m < 3:
        return moving
    a = data.accel[: m * n].reshape(m, n, 3)
    g = data.gyro[: m * n].reshape(m, n, 3)
    sa, sg = np.linalg.norm(a.std(axis=1), axis=1), np.linalg.norm(g.std(axis=1), axis=1)
    ma, mg = a.mean(axis=1), g.mean(axis=1)
    ja = np.r_[0.0, np.linalg.norm(np.diff(ma, axis=0), axis=1)]
    jg = np.r_[0.0, np.linalg.norm(np.diff(mg, axis=0), axis=1)]
    bad = (sa > max(5 * np.median(sa), 0.05)) | (sg > max(5 * np.median(sg), math.radians(0.2)))
    bad |= (ja > 5e-3 * 9.80665) | (jg > math.radians(0.5))
    med = np.median(ma, axis=0)
    cos = (ma @ med) / np.maximum(np.linalg.norm(ma, axis=1) * np.linalg.norm(med), 1e-12)
    bad |= cos < math.cos(math.radians(5.0))
    bad = bad | np.r_[bad[1:], False] | np.r_[False, bad[:-1]]  # and the windows either side
    moving[: m * n] = np.repeat(bad, n)
    if data.n > m * n:
        moving[m * n:] = bad[-1]
    return moving


def check_temperature(data: ImuData, min_span_c: float) -> tuple[np.ndarray, float, float]:
    """The finite temperature channel and its (low, high) range, or a one-line refusal."""
    what = data.shown or "the input"  # errors name the input as given (docs/conventions.md §3)
    t = data.temp
    if t is None or not np.any(np.isfinite(t)) or np.nanmax(t) == np.nanmin(t):
        if data.log_info is not None:
            detail = (f"its temperature reads {float(np.nanmax(t)):g} °C in every sample (not "
                      "logged)" if t is not None and np.any(np.isfinite(t))
                      else "it logs no temperature")
            raise ImucalError(f"{what}: the source {data.source or 'read'}: {detail}; choose "
                              "one that logs it with --topic / --imu (`imucal info "
                              f"{what}` lists each source and whether it has a temperature)")
        raise ImucalError(f"{what} has no temperature channel: record with `imucal capture` "
                          "(the MPU-6050 reports its temperature) or give a CSV with a temp "
                          "column (°C)")
    lo, hi = float(np.nanpercentile(t, 0.5)), float(np.nanpercentile(t, 99.5))
    if hi - lo < min_span_c:
        raise ImucalError(f"{what}: the temperature changes by only {hi - lo:.1f} °C "
                          f"({lo:.1f} … {hi:.1f} °C); tempcal needs at least {min_span_c:g} °C: "
                          "record still from a cold start (e.g. an hour in a fridge, sealed in "
                          "a bag) until it warms up, with `imucal capture --guided warm-up`")
    return t, lo, hi


_FRD = np.diag([1.0, -1.0, -1.0])
"""imucal's sensor frame ↔ FRD (docs/conventions.md §2)."""


def _param(meta: dict, name: str, default: float) -> float:
    try:
        v = float(meta[f"param.{name}"])
    except (KeyError, TypeError, ValueError):
        return default
    return v if math.isfinite(v) else default


def _imported_log_info(meta: dict | None) -> dict:
    """The part of a flight log's ``log_info`` :func:`board_frame` reads, from what an import
    recorded (``source`` "FORMAT:TOPIC[INSTANCE]"), or {} for a session not imported."""
    if not meta or "format" not in meta:
        return {}
    label = str(meta.get("source", "")).split(":", 1)[-1]
    topic, _, rest = label.partition("[")
    inst = int(rest.rstrip("]")) if rest.rstrip("]").isdigit() else None
    return {"format": meta["format"], "metadata": meta,
            "source": {"topic": topic, "instance": inst}}


def board_frame(data: ImuData) -> tuple[tuple[np.ndarray, np.ndarray] | None, str | None,
                                        list[str]]:
    """How a flight log's samples map back into the board frame the flight stacks' temperature
    corrections work in (docs/temperature-calibration.md, "Frames"): (accelerometer and gyro
    matrices in imucal's sensor frame, or None for the identity; a refusal for the exports, or
    None; warnings).

    ArduPilot logs its IMU samples after the driver's rotation, its INS_TCAL correction, the
    offsets, the scale factors and AHRS_ORIENTATION: v_logged = R·S·(v_board − tcal(T) −
    offset), so a change with temperature in the board frame is S⁻¹·Rᵀ of the logged one (the
    constant offset drops out of the change). PX4's sensor_combined is after the thermal
    compensation, the calibration and SENS_BOARD_ROT; its sensor_accel / sensor_gyro (and the
    FIFO topics) are the board frame before them, where TC_* apply."""
    info = data.log_info or _imported_log_info(getattr(data, "import_metadata", None))
    meta = info.get("metadata") or {}
    what = data.shown or "the input"
    warnings: list[str] = []
    if info.get("format") == "ArduPilot DataFlash":
        from imucal.algo.rotations import ardupilot_rotation, ardupilot_rotation_name

        inst = int((info.get("source") or {}).get("instance") or 0)
        n = inst + 1
        if (info.get("source") or {}).get("topic") == "ISBH" and \
                int(_param(meta, "INS_LOG_BAT_OPT", 0.0)) & 1:
            # the batch sampler at sensor rate samples before the correction chain, after the
            # driver's rotation only: the board frame, not temperature-corrected
            return None, None, warnings
        if "param.AHRS_ORIENTATION" not in meta:
            warnings.append("the log records no AHRS_ORIENTATION: the exports take its IMU "
                            "samples as the board frame (AHRS_ORIENTATION 0)")
        code = int(_param(meta, "AHRS_ORIENTATION", 0.0))
        r = ardupilot_rotation(code)
        if r is None:
            return None, (f"{what}: AHRS_ORIENTATION {code} ({ardupilot_rotation_name(code)}) "
                          "is not a fixed rotation imucal can undo, and ArduPilot logs its IMU "
                          "samples after it: the exported INS_TCAL/TC_* would be in the wrong "
                          "frame; record with AHRS_ORIENTATION 0 (or a listed rotation), or "
                          "drop --ardupilot/--px4"), warnings
        tag = "" if inst == 0 else str(n)
        scale = np.array([_param(meta, f"INS_ACC{tag}SCAL_{ax}", 1.0) for ax in "XYZ"])
        if np.any(scale <= 0):
            scale = np.ones(3)
        if str(n) in (meta.get("ins_tcal_active") or "").split(","):
            warnings.append(f"INS_TCAL{n}_ENABLE was 1 during the log: ArduPilot had already "
                            "corrected these samples for temperature, so the fit is what its "
                            "calibration left (a residual), not a calibration; to calibrate "
                            f"anew record with INS_TCAL{n}_ENABLE 0 (or 2, and use --tclr)")
        if code == 0 and np.all(scale == 1.0):
            return None, None, warnings
        m_a = _FRD @ np.diag(1.0 / scale) @ r.T @ _FRD
        m_g = _FRD @ r.T @ _FRD
        parts = []
        if code != 0:
            parts.append(f"AHRS_ORIENTATION {code} ({ardupilot_rotation_name(code)}) undone")
        if np.any(scale != 1.0):
            parts.append(f"the accelerometer divided by INS_ACC{tag}SCAL "
                         f"({', '.join(f'{v:g}' for v in scale)})")
        warnings.append("the log's IMU samples are in the vehicle frame: the exports are "
                        f"turned into the board frame INS_TCAL/TC_* work in ({'; '.join(parts)})"
                        "; the calibration file keeps the log's frame")
        return (m_a, m_g), None, warnings
    if info.get("format") == "PX4 ULog" and \
            (info.get("source") or {}).get("topic") == "sensor_combined":
        rot = int(_param(meta, "SENS_BOARD_ROT", 0.0))
        tc = [p for p in ("TC_A_ENABLE", "TC_G_ENABLE") if _param(meta, p, 0.0) == 1]
        if tc:
            warnings.append(f"{' and '.join(tc)} 1 in the log: PX4 had already corrected "
                            "sensor_combined for temperature, so the fit is a residual, not a "
                            "calibration; read --topic sensor_accel (before the thermal "
                            "compensation)")
        if rot != 0:
            return None, (f"{what}: sensor_combined is turned by SENS_BOARD_ROT {rot}, but "
                          "PX4 and ArduPilot apply a temperature calibration before the board "
                          "rotation: read --topic sensor_accel (the board frame, where TC_* "
                          "apply), or drop --ardupilot/--px4"), warnings
    return None, None, warnings


def tempcal(data: ImuData, settings: TempcalSettings = DEFAULT_TEMPCAL,
            static: Calibration | None = None, static_json: dict | None = None) -> TempcalResult:
    """Fit bias(T) per axis from a still recording through a temperature change; with
    ``static`` (a multi-position calibration) the model extends it, at its temperature."""
    validate(settings)
    what = data.shown or "the input"  # errors name the input as given (docs/conventions.md §3)
    temp, lo, hi = check_temperature(data, settings.min_span_c)
    moving = motion_mask(data, settings.motion_window_s)
    warnings: list[str] = []
    frac = float(moving.mean())
    if frac > settings.max_motion_fraction:
        first = float(data.t[np.argmax(moving)])
        raise ImucalError(f"{what}: the sensor moved during the recording ({frac:.0%} of it, "
                          f"first at t = {first:.0f} s); tempcal needs it still throughout: "
                          "record again with the sensor resting undisturbed (a multi-position "
                          "calibration is `imucal calibrate`)")
    if frac > 0:
        warnings.append(f"{moving.sum() / data.rate_hz:.1f} s with motion left out")
    ts = smooth(np.where(np.isfinite(temp), temp, np.nan),
                max(1, int(round(settings.smooth_s * data.rate_hz))))
    keep = ~moving & np.isfinite(ts)
    fit_settings = TemperatureFitSettings(order=settings.order, max_order=settings.max_order,
                                          bin_width_c=settings.bin_width_c,
                                          min_bin_samples=settings.min_bin_samples)
    both = np.empty((int(keep.sum()), 6))  # = concatenate([accel, gyro], axis=1)[keep], column
    for j in range(6):  # by column: no N×6 copy before the selection (issue 19 item 5)
        both[:, j] = (data.accel if j < 3 else data.gyro)[:, j % 3][keep]
    bins = bin_by_temperature(ts[keep], both, settings.bin_width_c, settings.min_bin_samples,
                              fit_settings.clip_mad, reorder_values=True)
    del both  # sorted by bin in place: no further use
    need = (settings.order or settings.max_order) + 3
    if bins.temp_c.size < need:
        raise ImucalError(f"{what}: only {bins.temp_c.size} temperature bins of "
                          f"{settings.bin_width_c:g} °C have {settings.min_bin_samples} samples "
                          f"(need {need}): record longer, or warm the sensor more slowly")
    if bins.t_max_c - bins.t_min_c < settings.min_span_c:
        raise ImucalError(f"{what}: the still part spans only {bins.t_max_c - bins.t_min_c:.1f} °C;"
                          f" tempcal needs {settings.min_span_c:g} °C: record still through a "
                          "larger warm-up (`imucal capture --guided warm-up`)")
    fits = []
    for cols in (slice(0, 3), slice(3, 6)):
        b = type(bins)(bins.temp_c, bins.value[:, cols], bins.sem[:, cols], bins.count,
                       bins.t_min_c, bins.t_max_c)
        fits.append(fit_temperature_bins(b, fit_settings))
    accel, gyro = fits
    if static is not None:
        ref = static.reference_temperature_c
        if ref is None and static.details is not None and static.details.temperature_c:
            ref = static.details.temperature_c.get("mean")  # a calibration made in this run
        if ref is None:
            raise ImucalError("the input calibration does not say at which temperature it was "
                              "made (no reference_temperature_c or temperature_c): calibrate "
                              "again with `imucal calibrate … -o cal.json`")
        if not bins.t_min_c <= ref <= bins.t_max_c:
            warnings.append(f"the input calibration was made at {ref:.1f} °C, outside the "
                            f"warm-up's {bins.t_min_c:.1f} … {bins.t_max_c:.1f} °C: its "
                            "temperature is clamped to the range")
        from imucal.analysis.board_check import tempcal_board_warning

        other = tempcal_board_warning(gyro.model.evaluate(ref), static, float(ref))
        if other:  # another board's static part (session 8 T8-16)
            warnings.append(other)
    else:
        ref = settings.reference_temperature_c
        if ref is None:
            ref = 0.5 * (bins.t_min_c + bins.t_max_c)
        check_reference(ref, bins.t_min_c, bins.t_max_c)
    for name, fit in (("accel", accel), ("gyro", gyro)):
        for ax, a in zip("xyz", fit.axes, strict=True):
            rej = int(np.count_nonzero(a.weights == 0))
            if rej > 0.1 * a.weights.size:
                warnings.append(f"{name} {ax}: {rej} of {a.weights.size} temperature bins "
                                "did not follow a smooth curve and were left out")
    duration_min = max(data.duration_s / 60.0, 1e-9)
    first, last = np.flatnonzero(np.isfinite(ts))[[0, -1]]
    result = TempcalResult(
        source=data.name or "the input", settings=settings, accel=accel, gyro=gyro,
        reference_temperature_c=float(ref),
        span_c=bins.t_max_c - bins.t_min_c, temperature_range_c=(lo, hi),
        rise_rate_c_per_min=float((ts[last] - ts[first]) / duration_min),
        samples_used=int(keep.sum()), motion_s=float(moving.sum() / data.rate_hz),
        static=static, static_json=static_json, warnings=warnings)
    result.truth = truth_errors(data, result)
    result.export_frame, result.export_refusal, frame_warnings = board_frame(data)
    result.warnings += frame_warnings
    return result


def truth_errors(data: ImuData, result: TempcalResult, points: int = 200) -> dict | None:
    """For a simulated warm-up: the largest error of the fitted bias change against the
    simulator's bias(T) across the valid range (change relative to the reference temperature),
    per axis, SI units. None without truth."""
    tm = (data.truth_params or {}).get("temperature_model")
    if not tm:
        return None
    lo, hi = result.valid_range_c
    t = np.linspace(lo, hi, points)
    out = {}
    for name, fit in (("accel", result.accel), ("gyro", result.gyro)):
        c = np.asarray(tm[name], dtype=float)

        def truth(x, c=c):
            return (np.asarray(x, float)[..., None] - tm["reference_c"]) ** np.arange(
                c.shape[1]) @ c.T

        ref = result.reference_temperature_c
        err = fit.model.change(t, ref) - (truth(t) - truth(np.clip(ref, lo, hi)))
        out[name] = np.abs(err).max(axis=0).tolist()
    return out


def check_export_order(result_orders: list[int]) -> None:
    if max(result_orders) > EXPORT_MAX_ORDER:
        raise ImucalError(f"the fit has order {max(result_orders)}; ArduPilot and PX4 take a "
                          f"cubic at most: give --order {EXPORT_MAX_ORDER} (or less)")


def px4_device_ids(data: ImuData) -> tuple[int | None, int | None]:
    """A PX4 log's accelerometer device ID (the source's) and the gyro's (the CAL_GYROn_ID
    recorded beside the CAL_ACCn_ID that names that accelerometer), else None."""
    info = data.log_info or {}
    if info.get("format") != "PX4 ULog":
        return None, None
    meta = info.get("metadata") or {}
    try:
        acc = int(info.get("source", {}).get("device_id") or meta.get("device_id") or 0) or None
    except (TypeError, ValueError):
        return None, None
    gyro = None
    if acc is not None:
        for n in range(3):
            if meta.get(f"param.CAL_ACC{n}_ID") == str(acc) and meta.get(f"param.CAL_GYRO{n}_ID"):
                try:
                    gyro = int(meta[f"param.CAL_GYRO{n}_ID"]) or None
                except ValueError:
                    gyro = None
    return acc, gyro


def tempcal_from_bins(accel: tuple[np.ndarray, np.ndarray, np.ndarray],
                      gyro: tuple[np.ndarray, np.ndarray, np.ndarray], source: str,
                      settings: TempcalSettings = DEFAULT_TEMPCAL,
                      static: Calibration | None = None,
                      static_json: dict | None = None, shown: str = "") -> TempcalResult:
    """bias(T) from bins already averaged (ArduPilot's TCLR learning records): each sensor
    (temperature °C, N×3 value in the sensor frame, samples per bin). The bins are fitted as
    :func:`tempcal` fits its own (robust, order by leave-one-out error). ``source`` is what
    the outputs record; ``shown`` (default ``source``) what errors name: the input as given."""
    from imucal.algo.temperature_model import TemperatureBins

    validate(settings)
    fits = []
    for name, (t, v, n) in (("accelerometer", accel), ("gyro", gyro)):
        t, v, n = np.asarray(t, float), np.asarray(v, float), np.asarray(n)
        ok = np.isfinite(t) & np.all(np.isfinite(v), axis=1)
        t, v, n = t[ok], v[ok], n[ok]
        need = (settings.order or settings.max_order) + 3
        if t.size < need:
            raise ImucalError(f"{shown or source}: only {t.size} {name} bins (need {need}): let "
                              "the learning run through a larger temperature rise")
        if np.ptp(t) < settings.min_span_c:
            raise ImucalError(f"{shown or source}: the {name} bins span only {np.ptp(t):.1f} °C; "
                              f"tempcal needs {settings.min_span_c:g} °C: let the learning run longer "
                              "(from a colder start)")
        b = TemperatureBins(t, v, np.zeros_like(v), n, float(t.min()), float(t.max()))
        fits.append(fit_temperature_bins(b, TemperatureFitSettings(
            order=settings.order, max_order=settings.max_order)))
    acc, gyr = fits
    lo, hi = max(acc.bins.t_min_c, gyr.bins.t_min_c), min(acc.bins.t_max_c, gyr.bins.t_max_c)
    # one valid range for both sensors: the temperatures both were learnt over
    for f in fits:
        f.model = replace(f.model, t_min_c=lo, t_max_c=hi)
    if static is not None:
        ref = static.reference_temperature_c
        if ref is None and static.details is not None and static.details.temperature_c:
            ref = static.details.temperature_c.get("mean")
        if ref is None:
            raise ImucalError("the input calibration does not say at which temperature it was "
                              "made (no reference_temperature_c or temperature_c)")
    else:
        ref = settings.reference_temperature_c if settings.reference_temperature_c is not None \
            else 0.5 * (lo + hi)
        check_reference(ref, lo, hi)
    return TempcalResult(
        source=source, settings=settings, accel=acc, gyro=gyr, reference_temperature_c=float(ref),
        span_c=hi - lo, temperature_range_c=(lo, hi), rise_rate_c_per_min=math.nan,
        samples_used=int(np.sum(acc.bins.count)), motion_s=0.0, static=static,
        static_json=static_json,
        warnings=["fitted from ArduPilot's TCLR learning records (its own 0.5 °C bins)"])
