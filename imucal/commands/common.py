"""Pieces every command shares: input options, output helpers, one-line errors."""

from __future__ import annotations

import contextlib
import json
import math
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
import typer
from rich.console import Console
from rich.markup import escape

from imucal.io.imu_csv import DEFAULT_CSV_UNITS
from imucal.io.imu_csv import AccelUnit as AccelUnitName
from imucal.io.imu_csv import GyroUnit as GyroUnitName
from imucal.session.compression import Compression, Layout

if TYPE_CHECKING:
    from rich.text import Text

    from imucal.io.imu_data import ImuData
    from imucal.session.model import Session

class _DegradingConsole(Console):
    """Rich's console writing, on a stream whose encoding lacks a character (an ISO-8859-1
    locale, ``PYTHONIOENCODING=cp1252``), its ASCII fallback (imucal/console_text.py) before
    the text is laid out, so the tables keep their columns: "m/s^2/sqrt Hz" for "m/s²/√Hz"."""

    def render_str(self, text: str, **kwargs: Any) -> Text:
        enc = self.encoding
        if not enc.startswith("utf"):
            from imucal.console_text import degrade

            text = degrade(text, enc)
        return super().render_str(text, **kwargs)


class _Console(_DegradingConsole):
    """Rich's console, but a closed stdout pipe (`imucal info X | head -1`) goes to the error
    boundary as every other closed pipe does (imucal/cli.py: quiet, exit code 141), where Rich
    would end the process with exit code 1 of its own."""

    def on_broken_pipe(self) -> None:
        from imucal.errors import OutputPipeClosed

        raise OutputPipeClosed()


console = _Console(highlight=False, soft_wrap=True)
err_console = _DegradingConsole(stderr=True, highlight=False)


def progress_shown() -> bool:
    """Whether a progress display is drawn: on standard error, and only when it is a terminal.
    Rich's display, on a stream that is not one, still writes a line break when it stops (a
    long `simulate` piped began its stdout with "\n", session 5 N6); stdout holds results only."""
    return err_console.is_terminal


def status_console(*outputs: Path | str | None) -> Console:
    """Where a command prints what it wrote: standard error when one of its outputs is the
    standard output (`-o /dev/stdout | mcap info -`), whose bytes are then the output's alone;
    else :data:`console`."""
    from imucal.io.output import is_own_stdout

    return err_console if any(o is not None and is_own_stdout(o) for o in outputs) else console

InputPath = Annotated[
    Path,
    typer.Argument(
        help="A session .mcap (from `imucal capture` or `imucal simulate`), a flight log (PX4 "
        ".ulg, ArduPilot .bin, a ROS 2 bag folder or .mcap with sensor_msgs/Imu; --imu/--topic "
        "pick its IMU) or a contract CSV (header t,ax,ay,az,gx,gy,gz[,temp]; SI units unless "
        "--accel-unit/--gyro-unit say otherwise).",
        show_default=False,
    ),
]
AccelUnit = Annotated[
    AccelUnitName, typer.Option("--accel-unit", help="CSV accelerometer unit: m/s², g or counts.",
                                rich_help_panel="CSV input")
]
GyroUnit = Annotated[
    GyroUnitName, typer.Option("--gyro-unit", help="CSV gyro unit: rad/s, deg/s or counts.",
                               rich_help_panel="CSV input")
]
AccelRange = Annotated[
    int, typer.Option("--accel-range", help="Full-scale range (g) for --accel-unit counts: "
                      "2, 4, 8 or 16.", rich_help_panel="CSV input")
]
GyroRange = Annotated[
    int, typer.Option("--gyro-range", help="Full-scale range (deg/s) for --gyro-unit counts: "
                      "250, 500, 1000 or 2000.", rich_help_panel="CSV input")
]
ImuInstance = Annotated[
    int | None, typer.Option("--imu", help="Flight logs: the IMU instance to read (PX4 "
                             "multi_id, ArduPilot IMU number, the n-th ROS Imu topic); default: "
                             "the highest-rate source with accelerometer and gyro.",
                             rich_help_panel="Flight logs", show_default=False)
]
LogTopic = Annotated[
    str | None, typer.Option("--topic", help="Flight logs: the topic / message to read "
                             "(sensor_combined, sensor_accel, sensor_accel_fifo, IMU, ACC, ISBH, "
                             "a ROS topic such as /imu/data).", rich_help_panel="Flight logs",
                             show_default=False)
]
CalibrationPath = Annotated[
    Path | None,
    typer.Option("--calibration", help="Apply this calibration file (from `imucal calibrate -o` "
                 "or `imucal tempcal -o`) to the samples first; its temperature model, if any, "
                 "per sample from the sample's temperature.", show_default=False),
]
RosImuFlag = Annotated[
    bool, typer.Option("--ros-imu", help="Also write every sample as a standard "
                       "sensor_msgs/msg/Imu in SI on /imu/data, for ROS tools (Kalibr, "
                       "allan_variance_ros, ros2 bag); its header.stamp is the sample's fitted "
                       "instant (`imucal export`'s t) on the host's clock, without the link's "
                       "jitter; written when the recording ends.")
]
JsonFlag = Annotated[
    bool, typer.Option("--json", help="Print exactly one JSON object on stdout, nothing else.")
]
OutputForce = Annotated[
    bool, typer.Option("--force", help="Replace an existing output file that imucal did not "
                       "write (a recording is never replaced).")
]
"""--force of the analysis commands' outputs (imucal.io.output.check_outputs)."""


