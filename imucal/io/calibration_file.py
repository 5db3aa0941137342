"""The calibration file (docs/conventions.md §3.3): read, write and apply.

    corrected = matrix @ (measured − bias − (p(T) − p(T_ref)))

for the accelerometer (m/s²) and the gyro (rad/s), ``measured`` being the SI reading at the
nominal sensitivity, T the sample's temperature and p the optional temperature model
(``imucal tempcal``; T and T_ref clamped to its valid range, docs/temperature-calibration.md).
Format /2 adds the temperature model and ``reference_temperature_c``; /1 files (no temperature
model) are still read. Extra keys (uncertainties, decomposition, intervals) are kept but
optional.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from imucal import __version__, mpu6050
from imucal.algo.temperature_model import MAX_ORDER, PolynomialModel
from imucal.errors import ImucalError
from imucal.io.imu_data import ImuData

FORMAT = "imucal-calibration/2"
READABLE_FORMATS = ("imucal-calibration/1", FORMAT)
MODEL = "corrected = matrix @ (measured - bias)"
TEMPERATURE_MODEL = ("corrected = matrix @ (measured - bias - (p(clamp(T)) - "
                     "p(clamp(reference_temperature_c))))")
POLYNOMIAL = "p[axis](T) = sum_k coefficients[axis][k] * (T - center_c)**k"
ANGLE_NAMES = ("alpha_yz", "alpha_zy", "alpha_zx")
"""The accelerometer's non-orthogonality angles, in the order of ``accel_angles_rad``."""


@dataclass(frozen=True)
class StillIntervalRecord:
    """A still pose the calibration used: samples [start, stop) of the session."""

    start: int
    stop: int
    label: str
    accel_mean: np.ndarray
    """m/s²."""


@dataclass(frozen=True)
class CalibrationDetails:
    """What ``imucal calibrate`` knows beyond the model: uncertainties, the decomposition, the
    poses (docs/conventions.md §3.3, the extra keys). Readers of the file may ignore it."""

    gravity_source: str
    accel_residual_rms_mps2: float
    accel_residual_rms_before_mps2: float
    accel_sigma: np.ndarray | None
    """1σ of (bias x y z m/s², scale x y z, angles rad) when the method gives it."""
    accel_scale: np.ndarray
    accel_angles_rad: np.ndarray
    accel_method: str
    accel_cost: float | None
    gyro_bias_sigma_rads: np.ndarray
    gyro_matrix_sigma: np.ndarray | None
    """1σ of the nine matrix entries, row-major."""
    gyro_method: str
    earth_rate_removed: str
    gyro_rotation_residual_rms_rads: float | None
    samples: int
    interval_source: str
    threshold_multiplier: float | None
    intervals: tuple[StillIntervalRecord, ...]
    temperature_c: dict | None
    warnings: tuple[str, ...]
    source: str
    accel_model: int | None = None
    """Accelerometer parameters fitted: 3, 6 or 9 (None: six-position closed form)."""
    accel_model_name: str = ""
    accel_model_reason: str = ""
    """Why this model: the data's choice (or --model) and what the others lacked."""
    accel_model_advice: tuple[str, ...] = ()
    """Poses that would determine the parameters left out."""
    accel_model_candidates: dict | None = None
    accel_between_pose_sigma_mps2: float | None = None
    """Scatter of the pose means beyond the noise floor (bias drift, placement)."""
    gyro_reason: str = ""
    gyro_g_sensitivity: dict | None = None
    """The gyro's g-sensitivity (``gyro.g_sensitivity``, docs/conventions.md §3.3) when the
    poses showed one; written only then."""
    gyro_closed_turns: list[dict] | None = None
    """``gyro.closed_turns`` when the rotation fit used full turns; written only then."""
    gyro_device_clock: dict | None = None
    """``gyro.device_clock`` (docs/conventions.md §3.3): the recording's device clock rate
    against the host's and what it does to the matrix; written only when measured."""
    initial_still_s: float | None = None
    """Still start the detector threshold came from, s."""


