"""Is the gyro's scale the one the accelerometer's tilt shows? A CSV in counts read with the
wrong ``--gyro-range`` (±2000 deg/s data read as ±500) turns the attitude 4× too little, and
every method then gives a wrong attitude (session 6, T6-5: 16–19° of inclination RMSE where
2.3°) without a word, while a wrong accelerometer range is refused (gravity's norm). The gyro's
range has no such norm, but the accelerometer shows the tilts the gyro must follow:
:func:`imucal.algo.attitude.gyro_scale.gyro_scale_fit` finds the scale of the gyro that fits
them, and :func:`gyro_range_warning` warns when it is clearly another than the gyro's own,
naming the range that would make it so. It never rescales the data: the user re-reads it."""

from __future__ import annotations

import math

import numpy as np

from imucal import mpu6050
from imucal._numba import plain_below
from imucal.algo.attitude.gyro_scale import gyro_scale_fit
from imucal.algo.attitude.offline_bias import first_rest, rest_mask
from imucal.algo.timebase import step_cap
from imucal.io.imu_data import ImuData

RATIO_TOLERANCE = 0.15
"""A fitted scale within this (relative) of a ratio of two full-scale ranges (2, 4, 8 or their
inverses) is named as that ratio."""


UNIT_RATIO = 180.0 / math.pi
"""deg/s read as rad/s turn the frame 57.3× too much (a fitted scale of 1/57.3), rad/s read as
deg/s 57.3× too little (57.3): the commonest unit slip of a CSV (finding T8-8)."""


def unit_ratio(scale: float) -> float | None:
    """:data:`UNIT_RATIO` or its inverse when ``scale`` is within :data:`RATIO_TOLERANCE` of
    it, else None."""
    for r in (UNIT_RATIO, 1.0 / UNIT_RATIO):
        if abs(scale / r - 1.0) <= RATIO_TOLERANCE:
            return r
    return None


def range_ratio(scale: float) -> float | None:
    """The ratio of two MPU-6050 gyro ranges (±250 … ±2000 deg/s: 2, 4, 8, ½, ¼, ⅛) that
    ``scale`` is within :data:`RATIO_TOLERANCE` of, or None."""
    for r in (2.0, 4.0, 8.0, 0.5, 0.25, 0.125):
        if abs(scale / r - 1.0) <= RATIO_TOLERANCE:
            return r
    return None


NOISY_GYRO_FACTOR = 8.0
"""A gyro read with a range 8× too large (±250 deg/s data as ±2000) is 8× as noisy: its rests
are looked for with the rest detector's gyro threshold this many times wider when none is
found at the usual one."""


def _bias_rest(data: ImuData) -> tuple[int, int] | None:
    """The samples of the first rest (≥ 1 s): :func:`first_rest` strict, else not, else one
    whose gyro stays within :data:`NOISY_GYRO_FACTOR` times the rest detector's threshold."""
    found = first_rest(data.gyro, data.accel, data.t, data.rate_hz, search_s=math.inf,
                       strict=True) or \
        first_rest(data.gyro, data.accel, data.t, data.rate_hz, search_s=math.inf)
    if found is not None:
        return found
    rest = rest_mask(data.gyro, data.accel, data.rate_hz, gyro_dps=NOISY_GYRO_FACTOR * 2.0)
    d = np.diff(np.concatenate([[0], rest.astype(np.int8), [0]]))
    for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True):
        if data.t[b - 1] - data.t[a] >= 1.0:
            return int(a), int(b)
    return None


def gyro_range_warning(data: ImuData) -> str | None:
    """A warning when the gyro turns the frame by a clear multiple of what the accelerometer's
    tilt shows (:func:`gyro_scale_fit` ``clear``), near a ratio of two ranges: for a CSV read in
    counts, the range that would give the fitted scale. None when the scale fits, when the
    accelerometer does not show the rotation (a multirotor in flight), or without a rest to
    take the gyro's bias from (an uncalibrated MPU-6050's turns frame I by up to 20 deg/s)."""
    from imucal.analysis.fuse import PLAIN_ROWS, gap_pieces

    if data.n < 2:
        return None
    with plain_below(PLAIN_ROWS):  # a short log's integrations without loading numba
        found = _bias_rest(data)
        if found is None:
            return None
        i, j = found
        fit = gyro_scale_fit(data.gyro, data.accel, data.t, data.rate_hz,
                             data.gyro[i:j].mean(axis=0),
                             gap_pieces(data.t, step_cap(data.rate_hz)))
    if fit is None or not fit.clear:
        return None
    turns = 1.0 / fit.scale
    head = (f"the gyro turns {turns:.2g}× what the accelerometer's tilt shows (a tilt misfit of "
            f"{fit.misfit_one_deg:.0f}° RMS as read, {fit.misfit_deg:.0f}° with the gyro "
            f"×{fit.scale:.3g})")
    unit = unit_ratio(fit.scale)
    if unit is not None and data.source == "csv" and data.gyro_read_unit in ("dps", "rads"):
        other = "rads" if data.gyro_read_unit == "dps" else "dps"
        if (unit > 1) == (data.gyro_read_unit == "dps"):  # read as dps: 57.3× too slow
            return (f"{head}: is --gyro-unit {other}? It was read as --gyro-unit "
                    f"{data.gyro_read_unit} (deg/s and rad/s are 57.3× apart), and the attitude "
                    "of every method is off by that factor; read it again with the file's unit")
    if unit is not None and data.source == "csv":
        return (f"{head}: are its values in another unit than read (deg/s and rad/s are 57.3× "
                "apart)? The attitude of every method is off by that factor; read it again "
                "with the file's --gyro-unit")
    ratio = range_ratio(fit.scale)
    if ratio is None:
        return None
    read = data.gyro_read_range_dps
    if read is not None:
        likely = int(round(read * ratio))
        if likely in mpu6050.GYRO_RANGES:
            return (f"{head}: is --gyro-range {likely}? It was read as ±{read} deg/s, and the "
                    "attitude of every method is off by that factor; read it again with the "
                    "board's range")
    if data.config is not None and data.source != "csv":
        return (f"{head}: the recording's gyro range (±{data.config.gyro_range_dps} deg/s) or "
                "its scale is not what the samples were taken with; the attitude is off by "
                "that factor")
    return (f"{head}: were its values converted with another full-scale range than the board's "
            f"(a factor of {max(ratio, 1 / ratio):g} between two of ±250, 500, 1000, 2000 "
            "deg/s)? The attitude of every method is off by that factor; convert them with "
            "the board's range")



