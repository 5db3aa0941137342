"""PX4's thermal calibration as a QGroundControl parameter file (``.params``: tab-separated
``vehicle component NAME VALUE TYPE`` lines, ``#`` comments).

PX4's temperature compensation (documented with its TC_* parameters) computes, per axis,

    offset = X0 + X1·dT + X2·dT² + X3·dT³,  dT = clamp(T, TMIN, TMAX) − TREF

and subtracts it from the sample (TC_A0_* for the accelerometer in m/s², TC_G0_* for the gyro
in rad/s; TC_A0_Xk_i is axis i). imucal writes p(clamp(T)) − p(clamp(T_ref)) in that form with
TREF = clamp(T_ref), so X0 = 0 and PX4's own calibrations (which, with thermal compensation on,
update X0) keep the static offset (docs/temperature-calibration.md). PX4's sensor axes are
forward-right-down: imucal's sensor frame maps to them as (x, −y, −z) (docs/conventions.md §2).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from imucal.errors import ImucalError
from imucal.io.calibration_file import TemperatureCorrection

FRD = np.array([1.0, -1.0, -1.0])
"""imucal sensor frame → FRD, per axis (docs/conventions.md §2)."""
INT32, REAL32 = 6, 9
"""MAV_PARAM_TYPE of the values."""


def px4_device_id_param(device_id: int, option: str = "the device ID") -> int:
    """A PX4 device ID as the TC_*_ID parameter holds it. PX4 device IDs are uint32 (the
    driver's bus type, bus, address and device type packed in 32 bits) but its parameters are
    int32 (``PARAM_DEFINE_INT32(TC_A0_ID, 0)`` in PX4's temperature_compensation parameter
    files), so an ID of 2**31 or more is stored as the same 32-bit pattern, negative. Refuses
    an ID outside 0..2**32 − 1 (``option``: its name, for the message)."""
    if not 0 <= device_id <= 0xFFFFFFFF:
        raise ImucalError(f"{option} must be a PX4 device ID within 0..{0xFFFFFFFF} (a uint32; "
                          f"got {device_id}): copy it from CAL_ACCn_ID / CAL_GYROn_ID")
    return device_id - (1 << 32) if device_id >= 1 << 31 else device_id


def px4_params(tc: TemperatureCorrection, instance: int = 0, accel_id: int | None = None,
               gyro_id: int | None = None) -> list[tuple[str, float | int, int]]:
    """(name, value, type) triples for TC_A*/TC_G*."""
    lo, hi = tc.valid_range_c
    tref = float(np.clip(tc.reference_temperature_c, lo, hi))
    out: list[tuple[str, float | int, int]] = []
    for tag, model, dev in (("A", tc.accel, accel_id), ("G", tc.gyro, gyro_id)):
        c = model.in_basis(tref, order=3)
        c[:, 0] -= model.evaluate(tc.reference_temperature_c)  # X0 = p(TREF) − p(clamp(T_ref))
        c = c * FRD[:, None] + 0.0  # (+ 0.0: no negative zeros in the file)
        p = f"TC_{tag}{instance}"
        out.append((f"TC_{tag}_ENABLE", 1, INT32))
        if dev is not None:
            out.append((f"{p}_ID", px4_device_id_param(int(dev)), INT32))
        out += [(f"{p}_TREF", tref, REAL32), (f"{p}_TMIN", lo, REAL32), (f"{p}_TMAX", hi, REAL32)]
        for k in range(4):
            for i in range(3):
                out.append((f"{p}_X{k}_{i}", float(c[i, k]), REAL32))
    return out


def write_px4_params(path: str | Path, tc: TemperatureCorrection, instance: int = 0,
                     accel_id: int | None = None, gyro_id: int | None = None,
                     source: str = "") -> None:
    lines = ["# Onboard parameters for Vehicle 1",
             "#", "# imucal tempcal: PX4 thermal calibration"
             + (f" from {source}" if source else ""),
             f"# valid {tc.valid_range_c[0]:.2f} ... {tc.valid_range_c[1]:.2f} degC; axes FRD "
             "(imucal x, -y, -z)"]
    if accel_id is None or gyro_id is None:
        lines.append(f"# set TC_A{instance}_ID / TC_G{instance}_ID to the sensors' device IDs "
                     f"(CAL_ACC{instance}_ID, CAL_GYRO{instance}_ID): PX4 applies a thermal "
                     "calibration only to the device whose ID it names")
    lines += ["#", "# Vehicle-Id Component-Id Name Value Type"]
    for name, value, kind in px4_params(tc, instance, accel_id, gyro_id):
        v = str(int(value)) if kind == INT32 else f"{value:.9g}"
        lines.append(f"1\t1\t{name}\t{v}\t{kind}")
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def read_params(path: str | Path) -> dict[str, float]:
    """A QGC .params file's values by name."""
    out = {}
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        if line.strip() and not line.startswith("#"):
            parts = line.split("\t")
            out[parts[2]] = float(parts[3])
    return out