@dataclass(frozen=True)
class TemperatureCorrection:
    """The temperature model of a calibration file: bias(T) per axis for both sensors, valid
    over one temperature range, relative to the temperature the static part holds at."""

    accel: PolynomialModel
    gyro: PolynomialModel
    reference_temperature_c: float

    @property
    def valid_range_c(self) -> tuple[float, float]:
        return self.accel.t_min_c, self.accel.t_max_c

    def accel_change(self, temp_c: np.ndarray) -> np.ndarray:
        return self.accel.change(temp_c, self.reference_temperature_c)

    def gyro_change(self, temp_c: np.ndarray) -> np.ndarray:
        return self.gyro.change(temp_c, self.reference_temperature_c)

    def to_json(self, **extra) -> dict:
        lo, hi = self.valid_range_c
        return {"model": TEMPERATURE_MODEL, "polynomial": POLYNOMIAL,
                "center_c": self.accel.center_c, "valid_range_c": [lo, hi],
                "accel": {"coefficients": self.accel.coefficients.tolist()},
                "gyro": {"coefficients": self.gyro.coefficients.tolist()}, **extra}


@dataclass(frozen=True)
class Calibration:
    """The calibration model (SI units) and, when it was made here, its details."""

    accel_bias: np.ndarray
    accel_matrix: np.ndarray
    gyro_bias: np.ndarray
    gyro_matrix: np.ndarray
    gravity: float
    """Local gravity the accelerometer was calibrated to, m/s²."""
    details: CalibrationDetails | None = None
    temperature: TemperatureCorrection | None = None
    reference_temperature_c: float | None = None
    """The temperature the static part was made at (the temperature model's T_ref)."""
    gyro_matrix_sigma: np.ndarray | None = None
    """The 1σ of each gyro matrix entry (3×3; the file's ``gyro.matrix_sigma``), None when
    the file gives none (a bias-only gyro fit) or when it is not finite and non-negative."""

    def apply_accel(self, a: np.ndarray, temp_c: np.ndarray | None = None) -> np.ndarray:
        if self.temperature is not None and temp_c is not None:
            a = a - self.temperature.accel_change(temp_c)
        return (a - self.accel_bias) @ self.accel_matrix.T

    def apply_gyro(self, w: np.ndarray, temp_c: np.ndarray | None = None) -> np.ndarray:
        if self.temperature is not None and temp_c is not None:
            w = w - self.temperature.gyro_change(temp_c)
        return (w - self.gyro_bias) @ self.gyro_matrix.T


UNITS: dict[str, dict[str, str]] = {
    "": {"gravity": "m/s²", "reference_temperature_c": "°C"},
    "accel": {"bias": "m/s²", "bias_sigma": "m/s²", "matrix": "1", "residual_rms": "m/s²",
              "residual_rms_before": "m/s²", "between_pose_sigma": "m/s²", "scale": "1",
              "scale_sigma": "1", "angles_deg": "deg", "angles_sigma_deg": "deg",
              "cost": "(m/s²)²"},
    "gyro": {"bias": "rad/s", "bias_sigma": "rad/s", "matrix": "1", "matrix_sigma": "1",
             "scale": "1", "rotation_residual_rms": "rad",
             "g_sensitivity.matrix": "rad/s per m/s²",
             "g_sensitivity.matrix_sigma": "rad/s per m/s²",
             "g_sensitivity.residual_rms": "rad/s"},
    "temperature_c": {"mean": "°C", "min": "°C", "max": "°C"},
    "static_intervals": {"initial_still_s": "s", "intervals.mean": "m/s²"},
    "preflight": {"residual_bias": "rad/s", "sigma": "rad/s", "seconds": "s",
                  "still_fraction": "1", "up_in_sensor": "1", "t_s": "s",
                  "temperature_c": "°C", "temperature_change_c": "°C",
                  "sigma_parts.noise": "rad/s", "sigma_parts.wander": "rad/s",
                  "sigma_parts.temperature_slope": "rad/s", "drift_over_time.t_s": "s",
                  "drift_over_time.drift": "rad/s"},
}
"""The unit of each number of the calibration file, per object ("": the top level), as the
``units`` map each object carries (docs/conventions.md §3.3): a reader need not know that imucal
works in SI (``1``: dimensionless)."""
TEMPERATURE_UNITS = {"accel": "m/s²", "gyro": "rad/s"}
"""The unit of each sensor's bias change in the temperature model (its coefficients: this unit
per °C^k, k the column)."""


