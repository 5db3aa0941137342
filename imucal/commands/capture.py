"""`imucal capture`: record an MPU-6050 (imucal firmware, a text sketch, Linux I2C, or the
simulator) into a session, optionally guiding a calibration capture pose by pose."""

from __future__ import annotations

import contextlib
import sys
from enum import Enum
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from imucal.commands import _live
from imucal.commands.common import RosImuFlag, console, warn
from imucal.errors import (
    ImucalError,
    Interrupted,
    note_signal,
    restore_signals,
    signal_name,
    take_signals,
    terminated,
    terminating_signal,
)
from imucal.sim.scenarios import Scenario


class Source(str, Enum):
    SERIAL = "serial"
    I2C = "i2c"
    SIM = "sim"


class SerialFormat(str, Enum):
    BINARY = "binary"
    TEXT = "text"


class Guided(str, Enum):
    SIX_POSITION = "six-position"
    MULTI_POSITION = "multi-position"
    WARM_UP = "warm-up"


def capture_cmd(
    ctx: typer.Context,
    output: Annotated[Path, typer.Option("-o", "--output", help="Session file to write.",
                                         show_default=False)],
    source: Annotated[Source, typer.Option(help="serial (an Arduino over USB), i2c (Linux "
                                           "/dev/i2c-N) or sim (the simulator, in real time).")]
    = Source.SERIAL,
    port: Annotated[str | None, typer.Option(help="Serial device, e.g. /dev/ttyUSB0.",
                                             show_default=False)] = None,
    baud: Annotated[int, typer.Option(help="Serial baud rate (1000000 for 1 kHz).")] = 1_000_000,
    fmt: Annotated[SerialFormat, typer.Option("--format", help="binary (the imucal firmware) or "
                                              "text (lines of ax ay az gx gy gz [temp] from any "
                                              "sketch).")]
    = SerialFormat.BINARY,
    rate: Annotated[float, typer.Option(help="Sample rate, Hz.")] = 100.0,
    accel_range: Annotated[int, typer.Option(help="±g: 2, 4, 8, 16.")] = 2,
    gyro_range: Annotated[int, typer.Option(help="±deg/s: 250, 500, 1000, 2000.")] = 250,
    dlpf: Annotated[int, typer.Option(help="DLPF_CFG 0..6.")] = 3,
    duration: Annotated[float | None, typer.Option(
        help="Record this many seconds of samples on the device's clock (the recording's own "
        "time: duration × rate samples, whatever --speed).", show_default=False)] = None,
    bus: Annotated[int, typer.Option(help="I2C bus number (i2c source).")] = 1,
    address: Annotated[str, typer.Option(help="I2C address of the MPU-6050 (AD0 low: 0x68, "
                                         "high: 0x69).")] = "0x68",
    guided: Annotated[Guided | None, typer.Option(
        help="six-position or multi-position: guide a calibration capture pose by pose; "
        "warm-up: a still capture for `imucal tempcal` that shows the temperature, its rise "
        "rate and the span gathered, and stops at --target-span or when the temperature "
        "stalls.", show_default=False)] = None,
    target_span: Annotated[float, typer.Option(help="--guided warm-up: stop when the "
                                               "temperature has changed by this much, °C.")]
    = 30.0,
    poses: Annotated[int, typer.Option(help="Poses for --guided multi-position.")] = 26,
    samples_per_pose: Annotated[int, typer.Option(help="Samples per guided pose.")] = 4000,
    scenario: Annotated[Scenario, typer.Option(help="sim source: the simulated scenario.")] \
    = Scenario.STATIC,
    speed: Annotated[float, typer.Option(help="sim source: × real time.")] = 1.0,
    ros_imu: RosImuFlag = False,
    live: Annotated[bool, typer.Option("--live", help="Serve a live Foxglove view while "
                                       "recording (docs/live-view.md).",
                                       rich_help_panel="Live view")] = False,
    live_port: _live.LivePort = 8765,
    live_host: _live.LiveHost = "127.0.0.1",
    calibration: _live.LiveCalibrationPath = None,
    force: Annotated[bool, typer.Option(
        "--force", help="Replace an existing recording at -o (the old file stays until the new "
        "one is complete; one cut short by Ctrl-C is saved beside it as NAME.interrupted.mcap)."
    )] = False,
) -> None:
    """Record an MPU-6050 into a session file, with a live display.

    Ctrl-C (or SIGTERM) stops and closes a valid file; the file is flushed every second, so a
    crash or power cut loses at most one second, and an unplugged cable ends the capture with
    a valid file. Dropped samples are counted from the device's sample counter. With --live
    --calibration the live view shows the samples and the attitude calibrated; the file holds
    the raw counts either way."""
    from imucal import mpu6050
    from imucal.device import capture as cap
    from imucal.device.sources import (
        AnySource,
        I2CSource,
        NoSamplesInLines,
        SerialBinarySource,
        SerialTextSource,
        SimSource,
    )

    if accel_range not in mpu6050.ACCEL_RANGES:
        raise ImucalError(f"--accel-range must be one of {mpu6050.ACCEL_RANGES}")
    if gyro_range not in mpu6050.GYRO_RANGES:
        raise ImucalError(f"--gyro-range must be one of {mpu6050.GYRO_RANGES}")
    if dlpf not in mpu6050.DLPF_TABLE:
        raise ImucalError("--dlpf must be 0..6")
    # the choices as plain names from here on (Typer has checked them)
    source_name, fmt_name = Source(source).value, SerialFormat(fmt).value
    guided_name = None if guided is None else Guided(guided).value
    scenario_name = Scenario(scenario).value
    if not target_span > 0:
        raise ImucalError("--target-span must be positive (°C)")
    try:
        addr = int(address, 0)
    except ValueError:
        raise ImucalError(f"--address {address!r} is not a number (0x68 or 0x69)") from None
    _check_bounds(baud=baud, duration=duration, speed=speed, poses=poses,
                  samples_per_pose=samples_per_pose)
    if guided_name == "multi-position":
        _check_guided_poses(poses)
    # the one range of --rate (simulate's too): the chip's at this DLPF (a text sketch's DLPF
    # is its own); the simulator's settings check it, with the simulator's own limit
    sim_settings = None
    if source_name == "sim":
        from imucal.sim.simulator import POSE_SCENARIOS, SimSettings

        # a pose scenario's length is its poses (the simulator refuses a duration for it);
        # capture's --duration still ends the recording
        sim_duration = duration + 5 if duration and scenario_name not in POSE_SCENARIOS \
            else None
        follow = cap.sim_guided_poses(scenario_name, guided_name, poses, samples_per_pose, rate)
        sim_settings = SimSettings(scenario=scenario_name, rate_hz=rate,
                                   accel_range_g=accel_range, gyro_range_dps=gyro_range,
                                   dlpf_cfg=dlpf, duration_s=sim_duration,
                                   poses=follow.get("poses"),
                                   samples_per_pose=follow.get("samples_per_pose"))
    else:
        mpu6050.check_sample_rate(rate, None if fmt_name == "text" else dlpf)
    _refuse_inapplicable(ctx, cap, source_name, fmt_name, guided_name)
    if output.exists() and output.suffix.lower() != ".mcap":
        raise ImucalError(f"{output} exists and is not a session; choose another name")
    if output.exists() and not force:
        raise ImucalError(f"{output} already exists ({output.stat().st_size:,} bytes): a capture "
                          "never replaces a recording; choose another name, or add --force to "
                          "replace it")
    from imucal.io.output import check_output_folders

    check_output_folders({"-o": output})  # before the device is opened; never created
    # read and checked as fuse --calibration reads it, before the device is opened
    live_cal = _live.calibration(calibration, live, "capture")
    live_settings = _live.settings(live_host, live_port) if live else None
    target, held = output, None
    if output.exists():  # --force: record beside it, replace it only when the new one is done
        held = _lock_existing(output)
        target = output.with_name(f"{output.stem}.partial{output.suffix}")
        if target.exists():
            raise ImucalError(f"{target} exists: a --force capture that could not finish "
                              f"(a full disk, a crash) left its samples there; run `imucal "
                              f"repair {target} -o FIXED.mcap`, or remove it, first")

    src: AnySource
    if source_name == "serial":
        if port is None:
            raise ImucalError("--source serial needs --port (e.g. /dev/ttyUSB0 or /dev/ttyACM0)")
        if fmt_name == "binary":
            src = SerialBinarySource(port, baud, accel_range, gyro_range, dlpf, rate, addr)
        elif fmt_name == "text":
            src = SerialTextSource(port, baud, accel_range, gyro_range, rate)
        else:
            raise ImucalError("--format must be binary or text")
    elif source_name == "i2c":
        src = I2CSource(bus, addr, accel_range, gyro_range, dlpf, rate)
    elif source_name == "sim":
        assert sim_settings is not None
        src = SimSource(sim_settings, speed)
    else:
        raise ImucalError("--source must be serial, i2c or sim")

    stopping = {"flag": False}

    def on_signal(signum, frame):  # SIGTERM is Ctrl-C (docs/conventions.md §3), taken at the
        stopping["flag"] = True  # loop's next check so that no chunk is cut mid-write
        note_signal(signum)

    try:
        view = None if live_settings is None else _live.start(
            src.config, live_settings,
            poses_planned=None if guided_name in (None, "warm-up") else 6 if guided_name == "six-position"
            else poses, calibration=live_cal)
    except BaseException:
        src.close()
        raise
    observer = None if view is None else view.offer

    def say(s: str) -> None:
        console.print(f"[bold cyan]▶[/] {s}")
        if view is not None:
            view.say(s)

    old = take_signals(on_signal)  # SIGTERM and SIGHUP (the SSH session dropped)
    try:
        try:
            if guided_name == "warm-up":
                say(f"Leave the sensor still (start it cold); recording until the temperature "
                    f"has changed by {target_span:g} °C or stops changing.")
                stats = _warm_up_live(cap, src, target, target_span, duration,
                                      lambda: stopping["flag"], ros_imu, observer)
            elif guided_name is not None:
                stats = cap.guided(src, target, guided_name, poses, samples_per_pose, say=say,
                                   stop=lambda: stopping["flag"], ros_imu=ros_imu,
                                   observer=observer)
            else:
                stats = _record_live(cap, src, target, duration, lambda: stopping["flag"],
                                     ros_imu, observer)
        finally:
            restore_signals(old)
            if view is not None:
                _live.finish(view)
    except KeyboardInterrupt:  # Ctrl-C outside the recording loop (which stops cleanly)
        raise Interrupted(f"what was recorded is in {target}" if target.exists()
                          else "nothing was recorded") from None
    except NoSamplesInLines:  # no sample at all: no empty recording left (finding T8-12)
        target.unlink(missing_ok=True)
        if held is not None:
            held.close()
        raise
    # --force: the old recording is replaced only by a complete new one (README); a full disk
    # leaves the new samples in NAME.partial.mcap for repair, a capture cut short moves beside
    # the old one (session 12 T12-8 and the T12-3 addendum), both named
    unchanged = f"; {output}, which --force was to replace, is unchanged" \
        if target != output else ""
    if stats.write_error is not None or stats.ended_by == "disk full":  # the file named (T12-3)
        if held is not None:
            held.close()
        raise ImucalError(cap.write_failure(target, stats) + unchanged)
    if stats.ended_by == "stopped" and terminated():  # SIGTERM's stop is Ctrl-C's (T12-2)
        stats.ended_by = "interrupted"
    # Ctrl-C (or SIGTERM) is the stop button of an open-ended capture; it cuts short one with
    # an end (a --duration, the guided poses, a warm-up's span), and that is an interruption
    cut_short = stats.ended_by == "interrupted" and (duration is not None or
                                                     guided_name is not None)
    saved = output
    if target != output:
        if cut_short:
            saved = cap.keep_beside(target, output)
        else:
            import os

            os.replace(target, output)
    if held is not None:
        held.close()
    for e in dict.fromkeys(stats.events):
        warn(e)
    how = {"duration": "duration reached", "stopped": "stopped",
           "interrupted": "interrupted" if cut_short else
           f"stopped ({signal_name(terminating_signal() or 0)})" if terminated() else
           "stopped (Ctrl-C)",
           "done": "all poses recorded"}.get(stats.ended_by, stats.ended_by)
    if stats.ended_by.startswith("device gone"):
        warn(f"the device disconnected ({stats.ended_by[13:]}); the file holds everything "
             "received before")
    console.print(f"[green]wrote[/] {escape(str(saved))}: {stats.samples:,} samples, "
                  f"{stats.dropped} "
                  f"dropped, {stats.overflows} FIFO overflow(s), {stats.poses} pose(s); {how}")
    if cut_short:
        planned = {"six-position": 6, "multi-position": poses}.get(guided_name or "")
        of = (f", {stats.poses} of {planned} poses" if planned else
              f", {stats.device_s:.1f} of {duration:g} s" if duration is not None else "")
        raise Interrupted(f"the capture so far is saved in {saved} ({stats.samples:,} "
                          f"samples{of}), a complete file{unchanged}")


