"""A calibration shown live (`capture --live --calibration`, `replay --live --calibration`):
the live view's SI samples and its attitude are corrected as `imucal fuse --calibration`
corrects a recording (io/calibration_file.py ``calibrated_samples``, the same code), the
filter takes the settings fuse takes for such samples (imucal/filter_settings.py), and the
recording stays the raw counts (docs/live-view.md)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imucal.filter_settings import CalibrationApplied
from imucal.io.calibration_file import (
    Calibration,
    calibrated_samples,
    gyro_matrix_sigma,
    read_calibration,
    temperature_warning_of,
)


@dataclass(frozen=True)
class LiveCalibration:
    """The calibration the live view applies, the file it came from, and what the filter is
    told of it (:class:`~imucal.filter_settings.CalibrationApplied`)."""

    calibration: Calibration
    path: Path
    applied: CalibrationApplied
    warnings: tuple[str, ...] = ()
    """What `fuse --calibration` would warn of on the same samples (a replay's temperatures
    outside the model's range), for the command to print."""

    def correct(self, accel: np.ndarray, gyro: np.ndarray, temp: np.ndarray | None
                ) -> tuple[np.ndarray, np.ndarray]:
        """A chunk's samples (m/s², rad/s, °C or None) corrected."""
        return calibrated_samples(self.calibration, accel, gyro, temp)


def live_calibration(path: Path, temp: np.ndarray | None = None, name: str = "",
                     rate_hz: float | None = None, recorded: bool = False) -> LiveCalibration:
    """Read ``path`` with fuse's checks (:func:`~imucal.io.calibration_file.read_calibration`:
    a missing, malformed or implausible file is the same one-line refusal), before anything is
    recorded or served.

    ``recorded`` (a replay): ``temp`` are all the recording's temperatures (None: it has none),
    and the temperature model counts as applied exactly when `fuse --calibration` counts it
    (:func:`~imucal.io.calibration_file.temperature_warning_of` finds nothing), its warning
    kept for the command to print. A capture's temperatures are still to come: the model
    counts as applied (as for a recording within its valid range); docs/live-view.md says
    what differs when the capture leaves that range."""
    cal = read_calibration(path)
    warnings: tuple[str, ...] = ()
    model = cal.temperature is not None
    if model and recorded:
        w = temperature_warning_of(temp, name, cal, rate_hz)
        model = w is None
        warnings = () if w is None else (w,)
    return LiveCalibration(cal, Path(path), CalibrationApplied(True, gyro_matrix_sigma(cal),
                                                                model), warnings)