def with_units(obj: dict[str, Any]) -> dict[str, Any]:
    """``obj`` (a calibration file's object) with a ``units`` map in it and in each of its
    objects that :data:`UNITS` knows, naming the unit of each of their numbers that is present
    (in place; returned for convenience)."""
    for where, units in UNITS.items():
        target = obj if where == "" else obj.get(where)
        if not isinstance(target, dict):
            continue
        present = {k: u for k, u in units.items() if k.split(".")[0] in target}
        if present:
            target["units"] = present
    tm = obj.get("temperature_model")
    if isinstance(tm, dict):
        tm["units"] = {"center_c": "°C", "valid_range_c": "°C", "bin_width_c": "°C",
                       "span_c": "°C"}
        for name, u in TEMPERATURE_UNITS.items():
            part = tm.get(name)
            if isinstance(part, dict):
                part["units"] = {k: v for k, v in (
                    ("coefficients", f"{u} per °C^k (k: the column)"), ("residual_rms", u),
                    ("spread_before", u), ("spread_after", u)) if k in part}
    return obj


def _list(v: np.ndarray | None) -> list | None:
    return None if v is None else np.asarray(v).tolist()


def to_json(cal: Calibration) -> dict[str, Any]:
    """The calibration file object (docs/conventions.md §3.3), with imucal's extra keys when
    the calibration has its details."""
    gyro_scale = np.linalg.norm(np.linalg.inv(cal.gyro_matrix), axis=1)
    obj: dict[str, Any] = {"format": FORMAT, "model": MODEL, "gravity": cal.gravity}
    if cal.reference_temperature_c is not None:
        obj["reference_temperature_c"] = cal.reference_temperature_c
    if cal.temperature is not None:
        obj["temperature_model"] = cal.temperature.to_json()
    d = cal.details
    if d is None:
        obj["accel"] = {"bias": _list(cal.accel_bias), "matrix": _list(cal.accel_matrix)}
        obj["gyro"] = {"bias": _list(cal.gyro_bias), "matrix": _list(cal.gyro_matrix),
                       "scale": gyro_scale.tolist()}
        return with_units(obj)
    s = d.accel_sigma
    obj["gravity_source"] = d.gravity_source
    obj["accel"] = {
        "bias": _list(cal.accel_bias),
        "matrix": _list(cal.accel_matrix),
        "residual_rms": d.accel_residual_rms_mps2,
        "residual_rms_before": d.accel_residual_rms_before_mps2,
        "bias_sigma": None if s is None else s[0:3].tolist(),
        "scale": _list(d.accel_scale),
        "scale_sigma": None if s is None else s[3:6].tolist(),
        "angles_deg": np.degrees(d.accel_angles_rad).tolist(),
        "angles_sigma_deg": None if s is None else np.degrees(s[6:9]).tolist(),
        "angles_names": list(ANGLE_NAMES),
        "method": d.accel_method,
        "model": d.accel_model,
        "model_name": d.accel_model_name,
        "model_reason": d.accel_model_reason,
        "model_advice": list(d.accel_model_advice),
        "model_candidates": d.accel_model_candidates,
        "between_pose_sigma": d.accel_between_pose_sigma_mps2,
        "cost": d.accel_cost,
    }
    obj["gyro"] = {
        "bias": _list(cal.gyro_bias),
        "matrix": _list(cal.gyro_matrix),
        "bias_sigma": _list(d.gyro_bias_sigma_rads),
        "matrix_sigma": None if d.gyro_matrix_sigma is None
        else np.asarray(d.gyro_matrix_sigma).reshape(3, 3).tolist(),
        "scale": gyro_scale.tolist(),
        "method": d.gyro_method,
        "calibrated": ["bias"] if d.gyro_matrix_sigma is None
        else ["bias", "scale", "misalignment"],
        "earth_rate_removed": d.earth_rate_removed,
        "rotation_residual_rms": d.gyro_rotation_residual_rms_rads,
        "reason": d.gyro_reason,
    }
    if d.gyro_g_sensitivity is not None:
        obj["gyro"]["g_sensitivity"] = d.gyro_g_sensitivity
    if d.gyro_closed_turns:
        obj["gyro"]["closed_turns"] = d.gyro_closed_turns
    if d.gyro_device_clock is not None:
        obj["gyro"]["device_clock"] = d.gyro_device_clock
    obj.update({
        "poses": len(d.intervals),
        "samples": d.samples,
        "static_intervals": {
            "source": d.interval_source,
            "threshold_multiplier": d.threshold_multiplier,
            "initial_still_s": d.initial_still_s,
            "intervals": [{"start": iv.start, "end": iv.stop - 1, "samples": iv.stop - iv.start,
                           "label": iv.label, "mean": _list(iv.accel_mean)}
                          for iv in d.intervals],
        },
        "temperature_c": d.temperature_c,
        "warnings": list(d.warnings),
        "source": d.source,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "imucal_version": __version__,
    })
    return with_units(obj)


