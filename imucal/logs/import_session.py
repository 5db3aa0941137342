"""`imucal import`: a flight log's IMU source as an imucal session (docs/flight-logs.md).

A session stores int16 counts at MPU-6050 full-scale ranges (docs/session-format.md), so the SI
samples are quantised at the finest ranges that hold them; the largest rounding error is
reported and recorded. The device counter numbers the samples, jumping over each of the log's
gaps by the samples the reader counts missing (so the session has the same samples, gaps and
dropped count, and the same clock-fit rate), ``device_time_us`` is the log's own time stamp,
and the MCAP log time is that same instant in ns (on the log's time base: since boot for
PX4/ArduPilot, the Unix epoch for ROS bags).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from imucal import mpu6050
from imucal.errors import ImucalError
from imucal.session.model import SensorConfig

IMPORT_METADATA = "imucal.import"
"""Metadata record of an imported session: where the samples came from (string → string)."""
NO_TEMPERATURE = "none"
"""``imucal.import`` ``temperature`` value when the log had none (the channel's counts are 0)."""


@dataclass
class ImportResult:
    path: Path
    samples: int
    accel_range_g: int
    gyro_range_dps: int
    max_error_accel_mps2: float
    max_error_gyro_rads: float
    source: str
    metadata: dict[str, str]
    warnings: list[str] = field(default_factory=list)
    """What the MPU-6050's int16 encoding could not hold (values clamped to its limits)."""
    rounding: tuple[float, float] = (0.0, 0.0)
    """The largest rounding of the values the ranges hold, accelerometer (m/s²) and gyro
    (rad/s); ``max_error_*`` are the largest changes, clamps included."""
    clamp: tuple[float | None, float | None] = (None, None)
    """The largest change of a value clamped at the widest range, per sensor (None: none)."""


def finest_range(peak: float, ranges: tuple[int, ...], scale) -> int:
    """The smallest full-scale range whose int16 counts hold ``peak`` (SI)."""
    for r in sorted(ranges):
        if peak < 32767 * scale(r):
            return r
    return max(ranges)


def counter_from_gaps(n: int, gaps: np.ndarray) -> np.ndarray:
    """The device counter of an import: one per sample, jumping over each gap's missing
    samples exactly as the log reader counted them (uint32), so that the session's gaps,
    dropped samples and clock-fit rate are those of the log read directly."""
    from imucal.logs.common import gap_counter

    return gap_counter(n, np.asarray(gaps, np.int64).reshape(-1, 2)).astype(np.uint32)


def import_log(data, output: Path, *, ros_imu: bool = False, compression: str | None = None,
               source_file: str = "", layout: str | None = None) -> ImportResult:
    """Write the ImuData of a flight log (``imucal.logs.read_log``) as a session."""
    from imucal.session.writer import SessionWriter

    if data.log_info is None:
        raise ImucalError("imucal import reads flight logs (.ulg, .bin, ROS 2 bags); a session "
                          "or CSV needs no import")
    if not data.rate_hz > 0:
        raise ImucalError(f"{data.shown}: the source has no sample rate (fewer than 2 samples)")
    peak_a = float(np.abs(data.accel).max())
    peak_g = float(np.abs(data.gyro).max())
    ar = finest_range(peak_a, mpu6050.ACCEL_RANGES, mpu6050.accel_scale)
    gr = finest_range(peak_g, mpu6050.GYRO_RANGES, mpu6050.gyro_scale)
    sa, sg = mpu6050.accel_scale(ar), mpu6050.gyro_scale(gr)
    raw = np.zeros((data.n, 7), np.int16)
    raw[:, 0:3] = np.clip(np.rint(data.accel / sa), -32768, 32767)
    raw[:, 4:7] = np.clip(np.rint(data.gyro / sg), -32768, 32767)
    clamped: list[str] = []
    for what, values, scale, unit in (("accelerometer", data.accel, sa, "m/s²"),
                                      ("gyro", data.gyro, sg, "rad/s")):
        over = int((np.abs(values) > 32767 * scale).any(axis=1).sum())
        if over:
            clamped.append(f"{over:,} {what} samples beyond ±{32767 * scale:.4g} {unit} (the "
                           "widest range) were clamped to it")
    if data.temp is not None:
        counts = np.rint((data.temp - mpu6050.TEMP_OFFSET_C) * mpu6050.TEMP_SENSITIVITY)
        over = int(((counts > 32767) | (counts < -32768)).sum())
        if over:
            lo = -32768 / mpu6050.TEMP_SENSITIVITY + mpu6050.TEMP_OFFSET_C
            hi = 32767 / mpu6050.TEMP_SENSITIVITY + mpu6050.TEMP_OFFSET_C
            clamped.append(f"{over:,} temperatures outside {lo:.1f} … {hi:.1f} °C (what the "
                           "chip's TEMP_OUT register holds) were clamped to it")
        raw[:, 3] = np.clip(counts, -32768, 32767)
    err_a = float(np.abs(raw[:, 0:3] * sa - data.accel).max())
    err_g = float(np.abs(raw[:, 4:7] * sg - data.gyro).max())
    (round_a, clamp_a), (round_g, clamp_g) = (
        largest_changes(raw[:, 0:3] * sa, data.accel, 32767 * sa),
        largest_changes(raw[:, 4:7] * sg, data.gyro, 32767 * sg))
    rounding, clamp = (round_a, round_g), (clamp_a, clamp_g)
    info = data.log_info
    counter = counter_from_gaps(data.n, data.gaps)
    log_ns = (np.int64(info["t0_log_ns"]) + np.rint(data.t * 1e9).astype(np.int64)).astype(
        np.uint64)
    dev_us = log_ns // np.uint64(1000)
    meta: dict[str, str] = dict(info["metadata"])
    meta.update({
        "file": source_file or data.name, "format": info["format"],
        "source": data.source, "frame": info["frame"], "time_base": info["time_base"],
        "t0_log_s": f"{info['t0_log_s']:.6f}", "attitude": info["attitude"] or "",
        "temperature": "°C from the log" if data.temp is not None else NO_TEMPERATURE,
        "quantisation": f"±{ar} g / ±{gr} deg/s counts; {changes_text(rounding, clamp)}",
        "samples": str(data.n), "gaps": str(len(data.gaps)),
    })
    if info["warnings"] or clamped:  # damage dropped (its samples are gaps), values clamped
        meta["warnings"] = "; ".join([*info["warnings"], *clamped])
    board = meta.get("ver_hw") or meta.get("firmware") or ""
    config = SensorConfig(accel_range_g=ar, gyro_range_dps=gr, dlpf_cfg=-1, smplrt_div=-1,
                          rate_hz=round(float(data.rate_hz), 6), source=f"import:{info['format']}",
                          firmware_version=meta.get("ver_sw", meta.get("firmware", "")),
                          device=f"{board} {info['source']['topic']}".strip(),
                          note=f"imported from {source_file or data.name} ({data.source})")
    with SessionWriter(output, config, ros_imu=ros_imu, compression=compression,
                       layout=layout) as w:
        w.add_metadata(IMPORT_METADATA, meta)
        w.write_samples(raw, counter, dev_us, log_ns)
    return ImportResult(output, data.n, ar, gr, err_a, err_g, data.source, meta, clamped,
                        rounding, clamp)


def largest_changes(stored: np.ndarray, values: np.ndarray, limit: float
                    ) -> tuple[float, float | None]:
    """(largest rounding, largest change by the clamp or None) of the SI ``values`` stored as
    ``stored`` (SI) in counts whose largest is ``limit`` (SI): a value beyond it is clamped, not
    rounded (session 7, T7-12: a 25 g spike stored at 16 g was called "rounding ≤ 88 m/s²")."""
    diff = np.abs(stored - values)
    over = np.abs(values) > limit
    rounded = diff[~over]
    return (float(rounded.max()) if rounded.size else 0.0,
            float(diff[over].max()) if over.any() else None)


def changes_text(rounding: tuple[float, float], clamp: tuple[float | None, float | None],
                 fmt: str = ".3g", rounding_word: str = "largest rounding ") -> str:
    """"largest rounding 0.0003 m/s², 7e-05 rad/s", and for a sensor clamped at its widest
    range "; clamped: largest change 88.1 m/s²"."""
    text = (f"{rounding_word}{rounding[0]:{fmt}} m/s², {rounding[1]:{fmt}} rad/s")
    parts = [f"{c:{fmt}} {u}" for c, u in zip(clamp, ("m/s²", "rad/s"), strict=True)
             if c is not None]
    return text + (f"; clamped: largest change {', '.join(parts)}" if parts else "")