ACCEL_UNIT = AccelUnitName(DEFAULT_CSV_UNITS.accel_unit)
GYRO_UNIT = GyroUnitName(DEFAULT_CSV_UNITS.gyro_unit)
ACCEL_RANGE = DEFAULT_CSV_UNITS.accel_range
GYRO_RANGE = DEFAULT_CSV_UNITS.gyro_range
"""The CSV unit options' defaults (those of the library, :data:`DEFAULT_CSV_UNITS`)."""


def load_input(path: Path, accel_unit: str = ACCEL_UNIT, gyro_unit: str = GYRO_UNIT,
               accel_range: int = ACCEL_RANGE, gyro_range: int = GYRO_RANGE,
               calibration: Path | None = None, imu: int | None = None,
               topic: str | None = None, truth: bool = True) -> ImuData:
    """Load a session, flight log or contract CSV with the shared unit and source options (and
    calibration); a flight log's damage (truncation, corrupt parts) is printed as warnings.
    ``truth=False``: a command that never looks at a simulated session's ground truth lets it
    go with the session (56 B per sample; issue 19 item 5)."""
    data = load_input_and_session(path, accel_unit, gyro_unit, accel_range, gyro_range,
                                  calibration, imu, topic, truth=truth)[0]
    if not truth and data.truth_q is not None:  # (a flight log's)
        from dataclasses import replace

        data = replace(data, truth_q=None, truth_omega=None)
    return data


def load_input_and_session(path: Path, accel_unit: str = ACCEL_UNIT, gyro_unit: str = GYRO_UNIT,
                           accel_range: int = ACCEL_RANGE, gyro_range: int = GYRO_RANGE,
                           calibration: Path | None = None, imu: int | None = None,
                           topic: str | None = None, truth: bool = True,
                           ) -> tuple[ImuData, Session | None]:
    """:func:`load_input`, and the session the data came from (None unless a session file);
    ``truth=False``: without a simulated session's ground truth (neither holds it)."""
    from imucal.io.imu_csv import CsvUnits
    from imucal.io.load import load_imu_and_session
    from imucal.logs.common import SourceSelection

    data, session = load_imu_and_session(
        path, CsvUnits(accel_unit, gyro_unit, accel_range, gyro_range),
        SourceSelection(imu=imu, topic=topic), truth=truth)
    if data.log_info is not None:  # a flight log's damage, named like a session's
        data.load_warnings[:0] = [f"{path.name}: {note}" for note in data.log_info["warnings"]]
    cal = None
    if calibration is not None:
        from imucal.io.calibration_file import read_calibration, temperature_warning

        cal = read_calibration(calibration)
        w = temperature_warning(data, cal)
        if w:
            data.load_warnings.append(w)
    for note in data.load_warnings:  # damage (already prefixed with the file's name), the
        warn(note)                   # calibration used outside its temperatures
    if cal is not None:
        from imucal.io.calibration_file import apply_calibration

        return apply_calibration(data, cal), session
    return data, session


