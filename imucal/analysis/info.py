"""What `imucal info` reports about a recording (contract keys in docs/conventions.md §3)."""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, replace
from pathlib import Path
from typing import cast

import numpy as np

from imucal._memory import release
from imucal.errors import ImucalError
from imucal.io.imu_csv import CsvUnits
from imucal.io.imu_data import ImuData, session_timebase
from imucal.io.load import (
    SESSION_TOPICS,
    check_options_apply,
    drop_dead_stretches,
    load_imu,
    reads_as_session,
)
from imucal.io.output import check_input_file
from imucal.logs import log_kind
from imucal.logs.common import SourceSelection
from imucal.session.model import Session, without_temperature
from imucal.session.reader import read_session, truncation_reason
from imucal.session.schema import REPAIR_METADATA


def describe(path: str | Path, units: CsvUnits | None = None,
             selection: SourceSelection | None = None) -> dict:
    """Summary of a session, flight log or CSV: samples, duration_s, rate_hz, dropped, source,
    and more; for a flight log also ``log`` (every IMU source with its rate, instance,
    temperature, duration and gaps; the attitude topic; board and parameters) and ``notes``."""
    path = Path(path)
    check_input_file(path)  # before any sniffing: a FIFO would block it
    if log_kind(path) is not None or (selection is not None and selection.topic not in
                                      SESSION_TOPICS):
        data = load_imu(path, units, selection)
        size = (sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.is_dir()
                else path.stat().st_size)
        damaged = [n for n in data.notes if "damaged" in n or "corrupt" in n or "cut short" in n]
        fmt = (data.log_info or {}).get("format", "flight log")
        info = {"file": str(path), "format": fmt, "file_bytes": size,
                "truncated": bool(damaged), "truncation": "; ".join(damaged), "config": None,
                "channels": [], "has_truth": False, "poses": 0, "log": data.log_info,
                "lost_messages": {},
                "has_log_attitude": data.log_reference_q is not None, "notes": data.notes,
                "mean_rate_hz": (data.n - 1) / data.duration_s if data.duration_s else None}
    elif reads_as_session(path):
        check_options_apply(path, "session", units)
        if selection is not None and selection.imu not in (None, 0):
            raise ImucalError(f"{path}: --imu {selection.imu}: an imucal session or CSV "
                              "holds one IMU")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # also what other readers check; the ground truth only counted (has_truth, its
            # channel's messages, lost_messages), its values never decoded (T7-8, 56 B a sample)
            session = read_session(path, check_blocks=True, truth=False)
        # a sensor that stopped measuring part-way: its samples left out as the loader leaves
        # them out (counted as dropped), said in "notes" (finding T11-6)
        session, dead = drop_dead_stretches(session)
        if dead:
            session = replace(session, notes=[*session.notes, *dead])
        if session.samples == 0:
            info = _session_info(path, session)
            # the same keys as a session with samples (docs/conventions.md §3), all empty
            info.update(samples=0, duration_s=0.0, rate_hz=None,
                        nominal_rate_hz=session.config.rate_hz, dropped=session.dropped,
                        lost_before=session.lost_before, lost_after=session.lost_after,
                        gap_count=0,
                        gaps=[], gaps_truncated=False, restart_count=0, restarts=[],
                        source=session.config.source,
                        temperature_c=None,
                        saturated_samples=0, repeated_samples=0,
                        repeated_samples_expected=0.0, possibly_clipped=False,
                        clipping_warning=None)
            return info
        info = _session_info(path, session)
        # the host's log times let go when the time base does not join runs on them: info's
        # peak is the read's, not the read's plus the decoded samples beside them (T7-8)
        session = _lean(session)
        release()
        tb = session_timebase(session)  # then the device times too are let go (8 B a sample)
        session = replace(session, device_time_us=np.empty(0, session.device_time_us.dtype))
        release()
        _add_counts(info, session, tb)  # from the counts: no float arrays of the samples
        if tb.note:  # a clock that stood still or stepped coarsely: what was seen, what done
            info["notes"] = [*info.get("notes", []), tb.note]
        return info
    else:
        data = load_imu(path, units, selection)
        # a CSV cut short while being written (its last row dropped): said as a flight log's
        # damage is (docs/conventions.md §3.7), its warning also in "warnings"
        # (and a temperature outside the chip's operating range: a warning, no truncation)
        from imucal.io.imu_csv import truncation_warnings

        cut = truncation_warnings(data.load_warnings)
        info = {"file": str(path), "format": "contract CSV", "file_bytes": path.stat().st_size,
                "truncated": bool(cut), "truncation": "; ".join(cut), "config": None,
                "channels": [], "has_truth": False, "poses": 0, "lost_messages": {},
                "warnings": list(data.load_warnings), "csv_notes": list(data.notes)}
    _add_data(info, data)
    return info


def describe_session(path: str | Path, data: ImuData, session: Session) -> dict:
    """:func:`describe` of a session already read (``data``: its samples), without reading the
    file again."""
    info = _session_info(Path(path), session)
    _add_data(info, data)
    return info


class _Scaled:
    """Rows of three columns of a session's raw counts from ``first``, times ``scale``, made
    when indexed (``x[a:b]`` or ``x[a:b, k]``): the values :func:`from_session` would hold
    (each its count's times the sensitivity), without the recording's float array."""

    def __init__(self, raw: np.ndarray, first: int, scale: float) -> None:
        self.raw, self.first, self.scale = raw, first, scale

    def __len__(self) -> int:
        return len(self.raw)

    def __getitem__(self, key):
        if isinstance(key, tuple):
            rows, k = key
            return self.raw[rows, self.first + k] * self.scale
        return self.raw[key, self.first:self.first + 3] * self.scale


