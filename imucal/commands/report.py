"""`imucal report` and `imucal demo`."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.markup import escape

from imucal.analysis.fuse_settings import FuseMethod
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
    console,
    err_console,
    progress_shown,
)
from imucal.errors import ImucalError
from imucal.io.imu_csv import CsvUnits

if TYPE_CHECKING:
    from imucal.analysis.calibrate_settings import CalibrationSettings


def report_cmd(
    session: InputPath,
    output: Annotated[Path, typer.Option("-o", "--output", help="report.html (one file, opens "
                                         "offline) or report.csv (per-sample table).",
                                         show_default=False)],
    calibration: CalibrationPath = None,
    attitude: Annotated[Path | None, typer.Option(
        "--attitude", help="An attitude CSV from `imucal fuse -o` to show.",
        show_default=False)] = None,
    method: Annotated[FuseMethod | None, typer.Option(
        help="Compute attitude with this fuse method (default: complementary, for recordings "
        "that move).", show_default=False)] = None,
    reference: Annotated[Path | None, typer.Option(
        "--reference", help="Ground truth CSV (t, qw, qx, qy, qz), or `log`: a flight log's "
        "own attitude estimate.", show_default=False)] = None,
    summary: Annotated[Path | None, typer.Option(
        "--summary", help="Also write the tables (calibration, noise, sweep) as CSV.",
        show_default=False)] = None,
    gravity: Annotated[float | None, typer.Option(
        help="Local gravity, m/s², for the report's calibration of a calibration capture (as "
        "`imucal calibrate --gravity`).", show_default=False)] = None,
    latitude: Annotated[float | None, typer.Option(
        help="Latitude, deg, for the report's calibration (as `imucal calibrate --latitude`): "
        "normal gravity there, and the Earth rate's vertical part removed from the gyro "
        "bias.", show_default=False)] = None,
    height: Annotated[float, typer.Option(help="Height above the ellipsoid, m (with "
                                          "--latitude).")] = 0.0,
    accel_unit: AccelUnit = ACCEL_UNIT,
    gyro_unit: GyroUnit = GYRO_UNIT,
    accel_range: AccelRange = ACCEL_RANGE,
    gyro_range: GyroRange = GYRO_RANGE,
    imu: ImuInstance = None,
    topic: LogTopic = None,
    force: OutputForce = False,
) -> None:
    """Write a report of a recording: HTML with plots, or a CSV table.

    Sections appear when their data exist: session summary and gaps, raw time series, static
    intervals and pose norms, calibration with 1σ, Allan deviation and noise, drift over time
    and temperature, attitude against the reference, and the gain sweep."""
    from imucal.analysis.fuse import attitude_on
    from imucal.analysis.info import describe_session
    from imucal.analysis.report_plan import analyse
    from imucal.commands.common import load_input_and_session, load_reference
    from imucal.io.attitude_csv import read_attitude_csv
    from imucal.io.calibration_file import read_calibration
    from imucal.io.output import (
        HTML_REPORT,
        REPORT_SUMMARY,
        SAMPLES_CSV,
        atomic_output,
        check_outputs,
    )
    from imucal.report.html_report import Report
    from imucal.report.session_report import (
        add_sections,
        summary_rows,
        write_csv,
        write_html,
        write_summary,
    )

    suffix = output.suffix.lower()
    if suffix not in (".html", ".htm", ".csv"):
        raise ImucalError("-o must end in .html or .csv")
    from dataclasses import replace as _replace

    from imucal.analysis.calibrate_settings import DEFAULT_CALIBRATION

    if height != 0.0 and latitude is None:
        raise ImucalError("--height goes with --latitude (normal gravity at that latitude and "
                          "height): give --latitude, or --gravity alone")
    # validated before the input is read (session 8 T8-17: the report's calibration used
    # the 45° default, 0.11 % off imu_tk's Xsens capture calibrated with its g = 9.81744)
    cal_settings = _replace(DEFAULT_CALIBRATION, gravity_mps2=gravity, latitude_deg=latitude,
                            height_m=height)
    if attitude is not None and method is not None:
        raise ImucalError("give --attitude or --method, not both")
    check_outputs({"-o": output, "--summary": summary},
                  {"": session, "--calibration": calibration, "--attitude": attitude,
                   "--reference": reference},
                  writes={"-o": SAMPLES_CSV if suffix == ".csv" else HTML_REPORT,
                          "--summary": REPORT_SUMMARY}, force=force)
    if suffix == ".csv" and summary is None and attitude is None and method is None and \
            reference is None and _table_of_counts(
                session, output, calibration, imu, topic,
                CsvUnits(accel_unit, gyro_unit, accel_range, gyro_range), cal_settings):
        return
    raw, decoded = load_input_and_session(session, accel_unit, gyro_unit, accel_range,
                                          gyro_range, imu=imu, topic=topic)  # decoded once
    cal = read_calibration(calibration) if calibration is not None else None
    if cal is not None:
        from imucal.commands.common import warn
        from imucal.io.calibration_file import temperature_warning

        if w := temperature_warning(raw, cal):
            warn(w)
    q_true = load_reference(raw, reference)
    att = None
    if attitude is not None:
        att = attitude_on(raw, *read_attitude_csv(attitude), str(attitude))
        from imucal.commands.common import check_attitude_vertical
        from imucal.io.calibration_file import apply_calibration

        check_attitude_vertical(raw if cal is None else apply_calibration(raw, cal), att.q,
                                str(attitude))
    info = describe_session(session, raw, decoded) if decoded is not None else None
    del decoded  # the session's raw arrays are not needed further: not kept through the
    # analysis (90 B per sample; issue 19 item 5)
    from imucal._memory import release

    release()  # and their heap pages
    content = analyse(raw, info=info, calibration=cal, attitude=att,
                      method=None if method is None else method.value,
                      q_true=q_true, table_only=suffix == ".csv" and summary is None,
                      calibration_settings=cal_settings, reference_given=reference is not None)
    if content.calibration_warning:
        from imucal.commands.common import warn

        warn(content.calibration_warning)
    from imucal.io.output import all_or_none

    with all_or_none():  # -o and --summary renamed into place together, or neither (T12-15)
        if suffix == ".csv":
            with atomic_output(output) as tmp:
                write_csv(tmp, content)
        else:
            rep = Report(f"imucal report: {raw.name}", f"from {session.name}")
            add_sections(rep, content)
            with atomic_output(output) as tmp:
                write_html(tmp, rep)
        if summary is not None:
            with atomic_output(summary) as tmp:
                write_summary(tmp, summary_rows(content, raw.name))
    console.print(f"[green]wrote[/] {escape(str(output))}"
                  + (f" and {escape(str(summary))}" if summary else ""))
    if content.calibration_note and content.calibration is None and raw.poses:
        console.print(f"  note: no calibration section: {escape(content.calibration_note)}")
    if content.drift_note:
        console.print(f"  note: no drift and noise section: {escape(content.drift_note)}")


def _table_of_counts(session: Path, output: Path, calibration: Path | None,
                     imu: int | None, topic: str | None, units: CsvUnits,
                     cal_settings: CalibrationSettings | None = None) -> bool:
    """``report -o x.csv`` of a session (its table: what analyse(table_only=True) decides —
    the samples, and the attitude of a recording that moves unless it calibrates) written a
    block at a time, never the recording's attitude or Euler arrays, nor (but for a recording
    whose poses a calibration is tried on) its float arrays (issue 19 item 1; the bytes of the
    whole analysis' table, tests/test_report.py): True. Nothing printed or written for a
    flight log, bag or CSV (False: the whole analysis)."""
    from dataclasses import replace

    from imucal._memory import release
    from imucal.analysis.report_plan import (
        STILL_FRACTION,
        still_fraction_of_counts,
        tries_calibration,
        try_calibrate,
        try_calibrate_accel,
    )
    from imucal.analysis.report_table import counts_rows, data_rows
    from imucal.commands.common import warn
    from imucal.io.calibration_file import read_calibration, temperature_warning_of
    from imucal.io.imu_data import gyro_values, temperature_values
    from imucal.io.load import load_session_counts, session_data
    from imucal.io.output import atomic_output
    from imucal.logs.common import SourceSelection
    from imucal.report.session_report import write_csv_of_counts, write_table

    counts = load_session_counts(session, SourceSelection(imu=imu, topic=topic),
                                 keep_session=True, units=units)
    if counts is None:
        return False
    still = still_fraction_of_counts(counts)
    release()  # its columns' pages, before anything else is decoded
    for line in counts.warnings:
        warn(line)
    cal = None
    if calibration is not None:
        cal = read_calibration(calibration)
        temp = temperature_values(counts.raw) if counts.temperature else None
        if w := temperature_warning_of(temp, session.name, cal, counts.rate_hz):
            warn(w)
        del temp
        from imucal.analysis.board_check import other_board_warning_of_counts

        if w := other_board_warning_of_counts(counts, cal):  # session 8 T8-16
            warn(w)
    moving = still < STILL_FRACTION
    poses = bool(counts.session is not None and counts.session.poses)
    data, note = None, None
    if moving and tries_calibration(poses, still):  # analyse tries a calibration: the
        probe = session_data(counts, gyro=False)  # accelerometer's part first, the gyro
        poses = bool(probe.poses)  # not decoded (most recordings that move are refused there)
        counts = replace(counts, session=None)  # (its counter: the probe has gaps and poses)
        release()
        passed = False
        if tries_calibration(poses, still):
            passed, note = try_calibrate_accel(probe, cal_settings)
        if passed:  # the whole calibration decides: on the decoded arrays, which then give
            data = replace(probe, gyro=gyro_values(counts.raw, counts.config))  # the table's
            counts = replace(counts, raw=counts.raw[:0])  # rows (the counts let go)
        del probe
        release()
        if data is not None:
            found, note = try_calibrate(data, cal_settings)
            moving = found is None
            del found
            release()
    counts = replace(counts, session=None)  # the counter, before the table
    release()
    with atomic_output(output) as tmp:
        if data is not None:
            write_table(tmp, data.t, data_rows(data, cal), data.rate_hz, data.temp is not None,
                        moving)
        elif moving:
            write_table(tmp, counts.t, counts_rows(counts, cal), counts.rate_hz,
                        counts.temperature, True)
        else:
            write_csv_of_counts(tmp, counts, cal)
    console.print(f"[green]wrote[/] {escape(str(output))}")
    if note and moving and poses:
        console.print(f"  note: no calibration section: {escape(note)}")
    return True


DEMO_MARKER = ".imucal-demo"
"""The file `imucal demo` leaves in its folder: a later demo may replace that folder's files."""


def check_demo_folder(output: str, force: bool) -> Path:
    """The demo's output folder, refused (one line, the fix) when empty, an existing
    non-folder, or a non-empty folder that no earlier demo wrote (no :data:`DEMO_MARKER`)
    unless ``force``."""
    if not output.strip():
        raise ImucalError("-o is empty: give a folder for the demo's sessions and reports "
                          "(e.g. -o imucal-demo)")
    path = Path(output)
    from imucal.io.output import check_output_folders

    # the demo makes its own folder, inside one that exists: -o never creates parents (a
    # missing one is usually a typo), as every command's -o (README "Outputs are safe")
    check_output_folders({"-o": path})
    if path.exists() and not path.is_dir():
        raise ImucalError(f"-o {path} exists and is not a folder; give a new or empty folder "
                          "for the demo's outputs (e.g. -o imucal-demo)")
    if path.is_dir() and not force and not (path / DEMO_MARKER).exists() and \
            any(path.iterdir()):
        raise ImucalError(f"-o {path} is a folder that holds other files (not an earlier demo's "
                          "output); give a new or empty folder, or add --force to write the "
                          "demo's files into it (replacing files of the same names)")
    return path


DEMO_SESSIONS = {"calibration": "multi-position", "warm-up": "warm-up", "still": "static",
                 "flight": "flight"}
"""The demo's sessions (file stem → the simulator scenario it writes there)."""
DEMO_FILES = ("cal.json", "imu.yaml", "report.html", "flight_report.csv", "summary.csv")
"""The demo's other outputs (flight_report.csv is a CSV of samples, as `report -o` writes)."""


def check_demo_files(output: Path, force: bool) -> None:
    """Refuse, before anything is simulated, to replace a file in ``output`` that the demo did
    not write, even in an earlier demo's folder (the marker licenses the demo's own files, not
    the ones a user has put there since; session 8, T8-9): a session of the demo's name that is
    not a simulation of the demo's scenario (an import, a capture, another scenario) or any
    other recording is refused even with ``force`` (imucal never writes over a recording); any
    other file is replaced only when imucal wrote it (a calibration file, a Kalibr file, a
    report, a summary or sample CSV of its own), or with ``force``."""
    from imucal.io.output import (
        CALIBRATION,
        HTML_REPORT,
        KALIBR,
        REPORT_SUMMARY,
        SAMPLES_CSV,
        SESSION,
        check_replaceable,
        recording_kind,
    )
    from imucal.session.reader import read_session

    fix = f"move it out of {output} or give the demo another folder"
    for stem, scenario in DEMO_SESSIONS.items():
        path = output / f"{stem}.mcap"
        if not path.is_file():
            continue
        kind = recording_kind(path)
        if kind != "an MCAP session":
            check_replaceable("-o", path, SESSION, force, fix)  # a flight log, a CSV, notes
            continue
        try:
            session = read_session(path, warn=False)
            source = session.config.source
            found = (session.truth_params or {}).get("scenario")
        except ImucalError:
            source, found = None, None
        if source == "sim" and found == scenario:
            continue  # an earlier demo's simulation (the demo makes it again)
        what = (f"a simulated {found} session" if source == "sim" else
                "an MCAP file imucal cannot read as a session" if source is None else
                f"a recording (source {source})")
        raise ImucalError(f"-o {output}: {path.name} is {what}, not the demo's simulated "
                          f"{scenario} session: imucal never writes over a recording; {fix} "
                          "(nothing was written)")
    kinds = {"cal.json": CALIBRATION, "imu.yaml": KALIBR, "report.html": HTML_REPORT,
             "flight_report.csv": SAMPLES_CSV, "summary.csv": REPORT_SUMMARY}
    for name in DEMO_FILES:
        check_replaceable("-o", output / name, kinds[name], force, fix)


def demo_cmd(
    output_dir: Annotated[str, typer.Option("-o", "--output", help="Folder for the sessions and "
                                        "reports (new or empty, or an earlier demo's).")
                      ] = "imucal-demo",
    seed: Annotated[int, typer.Option(help="Simulator seed.")] = 1,
    force: Annotated[bool, typer.Option(
        "--force", help="Write into a folder that holds other files (files named as the "
        "demo's are replaced; a recording never).")] = False,
) -> None:
    """Run the whole job with no hardware: simulate a multi-position calibration capture, a
    warm-up, a still recording and a flight; calibrate, fit bias against temperature,
    characterise the noise, fuse with the thesis' filter at gain 0.95 and with the smoother,
    sweep the gain; write HTML and CSV reports."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from imucal.analysis.calibrate import CalibrationSettings
    from imucal.analysis.fuse import inclination_rmse_deg, sweep
    from imucal.analysis.fuse_settings import ComplementaryFuse, SmootherFuse
    from imucal.analysis.report_plan import ReportContent
    from imucal.analysis.tempcal import tempcal
    from imucal.api import calibrate, drift, fuse
    from imucal.io.calibration_file import (
        apply_calibration,
        read_calibration,
        read_calibration_json,
        write_calibration,
    )
    from imucal.io.kalibr import write_kalibr_yaml
    from imucal.io.load import load_imu
    from imucal.io.output import atomic_output, describe_os_error
    from imucal.report.html_report import Report
    from imucal.report.session_report import (
        add_sections,
        summary_rows,
        write_csv,
        write_html,
        write_summary,
    )
    from imucal.sim.simulator import SimSettings, WarmupSettings, simulate

    SimSettings(seed=seed)  # a bad seed refused before the folder is made
    output = check_demo_folder(output_dir, force)
    check_demo_files(output, force)
    t0 = time.perf_counter()
    try:
        output.mkdir(exist_ok=True)
        (output / DEMO_MARKER).write_text("written by `imucal demo`: a later demo may replace "
                                          "the files in this folder\n",
                                          encoding="utf-8")
    except OSError as exc:
        raise ImucalError(describe_os_error(exc, output)) from None
    paths = {k: output / f"{k}.mcap" for k in DEMO_SESSIONS}
    steps = ["simulate calibration capture", "simulate warm-up", "simulate still recording",
             "simulate flight", "calibrate", "temperature model", "drift and noise",
             "fuse (complementary 0.95, smoother)", "gain sweep",
             "reports"]
    with Progress(TextColumn("{task.description:38s}"), BarColumn(), TextColumn(
            "{task.completed}/{task.total}"), TimeElapsedColumn(), console=err_console,
            disable=not progress_shown()) as prog:
        task = prog.add_task("starting", total=len(steps))

        def step(i):
            prog.update(task, completed=i, description=steps[i] if i < len(steps) else "done")

        step(0)
        with atomic_output(paths["calibration"]) as tmp:
            simulate(SimSettings(scenario="multi-position", seed=seed, poses=26,
                                 samples_per_pose=4000)).write(tmp)
        step(1)
        # the same unit (seed) cold-started at 12 °C, warming to 48 °C in 5 minutes
        with atomic_output(paths["warm-up"]) as tmp:
            simulate(SimSettings(scenario="warm-up", seed=seed, duration_s=300.0,
                                 warmup=WarmupSettings(start_c=12.0, end_c=48.0))).write(tmp)
        step(2)
        with atomic_output(paths["still"]) as tmp:
            simulate(SimSettings(scenario="static", seed=seed, duration_s=1800.0)).write(tmp)
        step(3)
        with atomic_output(paths["flight"]) as tmp:
            simulate(SimSettings(scenario="flight", seed=seed, duration_s=120.0)).write(tmp)
        step(4)
        cal_data = load_imu(paths["calibration"])
        cal_result = calibrate(cal_data, CalibrationSettings(latitude_deg=50.45, height_m=180.0))
        cal_file = output / "cal.json"
        with atomic_output(cal_file) as tmp:
            write_calibration(tmp, cal_result.calibration())
        step(5)
        # the temperature model extends the multi-position calibration: one file
        warm_data = load_imu(paths["warm-up"])
        temp_result = tempcal(warm_data, static=read_calibration(cal_file),
                              static_json=read_calibration_json(cal_file))
        with atomic_output(cal_file) as tmp:
            write_calibration(tmp, temp_result.to_json())
        cal = read_calibration(cal_file)
        step(6)
        # the same seed simulates the same unit: its calibration applies to all three sessions
        still_raw = load_imu(paths["still"])
        still = apply_calibration(still_raw, cal)
        drift_result = drift(still)
        with atomic_output(output / "imu.yaml") as tmp:
            write_kalibr_yaml(tmp, drift_result.kalibr(), note="imucal demo")
        step(7)
        flight_raw = load_imu(paths["flight"])
        flight = apply_calibration(flight_raw, cal)
        q_true = flight.truth_q
        assert q_true is not None  # a simulated flight carries its truth
        comp = fuse(flight, ComplementaryFuse(gain=0.95))
        best = fuse(flight, SmootherFuse())
        rm_comp = inclination_rmse_deg(comp.q, q_true)
        rm_best = inclination_rmse_deg(best.q, q_true)
        step(8)
        sw = sweep(flight, "complementary", None, q_true)
        step(9)
        rep = Report("imucal demo report", "four simulated MPU-6050 recordings: a 26-pose "
                     "calibration capture, a 5-minute warm-up from 12 to 48 °C, 30 minutes "
                     "still, 2 minutes of flight")
        c1 = ReportContent(data=cal_data, raw=cal_data, calibration=cal_result)
        c_warm = ReportContent(data=warm_data, raw=warm_data, tempcal=temp_result)
        c2 = ReportContent(data=still, raw=still_raw, drift=drift_result)
        c3 = ReportContent(data=flight, raw=flight_raw, fused=[(comp, rm_comp), (best, rm_best)],
                           q_true=q_true, sweep=sw)
        add_sections(rep, c1, "cal-")
        add_sections(rep, c_warm, "warm-")
        add_sections(rep, c2, "still-")
        add_sections(rep, c3, "flight-")
        html_path = output / "report.html"
        with atomic_output(html_path) as tmp:
            write_html(tmp, rep)
        csv_path = output / "flight_report.csv"
        with atomic_output(csv_path) as tmp:
            write_csv(tmp, c3)
        summary = output / "summary.csv"
        with atomic_output(summary) as tmp:
            write_summary(tmp, summary_rows(c1, "calibration") + summary_rows(c_warm, "warm-up")
                          + summary_rows(c2, "still") + summary_rows(c3, "flight"))
        step(len(steps))
    console.print(f"[bold]imucal demo[/] finished in {time.perf_counter() - t0:.1f} s:")
    console.print(f"  calibration: {len(cal_result.intervals)} poses, |a| − g residual "
                  f"{cal_result.residual_before * 1e3:.1f} → {cal_result.residual_after * 1e3:.1f}"
                  f" mm/s², written to {cal_file}")
    sp = temp_result.spread()
    console.print(f"  temperature model: {temp_result.span_c:.0f} °C warm-up, gyro bias spread "
                  f"{max(sp['gyro']['before']) * 57.29578:.2f} → "
                  f"{max(sp['gyro']['after']) * 57.29578:.3f} deg/s, accelerometer "
                  f"{max(sp['accel']['before']) * 101.97:.1f} → "
                  f"{max(sp['accel']['after']) * 101.97:.2f} mg (in {cal_file})")
    g = drift_result.sensors["gyro"].term("white")
    console.print(f"  noise: gyro density {max(v for v in g if v is not None):.2e} rad/s/√Hz "
                  f"(Kalibr file {output / 'imu.yaml'})")
    console.print(f"  attitude: complementary K=0.95 {rm_comp:.2f}°, smoother {rm_best:.2f}° "
                  f"inclination RMSE; best gain in the sweep K = {sw.best:.4f} (T = "
                  f"{sw.best_time_constant_s:.2f} s, {sw.best_score:.2f}°)")
    console.print(f"  files: {html_path}, {csv_path}, {summary}, sessions "
                  f"{', '.join(str(p) for p in paths.values())}")


def register(app) -> None:
    app.command("report")(report_cmd)
    app.command("demo")(demo_cmd)