@contextlib.contextmanager
def naming_input(data: ImuData) -> Iterator[None]:
    """Within: a refusal of the analysis that does not name the input yet gets it first (every
    error names the input it is about, docs/conventions.md §3)."""
    from imucal.errors import ImucalError

    try:
        yield
    except ImucalError as exc:
        if data.shown and not str(exc).startswith(data.shown):
            raise ImucalError(f"{data.shown}: {exc}") from None
        raise


def with_load_warnings(obj: dict, data: ImuData | None) -> dict:
    """``obj`` with the input's warnings (a truncated or damaged session or log, a calibration
    used outside its temperatures; ``data`` None: none) first in its "warnings" list, which it
    then always has: what stderr said, for --json readers too; and with ``log_source``, the
    flight-log source read (null for a session or a CSV): :func:`with_log_source`."""
    loaded = data.load_warnings if data is not None else []
    return {**with_log_source(obj, data), "warnings": [*loaded, *obj.get("warnings", [])]}


def with_log_source(obj: dict, data: ImuData | None) -> dict:
    """``obj`` with ``log_source``: which source (and instance) of a flight log the figures
    are of, as `info` and `import` word it (``ArduPilot DataFlash:IMU2[1]``; null for a
    session or a CSV; docs/flight-logs.md, "Sources and the choice among them")."""
    from imucal.logs.common import log_source

    return {**obj, "log_source": log_source(data)}


def log_source_line(data: ImuData | None) -> str | None:
    """The human output's line naming the flight-log source read (``  source: PX4
    ULog:sensor_combined (the log holds 4 IMU sources: …)``), None for a session or a CSV:
    the same words as `info`'s ``source`` row, printed by every command that reads a log."""
    from imucal.logs.common import log_source

    src = log_source(data)
    if src is None or data is None:
        return None
    held = len((data.log_info or {}).get("sources") or [])
    more = (f" (the log holds {held} IMU sources: `imucal info {data.name}` lists them, "
            "--topic / --imu choose one)" if held > 1 else "")
    return f"  source: {src}{more}"


def print_log_source(data: ImuData | None) -> None:
    """Print :func:`log_source_line` when the input is a flight log."""
    line = log_source_line(data)
    if line is not None:
        console.print(escape(line))


def print_json(obj) -> None:
    """One JSON object on stdout (numpy values converted; NaN → null)."""
    sys.stdout.write(json.dumps(_plain(obj), allow_nan=False) + "\n")


def _plain(v):
    if isinstance(v, float):  # (np.float64 too) first: most of a JSON document's values
        return float(v) if math.isfinite(v) else None
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, Path):
        return str(v)
    return v


def duration_text(seconds: float) -> str:
    """A recording's length as a person reads it: seconds below a minute ("3.9 s"), minutes
    below an hour ("12.5 min"), hours above ("2.50 h"); a 4 s log is not "0.00 h"."""
    if seconds < 60:
        return f"{seconds:.1f} s"
    if seconds < 3600:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.2f} h"


def warn(message: str) -> None:
    err_console.print(f"[yellow]warning:[/] {escape(str(message))}", soft_wrap=True)


LOG_REFERENCE = "log"
"""``--reference log``: the flight log's own attitude estimate (ImuData.log_reference_q)."""


