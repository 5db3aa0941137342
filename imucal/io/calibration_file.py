"""The calibration file (docs/conventions.md §3): read, write and apply.

    corrected = matrix @ (measured − bias)

for the accelerometer (m/s²) and the gyro (rad/s), ``measured`` being the SI reading at the
nominal sensitivity. Extra keys (uncertainties, decomposition, intervals) are kept but optional.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from imucal import mpu6050
from imucal.errors import ImucalError
from imucal.io.imu_data import ImuData

FORMAT = "imucal-calibration/1"
MODEL = "corrected = matrix @ (measured - bias)"


@dataclass(frozen=True)
class Calibration:
    accel_bias: np.ndarray
    accel_matrix: np.ndarray
    gyro_bias: np.ndarray
    gyro_matrix: np.ndarray
    gravity: float

    def apply_accel(self, a: np.ndarray) -> np.ndarray:
        return (a - self.accel_bias) @ self.accel_matrix.T

    def apply_gyro(self, w: np.ndarray) -> np.ndarray:
        return (w - self.gyro_bias) @ self.gyro_matrix.T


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
    """Load and validate a calibration file."""
    path = Path(path)
    if not path.exists():
        raise ImucalError(f"{path}: no such calibration file")
    try:
        d = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ImucalError(f"{path.name}: not valid JSON ({exc.args[0] if exc.args else exc})") from None
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise ImucalError(f"{path.name}: not an imucal calibration file (\"format\" must be "
                          f"\"{FORMAT}\"); make one with `imucal calibrate SESSION -o cal.json`")
    for k in ("accel", "gyro"):
        if not isinstance(d.get(k), dict):
            raise ImucalError(f"{path.name}: missing the \"{k}\" object")
    cal = Calibration(
        accel_bias=_vec(d["accel"], "bias", f"{path.name} accel", (3,)),
        accel_matrix=_vec(d["accel"], "matrix", f"{path.name} accel", (3, 3)),
        gyro_bias=_vec(d["gyro"], "bias", f"{path.name} gyro", (3,)),
        gyro_matrix=_vec(d["gyro"], "matrix", f"{path.name} gyro", (3, 3)),
        gravity=float(d.get("gravity", mpu6050.G0)),
    )
    for name, m in (("accel", cal.accel_matrix), ("gyro", cal.gyro_matrix)):
        if abs(np.linalg.det(m)) < 1e-6:
            raise ImucalError(f"{path.name}: the {name} matrix is singular")
    return cal


def write_calibration(path: str | Path, obj: dict) -> None:
    Path(path).write_text(json.dumps(obj, indent=2) + "\n")


def apply_calibration(data: ImuData, cal: Calibration) -> ImuData:
    """A copy of ``data`` with the calibration applied to both sensors."""
    return replace(data, accel=cal.apply_accel(data.accel), gyro=cal.apply_gyro(data.gyro),
                   notes=[*data.notes, "calibration applied"])