def _vec(d: dict, key: str, where: str, shape) -> np.ndarray:
    try:
        v = np.asarray(d[key], dtype=float)
    except KeyError:
        raise ImucalError(f"{where}: missing \"{key}\"") from None
    except (TypeError, ValueError):
        raise ImucalError(f"{where}: \"{key}\" is not numeric") from None
    if v.shape != shape or not np.all(np.isfinite(v)):
        raise ImucalError(f"{where}: \"{key}\" must be {'×'.join(map(str, shape))} finite numbers")
    return v


def read_calibration_json(path: str | Path) -> dict[str, Any]:
    """The calibration file's JSON object as it is (all keys), checked to be one (format /1 or
    /2; :func:`from_json` validates the model)."""
    path = Path(path)
    if not path.exists():
        raise ImucalError(f"{path}: no such calibration file")
    if not path.is_file():
        raise ImucalError(f"{path}: is not a file (a directory?); give the calibration .json "
                          "that `imucal calibrate -o` wrote")
    if path.stat().st_size > MAX_FILE_BYTES:
        raise ImucalError(f"{path}: {path.stat().st_size:,} bytes is not a calibration "
                          f"file (they are a few kB; at most {MAX_FILE_BYTES:,} bytes are read)")
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ImucalError(f"{path}: not valid JSON ({exc.args[0] if exc.args else exc})") from None
    except RecursionError:
        raise ImucalError(f"{path}: nested too deeply to be a calibration file") from None
    _check_format(d, str(path))
    return d


def read_calibration(path: str | Path) -> Calibration:
    """Load and validate a calibration file (the model; the extra keys are not read back)."""
    return from_json(read_calibration_json(path), str(path))


def _check_format(d: Any, where: str) -> None:
    if not isinstance(d, dict) or d.get("format") not in READABLE_FORMATS:
        raise ImucalError(f"{where}: not an imucal calibration file (\"format\" must be "
                          f"\"{FORMAT}\" or \"{READABLE_FORMATS[0]}\"); make one with "
                          "`imucal calibrate SESSION -o cal.json`")


def reference_temperature(d: dict) -> float | None:
    """The temperature a calibration file's static part was made at: ``reference_temperature_c``
    (format /2), else the mean of its ``temperature_c`` statistics (format /1)."""
    v = d.get("reference_temperature_c")
    if v is None and isinstance(d.get("temperature_c"), dict):
        v = d["temperature_c"].get("mean")
    try:
        v = None if v is None else float(v)
    except (TypeError, ValueError):
        return None
    return v if v is not None and np.isfinite(v) else None


def _temperature_model(d: dict, where: str, ref: float | None) -> TemperatureCorrection | None:
    tm = d.get("temperature_model")
    if tm is None:
        return None
    w = f"{where} temperature_model"
    if not isinstance(tm, dict):
        raise ImucalError(f"{w}: must be an object")
    rng = _vec(tm, "valid_range_c", w, (2,))
    if not rng[1] > rng[0]:
        raise ImucalError(f"{w}: \"valid_range_c\" must be [low, high] with low < high")
    center = _vec(tm, "center_c", w, ())
    if ref is None:
        raise ImucalError(f"{where}: the temperature model needs \"reference_temperature_c\"")
    models = {}
    for k in ("accel", "gyro"):
        if not isinstance(tm.get(k), dict):
            raise ImucalError(f"{w}: missing the \"{k}\" object")
        try:
            c = np.asarray(tm[k].get("coefficients"), dtype=float)
        except (TypeError, ValueError):
            raise ImucalError(f"{w} {k}: \"coefficients\" is not numeric") from None
        if c.ndim != 2 or c.shape[0] != 3 or not 1 <= c.shape[1] <= MAX_ORDER + 1 \
                or not np.all(np.isfinite(c)):
            raise ImucalError(f"{w} {k}: \"coefficients\" must be 3 rows of 1 to "
                              f"{MAX_ORDER + 1} finite numbers")
        models[k] = PolynomialModel(float(center), c, float(rng[0]), float(rng[1]))
    return TemperatureCorrection(models["accel"], models["gyro"], ref)


