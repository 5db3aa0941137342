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
        data.notes.extend(str(w.message) for w in caught)
        if session.samples == 0:
            raise ImucalError(f"{path.name}: the session holds no samples")
        return data, session
    return read_imu_csv(path, units), None
