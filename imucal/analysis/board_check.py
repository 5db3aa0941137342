"""Is a ``--calibration`` file this board's? After the correction a still MPU-6050's gyro reads
its residual bias: within ≈ 5 deg/s for the board the file was made for, ≈ 10 deg/s or more for
another board (each board's own bias is up to ±20 deg/s, its datasheet). fuse, drift and
``calibrate --method preflight`` check it on the bias they estimate anyway; export, report and
tempcal (session 8 T8-16) through :func:`other_board_warning` (a still stretch's gyro) and
:func:`tempcal_board_warning` (the warm-up's fitted bias at the file's temperature). A
warning, never a refusal: an old calibration of this board warms, ages and drifts too."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from imucal.io.calibration_file import CALIBRATION_APPLIED, Calibration
from imucal.io.imu_data import ImuData

if TYPE_CHECKING:
    from imucal.io.load import SessionCounts

CALIBRATED_BIAS_LIMIT_DPS = 5.0
"""The largest still gyro bias a calibrated MPU-6050 plausibly shows, deg/s: its bias moves by
about 1 deg/s from one power-up to the next and by at most ≈ 0.3 deg/s per °C away from the
calibration's temperature (datasheet: ZRO variation ±20 deg/s over −40…85 °C), so 5 deg/s
allows a board ≈ 10 °C off; an uncalibrated board's own bias is up to ±20 deg/s (datasheet
initial ZRO tolerance), so another board's calibration typically leaves ≈ 10 deg/s or more."""


def residual_bias_warning(bias: np.ndarray, what: str = "the still gyro bias") -> str | None:
    """The warning when the residual gyro bias ``bias`` (rad/s, after the calibration) is beyond
    :data:`CALIBRATED_BIAS_LIMIT_DPS` on some axis, else None."""
    worst = float(np.degrees(np.abs(bias)).max())
    if not worst > CALIBRATED_BIAS_LIMIT_DPS:
        return None
    return (f"after --calibration {what} is still {worst:.1f} deg/s (a calibrated "
            f"MPU-6050 keeps within ≈ {CALIBRATED_BIAS_LIMIT_DPS:g} deg/s): the calibration "
            "file is probably another board's, or this board's from long ago; calibrate this "
            "board (imucal calibrate) and give that file")


def calibrated_bias_warning(data: ImuData, bias: np.ndarray) -> str | None:
    """A warning when ``data`` has a calibration applied (``--calibration``) and its still
    gyro bias ``bias`` (rad/s) is still beyond :data:`CALIBRATED_BIAS_LIMIT_DPS` on some
    axis: the calibration is probably another board's (or an old one)."""
    if CALIBRATION_APPLIED not in data.notes:
        return None
    return residual_bias_warning(bias)


def other_board_warning(data: ImuData, cal: Calibration | None = None) -> str | None:
    """:func:`residual_bias_warning` of the gyro's mean over the recording's first stretch
    holding still (anywhere; imucal/algo/attitude/offline_bias.first_rest, strict): of ``data``
    as it is when ``cal`` is None (then only if a calibration was applied), else of ``data``
    uncorrected with ``cal`` applied to that stretch alone (no N×3 copy). None without such a
    stretch: nothing to tell by."""
    if cal is None and CALIBRATION_APPLIED not in data.notes:
        return None
    return _at_first_rest(data.gyro, data.accel, data.t, data.rate_hz, data.temp, cal)


COUNTS_SEARCH_S = 120.0
"""``report -o x.csv`` of a session's counts (never decoded whole): its first rest is looked
for in this many seconds of it."""


def other_board_warning_of_counts(counts: SessionCounts, cal: Calibration) -> str | None:
    """:func:`other_board_warning` of a session's counts (``imucal.io.load.SessionCounts``)
    with ``cal``: the first :data:`COUNTS_SEARCH_S` decoded, not the whole session."""
    from imucal.io.imu_data import sample_values

    n = min(len(counts.t), int(COUNTS_SEARCH_S * counts.rate_hz) + 1)
    accel, gyro, temp = sample_values(counts.raw[:n], counts.config)
    return _at_first_rest(gyro, accel, counts.t[:n], counts.rate_hz,
                          temp if counts.temperature else None, cal)


def _at_first_rest(gyro: np.ndarray, accel: np.ndarray, t: np.ndarray, rate_hz: float,
                   temp: np.ndarray | None, cal: Calibration | None) -> str | None:
    from imucal.algo.attitude.offline_bias import first_rest

    found = first_rest(gyro, accel, t, rate_hz, search_s=math.inf, strict=True)
    if found is None:
        return None
    a, b = found
    w = gyro[a:b]
    if cal is not None:
        tr = temp[a:b] if cal.temperature is not None and temp is not None else None
        if tr is not None and cal.temperature is not None:  # as apply_calibration does
            tr = np.where(np.isfinite(tr), tr, cal.temperature.reference_temperature_c)
        w = cal.apply_gyro(w, tr)
    return residual_bias_warning(w.mean(axis=0))


def tempcal_board_warning(raw_bias_at_reference: np.ndarray, cal: Calibration,
                          reference_c: float) -> str | None:
    """``tempcal --calibration``: the warm-up's fitted (uncorrected) gyro bias at the file's
    temperature ``reference_c`` (rad/s) corrected with ``cal``'s static part — what this board
    reads still at that temperature after the file: beyond :data:`CALIBRATED_BIAS_LIMIT_DPS`
    the temperature model would extend another board's calibration."""
    residual = cal.apply_gyro(np.asarray(raw_bias_at_reference, float)[None, :])[0]
    w = residual_bias_warning(residual, f"the warm-up's gyro bias at {reference_c:.1f} °C "
                              "(the file's temperature)")
    return None if w is None else w + ("; the temperature model written extends that file's "
                                       "static part")
