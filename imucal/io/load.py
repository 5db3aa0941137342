"""One entry point for every analysis command: a session .mcap or a contract .csv → ImuData."""

from __future__ import annotations

import warnings
from pathlib import Path

from imucal.errors import ImucalError
from imucal.io.imu_csv import CsvUnits, read_imu_csv
from imucal.io.imu_data import ImuData, from_session
from imucal.session import records as mcap_records
from imucal.session.reader import read_session


def is_session_file(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(len(mcap_records.MAGIC)) == mcap_records.MAGIC
    except OSError:
        return False


def load_imu(path: str | Path, units: CsvUnits | None = None) -> ImuData:
    """Load IMU data from a session (.mcap) or contract CSV; unit options apply to CSVs only."""
    path = Path(path)
    if not path.exists():
        raise ImucalError(f"{path}: no such file")
    if path.is_dir():
        raise ImucalError(f"{path}: is a directory; give a session .mcap or a contract .csv")
    if path.suffix.lower() == ".mcap" or is_session_file(path):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            session = read_session(path)
        data = from_session(session)
        data.notes.extend(str(w.message) for w in caught)
        if session.samples == 0:
            raise ImucalError(f"{path.name}: the session holds no samples")
        return data
    return read_imu_csv(path, units)
