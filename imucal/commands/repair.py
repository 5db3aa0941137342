"""`imucal repair`: rewrite a session whose writer died (no summary, cut-short chunk) or whose
file was damaged (flipped bits): every undamaged chunk is kept, each one CRC-checked."""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from imucal.commands.common import LayoutOption, status_console
from imucal.errors import ImucalError
from imucal.session.compression import Layout
from imucal.session.schema import ROS_IMU_TOPIC


def repair_cmd(
    broken: Annotated[Path, typer.Argument(help="The damaged or unfinished session .mcap.",
                                           show_default=False)],
    output: Annotated[Path, typer.Option("-o", "--output", help="Where to write the complete "
                                         "session (never over the input).", show_default=False)],
    force: Annotated[bool, typer.Option(
        "--force", help="Replace an existing file at -o (the old file stays until the new "
        "one is complete).")] = False,
    layout: LayoutOption = Layout.BLOCKS,
    ros_imu: Annotated[bool | None, typer.Option(
        "--ros-imu/--no-ros-imu", help="Write (or leave out) the per-sample sensor_msgs/Imu "
        "on /imu/data in the copy; by default it is written when the input has it, "
        "regenerated from the raw counts for every recovered sample.",
        show_default=False)] = None,
) -> None:
    """Recover a session cut short by a crash, power loss or an unplugged cable, or damaged on
    disk.

    Every complete chunk whose CRC checks out is kept — also those after a damaged one — and
    written as a complete, indexed file; a damaged chunk is left out (its samples show as
    dropped: the repaired file records what was lost, and `imucal info` shows it). The copy is
    written in the block layout unless --layout samples (a complete session is converted).
    A session recorded with --ros-imu keeps its /imu/data channel (made again from the raw
    counts, so every recovered sample has it)."""
    from imucal.io.output import atomic_output, check_outputs, refuse_existing
    from imucal.session.reader import read_session, truncation_reason
    from imucal.session.writer import write_session

    check_outputs({"-o": output}, [broken], sessions=True)
    refuse_existing("-o", output, force)
    refuse_what_repair_does_not_take(broken)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        session = read_session(broken, check_blocks=True,  # a damaged checksum is fixed too
                               restore_metadata=True)
    if session.truncated and session.samples == 0:
        from imucal.io.load import no_samples_reason

        raise ImucalError(no_samples_reason(
            session, broken, "so there is nothing to repair (nothing was written)"))
    had_ros_imu = any(c.get("topic") == ROS_IMU_TOPIC for c in session.channels)
    with_ros_imu = had_ros_imu if ros_imu is None else ros_imu
    with atomic_output(output, replace=force) as tmp:  # another run's -o kept (T8-19)
        write_session(tmp, session, ros_imu=with_ros_imu,
                      extra_metadata=repair_metadata(session, broken.name,
                                                     ros_imu=with_ros_imu),
                      layout=Layout(layout).value)
    name, out = escape(broken.name), escape(str(output))
    say = status_console(output)
    ros_words = ("" if with_ros_imu == had_ros_imu else
                 f"; {'with' if with_ros_imu else 'without'} /imu/data (sensor_msgs/Imu)")
    if with_ros_imu and had_ros_imu and session.truncated:
        ros_words = "; /imu/data written again for every recovered sample"
    if session.truncated:
        from imucal.session.reader import describe_lost

        problem = escape(truncation_reason(session))
        lost = describe_lost({k: v for k, v in session.lost_messages.items()
                              if not (with_ros_imu and k == ROS_IMU_TOPIC)})
        say.print(
            f"[yellow]repaired[/] {name}: {problem}. Recovered {session.samples:,} "
            f"samples ({session.recovered_bytes:,} of {session.file_bytes:,} bytes)"
            f"{'; lost ' + escape(lost) + ' (recorded in the copy)' if lost else ''}"
            f"{ros_words}; wrote {out}")
    else:
        say.print(f"[green]{name} was complete[/]; wrote the same session to {out} "
                  f"({session.samples:,} samples, {Layout(layout).value} layout{ros_words})")


def refuse_what_repair_does_not_take(path: Path) -> None:
    """Repair rewrites a damaged session .mcap: anything else gets a one-line error that says
    what the file is and what to do with it (before it is read)."""
    from imucal.io.load import is_session_file
    from imucal.io.output import csv_table_kind
    from imucal.logs import log_kind

    if not path.exists() or (path.is_dir() and log_kind(path) is None):
        return  # the session reader names these
    from imucal.logs.rosbag import mcap_library

    kind = log_kind(path)
    if kind is not None and not (kind == "rosbag" and is_session_file(path) and
                                 mcap_library(path).startswith("imucal")):
        # a ROS 2 MCAP bag too, whole or cut short (T11-1): every command reads it
        what = {"ulog": "a PX4 ULog", "dataflash": "an ArduPilot DataFlash log",
                "rosbag": "a ROS bag"}[kind]
        raise ImucalError(
            f"{path} is {what}: flight logs need no repair (every command reads a damaged "
            f"log as far as it is sound and says what it skipped); `imucal import {path} "
            "-o SESSION.mcap` makes a session of it")
    if is_session_file(path):
        return
    if csv_table_kind(path) is not None or path.suffix.lower() == ".csv":
        raise ImucalError(f"{path} is a CSV: imucal repair rewrites a damaged session "
                          ".mcap; a CSV is read as it is (fix or remove a bad row by hand)")
    if path.is_file() and path.stat().st_size == 0:
        return  # the session reader names an empty file, as every reader does
    raise ImucalError(f"{path}: not an MCAP session (neither its first nor its last bytes "
                      "are MCAP's magic): imucal repair rewrites a damaged session .mcap, and "
                      "this file is not one")


def repair_metadata(session, name: str, ros_imu: bool = False) -> dict[str, dict[str, str]]:
    """The metadata records the repaired copy carries besides the configuration and truth: the
    input's others (a flight log's ``imucal.import`` …; the writer writes the copy's own
    ``imucal.counter``) and, for a damaged or unfinished input,
    ``imucal.repair``: what was wrong and how many samples are missing, so the complete copy
    still counts them as dropped (the ones before the first and after the last sample, which
    its counter cannot show) — docs/session-format.md. With ``ros_imu`` the copy writes
    /imu/data again for every recovered sample, so the input's lost /imu/data messages are
    not lost in the copy (those of lost samples are counted as samples)."""
    from imucal import __version__
    from imucal.session import schema as ss
    from imucal.session.reader import truncation_reason

    out = {k: v for k, v in session.metadata.items()
           if k not in (ss.CONFIG_METADATA, ss.TRUTH_METADATA, ss.COUNTER_METADATA)}
    if session.truncated:
        out[ss.REPAIR_METADATA] = {
            "file": name, "problem": truncation_reason(session),
            "samples": str(session.samples), "dropped": str(session.dropped),
            "lost_before": str(session.lost_before), "lost_after": str(session.lost_after),
            "recovered_bytes": str(session.recovered_bytes),
            "file_bytes": str(session.file_bytes),
            "lost_messages": json.dumps({k: v for k, v in session.lost_messages.items()
                                         if not (ros_imu and k == ss.ROS_IMU_TOPIC)}),
            "by": f"imucal {__version__}"}
    return out


def register(app) -> None:
    app.command("repair")(repair_cmd)
