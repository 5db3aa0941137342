"""ArduPilot's temperature-calibration learning records (``TCLR``) from a DataFlash log.

While ArduPilot learns a temperature calibration (INS_TCALn_ENABLE = 2) it logs, every 0.5 °C
of rise, one ``TCLR`` record per IMU ``I`` and sensor ``SType`` (0 accelerometer, 1 gyro): the
mean temperature ``Temp`` (°C) and the mean ``X, Y, Z`` of the samples since the last record
(FRD; the accelerometer's relative to its first record), over ``NSamp`` samples. These are
temperature bins already: ``imucal tempcal --tclr`` fits them (docs/temperature-calibration.md).
Values are returned in imucal's sensor frame, (x, −y, −z) (docs/conventions.md §2).

The first firmware with temperature learning logged the same records as
``TimeUS,I,Si,Temp,TDiff,X,Y,Z``: ``Si`` is the sensor as ``SType`` is (0 accelerometer, 1 gyro),
``TDiff`` the temperature less its reference, and no sample count (each record averages at
least 100 samples). That firmware also corrected about (TMIN + TMAX)/2, not 35 °C.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imucal.errors import ImucalError
from imucal.logs.common import FRD_TO_SENSOR


@dataclass
class TclrBins:
    """One sensor's learning records: temperature (°C), value (N×3, sensor frame), samples."""

    temp_c: np.ndarray
    value: np.ndarray
    count: np.ndarray


EARLY_LAYOUT = "TimeUS,I,Si,Temp,TDiff,X,Y,Z"
"""The TCLR fields of the first firmware with temperature learning (no sample count)."""
EARLY_MIN_SAMPLES = 100
"""What that firmware averaged at least into each record: the count given its records."""


def read_tclr(path: str | Path, imu: int | None = None
              ) -> tuple[int, TclrBins, TclrBins, bool]:
    """(IMU instance, accelerometer bins, gyro bins, early) of the log's TCLR records; ``imu``
    is the instance (0-based ``I``), default the first one logged. ``early``: the records are in
    :data:`EARLY_LAYOUT` (counts are then :data:`EARLY_MIN_SAMPLES`, a lower bound)."""
    from pymavlink import DFReader

    from imucal.logs.dataflash import looks_like_dataflash

    path = Path(path)
    if not path.is_file() or not looks_like_dataflash(path):
        # checked first: pymavlink reads any bytes, printing a line per bad record
        raise ImucalError(f"{path} is not an ArduPilot DataFlash log (.bin): --tclr reads "
                          "the TCLR learning records ArduPilot logs; drop --tclr for other "
                          "recordings")
    try:
        reader = DFReader.DFReader_binary(str(path), zero_time_base=False)
    except Exception as exc:  # noqa: BLE001 - pymavlink raises bare exceptions on damage
        raise ImucalError(f"{path}: not a readable DataFlash log ({type(exc).__name__}: "
                          f"{exc})") from None
    rows: list[tuple[int, int, float, float, float, float, int]] = []
    early = False
    try:
        while (m := reader.recv_match(type="TCLR")) is not None:
            fields = set(m.get_fieldnames())
            if {"I", "SType", "Temp", "X", "Y", "Z", "NSamp"} <= fields:
                sensor, count = int(m.SType), int(m.NSamp)
            elif {"I", "Si", "Temp", "X", "Y", "Z"} <= fields:
                sensor, count, early = int(m.Si), EARLY_MIN_SAMPLES, True
            else:
                raise ImucalError(
                    f"{path}: TCLR records in a layout imucal does not read "
                    f"({','.join(m.get_fieldnames())}); it reads TimeUS,I,SType,Temp,X,Y,Z,NSamp "
                    f"and {EARLY_LAYOUT}: drop --tclr to fit the IMU samples instead")
            rows.append((int(m.I), sensor, float(m.Temp), float(m.X), float(m.Y),
                         float(m.Z), count))
    finally:
        reader.filehandle.close()
    if not rows:
        raise ImucalError(f"{path} holds no TCLR records (ArduPilot logs them while it "
                          "learns a temperature calibration, INS_TCAL1_ENABLE = 2): drop --tclr "
                          "to fit the IMU samples instead")
    a = np.array(rows, dtype=float)
    instances = sorted({int(i) for i in a[:, 0]})
    inst = instances[0] if imu is None else imu
    if inst not in instances:
        raise ImucalError(f"{path}: no TCLR records for IMU instance {inst}; it has "
                          f"{', '.join(map(str, instances))}")

    def bins(stype: int) -> TclrBins:
        sel = (a[:, 0] == inst) & (a[:, 1] == stype)
        return TclrBins(a[sel, 2], a[sel, 3:6] * FRD_TO_SENSOR, a[sel, 6].astype(np.int64))

    return inst, bins(0), bins(1), early