GUIDED_MIN_POSES = 4
"""The fewest poses `imucal calibrate` fits (a bias-only fit of 3 parameters)."""
GUIDED_BIAS_SCALE_POSES = 7
"""… and a bias + scale fit (6 parameters); the full model takes ``--min-poses`` (12)."""


def _check_guided_poses(poses: int) -> None:
    """``--guided multi-position --poses N``: refuse a capture `imucal calibrate` could not fit
    (under 4 poses), before the device is opened, and warn of one that gives only part of the
    model (session 9 T9-7)."""
    from imucal.analysis.calibrate_settings import CalibrationSettings

    full = CalibrationSettings().min_poses
    if poses < GUIDED_MIN_POSES:
        raise ImucalError(
            f"--poses {poses}: `imucal calibrate` needs at least {GUIDED_MIN_POSES} poses (a "
            f"bias-only fit; {GUIDED_BIAS_SCALE_POSES} for bias and scale, {full} for the full "
            "model); give --poses 12 or more (the default is 26)")
    if poses < full:
        part = "bias only" if poses < GUIDED_BIAS_SCALE_POSES else "bias and scale at most"
        warn(f"--poses {poses}: a calibration of {poses} poses fits the accelerometer's "
             f"{part}; the full model (bias, scale, misalignment) needs {full} (the default is "
             "26)")