def load_reference(data: ImuData, reference: Path | None):
    """Ground truth on the data's samples: a reference CSV (t, qw, qx, qy, qz) when given,
    the flight log's own attitude for ``--reference log``, else the session's own truth
    (simulated sessions), else None."""
    from imucal.analysis.fuse import reference_on
    from imucal.io.imu_csv import read_reference_csv

    if reference is not None and str(reference) == LOG_REFERENCE:
        if data.log_reference_q is None:
            from imucal.errors import ImucalError

            raise ImucalError(f"{data.shown}: --reference log needs a flight log with its own "
                              "attitude estimate (PX4 vehicle_attitude, ArduPilot ATT/AHR2, a ROS "
                              "Imu orientation); this input has none")
        _coverage(data, data.log_reference_q, f"{data.shown}'s own attitude")
        return data.log_reference_q
    if reference is None:
        q = reference_on(data)
        if q is not None:  # a damaged session may have lost some of its truth
            _coverage(data, q, f"{data.shown}'s ground truth")
        return q
    import warnings

    with warnings.catch_warnings(record=True) as caught:  # a reference cut short: its last
        warnings.simplefilter("always")                   # row dropped, said once, in --json too
        t_ref, q_ref = read_reference_csv(reference)
    from imucal.errors import reissue_developer_warnings

    for w in reissue_developer_warnings(caught):
        warn(str(w.message))
        data.load_warnings.append(str(w.message))
    clock: list[str] = []
    q = reference_on(data, t_ref, q_ref, str(reference), clock)  # as the user named it
    for m in clock:  # which clock its t was read on, when the input's own clock is not 0
        warn(m)
        data.load_warnings.append(m)
    _coverage(data, q, str(reference), bool(np.isnan(q_ref).any()))
    _vertical(data, q, str(reference))
    return q


def _vertical(data: ImuData, q: np.ndarray, name: str, **attitude: Any) -> None:
    """A reference CSV whose vertical contradicts the accelerometer's — at the rests, or
    low-passed over the whole recording: refused when another common convention fits
    (scalar last, NED, FRD …), else warned (stderr and the --json "warnings"), as is an
    FRD → NED x-flip and a reference that could not be checked at all;
    imucal/analysis/reference_check.py. ``attitude``: the limit and question of an attitude
    CSV (:func:`check_attitude_vertical`), checked at the rests only."""
    from imucal.analysis.fuse import quasi_static
    from imucal.analysis.reference_check import check_reference, check_reference_vertical

    rest = quasi_static(data)
    if attitude:
        w = check_reference_vertical(data.accel, q, rest, float(rest.sum()) / data.rate_hz,
                                     name, **attitude)
    else:
        w = check_reference(data.accel, q, rest, data.rate_hz, name, data.gyro, data.t)
    if w:
        warn(w)
        data.load_warnings.append(w)


def check_attitude_vertical(data: ImuData, q: np.ndarray, name: str) -> None:
    """``report --attitude``: the reference's gravity-at-rest check (docs/conventions.md §3.2)
    for an attitude CSV shown as this recording's, warned from a closer angle (session 6
    T6-9; imucal/analysis/reference_check.py ATTITUDE_DISAGREE_DEG). ``data``: the samples
    the attitude was fused from (calibrated when the report applies a calibration)."""
    from imucal.analysis.reference_check import ATTITUDE_DISAGREE_DEG

    _vertical(data, q, name, limit_deg=ATTITUDE_DISAGREE_DEG,
              doubt=f"an attitude of another recording (or fused with another calibration, or "
                    f"by --method gyro, which drifts)? Write it with `imucal fuse {data.shown} "
                    f"-o {name}`")


def _coverage(data: ImuData, q, name: str, unknown_rows: bool = False) -> None:
    """A reference covering little of the session (or, ``unknown_rows``, missing any of it):
    warned (stderr, and the --json "warnings" through the input's warnings); covering none:
    refused."""
    from imucal.analysis.fuse import reference_coverage_warning

    w = reference_coverage_warning(data, q, name, unknown_rows)
    if w:
        warn(w)
        data.load_warnings.append(w)


CompressionOption = Annotated[Compression | None, typer.Option(
    help="Chunk compression of the session file (default: lz4, the fastest to load; zstd "
    "makes a block-layout file about 15 % smaller).", show_default=False)]
LayoutOption = Annotated[Layout, typer.Option(
    help="How the session stores its samples: blocks (a message per chunk holding each field "
    "as an array, 0.55–0.76× the size of the decoded arrays) or samples (a /imu/raw message "
    "per sample, e.g. to plot its fields in Foxglove; --ros-imu adds per-sample /imu/data to "
    "either). docs/session-format.md.")]
