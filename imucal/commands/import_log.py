"""`imucal import`: a flight log (PX4 ULog, ArduPilot DataFlash, ROS 2 bag) as an imucal session."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from imucal.commands.common import (
    CompressionOption,
    ImuInstance,
    JsonFlag,
    LayoutOption,
    LogTopic,
    RosImuFlag,
    load_input,
    print_json,
    status_console,
    warn,
)
from imucal.errors import ImucalError
from imucal.session.compression import Layout, mcap_compression

LogPath = Annotated[
    Path,
    typer.Argument(
        help="The flight log to import: a PX4 .ulg, an ArduPilot .bin, or a ROS 2 bag (its "
        "folder, or its .mcap / .db3) or ROS 1 .bag with sensor_msgs/Imu; --imu/--topic pick its "
        "IMU source (`imucal info LOG` lists them). Sessions and CSVs need no import: every "
        "command reads them directly.",
        show_default=False,
    ),
]


def import_cmd(
    log: LogPath,
    output: Annotated[Path, typer.Option("-o", "--output", help="Session file to write (.mcap).",
                                         show_default=False)],
    imu: ImuInstance = None,
    topic: LogTopic = None,
    ros_imu: RosImuFlag = False,
    compression: CompressionOption = None,
    layout: LayoutOption = Layout.BLOCKS,
    json_out: JsonFlag = False,
    force: Annotated[bool, typer.Option(
        "--force", help="Replace an existing session at -o (the old file stays until the new "
        "one is complete).")] = False,
) -> None:
    """Write a flight log's IMU source as an imucal session, with where it came from.

    The session records the log's board, software, sensor ids, logged rates and the relevant
    parameters (metadata record imucal.import); the samples are in imucal's sensor frame
    (FRD logs converted as x, −y, −z), stored as counts at the finest MPU-6050 ranges that hold
    them (the largest rounding error is printed). --ros-imu adds the standard
    sensor_msgs/msg/Imu channel /imu/data for ROS tools."""
    from imucal.io.output import atomic_output, check_outputs, refuse_existing
    from imucal.logs.import_session import changes_text, import_log

    # before the log is read: the error is the only line
    check_outputs({"-o": output}, [log], sessions=True, json=json_out)
    refuse_existing("-o", output, force)
    data = load_input(log, imu=imu, topic=topic)
    if data.log_info is None:
        raise ImucalError(f"{log} is not a flight log (.ulg, .bin, ROS 2 bag): sessions and "
                          "CSVs are read directly by every command")
    with atomic_output(output, replace=force) as tmp:  # another run's -o kept (T8-19)
        res = import_log(data, tmp, ros_imu=ros_imu,
                         compression=mcap_compression(compression), layout=Layout(layout).value,
                         source_file=log.name)
    obj = {"output": str(output), "samples": res.samples, "source": res.source,
           "accel_range_g": res.accel_range_g, "gyro_range_dps": res.gyro_range_dps,
           "max_error_accel_mps2": res.max_error_accel_mps2,
           "max_error_gyro_rads": res.max_error_gyro_rads, "ros_imu": ros_imu,
           "metadata": res.metadata, "warnings": res.warnings}
    for w in res.warnings:
        warn(f"{log.name}: {w}")
    if json_out:
        print_json(obj)
        return
    status_console(output).print(
        f"[green]wrote[/] {output}: {res.samples:,} samples of {res.source} "
        f"(±{res.accel_range_g} g, ±{res.gyro_range_dps} deg/s counts; "
        f"{changes_text(res.rounding, res.clamp, '.2g', 'rounding ≤ ')})"
        + (", with /imu/data" if ros_imu else ""))


def register(app) -> None:
    app.command("import")(import_cmd)