CAPTURE_BOUNDS = {"baud": (1, 4_000_000), "duration": (0.001, 7 * 86400.0),
                  "speed": (0.01, 1000.0), "poses": (1, 200), "samples_per_pose": (1, 1_000_000)}
"""Accepted ranges of capture's numeric options (a week at most; the simulator runs at most
1000× real time); --rate's is the chip's, :func:`imucal.mpu6050.check_sample_rate`."""


_FLAGS = {"fmt": "--format"}


def _refuse_inapplicable(ctx: typer.Context, cap, source: str, fmt: str,
                         guided: str | None) -> None:
    """An option given on the command line that the source (or the guided capture) does not
    take is an error, not silently ignored (``capture --source sim --address 0x69``)."""
    given = {name for name in ctx.params
             if getattr(ctx.get_parameter_source(name), "name", "") == "COMMANDLINE"}
    kind = f"serial {fmt}" if source == "serial" else source
    for name, sources, guides in cap.inapplicable_settings(kind, given, guided):
        flag = _FLAGS.get(name, "--" + name.replace("_", "-"))
        if guides:
            what = "a capture without --guided" if guided is None else f"--guided {guided}"
            for_ = " or ".join(f"--guided {g}" for g in guides)
        else:
            what = f"--source {source}" + (f" --format {fmt}" if source == "serial" else "")
            names = [f"--source {s}" if not s.startswith("serial ") else
                     f"--source serial --format {s[7:]}" for s in sources]
            if {"serial binary", "serial text"} <= set(sources):
                names = ["--source serial", *names[2:]]
            for_ = " or ".join(names)
        raise ImucalError(f"{flag} does not apply to {what}: it is for {for_}; drop {flag}")


