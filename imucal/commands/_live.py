"""The `--live` options and wording shared by `imucal capture` and `imucal replay`."""

from __future__ import annotations

from typing import Annotated

import typer

from imucal._numba import on_compile
from imucal.commands.common import console, warn

LivePort = Annotated[int, typer.Option("--live-port", help="TCP port of the live view (0: any "
                                       "free port).", rich_help_panel="Live view")]
LiveHost = Annotated[str, typer.Option(
    "--live-host", help="Address the live view listens on. The default is this machine only; "
    "0.0.0.0 lets anyone on the network watch (read only, no password).",
    rich_help_panel="Live view")]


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
    return view


def finish(view, recording: bool = True) -> None:
    rep = view.close()
    tail = " (the recording is complete either way)" if recording and rep.view_dropped else ""
    console.print(f"live view: {rep.published:,} samples shown, {rep.view_dropped:,} skipped by "
                  f"the view{tail}")
    if view.error:
        warn(f"the live view stopped publishing some data: {view.error}")
