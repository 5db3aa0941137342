"""One entry point for every analysis command: a session .mcap, a contract .csv, or a flight log
(PX4 .ulg, ArduPilot .bin, ROS 2 bag; imucal/logs/, docs/flight-logs.md) → ImuData."""

from __future__ import annotations

import warnings
from pathlib import Path

from imucal.errors import ImucalError
from imucal.io.imu_csv import CsvUnits, read_imu_csv
from imucal.io.imu_data import ImuData, from_session
from imucal.logs.common import DEFAULT_SELECTION, SourceSelection
from imucal.session import records as mcap_records
from imucal.session import schema as ss
from imucal.session.model import Session
from imucal.session.reader import read_session


def is_session_file(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(len(mcap_records.MAGIC)) == mcap_records.MAGIC
    except OSError:
        return False


def load_imu(path: str | Path, units: CsvUnits | None = None,
             selection: SourceSelection | None = None) -> ImuData:
    """Load IMU data by file type: a session (.mcap), a flight log or bag (``selection`` picks
    its IMU source), or a contract CSV; unit options apply to CSVs only."""
    return load_imu_and_session(path, units, selection)[0]


def load_imu_and_session(path: str | Path, units: CsvUnits | None = None,
                         selection: SourceSelection | None = None,
                         ) -> tuple[ImuData, Session | None]:
    """As :func:`load_imu`, and the session the data were decoded from (None for a flight log
    or CSV), for callers that need both without reading the file twice."""
    from imucal.logs import log_kind, read_log

    path = Path(path)
    if not path.exists():
        raise ImucalError(f"{path}: no such file")
    kind = log_kind(path)
    sel = selection or DEFAULT_SELECTION
    if kind is None and sel.topic not in (None, ss.SAMPLE_TOPIC) and is_session_file(path):
        kind = "rosbag"  # e.g. --topic /imu/data of a session: read as ROS tools read it
    if kind is not None:
        return read_log(path, sel, kind), None
    if path.is_dir():
        raise ImucalError(f"{path}: is a directory (and not a ROS 2 bag: no metadata.yaml); give "
                          "a session .mcap, a flight log (.ulg, .bin) or a contract .csv")
    if sel.imu not in (None, 0):
        raise ImucalError(f"{path.name}: --imu {sel.imu}: an imucal session or CSV holds one IMU")
    if path.suffix.lower() == ".mcap" or is_session_file(path):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            session = read_session(path)
        data = from_session(session)
        found = [str(w.message) for w in caught]
        data.notes.extend(found)
        data.load_warnings.extend(found)
        if session.samples == 0:
            raise ImucalError(f"{path.name}: the session holds no samples")
        return _enough(data, path), session
    return plausible_csv(_enough(read_imu_csv(path, units), path), path, units), None


MIN_SAMPLES = 2
"""Fewer samples have no sample rate: nothing can be analysed."""
ACCEL_LIMIT_G = 32.0
GYRO_LIMIT_DPS = 4000.0
"""Twice the MPU-6050's widest ranges (±16 g, ±2000 deg/s): a calibrated reading may exceed a
range a little, a value beyond these was never measured by the chip."""


def _enough(data: ImuData, path: Path) -> ImuData:
    if data.n < MIN_SAMPLES:
        raise ImucalError(f"{path.name}: {data.n} sample(s): at least {MIN_SAMPLES} are needed "
                          "(a sample rate needs two)")
    return data


def plausible_csv(data: ImuData, path: Path, units: CsvUnits | None) -> ImuData:
    """Refuse CSV values no MPU-6050 produces, and an accelerometer that does not read about
    one g: both mean the unit options do not match the file (docs/conventions.md §3.1)."""
    import numpy as np

    from imucal.mpu6050 import G0

    u = units or CsvUnits()
    for name, values, limit, unit in (("accel", data.accel, ACCEL_LIMIT_G * G0, "m/s²"),
                                      ("gyro", data.gyro, np.radians(GYRO_LIMIT_DPS), "rad/s")):
        peak = float(np.max(np.abs(values)))
        if peak > limit:
            opt = (f"--accel-unit {u.accel_unit}" if name == "accel"
                   else f"--gyro-unit {u.gyro_unit}")
            raise ImucalError(
                f"{path.name}: {name} reaches {peak:.4g} {unit}, beyond anything an MPU-6050 "
                f"measures (±{ACCEL_LIMIT_G / 2:g} g, ±{GYRO_LIMIT_DPS / 2:g} deg/s): check "
                f"{opt} and the ranges")
    norm = float(np.median(np.linalg.norm(data.accel, axis=1))) / G0
    if not 0.3 <= norm <= 3.0:
        hint = (f"--accel-range {u.accel_range}" if u.accel_unit == "counts"
                else f"--accel-unit {u.accel_unit}")
        raise ImucalError(
            f"{path.name}: the accelerometer's median magnitude is {norm:.3g} g, not about 1 g "
            f"(gravity): the file's unit does not match {hint}")
    return data