def _check_bounds(**values) -> None:
    import math

    for name, v in values.items():
        if v is None:
            continue
        lo, hi = CAPTURE_BOUNDS[name]
        if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
            opt = "--" + name.replace("_", "-")
            raise ImucalError(f"{opt} {v:g} is out of range: it must be between {lo:g} and "
                              f"{hi:g}")


def _lock_existing(path: Path):
    """Hold an exclusive lock on a recording we are about to replace: refused while another
    capture is writing it."""
    import fcntl

    f = open(path, "rb")  # noqa: SIM115 - closed by the caller after the replacement
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        raise ImucalError(f"{path} is being recorded by another imucal capture; wait for it "
                          "to finish or choose another name") from None
    return f


def _record_live(cap, src, output, duration, stop, ros_imu: bool = False,
                 observer=None):
    from rich.live import Live
    from rich.table import Table

    def table(s):
        t = Table(show_header=False, box=None)
        t.add_row("recording", escape(str(output)))
        t.add_row("recorded", f"{s.device_s:.1f} s" + (f" / {duration:g} s" if duration else "")
                  + f" (elapsed {s.elapsed_s:.1f} s)")
        if duration:
            frac = min(1.0, s.device_s / duration)
            t.add_row("progress", "[cyan]" + "█" * int(30 * frac) + "[/]" + "░" *
                      (30 - int(30 * frac)) + f" {100 * frac:.0f} %")
        t.add_row("rate", f"{s.rate_hz:.1f} Hz")
        t.add_row("samples", f"{s.samples:,}")
        t.add_row("dropped", f"{s.dropped}")
        if s.restarts:
            t.add_row("device restarts", f"{s.restarts} (samples kept, a new run each)")
        t.add_row("FIFO overflows", f"{s.overflows}")
        t.add_row("temperature", "—" if s.temperature_c is None else f"{s.temperature_c:.2f} °C")
        t.add_row("still", "[green]yes[/]" if s.still else "[yellow]moving[/]")
        return t

    if not sys.stdout.isatty():
        return cap.record(src, output, duration, stop, ros_imu=ros_imu, observer=observer)
    with _shown(Live(table(cap.CaptureStats()), console=console, refresh_per_second=4)) as live:
        return cap.record(src, output, duration, stop, on_update=lambda s: live.update(table(s)),
                          ros_imu=ros_imu, observer=observer)


