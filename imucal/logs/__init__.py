"""Flight-log readers: PX4 ULog, ArduPilot DataFlash, ROS 2 bags → ImuData (docs/flight-logs.md).

``log_kind(path)`` says which reader a file needs (by its content, then its name); ``read_log``
reads the selected IMU source into the ImuData every analysis command takes.
"""

from __future__ import annotations

from pathlib import Path

from imucal.logs.common import DEFAULT_SELECTION, LogImu, SourceSelection, to_imu_data

KINDS = ("ulog", "dataflash", "rosbag")


def log_kind(path: Path) -> str | None:
    """"ulog", "dataflash", "rosbag" or None (an imucal session, a CSV, anything else), by the
    file's content (imucal.io.file_magic); its suffix decides only when the content names no
    format (a damaged header, an empty file): a DataFlash log saved as ``.ulg`` is DataFlash, a
    ROS 1 bag or a ``.db3`` saved as ``.dat`` a bag, a CSV or an MCAP saved as ``.ulg``, ``.bin``
    or ``.bag`` is not a flight log (an MCAP holding ROS Imu messages is a bag)."""
    from imucal.io.file_magic import content_kind
    from imucal.logs import rosbag

    if rosbag.is_bag_dir(path):
        return "rosbag"
    if path.is_dir():
        return None
    content = content_kind(path)
    if content in ("ulog", "dataflash"):
        return content
    if content in ("rosbag1", "sqlite"):  # a ROS 1 bag, a ROS 2 bag's .db3, under any name
        return "rosbag"
    suffix = path.suffix.lower()
    if content is None:
        if suffix == ".ulg":
            return "ulog"
        if suffix == ".bin":
            return "dataflash"
        if suffix in (".db3", ".bag"):
            return "rosbag"
    if suffix == ".mcap" or content == "mcap":
        from imucal.session import schema as ss

        topics = rosbag.mcap_imu_topics(path)
        if topics is None:  # no summary (cut short): the channels its data section declares
            topics = rosbag.mcap_stream_topics(path)
            writer = rosbag.mcap_library(path)
            if topics is None and writer and "imucal" not in writer:
                return "rosbag"  # cut before its channels, and not imucal's: a bag (T11-1)
        if topics is not None and topics.get(ss.SAMPLE_TOPIC) != ss.SAMPLE_SCHEMA and \
                topics.get(ss.SAMPLE_BLOCK_TOPIC) not in ss.BLOCK_FIELDS and \
                rosbag.IMU_TYPE in topics.values():
            return "rosbag"
    return None


def read_raw(path: Path, kind: str, selection: SourceSelection = DEFAULT_SELECTION) -> LogImu:
    """The selected source of a log, on the log's own time base."""
    from imucal.logs import dataflash, rosbag, ulog

    if kind == "ulog":
        return ulog.read_ulog(path, selection)
    if kind == "dataflash":
        return dataflash.read_dataflash(path, selection)
    return rosbag.read_bag(path, selection)


def read_log(path: str | Path, selection: SourceSelection = DEFAULT_SELECTION,
             kind: str | None = None):
    """ImuData of a flight log or bag (sensor frame, SI, t from the first sample)."""
    from imucal.errors import ImucalError

    path = Path(path)
    kind = kind or log_kind(path)
    if kind not in KINDS:
        raise ImucalError(f"{path}: not a PX4 ULog, ArduPilot DataFlash log or ROS 2 bag")
    return to_imu_data(read_raw(path, kind, selection), path.name, str(path))


__all__ = ["DEFAULT_SELECTION", "KINDS", "SourceSelection", "log_kind", "read_log", "read_raw"]
