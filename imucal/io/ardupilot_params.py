"""ArduPilot's IMU temperature calibration as a parameter file (``.parm``: ``NAME VALUE`` lines,
``#`` comments; Mission Planner and MAVProxy load it).

ArduPilot corrects each IMU sample (AP_InertialSensor temperature calibration, documented with
its INS_TCALn_* parameters) as

    v −= P(clamp(T) − 35) − P(clamp(CALTEMP) − 35),  P(x) = (c1·x + c2·x² + c3·x³) · 1e−6

with T clamped to INS_TCALn_TMIN … TMAX, c_k the parameters INS_TCALn_ACCk_X/Y/Z (m/s²) and
INS_TCALn_GYRk_X/Y/Z (rad/s), and CALTEMP the temperature of the accelerometer
(INS_ACCn_CALTEMP) or gyro (INS_GYRn_CALTEMP) calibration. That equals imucal's
``p(clamp(T)) − p(clamp(T_ref))`` (docs/temperature-calibration.md) when P is p re-expanded about
35 °C without its constant term and CALTEMP = T_ref. ArduPilot's IMU axes are forward-right-down:
imucal's sensor frame maps to them as (x, −y, −z) (docs/conventions.md §2).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from imucal.io.calibration_file import TemperatureCorrection

REFERENCE_C = 35.0
SCALE = 1.0e6
FRD = np.array([1.0, -1.0, -1.0])
"""imucal sensor frame → FRD, per axis (docs/conventions.md §2)."""


def ardupilot_params(tc: TemperatureCorrection, imu: int = 1, with_caltemp: bool = True,
                     reference_c: float | None = None) -> list[tuple[str, float]]:
    """(name, value) pairs of INS_TCAL{imu}_* (and the CALTEMPs when ``with_caltemp``).
    ``reference_c``: the temperature the firmware corrects about, default :data:`REFERENCE_C`
    (the first firmware with temperature learning used (TMIN + TMAX)/2)."""
    if imu not in (1, 2, 3):
        raise ValueError("ArduPilot has IMUs 1, 2 and 3")
    lo, hi = tc.valid_range_c
    out: list[tuple[str, float]] = [(f"INS_TCAL{imu}_ENABLE", 1.0), (f"INS_TCAL{imu}_TMIN", lo),
                                    (f"INS_TCAL{imu}_TMAX", hi)]
    for tag, model in (("ACC", tc.accel), ("GYR", tc.gyro)):
        c = model.in_basis(REFERENCE_C if reference_c is None else reference_c,
                                 order=3) * FRD[:, None] * SCALE
        for k in (1, 2, 3):
            for i, ax in enumerate("XYZ"):
                out.append((f"INS_TCAL{imu}_{tag}{k}_{ax}", float(c[i, k])))
    if with_caltemp:
        out += [(f"INS_ACC{imu}_CALTEMP", tc.reference_temperature_c),
                (f"INS_GYR{imu}_CALTEMP", tc.reference_temperature_c)]
    return out


def write_ardupilot_params(path: str | Path, tc: TemperatureCorrection, imu: int = 1,
                           with_caltemp: bool = True, source: str = "",
                           reference_c: float | None = None) -> None:
    lines = [f"# imucal tempcal: ArduPilot IMU {imu} temperature calibration"
             + (f" from {source}" if source else ""),
             f"# valid {tc.valid_range_c[0]:.2f} ... {tc.valid_range_c[1]:.2f} degC; axes FRD "
             "(imucal x, -y, -z)"]
    if reference_c is not None:
        lines.append(f"# coefficients about {reference_c:.2f} degC = (TMIN + TMAX)/2, for the "
                     "first firmware with temperature learning (current firmware: 35 degC)")
    if not with_caltemp:
        lines.append(f"# INS_ACC{imu}_CALTEMP / INS_GYR{imu}_CALTEMP not set: ArduPilot keeps "
                     "the temperatures of its own accelerometer and gyro calibrations")
    lines += [f"{name} {value:.9g}" for name, value in
              ardupilot_params(tc, imu, with_caltemp, reference_c)]
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def read_params(path: str | Path) -> dict[str, float]:
    """A .parm file's values (``NAME VALUE`` or ``NAME,VALUE``; ``#`` comments)."""
    out = {}
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, value = line.replace(",", " ").split()[:2]
            out[name] = float(value)
    return out