MAX_FILE_BYTES = 10_000_000
GRAVITY_RANGE_MPS2 = (9.7, 9.9)
"""g anywhere on the Earth's surface (9.78–9.83 m/s²), with a margin."""
MAX_ACCEL_BIAS_MPS2 = 0.5 * mpu6050.G0
MAX_GYRO_BIAS_RADS = float(np.radians(50.0))
"""Zero-offsets far beyond the MPU-6050's datasheet tolerances (±80–150 mg, ±20 deg/s)."""
MATRIX_GAIN_RANGE = (0.5, 2.0)
"""Singular values of a calibration matrix: scale errors are a few per cent, not factors."""


def check_plausible(cal: Calibration, where: str) -> None:
    """Refuse calibrations no MPU-6050 needs: applied, they would turn data into nonsense."""
    lo, hi = GRAVITY_RANGE_MPS2
    if not lo <= cal.gravity <= hi:
        raise ImucalError(f"{where}: \"gravity\" {cal.gravity:g} m/s² is not g on Earth "
                          f"({lo:g}–{hi:g} m/s²)")
    for name, bias, limit, unit in (("accel", cal.accel_bias, MAX_ACCEL_BIAS_MPS2, "m/s²"),
                                    ("gyro", cal.gyro_bias, MAX_GYRO_BIAS_RADS, "rad/s")):
        if np.max(np.abs(bias)) > limit:
            raise ImucalError(f"{where}: the {name} bias {np.max(np.abs(bias)):.4g} {unit} is "
                              f"beyond any MPU-6050's (at most {limit:.3g} {unit}); the file is "
                              "wrong or in other units")
    for name, m in (("accel", cal.accel_matrix), ("gyro", cal.gyro_matrix)):
        sv = np.linalg.svd(m, compute_uv=False)
        lo, hi = MATRIX_GAIN_RANGE
        if sv.min() < lo or sv.max() > hi:
            raise ImucalError(f"{where}: the {name} matrix scales by {sv.min():.3g}–"
                              f"{sv.max():.3g}, not the few per cent of a calibration (allowed "
                              f"{lo:g}–{hi:g})")
        if np.linalg.det(m) <= 0:
            raise ImucalError(f"{where}: the {name} matrix mirrors the axes (determinant "
                              f"{np.linalg.det(m):.3g} ≤ 0); a calibration only scales and "
                              "aligns them")


def _matrix_sigma(v: Any) -> np.ndarray | None:
    """A file's ``gyro.matrix_sigma`` as a 3×3 array, or None when it is absent or not 3×3
    finite non-negative numbers (a statistic, not the model: the calibration stays usable,
    and its uses fall back to a fixed residual)."""
    if v is None:
        return None
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        return None
    if a.shape != (3, 3) or not np.all(np.isfinite(a)) or np.any(a < 0):
        return None
    return a


def from_json(d: Any, where: str = "calibration") -> Calibration:
    """The calibration in a calibration file object, validated (``where`` names it in errors)."""
    _check_format(d, where)
    for k in ("accel", "gyro"):
        if not isinstance(d.get(k), dict):
            raise ImucalError(f"{where}: missing the \"{k}\" object")
    try:
        gravity = float(d.get("gravity", mpu6050.G0))
    except (TypeError, ValueError):
        raise ImucalError(f"{where}: \"gravity\" is not a number") from None
    cal = Calibration(
        accel_bias=_vec(d["accel"], "bias", f"{where} accel", (3,)),
        accel_matrix=_vec(d["accel"], "matrix", f"{where} accel", (3, 3)),
        gyro_bias=_vec(d["gyro"], "bias", f"{where} gyro", (3,)),
        gyro_matrix=_vec(d["gyro"], "matrix", f"{where} gyro", (3, 3)),
        gravity=gravity,
        temperature=_temperature_model(d, where, reference_temperature(d)),
        reference_temperature_c=reference_temperature(d),
        gyro_matrix_sigma=_matrix_sigma(d["gyro"].get("matrix_sigma")),
    )
    check_plausible(cal, where)  # before the determinant: a 1e200 matrix overflows it
    for name, m in (("accel", cal.accel_matrix), ("gyro", cal.gyro_matrix)):
        if abs(np.linalg.det(m)) < 1e-6:
            raise ImucalError(f"{where}: the {name} matrix is singular")
    return cal


