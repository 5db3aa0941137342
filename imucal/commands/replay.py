"""`imucal replay`: stream a recorded session to the live Foxglove view at real speed."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from imucal.commands import _live
from imucal.commands.common import console, warn
from imucal.errors import (
    ImucalError,
    Interrupted,
    note_signal,
    restore_signals,
    take_signals,
    terminated,
)


def replay_cmd(
    session: Annotated[Path, typer.Argument(help="A session .mcap (from `imucal capture` or "
                                            "`imucal simulate`).", show_default=False)],
    live: Annotated[bool, typer.Option("--live", help="Serve the session to a live Foxglove "
                                       "view (docs/live-view.md).",
                                       rich_help_panel="Live view")] = False,
    speed: Annotated[float, typer.Option(help="× real time (on the device clock).")] = 1.0,
    wait: Annotated[bool, typer.Option("--wait/--no-wait", help="Start when the first viewer "
                                       "subscribes (default), or at once.")] = True,
    live_port: _live.LivePort = 8765,
    live_host: _live.LiveHost = "127.0.0.1",
    calibration: _live.LiveCalibrationPath = None,
) -> None:
    """Replay a recorded session into the live view, with the channels of `capture --live`.

    The samples go out as they fall due on the device clock (divided by --speed), carrying the
    recording's own times; a simulated session also shows its true attitude. With
    --calibration the SI samples and the attitude are the calibrated ones, the attitude that
    of `imucal fuse --method quaternion --calibration` on the same recording. Ctrl-C stops."""
    from imucal.io.load import is_session_file
    from imucal.live.replay import attitude_clock, replay
    from imucal.session.reader import read_session

    if not live:
        raise ImucalError("imucal replay streams to the live view only: add --live "
                          "(then connect Foxglove to the printed URL)")
    if not session.exists():
        raise ImucalError(f"{session} does not exist")
    from imucal.logs import log_kind
    from imucal.logs.rosbag import mcap_library

    kind = log_kind(session)
    if kind is not None and not (is_session_file(session) and
                                 mcap_library(session).startswith("imucal")):
        out = Path(session.with_suffix(".mcap").name)  # written where the command runs
        if out.exists() or out.name == session.name:  # never a file already there
            out = Path(f"{session.stem}-session.mcap")
        raise ImucalError(f"{session} is not a session .mcap; replay reads sessions only: "
                          f"write one with `imucal import {session} -o {out.name}` (a flight "
                          "log or bag), then replay that")
    if not is_session_file(session):  # a CSV: import takes flight logs and bags only (T11-4)
        raise ImucalError(f"{session} is not a session .mcap: replay streams imucal sessions "
                          "(from capture, simulate, or import of a flight log or bag), and a "
                          "CSV or another file cannot be made into one; look at a CSV with the "
                          "analysis commands (info, fuse, drift, report) instead")
    if not speed > 0:
        raise ImucalError(f"--speed must be a positive number (× real time), not {speed}")
    s = read_session(session)
    if s.samples == 0:
        raise ImucalError(f"{session} holds no samples: nothing to replay")
    t_att, rate = attitude_clock(s)  # fuse's sample instants and rate for the recording
    cal = None
    if calibration is not None:
        from imucal.io.imu_data import temperature_values
        from imucal.session.model import without_temperature

        temp = None if without_temperature(s.metadata) else temperature_values(s.raw)
        cal = _live.calibration(calibration, live, "replay", temp, session.name, rate,
                                recorded=True)
        del temp
    live_settings = _live.settings(live_host, live_port)
    view = _live.start(s.config, live_settings, mode="replay", speed=speed,
                       total_samples=s.samples, with_truth=s.truth is not None,
                       calibration=cal, attitude_rate_hz=rate)
    stopping = {"flag": False}

    def on_signal(signum, frame):  # SIGTERM is Ctrl-C (docs/conventions.md §3)
        stopping["flag"] = True
        note_signal(signum)

    old = take_signals(on_signal)  # SIGTERM and SIGHUP
    try:
        st = _run(view, s, speed, wait, stopping, replay, t_att)
        if terminated():
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        raise Interrupted(f"{session} is unchanged (a replay writes nothing)") from None
    finally:
        restore_signals(old)
        _live.finish(view, recording=False)
    if st.ended_by not in ("done", ""):
        warn(f"replay {st.ended_by} after {st.samples:,} of {s.samples:,} samples")
    console.print(f"replayed {session}: {st.samples:,} samples, {st.device_s:.1f} s at "
                  f"{speed:g}× real time")


def _run(view, s, speed: float, wait: bool, stopping: dict, replay, t_att=None):
    """Wait for a viewer (unless not ``wait``), then replay the session into the view."""
    if wait:
        console.print("waiting for a viewer to subscribe: connect Foxglove to the URL and open "
                      "a panel that shows one of its topics (the layout "
                      "docs/foxglove-layout.json has them all); --no-wait starts at once, "
                      "Ctrl-C stops …")
        view.wait_for_viewer(stop=lambda: stopping["flag"])
    return replay(s, view, speed, stop=lambda: stopping["flag"], attitude_t_s=t_att)


def register(app) -> None:
    app.command("replay")(replay_cmd)
