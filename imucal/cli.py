"""The `imucal` command: Typer app, subcommand registration, and the error boundary."""

from __future__ import annotations

import os
import sys

import typer

from imucal import __version__
from imucal.errors import ImucalError

app = typer.Typer(
    name="imucal",
    help="Record, calibrate and characterise MPU-6050 accelerometer + gyroscope sensors, and "
    "reconstruct attitude from the logs. Start with `imucal simulate flight -o flight.mcap` "
    "and `imucal info flight.mcap` if you have no hardware at hand.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"imucal {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                 help="Show the version and exit."),
) -> None:
    """imucal: MPU-6050 calibration, noise and attitude toolkit."""


def _register() -> None:
    from imucal.commands import (
        calibrate,
        capture,
        drift,
        export,
        fuse,
        info,
        repair,
        report,
        simulate,
    )

    for module in (capture, simulate, info, calibrate, drift, fuse, report, export, repair):
        module.register(app)


_register()


def main() -> None:
    """Entry point: user errors become one line on stderr and exit code 2, never a traceback."""
    debug = bool(os.environ.get("IMUCAL_DEBUG"))
    try:
        app()  # standalone: Typer reports usage errors itself (exit code 2)
    except ImucalError as exc:
        if debug:
            raise
        print(f"imucal: error: {exc}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("imucal: interrupted", file=sys.stderr)
        sys.exit(130)
    except BrokenPipeError:
        sys.exit(0)
    except MemoryError:
        print("imucal: error: out of memory; process a shorter session or fewer samples",
              file=sys.stderr)
        sys.exit(1)
    except Exception as exc:  # noqa: BLE001 - the promise is: no traceback for users
        if debug:
            raise
        print(f"imucal: internal error: {type(exc).__name__}: {exc} "
              "(set IMUCAL_DEBUG=1 for a traceback, and please report it)", file=sys.stderr)
        sys.exit(1)