def write_calibration(path: str | Path, cal: Calibration | dict[str, Any]) -> None:
    """Write the calibration file: a :class:`Calibration`, or an object :func:`to_json` made
    (with keys a caller added, e.g. ``i2cdevlib``)."""
    obj = to_json(cal) if isinstance(cal, Calibration) else cal
    bad = _non_finite(obj)
    if bad is not None:
        # an invariant: no command may pass NaN/inf on as a calibration (the settings refuse
        # the inputs that lead to it); never write a file that would corrupt every later use
        raise ImucalError(f"refusing to write a calibration holding a non-finite number at "
                          f"{bad}: the inputs gave no valid calibration (please report it)")
    Path(path).write_text(json.dumps(obj, indent=2, allow_nan=False) + "\n", encoding="utf-8")


def _non_finite(obj: Any, where: str = "") -> str | None:
    """The key path of the first NaN or infinity in a JSON-ready object, or None."""
    if isinstance(obj, float):
        return None if math.isfinite(obj) else (where or "the top level")
    if isinstance(obj, dict):
        items: Any = ((f"{where}.{k}" if where else str(k), v) for k, v in obj.items())
    elif isinstance(obj, (list, tuple)):
        items = ((f"{where}[{i}]", v) for i, v in enumerate(obj))
    else:
        return None
    for w, v in items:
        found = _non_finite(v, w)
        if found is not None:
            return found
    return None


def temperature_warning(data: ImuData, cal: Calibration) -> str | None:
    """Why the temperature model cannot be applied as made for these samples, or None."""
    return temperature_warning_of(data.temp, data.name, cal, data.rate_hz)


TEMPERATURE_SMOOTH_S = 1.0
"""The moving average `imucal tempcal` applies to the temperature before fitting (its
``TempcalSettings.smooth_s``): the model's valid range is the smoothed temperature's, so a sample
is judged by its smoothed temperature too (docs/temperature-calibration.md)."""
TEMPERATURE_RESOLUTION_C = 1.0 / mpu6050.TEMP_SENSITIVITY
"""One count of the MPU-6050's temperature, °C: closer to the range than this is in it."""


