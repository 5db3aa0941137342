"""The calibration file (docs/conventions.md §3): read, write and apply.

    corrected = matrix @ (measured − bias)

for the accelerometer (m/s²) and the gyro (rad/s), ``measured`` being the SI reading at the
nominal sensitivity. Extra keys (uncertainties, decomposition, intervals) are kept but optional.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from imucal import __version__, mpu6050
from imucal.errors import ImucalError
from imucal.io.imu_data import ImuData

FORMAT = "imucal-calibration/1"
MODEL = "corrected = matrix @ (measured - bias)"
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

    def apply_accel(self, a: np.ndarray) -> np.ndarray:
        return (a - self.accel_bias) @ self.accel_matrix.T

    def apply_gyro(self, w: np.ndarray) -> np.ndarray:
        return (w - self.gyro_bias) @ self.gyro_matrix.T


def _list(v: np.ndarray | None) -> list | None:
    return None if v is None else np.asarray(v).tolist()


def to_json(cal: Calibration) -> dict[str, Any]:
    """The calibration file object (docs/conventions.md §3.3), with imucal's extra keys when
    the calibration has its details."""
    gyro_scale = np.linalg.norm(np.linalg.inv(cal.gyro_matrix), axis=1)
    obj: dict[str, Any] = {"format": FORMAT, "model": MODEL, "gravity": cal.gravity}
    d = cal.details
    if d is None:
        obj["accel"] = {"bias": _list(cal.accel_bias), "matrix": _list(cal.accel_matrix)}
        obj["gyro"] = {"bias": _list(cal.gyro_bias), "matrix": _list(cal.gyro_matrix),
                       "scale": gyro_scale.tolist()}
        return obj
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
        "earth_rate_removed": d.earth_rate_removed,
        "rotation_residual_rms": d.gyro_rotation_residual_rms_rads,
    }
    obj.update({
        "poses": len(d.intervals),
        "samples": d.samples,
        "static_intervals": {
            "source": d.interval_source,
            "threshold_multiplier": d.threshold_multiplier,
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
    return obj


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


def read_calibration(path: str | Path) -> Calibration:
    """Load and validate a calibration file (the model; the extra keys are not read back)."""
    path = Path(path)
    if not path.exists():
        raise ImucalError(f"{path}: no such calibration file")
    try:
        d = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ImucalError(f"{path.name}: not valid JSON ({exc.args[0] if exc.args else exc})") from None
    return from_json(d, path.name)


def from_json(d: Any, where: str = "calibration") -> Calibration:
    """The calibration in a calibration file object, validated (``where`` names it in errors)."""
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise ImucalError(f"{where}: not an imucal calibration file (\"format\" must be "
                          f"\"{FORMAT}\"); make one with `imucal calibrate SESSION -o cal.json`")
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
    )
    for name, m in (("accel", cal.accel_matrix), ("gyro", cal.gyro_matrix)):
        if abs(np.linalg.det(m)) < 1e-6:
            raise ImucalError(f"{where}: the {name} matrix is singular")
    return cal


def write_calibration(path: str | Path, cal: Calibration | dict[str, Any]) -> None:
    """Write the calibration file: a :class:`Calibration`, or an object :func:`to_json` made
    (with keys a caller added, e.g. ``i2cdevlib``)."""
    obj = to_json(cal) if isinstance(cal, Calibration) else cal
    Path(path).write_text(json.dumps(obj, indent=2) + "\n")


def apply_calibration(data: ImuData, cal: Calibration) -> ImuData:
    """A copy of ``data`` with the calibration applied to both sensors."""
    return replace(data, accel=cal.apply_accel(data.accel), gyro=cal.apply_gyro(data.gyro),
                   notes=[*data.notes, "calibration applied"])
