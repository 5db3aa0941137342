"""`imucal export`: a session as the contract CSV (and its ground truth as a reference CSV)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import numpy as np
import typer
from rich.markup import escape

from imucal.commands.common import (
    ACCEL_RANGE,
    ACCEL_UNIT,
    GYRO_RANGE,
    GYRO_UNIT,
    AccelRange,
    AccelUnit,
    CalibrationPath,
    GyroRange,
    GyroUnit,
    ImuInstance,
    InputPath,
    LogTopic,
    OutputForce,
    load_input,
    status_console,
    warn,
)
from imucal.errors import ImucalError

if TYPE_CHECKING:
    from imucal.session.model import SensorConfig


def export_cmd(
    session: InputPath,
    output: Annotated[Path, typer.Option("-o", "--output", help="CSV to write: t, ax, ay, az, "
                                         "gx, gy, gz, temp (s, m/s², rad/s, °C).",
                                         show_default=False)],
    reference: Annotated[Path | None, typer.Option(
        "--reference", help="Also write the reference attitude (t, qw, qx, qy, qz) to this CSV "
        "file: a simulated session's ground truth, or a flight log's own attitude estimate "
        "(what fuse/report call --reference log).", show_default=False)] = None,
    accel_unit: AccelUnit = ACCEL_UNIT,
    gyro_unit: GyroUnit = GYRO_UNIT,
    accel_range: AccelRange = ACCEL_RANGE,
    gyro_range: GyroRange = GYRO_RANGE,
    imu: ImuInstance = None,
    topic: LogTopic = None,
    calibration: CalibrationPath = None,
    frame: Annotated[str, typer.Option(
        help="sensor (imucal's frame, the contract) or log: a PX4/ArduPilot log's own FRD "
        "frame (also of a session imported from one), for tools of the flight stack; its "
        "axis columns are ax_frd … gz_frd.")] = "sensor",
    force: OutputForce = False,
) -> None:
    """Write a session's samples as a contract CSV in SI units.

    Values are at the nominal sensitivities of the configured ranges, or corrected with
    --calibration (its temperature model, if any, per sample from the sample's temperature).
    Time t is in seconds from the first sample, from the device's sample counter (jitter
    removed); dropped samples leave gaps in t."""
    from imucal.io.imu_csv import write_imu_csv, write_reference_csv
    from imucal.io.output import ATTITUDE_CSV, SAMPLES_CSV, atomic_output, check_outputs

    if frame not in ("sensor", "log"):  # before the input is read: the error is the only line
        raise ImucalError(f"--frame {frame!r}: give sensor or log")
    if reference is not None and str(reference) == "log":
        raise ImucalError(
            "--reference log is the log's own attitude in fuse/report; export writes the "
            "reference to a file: give a file name such as ref.csv")
    check_outputs({"-o": output, "--reference": reference}, {"": session, "--calibration": calibration},
                  writes={"-o": SAMPLES_CSV, "--reference": ATTITUDE_CSV}, force=force)
    if calibration is None and reference is None and frame == "sensor":
        from imucal.io.imu_csv import CsvUnits
        from imucal.io.load import load_session_counts
        from imucal.logs.common import SourceSelection

        counts = load_session_counts(session, SourceSelection(imu=imu, topic=topic),
                                     units=CsvUnits(accel_unit, gyro_unit, accel_range,
                                                    gyro_range))
        if counts is not None:  # a session: t and the raw counts only (22 B per sample), each
            # count's text made once and looked up (io.imu_csv.write_session_csv): not the
            # float arrays, the truth or the session's other columns beside the writer, and
            # no numba (issue 19 item 1)
            for note in counts.warnings:
                warn(note)
            _export_session(output, counts.t, counts.raw, counts.config, counts.temperature)
            status_console(output).print(f"[green]wrote[/] {escape(str(output))} "
                                         f"({len(counts.t)} samples)")
            return
    data = load_input(session, accel_unit, gyro_unit, accel_range, gyro_range, calibration,
                      imu=imu, topic=topic, truth=reference is not None)
    if calibration is not None:  # as fuse, drift and preflight warn (session 8 T8-16)
        from imucal.analysis.board_check import other_board_warning

        if w := other_board_warning(data):
            warn(w)
    from dataclasses import replace

    from imucal.logs.common import FRD_TO_SENSOR, converted_from_frd

    truth = data.truth_q if data.truth_q is not None else data.log_reference_q
    if reference is not None and truth is None:
        raise ImucalError(f"{session} has no ground truth or log attitude; drop --reference")
    if frame == "log":
        if not converted_from_frd(data):
            raise ImucalError(
                f"{session}: --frame log writes a PX4/ArduPilot log's FRD frame, and this "
                f"{_input_kind(data)} was recorded in imucal's sensor frame (no other frame to "
                "go back to): drop --frame log")
        data = replace(data, accel=data.accel * FRD_TO_SENSOR, gyro=data.gyro * FRD_TO_SENSOR)
    from imucal.io.output import all_or_none

    with all_or_none():  # -o and --reference renamed into place together, or neither (T12-15)
        with atomic_output(output) as tmp:
            write_imu_csv(tmp, data, frame="frd" if frame == "log" else "sensor")
        msg = f"[green]wrote[/] {escape(str(output))} ({data.n} samples)"
        if reference is not None and truth is not None:
            ok = np.isfinite(truth[:, 0])
            with atomic_output(reference) as tmp:  # sensor → ENU (docs/conventions.md §3.2)
                write_reference_csv(tmp, data.t[ok], truth[ok])
            msg += f" and {escape(str(reference))} ({int(ok.sum())} reference attitudes)"
    from imucal.io.imu_data import time_base_note

    if base := time_base_note(data):  # a CSV on its own clock (T12-14)
        msg += f"\n  note: {escape(base)}"
    status_console(output, reference).print(msg)


def _input_kind(data) -> str:
    if data.log_info is not None:
        return "log"
    return "CSV" if data.source == "csv" else "session"


def _export_session(output: Path, t: np.ndarray, raw: np.ndarray, config: SensorConfig,
                    temp: bool) -> None:
    """The contract CSV of a session's samples at the nominal sensitivities (t, and the raw
    counts converted a block at a time: io.imu_csv.write_session_csv, the bytes of
    write_imu_csv of from_session's data)."""
    from imucal.io.imu_csv import write_session_csv
    from imucal.io.output import atomic_output

    with atomic_output(output) as tmp:
        write_session_csv(tmp, t, raw, config, temp)


def register(app) -> None:
    app.command("export")(export_cmd)
