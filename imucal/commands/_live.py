"""The `--live` options and wording shared by `imucal capture` and `imucal replay`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from imucal._numba import on_compile
from imucal.commands.common import console, warn

LivePort = Annotated[int, typer.Option("--live-port", help="TCP port of the live view (0: any "
                                       "free port).", rich_help_panel="Live view")]
LiveHost = Annotated[str, typer.Option(
    "--live-host", help="Address the live view listens on. The default is this machine only; "
    "0.0.0.0 lets anyone on the network watch (read only, no password).",
    rich_help_panel="Live view")]


LiveCalibrationPath = Annotated[Path | None, typer.Option(
    "--calibration", help="With --live: show the samples and the attitude corrected by this "
    "calibration file (from `imucal calibrate -o` or `imucal tempcal -o`), as `imucal fuse "
    "--calibration` corrects them; the recording stays the raw counts.", show_default=False,
    rich_help_panel="Live view")]


def calibration(path: Path | None, live: bool, command: str, temp=None, name: str = "",
                rate_hz: float | None = None, recorded: bool = False):
    """The calibration ``--calibration`` names, read and checked as `fuse --calibration` reads
    it (the same one-line refusals), before any device is opened or view served; None without
    one. Refused without --live: it changes only the live view (``command``: capture or
    replay, for the message). ``temp``, ``name``, ``rate_hz``, ``recorded``: a replay's
    recording (:func:`imucal.live.calibration.live_calibration`); its warnings are printed."""
    from imucal.errors import ImucalError

    if path is None:
        return None
    if not live:
        raise ImucalError(f"--calibration applies to the live view only (a {command} records "
                          "the raw counts either way): add --live, or drop --calibration and "
                          "apply it afterwards (`imucal fuse SESSION --calibration FILE`)")
    from imucal.live.calibration import live_calibration

    cal = live_calibration(path, temp, name, rate_hz, recorded)
    for w in cal.warnings:
        warn(w)
    return cal


def settings(host: str, port: int):
    """Validated settings, before any device is opened."""
    from imucal.live.server import prepare
    from imucal.live.settings import LiveSettings

    s = LiveSettings(host=host, port=port)
    s.validate()
    # a filter not in numba's cache yet (the first --live after installing) is compiled: tens
    # of seconds, said so that a silent start does not look like a hang; only when numba does
    # compile (loading it from the cache, however long a busy machine takes, is not)
    with on_compile(lambda: console.print(COMPILING)):
        prepare()
    return s


COMPILING = ("compiling the live view's attitude filter (not in numba's cache yet: tens of "
             "seconds) …")
"""What --live prints when numba compiles the live filter (:func:`imucal._numba.on_compile`)."""


def start(config, s, **kw):
    from imucal.live.server import LiveView
    from imucal.live.settings import EXPOSURE

    view = LiveView(config, s, **kw)
    console.print(f"[bold]live view[/] on {view.url} — in Foxglove: Open connection → Foxglove "
                  "WebSocket → this URL (layout: docs/foxglove-layout.json)")
    if not s.loopback:
        warn(EXPOSURE.format(host=s.host, port=view.port))
    cal = kw.get("calibration")
    if cal is not None:
        kept = "the recording stays the raw counts" if kw.get("mode", "capture") == "capture" \
            else "/imu/raw stays the recorded counts"
        console.print(f"live view: the SI samples and the attitude corrected by "
                      f"{escape(str(cal.path))}, as `imucal fuse --calibration` corrects them "
                      f"({kept})")
    return view


def finish(view, recording: bool = True) -> None:
    rep = view.close()
    tail = " (the recording is complete either way)" if recording and rep.view_dropped else ""
    console.print(f"live view: {rep.published:,} samples shown, {rep.view_dropped:,} skipped by "
                  f"the view{tail}")
    if view.error:
        warn(f"the live view stopped publishing some data: {view.error}")
    bias = view.attitude.start_bias
    if view.calibration is not None and bias is not None:
        # fuse's warning of a calibration that leaves a still board's gyro far off zero
        from imucal.analysis.board_check import residual_bias_warning

        w = residual_bias_warning(bias, "the gyro bias of the still start")
        if w:
            warn(f"live view: {w}")