def _add_counts(info: dict, session: Session, tb) -> None:
    """:func:`_add_data` of the session's data (:func:`from_session` with the time base
    ``tb``) — the same keys and values — from its counts: the temperatures decoded (8 B per
    sample), the saturated rows counted and the clipping looked for a block at a time, so
    info's peak is the read's, not the read's plus 70 B per sample of decoded arrays."""
    from imucal import mpu6050
    from imucal.algo.hidden_clipping import hidden_clipping
    from imucal.io.imu_data import gaps_from_counter, temperature_values

    cfg, raw = session.config, session.raw
    gaps = gaps_from_counter(session.unwrapped_counter())
    rate = 1.0 / tb.period_s if tb.period_s and np.isfinite(tb.period_s) else cfg.rate_hz
    temp: np.ndarray | None = temperature_values(raw)
    if without_temperature(session.metadata):
        temp = None
    saturated = 0
    step = 1 << 16
    for a in range(0, len(raw), step):
        block = raw[a:a + step][:, [0, 1, 2, 4, 5, 6]]
        saturated += int(((block == 32767) | (block == -32768)).any(axis=1).sum())
    lite = ImuData(t=tb.t, accel=np.empty((0, 3)), gyro=np.empty((0, 3)), temp=temp,
                   rate_hz=float(rate), source=cfg.source,
                   name=session.path.name if session.path else "", gaps=gaps,
                   lost_before=session.lost_before, lost_after=session.lost_after, config=cfg,
                   restarts=np.asarray(session.restarts, np.int64))
    check = None
    if cfg.dlpf_cfg >= 0 and cfg.accel_range_g:  # as clipping_check (ranges, DLPF known)
        check = hidden_clipping(cast(np.ndarray, _Scaled(raw, 0, cfg.accel_scale)),
                                cast(np.ndarray, _Scaled(raw, 4, cfg.gyro_scale)),
                                float(rate), cfg.accel_range_g, cfg.gyro_range_dps or None,
                                mpu6050.G0)
    from imucal.io.load import repeated_samples

    repeats = repeated_samples(raw[:, 0:3], raw[:, 4:7])  # the counts': the same repeats
    _add_data(info, lite, saturated, check, repeats)


def _lean(session: Session) -> Session:
    """The session without what :func:`_add_data` does not read: its ground truth, and its
    host log times unless the device restarted (the runs are joined on them)."""
    return replace(session, truth=None, log_time_ns=session.log_time_ns if session.restarts
                   else np.empty(0, session.log_time_ns.dtype))


def _session_info(path: Path, session: Session) -> dict:
    return {
        "file": str(path),
        "format": "imucal session (MCAP)",
        "file_bytes": session.file_bytes,
        "compression": session.compression,
        "layout": session.layout,
        "truncated": session.truncated,
        "recovered_bytes": session.recovered_bytes,
        "truncation": truncation_reason(session),
        "config": asdict(session.config),
        "channels": session.channels,
        "has_truth": session.truth is not None or session.truth_left_out,
        "truth_params": bool(session.truth_params),
        "poses": len(session.poses),
        "verified": session.config.source != "serial-text",
        # text lines carry no CRC: only their form and range were checked at capture
        "imported": session.metadata.get("imucal.import"),
        "repaired": session.metadata.get(REPAIR_METADATA),
        "lost_messages": dict(session.lost_messages),
        "notes": list(session.notes),
    }


LISTED_GAPS = 100
"""``gaps`` lists the first this many gaps (``gap_count`` counts them all, ``gaps_truncated``
says whether the list stops short); ``restarts`` the first this many restarts of the device
(``restart_count`` counts them all)."""


def _add_data(info: dict, data: ImuData, saturated: int | None = None,
              check=None, repeats=None) -> None:
    """``data``'s keys of info; ``saturated``, ``check`` and ``repeats`` (its saturated rows,
    its :func:`~imucal.analysis.saturation.clipping_check` and its
    :func:`~imucal.io.load.repeated_samples`, when counted already from the counts:
    :func:`_add_counts`)."""
    from imucal.io.load import repeated_samples

    if saturated is None:
        saturated = int(data.saturated.any(axis=1).sum()) if data.saturated is not None else 0
    if repeats is None:
        repeats = repeated_samples(data.accel, data.gyro)
    info.update(
        samples=data.n,
        duration_s=data.duration_s,
        rate_hz=data.rate_hz if math.isfinite(data.rate_hz) and data.rate_hz > 0 else None,
        nominal_rate_hz=data.config.rate_hz if data.config else None,
        dropped=data.dropped,
        lost_before=data.lost_before,
        lost_after=data.lost_after,
        gap_count=int(len(data.gaps)),
        gaps=[{"index": int(i), "t": float(data.t[i]), "missing": int(m)}
              for i, m in data.gaps[:LISTED_GAPS]],
        gaps_truncated=len(data.gaps) > LISTED_GAPS,
        restart_count=int(len(data.restarts)),
        restarts=[{"index": int(i), "t": float(data.t[i]), "gap_s": float(data.t[i] - data.t[i - 1])}
                  for i in data.restarts[:LISTED_GAPS]],
        source=data.source,
        temperature_c=None if data.temp is None else
        {"min": float(np.min(data.temp)), "max": float(np.max(data.temp)),
         "mean": float(np.mean(data.temp))},
        saturated_samples=saturated,
        repeated_samples=repeats.samples,
        repeated_samples_expected=round(repeats.expected, 1),
    )
    # a DLPF's output can hide clipping before it (docs/conventions.md, "Saturation")
    from imucal.analysis.saturation import hidden_clipping_warning

    clipped = hidden_clipping_warning(data, check) if check is not None else \
        hidden_clipping_warning(data) if data.accel.size else None
    info.update(possibly_clipped=clipped is not None, clipping_warning=clipped)