def temperature_warning_of(temp: np.ndarray | None, name: str, cal: Calibration,
                           rate_hz: float | None = None) -> str | None:
    """:func:`temperature_warning` of the temperatures ``temp`` (None: no channel) of the input
    ``name`` sampled at ``rate_hz`` (None or 0: judged sample by sample). A sample is outside the
    model's valid range when its temperature, and that temperature smoothed as tempcal smooths
    it (:data:`TEMPERATURE_SMOOTH_S`, shorter at the ends), are more than one temperature count
    beyond it: the range is the smoothed temperature's, so the recording a model was fitted on,
    whose first and last raw samples lie ~0.03 °C beyond it, is within it (session 7, T7-4)."""
    tc = cal.temperature
    if tc is None:
        return None
    if temp is None or not np.any(np.isfinite(temp)):
        return (f"{name or 'the input'} has no temperature channel: the calibration's "
                "temperature model is not applied (static part only)")
    lo, hi = tc.valid_range_c
    lo_in, hi_in = lo - TEMPERATURE_RESOLUTION_C, hi + TEMPERATURE_RESOLUTION_C
    finite = np.isfinite(temp)
    with np.errstate(invalid="ignore"):
        candidates = np.flatnonzero(finite & ((temp < lo_in) | (temp > hi_in)))
    if not candidates.size:
        return None
    n = max(1, int(round(TEMPERATURE_SMOOTH_S * rate_hz))) if rate_hz and \
        math.isfinite(rate_hz) and rate_hz > 0 else 1
    if n > 1:  # the centred moving average at the candidates only (tempcal's, less its NaN)
        total = np.concatenate([[0.0], np.cumsum(np.where(finite, temp, 0.0))])
        count = np.concatenate([[0], np.cumsum(finite)])
        a = np.clip(candidates - n // 2, 0, temp.size)
        b = np.clip(candidates + n // 2 + 1, 0, temp.size)
        smoothed = (total[b] - total[a]) / (count[b] - count[a])
        del total, count
    else:
        smoothed = temp[candidates]
    below = int(np.count_nonzero(smoothed < lo_in))
    above = int(np.count_nonzero(smoothed > hi_in))
    if not below + above:
        return None
    parts = []
    if below:
        parts.append(f"{below:,} below it, down to {float(np.min(smoothed)):.2f} °C")
    if above:
        parts.append(f"{above:,} above it, up to {float(np.max(smoothed)):.2f} °C")
    return (f"{share_text(below + above, int(finite.sum()))} of the samples ({'; '.join(parts)}"
            f"{', 1 s averages' if n > 1 else ''}) are outside the temperature model's valid "
            f"range {lo:.2f} … {hi:.2f} °C: corrected at the nearest end of the range; record a "
            "wider warm-up (`imucal tempcal`) to cover them")


def share_text(part: int, whole: int) -> str:
    """``part`` of ``whole`` as a percentage with the digits it needs: "37 %", "0.06 %",
    "0.0011 %" — never "0 %" for a share that is not 0 nor "100 %" for one short of all."""
    pct = 100.0 * part / whole
    if part == whole:
        return "100 %"
    if pct >= 99:  # the digits that tell it from all
        return f"{100 - float(f'{100 - pct:.2g}'):g} %"
    if pct >= 10:
        return f"{pct:.0f} %"
    if pct >= 1:
        return f"{pct:.1f} %"
    return f"{float(f'{pct:.2g}'):g} %"


CALIBRATION_APPLIED = "calibration applied"
"""The note :func:`apply_calibration` adds to the data's notes (analyses check for it)."""
TEMPERATURE_MODEL_APPLIED = "temperature model applied per sample"
"""The note :func:`apply_calibration` adds when the file's temperature model corrected every
sample within its valid range (else its note is :func:`temperature_warning`'s)."""


def apply_calibration(data: ImuData, cal: Calibration) -> ImuData:
    """A copy of ``data`` with the calibration applied to both sensors, the temperature model
    (when the file has one) per sample from the sample's temperature
    (:func:`calibrated_samples`)."""
    notes = [*data.notes, CALIBRATION_APPLIED]
    if cal.temperature is not None:
        w = temperature_warning(data, cal)
        notes.append(w if w else TEMPERATURE_MODEL_APPLIED)
    accel, gyro = calibrated_samples(cal, data.accel, data.gyro, data.temp)
    return replace(data, accel=accel, gyro=gyro, notes=notes,
                   gyro_matrix_sigma=gyro_matrix_sigma(cal))


def calibrated_samples(cal: Calibration, accel: np.ndarray, gyro: np.ndarray,
                       temp: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The calibration applied to samples (N×3 m/s², N×3 rad/s, N temperatures °C or None):
    the correction `--calibration` makes (:func:`apply_calibration` on a whole recording, the
    live view of `capture`/`replay --live --calibration` a chunk at a time, the same
    numbers). The temperature model, when the file has one, per sample from its temperature
    (clamped to the model's valid range); samples without one are taken at the reference
    temperature, and none of them having one leaves the model out (the static part only)."""
    if cal.temperature is None or temp is None or not np.any(np.isfinite(temp)):
        temp = None
    elif not np.all(np.isfinite(temp)):
        temp = np.where(np.isfinite(temp), temp, cal.temperature.reference_temperature_c)
    return cal.apply_accel(accel, temp), cal.apply_gyro(gyro, temp)


def gyro_matrix_sigma(cal: Calibration) -> np.ndarray | None:
    """The calibration's gyro matrix 1σ (3×3): the file's ``gyro.matrix_sigma``, else its
    details' (made here), else None (a bias-only gyro fit)."""
    sigma = cal.gyro_matrix_sigma
    if sigma is None and cal.details is not None and cal.details.gyro_matrix_sigma is not None:
        sigma = np.asarray(cal.details.gyro_matrix_sigma, float).reshape(3, 3)
    return sigma


ACCEL_PART = "accel"
GYRO_BIAS_PART = "gyro bias"
GYRO_MATRIX_PART = "gyro matrix"
MODEL_PART = "temperature model"
STATIC_PARTS = frozenset({ACCEL_PART, GYRO_BIAS_PART, GYRO_MATRIX_PART})
"""The parts of a calibration file one command writes and another may not carry: calibrate's
static part (the accelerometer's bias and matrix, the gyro's bias and matrix), the pre-flight's
gyro bias, tempcal's temperature model."""


def _not_identity(v: Any, identity: np.ndarray) -> bool:
    try:
        a = np.asarray(v, float)
    except (TypeError, ValueError):
        return False
    return a.shape == identity.shape and bool(np.any(np.abs(a - identity) > 1e-12))


def parts_held(obj: Any) -> frozenset[str]:
    """Which parts (:data:`STATIC_PARTS`, :data:`MODEL_PART`) a calibration file object holds:
    a static part that is not the identity (bias 0, matrix I: what tempcal without
    --calibration writes), a temperature model."""
    if not isinstance(obj, dict):
        return frozenset()
    accel: dict[str, Any] = obj["accel"] if isinstance(obj.get("accel"), dict) else {}
    gyro: dict[str, Any] = obj["gyro"] if isinstance(obj.get("gyro"), dict) else {}
    held = set()
    if _not_identity(accel.get("bias"), np.zeros(3)) or \
            _not_identity(accel.get("matrix"), np.eye(3)):
        held.add(ACCEL_PART)
    if _not_identity(gyro.get("bias"), np.zeros(3)):
        held.add(GYRO_BIAS_PART)
    if _not_identity(gyro.get("matrix"), np.eye(3)):
        held.add(GYRO_MATRIX_PART)
    if isinstance(obj.get("temperature_model"), dict):
        held.add(MODEL_PART)
    return frozenset(held)


def parts_at(path: str | Path | None) -> tuple[frozenset[str], dict[str, Any]]:
    """:func:`parts_held` of the calibration file at ``path`` and its object (nothing for no
    file or a file that is not a calibration file: check_outputs judges those)."""
    if path is None or not Path(path).is_file():
        return frozenset(), {}
    try:
        obj = read_calibration_json(path)
    except (ImucalError, OSError, ValueError):
        return frozenset(), {}
    return parts_held(obj), obj


def describe_parts(parts: frozenset[str] | set[str], obj: dict[str, Any]) -> str:
    """"a static calibration (calibrate's: accel bias and matrix, gyro matrix) and a
    temperature model (tempcal's, valid 12–48 °C)"."""
    words = []
    static = [p for p in (ACCEL_PART, GYRO_MATRIX_PART, GYRO_BIAS_PART) if p in parts]
    if static:
        names = [{"accel": "accel bias and matrix"}.get(p, p) for p in static]
        words.append(f"a static calibration (calibrate's: {', '.join(names)})")
    if MODEL_PART in parts:
        model = obj.get("temperature_model") or {}
        try:
            lo, hi = (float(v) for v in model.get("valid_range_c"))  # type: ignore[union-attr]
            words.append(f"a temperature model (tempcal's, valid {lo:g}–{hi:g} °C)")
        except (TypeError, ValueError):
            words.append("a temperature model (tempcal's)")
    return " and ".join(words)


def calibration_loss(name: str, output: str | Path | None, carries: frozenset[str] | set[str],
                     why: str, fix: str, force: bool) -> str | None:
    """Refuse (unless ``force``) an output ``name`` that would replace the calibration file at
    ``output`` by one that does not carry all it holds (``carries``: the parts the new file
    will hold) — T8-18's rule both ways (session 12 T12-12: `tempcal warm.mcap -o cal.json`
    without --calibration replaced calibrate's static part by the identity; `calibrate --method
    preflight -o cal.json` dropped the accelerometer's part and the temperature model).
    ``why`` says what the command writes, ``fix`` how to keep it. With ``force``: the warning
    to give once written (None: nothing lost)."""
    held, obj = parts_at(output)
    lost = held - frozenset(carries)
    if not lost:
        return None
    what = describe_parts(lost, obj)
    if not force:
        raise ImucalError(f"{name} {output} holds {what} that the new file would not carry "
                          f"({why}): {fix}, write it elsewhere, or add --force to replace it "
                          "(nothing was written)")
    return f"{output} held {what}, which this file does not carry ({why}): replaced, as --force asked"