@contextlib.contextmanager
def _shown(live):
    """A Rich Live display whose end does not fail the capture when the terminal is gone (the
    SSH session dropped, SIGHUP: writes to it fail with EIO): the recording and its file's
    closing go on; the error boundary takes the next write's EIO as the interruption."""
    live.start()
    try:
        yield live
    finally:
        with contextlib.suppress(OSError):
            live.stop()


def _warm_up_live(cap, src, output, target_span, duration, stop, ros_imu, observer):
    from rich.live import Live
    from rich.table import Table

    settings = cap.WarmupCaptureSettings(target_span_c=target_span)

    def table(s, tr):
        t = Table(show_header=False, box=None)
        t.add_row("recording", str(output))
        t.add_row("elapsed", f"{s.device_s:.0f} s")
        t.add_row("temperature", "—" if s.temperature_c is None else f"{s.temperature_c:.2f} °C")
        t.add_row("rise rate", f"{tr.rate_c_per_min:+.2f} °C/min")
        frac = min(1.0, tr.span_c / target_span)
        t.add_row("span", "[cyan]" + "█" * int(30 * frac) + "[/]" + "░" * (30 - int(30 * frac))
                  + f" {tr.span_c:.1f} / {target_span:g} °C")
        t.add_row("still", "[green]yes[/]" if s.still else "[yellow]moving: keep it still[/]")
        return t

    if not sys.stdout.isatty():
        stats, tracker = cap.warm_up(src, output, settings, duration, stop, ros_imu=ros_imu,
                                     observer=observer)
    else:
        with _shown(Live(console=console, refresh_per_second=4)) as live:
            stats, tracker = cap.warm_up(src, output, settings, duration, stop,
                                         on_update=lambda s, tr: live.update(table(s, tr)),
                                         ros_imu=ros_imu, observer=observer)
    if tracker.span_c < 10.0:
        warn(f"the temperature changed by only {tracker.span_c:.1f} °C: `imucal tempcal` needs "
             "10 °C; start colder (e.g. after an hour in a fridge, sealed in a bag)")
    return stats


def register(app) -> None:
    app.command("capture")(capture_cmd)
