"""The report's per-sample table (``report -o x.csv``, docs/conventions.md §3) of a session a
block of rows at a time: the samples (calibrated when a calibration is given) and, for a
recording that moves, the attitude by fuse's default method — the values of
:func:`imucal.analysis.report_plan.analyse`'s table (``report.session_report.csv_columns``)
to the bit, without the recording's N×4 attitude, its Euler angles or (from the counts) its
float arrays (issue 19 item 1). The filter is fuse's own block-wise form
(:func:`imucal.algo.attitude.complementary.complementary_blocks`); its pre-flight bias is
:func:`imucal.algo.attitude.offline_bias.initial_bias` of the first rows, as
:func:`imucal.analysis.fuse.fuse` takes it."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING

import numpy as np

from imucal.analysis.fuse_settings import DEFAULT_FUSE, ComplementaryFuse

if TYPE_CHECKING:
    from imucal.io.calibration_file import Calibration
    from imucal.io.imu_data import ImuData
    from imucal.io.load import SessionCounts

SampleRows = Callable[[int, int], tuple[np.ndarray, np.ndarray, np.ndarray | None]]
"""rows(s, e): the accelerometer (m/s², (e−s)×3), gyro (rad/s) and temperature (°C, or None
without a temperature channel) of the samples s … e−1, calibrated when a calibration is
applied."""

SAMPLE_COLUMNS = ("t", "ax", "ay", "az", "gx", "gy", "gz")
ATTITUDE_COLUMNS = ("roll_deg", "pitch_deg", "yaw_deg", "qw", "qx", "qy", "qz")


def counts_rows(counts: SessionCounts, cal: Calibration | None = None) -> SampleRows:
    """The rows of a session's counts, converted (:func:`imucal.io.imu_data.sample_values`)
    and calibrated a block at a time, as ``apply_calibration`` does the whole arrays (each
    value its row's own)."""
    from imucal.io.imu_data import sample_values

    def rows(s: int, e: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        accel, gyro, temp = sample_values(counts.raw[s:e], counts.config)
        return _calibrated(accel, gyro, temp if counts.temperature else None, cal)
    return rows


def data_rows(data: ImuData, cal: Calibration | None = None) -> SampleRows:
    """The rows of decoded samples, calibrated a block at a time."""
    def rows(s: int, e: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        return _calibrated(data.accel[s:e], data.gyro[s:e],
                           None if data.temp is None else data.temp[s:e], cal)
    return rows


def _calibrated(accel: np.ndarray, gyro: np.ndarray, temp: np.ndarray | None,
                cal: Calibration | None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """= :func:`imucal.io.calibration_file.apply_calibration`'s values, of these rows."""
    if cal is None:
        return accel, gyro, temp
    model_temp = temp if cal.temperature is not None else None
    if model_temp is not None and not np.all(np.isfinite(model_temp)):
        raise ValueError("the rows' temperatures must be finite (a session's always are)")
    return cal.apply_accel(accel, model_temp), cal.apply_gyro(gyro, model_temp), temp


def table_columns(temperature: bool, attitude: bool) -> list[str]:
    """The table's column names (``csv_columns``'s order)."""
    return [*SAMPLE_COLUMNS, *(["temp"] if temperature else []),
            *(ATTITUDE_COLUMNS if attitude else [])]


def table_blocks(t: np.ndarray, rows: SampleRows, rate_hz: float, temperature: bool,
                 attitude: bool, block: int) -> Iterator[tuple[int, int, np.ndarray]]:
    """(s, e, the table's rows s … e−1 as an (e−s) × len(:func:`table_columns`) float64 array)
    for consecutive blocks of ``block`` rows; ``attitude``: with fuse's default method's
    attitude (:data:`DEFAULT_FUSE`, complementary) as ``analyse`` computes it for a recording
    that moves, ``rate_hz`` the data's (``ImuData.rate_hz``)."""
    from imucal._numba import plain_below

    n = len(t)
    names = table_columns(temperature, attitude)
    cache: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray | None]] = {}

    def cached(s: int, e: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        if (s, e) not in cache:  # each block converted once, for the filter and the table
            cache.clear()
            cache[s, e] = rows(s, e)
        return cache[s, e]

    def gyro_accel(s: int, e: int) -> tuple[np.ndarray, np.ndarray]:
        accel, gyro, _ = cached(s, e)
        return gyro, accel

    def sample_block(s: int, e: int) -> np.ndarray:
        accel, gyro, temp = cached(s, e)
        out = np.empty((e - s, len(names)))
        out[:, 0] = t[s:e]
        out[:, 1:4] = accel
        out[:, 4:7] = gyro
        if temperature:
            assert temp is not None
            out[:, 7] = temp
        return out

    if not attitude:
        for s in range(0, n, block):
            e = min(n, s + block)
            yield s, e, sample_block(s, e)
        return
    from imucal.algo import quaternion as quat

    # the kernels as their plain twins (their values to the bit, tests/test_memory.py): the
    # CSV of a recording that moves loads no numba nor LLVM (≈ 70 MB, issue 19 item 1); only
    # around the filter's own steps, not the caller's between them (the CSV's formatter)
    with plain_below(max(n, 1)):
        blocks = attitude_blocks(t, gyro_accel, rate_hz, block)
    unwrap = quat.Unwrap()
    while True:
        with plain_below(max(n, 1)):
            item = next(blocks, None)
        if item is None:
            return
        s, e, q = item
        out = sample_block(s, e)
        r, p, y = quat._to_euler(q)  # = FuseResult.euler_deg's, a block at a time
        k = 8 if temperature else 7
        out[:, k] = np.degrees(r)
        out[:, k + 1] = np.degrees(p)
        out[:, k + 2] = np.degrees(unwrap.next(y))
        out[:, k + 3:k + 7] = q
        yield s, e, out


def attitude_blocks(t: np.ndarray, rows: Callable[[int, int], tuple[np.ndarray, np.ndarray]],
                    rate_hz: float, block: int) -> Iterator[tuple[int, int, np.ndarray]]:
    """(s, e, q) of fuse's default method (complementary, its pre-flight bias), a block at
    a time: :func:`imucal.analysis.fuse.fuse`'s attitude to the bit. ``rows(s, e)``: the
    (gyro, accel) of rows s … e−1."""
    from imucal.algo.attitude.complementary import complementary_blocks
    from imucal.algo.attitude.offline_bias import initial_bias, search_rows
    from imucal.algo.timebase import step_cap

    s = DEFAULT_FUSE
    if not isinstance(s, ComplementaryFuse):  # pragma: no cover - a change of the default
        raise NotImplementedError(f"the block-wise table knows complementary, not {s.method}")
    b = None
    if s.initial_bias:  # = fuse's _bias0: the first rest within the search's rows
        m = search_rows(len(t), rate_hz)
        g, a = rows(0, m)
        b = initial_bias(g, a, t[:m], rate_hz)
    return complementary_blocks(t, rows, s.gain_at(rate_hz), np.zeros(3) if b is None else b,
                                step_cap(rate_hz), block)
