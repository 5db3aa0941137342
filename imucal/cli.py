"""The `imucal` command: Typer app, subcommand registration, and the error boundary."""

from __future__ import annotations

import contextlib
import enum
import inspect
import os
import re
import sys
from collections.abc import Iterator
from typing import Any

import typer

from imucal import __version__
from imucal.errors import ImucalError, Interrupted, OutputPipeClosed

HELP = ("Record, calibrate and characterise MPU-6050 accelerometer + gyroscope sensors, and "
        "reconstruct attitude from the logs. Start with `imucal simulate flight -o flight.mcap` "
        "and `imucal info flight.mcap` if you have no hardware at hand.")

COMMANDS: dict[str, str] = {
    "capture": "capture",
    "simulate": "simulate",
    "import": "import_log",
    "info": "info",
    "calibrate": "calibrate",
    "tempcal": "tempcal",
    "drift": "drift",
    "fuse": "fuse",
    "sweep": "fuse",
    "report": "report",
    "demo": "report",
    "export": "export",
    "repair": "repair",
    "replay": "replay",
    "batch": "batch",
}
"""Every command and the module of ``imucal.commands`` that registers it, in the order
``imucal --help`` lists them. A run imports only the invoked command's module (issue 19 item 3:
the others' imports and Typer's work on their options cost ≈ 0.1 s); ``--help``, no command or
an unknown one registers them all."""

_MODULES = tuple(dict.fromkeys(COMMANDS.values()))


def _version(value: bool) -> None:
    if value:
        typer.echo(f"imucal {__version__}")
        raise typer.Exit()


def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                 help="Show the version and exit."),
) -> None:
    """imucal: MPU-6050 calibration, noise and attitude toolkit."""


def build_app(modules: tuple[str, ...] = _MODULES) -> typer.Typer:
    """The Typer app with the commands of ``modules`` (default: all)."""
    import importlib

    application = typer.Typer(
        name="imucal",
        help=HELP,
        no_args_is_help=True,
        add_completion=False,
        pretty_exceptions_enable=False,
        context_settings={"help_option_names": ["-h", "--help"]},
    )
    application.callback()(_root)
    for name in modules:
        importlib.import_module(f"imucal.commands.{name}").register(application)
    _unwrap_help(application)
    _guarded(application)
    return application


def _command_infos(application: typer.Typer) -> Iterator[Any]:
    """The registration of every command: the app's own, then those of its groups (batch)."""
    apps = [application, *(g.typer_instance for g in application.registered_groups
                           if g.typer_instance is not None)]
    for app in apps:
        yield from app.registered_commands


def _guarded(application: typer.Typer) -> None:
    """Wrap every command, those of groups too, once:
    - NaN and ±infinity in its number options are refused (``non_finite_option``) before it
      reads anything, as a usage error: one line, exit code 2;
    - Ctrl-C (or SIGTERM, :class:`imucal.errors.Terminated`) inside it reaches the error
      boundary as :class:`Interrupted` (Typer would turn a KeyboardInterrupt into a silent
      exit 130), and a write to a pipe whose reader has gone
      as :class:`OutputPipeClosed` (click would end with exit code 1)."""
    import functools

    from imucal.errors import Interrupted, OutputPipeClosed, is_closed_pipe

    for info in _command_infos(application):
        callback = info.callback
        if callback is None or getattr(callback, "imucal_guarded", False):
            continue

        @functools.wraps(callback)
        def run(*args: Any, _callback: Any = callback, **kwargs: Any) -> Any:
            try:
                problem = non_finite_option(_callback, kwargs)
                if problem is not None:
                    raise ImucalError(problem)
                return _callback(*args, **kwargs)
            except KeyboardInterrupt:
                raise Interrupted() from None
            except OSError as exc:
                if is_closed_pipe(exc):
                    raise OutputPipeClosed() from None
                raise

        run.imucal_guarded = True  # type: ignore[attr-defined]
        info.callback = run


def _flag_of(callback: Any, name: str) -> str:
    """The option's flag as the user typed it (``--heading``) for the parameter ``name``."""
    import typing

    try:
        hint = typing.get_type_hints(callback, include_extras=True).get(name)
    except Exception:  # noqa: BLE001 - only the wording depends on it
        hint = None
    for meta in getattr(hint, "__metadata__", ()):
        decls = [d for d in getattr(meta, "param_decls", ()) or () if d.startswith("--")]
        if decls:
            return decls[0]
    return "--" + name.replace("_", "-")


def non_finite_option(callback: Any, values: dict[str, Any]) -> str | None:
    """The one-line error for the first option given NaN or ±infinity, else None. click's
    float type takes "nan" and "inf"; no imucal option means either (a window, a heading, a
    time constant, a temperature coefficient), and a NaN would otherwise flow into the numbers
    of a result (a calibration with a NaN bias) or end as an internal error."""
    import math

    for name, value in values.items():
        items = value if isinstance(value, (list, tuple)) else (value,)
        bad = [v for v in items if isinstance(v, float) and not math.isfinite(v)]
        if bad:
            return f"{_flag_of(callback, name)} {bad[0]:g}: give a finite number"
    return None


def modules_for(args: list[str]) -> tuple[str, ...]:
    """The command modules a run with these arguments needs: the invoked command's, or all
    of them for help at the top, no command or a name that is not a command."""
    for arg in args:
        if arg in ("-h", "--help"):
            return _MODULES
        if not arg.startswith("-"):
            return (COMMANDS[arg],) if arg in COMMANDS else _MODULES
    return _MODULES


def _paragraphs(text: str) -> str:
    """Help text with each paragraph on one line: docstrings are wrapped at the source's width,
    and a help screen that kept those breaks would cut sentences in the middle."""
    return "\n\n".join(" ".join(p.split()) for p in inspect.cleandoc(text).split("\n\n"))


def _unwrap_help(application: typer.Typer) -> None:
    for info in application.registered_commands:
        text = info.help or (info.callback.__doc__ if info.callback else None)
        if text:
            info.help = _paragraphs(text)


def _flags_without_a_value() -> None:
    """Recent Typer prints every option's type in help, flags included (``--json <bool>``), as
    if a flag took a value: print flags bare, as click does. (Older Typer has no such column.)"""
    option = getattr(getattr(typer, "core", None), "TyperOption", None)
    show = getattr(option, "display_type_rich", None)
    if option is None or show is None or getattr(show, "imucal_flags", False):
        return

    def display_type_rich(self: Any, ctx: Any) -> str | None:
        if getattr(self, "is_flag", False) and not getattr(self, "count", False):
            return None
        return show(self, ctx)

    display_type_rich.imucal_flags = True  # type: ignore[attr-defined]
    option.display_type_rich = display_type_rich


_NOT_LIGHT = object()


def light_value(param: Any, value: Any, ctx: Any) -> Any:
    """What Typer's coercion makes of ``value`` for the values it leaves as they are, or
    ``_NOT_LIGHT``: None; a default already of its annotated type (an enum member, an int, a
    float, a str, without bounds or a parser); a path given as a string, through Typer's own
    path checks. Those need no pydantic TypeAdapter (below)."""
    from pathlib import Path

    desc = param.type_descriptor
    info = desc.parameter_info
    many = param.multiple or param.nargs != 1
    if value is None:  # as Typer's RuntimeParam.coerce: () only for a repeated or variadic
        return () if param.multiple or param.nargs == -1 else None  # one (a pair: None)
    ann = desc.annotation
    if many or info.parser is not None or desc.file_annotation is not None:
        return _NOT_LIGHT
    if ann is Path and isinstance(value, str):
        from typer._param_types import coerce_cli_path

        return coerce_cli_path(Path(value), info, path_type=info.path_type or Path,
                               param=param, ctx=ctx)
    if type(value) is ann and (ann in (int, float, str) or issubclass(ann, enum.Enum)):
        if desc.is_ranged:
            return _NOT_LIGHT
        return value
    return _NOT_LIGHT


class _Ready:
    """A runtime parameter whose coercion is done (``light_value``'s)."""

    def __init__(self, value: Any) -> None:
        self.value = value

    def coerce(self, value: Any, param: Any, ctx: Any) -> Any:
        return self.value


def _values_without_pydantic() -> None:
    """Recent Typer coerces every parameter's value through a pydantic TypeAdapter, and
    importing pydantic for it costs more than a third of numpy's import — on every command
    (issue 19 item 3). The values it would return unchanged (``light_value``) skip the
    adapter; any other value (a user's number or choice) still goes through Typer's own
    coercion, so its result and its error messages are Typer's. Typer without these internals:
    nothing changes."""
    core = getattr(typer, "core", None)
    parameter = getattr(core, "_TyperParameter", None)
    process = getattr(parameter, "process_value", None)
    if parameter is None or process is None or getattr(process, "imucal_light", False) or \
            not hasattr(parameter, "get_runtime_param"):
        return
    try:
        from typer._param_types import coerce_cli_path  # noqa: F401 - what light_value uses
    except ImportError:
        return

    def process_value(self: Any, ctx: Any, value: Any) -> Any:
        if getattr(self, "_runtime_param", 0) is None and hasattr(self, "type_descriptor"):
            light = light_value(self, value, ctx)
            if light is not _NOT_LIGHT:
                self._runtime_param = _Ready(light)
                try:
                    return process(self, ctx, value)
                finally:
                    self._runtime_param = None
        return process(self, ctx, value)

    process_value.imucal_light = True  # type: ignore[attr-defined]
    parameter.process_value = process_value


_flags_without_a_value()
_values_without_pydantic()

_full_app: typer.Typer | None = None


def __getattr__(name: str) -> Any:
    """``imucal.cli.app``: the app with every command (built on first use)."""
    global _full_app
    if name == "app":
        if _full_app is None:
            _full_app = build_app()
        return _full_app
    raise AttributeError(name)


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _command_path(args: list[str]) -> str:
    """``imucal CMD`` for a usage error that carries no context (the option parser's, such as
    ``report --summary`` without its value), so that its hint points at the command's help:
    the first argument that is not an option, when it is a command."""
    for arg in args:
        if not arg.startswith("-"):
            return f"imucal {arg}" if arg in COMMANDS else "imucal"
    return "imucal"


_CHOICE_ERROR = re.compile(r"^(?:Value error, )?(?P<value>'.*') is not one of (?P<choices>.*?)\.?$",
                           re.DOTALL)
"""Typer's (pydantic's) wording of a value that is not one of an option's choices."""


def _not_a_choice(exc: Exception) -> str | None:
    """A value that is not one of a choice option's choices, in the project's words
    (``--method bogus: not a method; choose one of gyro, accel, …``) instead of the
    validator's ("Value error, 'bogus' is not one of 'gyro', …"); None for any other error."""
    match = _CHOICE_ERROR.match(getattr(exc, "message", "") or "")
    param = getattr(exc, "param", None)
    if match is None or param is None:
        return None
    opts = [o for o in getattr(param, "opts", []) if o.startswith("--")]
    name = (param.name or "value").replace("_", " ")
    flag = max(opts, key=len) if opts else name.upper()
    value = match["value"][1:-1]
    choices = ", ".join(c.strip().strip("'") for c in match["choices"].split(","))
    return f"{flag} {value}: not a {name}; choose one of {choices}"


def _pair_cut_short(exc: Exception, args: list[str]) -> str | None:
    """click's "Option '--gyro-gm' requires 2 arguments." for an option of several values
    given its values joined in one (``--gyro-gm 0.05,20`` last on the line), in the words
    the option's own parser has for that value — what it says where the joined value is not
    the line's last (``Invalid value for '--gyro-gm': '0.05,20' is not a number: give σ and
    the correlation time as two numbers separated by a space …``, commands/simulate.py
    ``_gm_number``); None for any other error, or values the parser takes (then click's words
    stand: a value is missing)."""
    name = getattr(exc, "option_name", None)
    if not name or "requires" not in (getattr(exc, "message", "") or ""):
        return None
    cmd = _command_path(args).removeprefix("imucal").strip()
    if not cmd:
        return None
    command = getattr(typer.main.get_command(build_app(modules_for(args))), "commands",
                      {}).get(cmd)
    param = next((p for p in getattr(command, "params", ()) if name in getattr(p, "opts", ())),
                 None)
    info = getattr(getattr(param, "type_descriptor", None), "parameter_info", None)
    parser = getattr(info, "parser", None)
    if param is None or parser is None or getattr(param, "nargs", 1) < 2:
        return None
    at = max((i for i, a in enumerate(args) if a == name or a.startswith(name + "=")),
             default=None)
    if at is None:
        return None
    given = args[at + 1:]
    if args[at] != name:
        given = [args[at].split("=", 1)[1], *given]
    for value in given:
        try:
            parser(value)
        except ValueError as err:
            return f"Invalid value for '{name}': {err}"
    return None


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings for users (ImucalWarning) as one line, in the style of every command's own
    warnings (``commands.common.warn``: "warning: …"); library warnings (NumPy's invalid
    value, matplotlib's) are not the user's business and are dropped (IMUCAL_DEBUG shows them)."""
    from imucal.errors import ImucalWarning

    if issubclass(category, ImucalWarning):
        from imucal.commands.common import warn

        warn(_one_line(message))


def _click_exceptions():
    """click's exception classes as Typer raises them (recent Typer vendors click)."""
    try:
        from typer._click import exceptions
    except ImportError:  # Typer that uses click itself
        from click import exceptions
    return exceptions


def _interrupted(kept: str) -> None:
    """The one line for Ctrl-C or SIGTERM: what was kept (the command's words, or that no
    output is left half-written), and exit code 130 (128 + SIGINT, as shells report it), 143
    after SIGTERM (128 + SIGTERM; imucal.errors.interrupt_exit_code)."""
    from imucal.errors import NOTHING_HALF_WRITTEN, interrupt_exit_code

    if "imucal.io.output" in sys.modules:  # a temporary a thread still held (none, as a rule)
        sys.modules["imucal.io.output"].remove_temporaries()
    try:
        print(f"imucal: interrupted; {_one_line(kept or NOTHING_HALF_WRITTEN)}", file=sys.stderr)
    except OSError:  # after SIGHUP the terminal may be gone (EIO): the exit code still tells,
        _to_devnull()  # and the interpreter's last flush must not fail (it would exit 120)
    sys.exit(interrupt_exit_code())


def _to_devnull() -> None:
    """Point stdout and stderr at /dev/null: what is left to print has nowhere to go."""
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        for fd in (1, 2):
            os.dup2(devnull, fd)
        os.close(devnull)


def _terminal_gone(exc: OSError) -> bool:
    """An I/O error writing to the terminal after SIGHUP (the SSH session dropped): the run
    was interrupted, not failed (what it kept is kept: capture closed its file first)."""
    import errno

    from imucal.errors import terminated

    return terminated() and exc.errno == errno.EIO


CLOSED_PIPE_EXIT = 141
"""Exit code when the reader of imucal's output closed the pipe (`imucal export X -o
/dev/stdout | head`): 128 + SIGPIPE, what a shell reports for cat, seq or grep cut off the same
way, so a script with `set -o pipefail` sees imucal as it sees them (the output was not all
read), and nothing is printed: the reader stopped on purpose, it is not an error to word.
(Exit 0 would call a cut-off export complete.) Outputs to files are cleaned up as on any other
error before the exit (no half-written file stays)."""


def _closed_pipe() -> None:
    """End quietly after the reader closed the pipe: stdout is pointed at /dev/null first, so
    that the interpreter's last flush of the lost bytes does not fail with its own message."""
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    sys.exit(CLOSED_PIPE_EXIT)


def _caused_by_interrupt(exc: BaseException) -> bool:
    seen = 0
    cause: BaseException | None = exc
    while cause is not None and seen < 20:
        if isinstance(cause, KeyboardInterrupt):
            return True
        cause, seen = cause.__cause__ or cause.__context__, seen + 1
    return False


def _ascii_fallback(exc: UnicodeError) -> tuple[str, int]:
    """The codec error handler: each character the stream cannot encode as its ASCII fallback."""
    if not isinstance(exc, UnicodeEncodeError):
        raise exc
    from imucal.console_text import FALLBACKS

    return "".join(FALLBACKS.get(ch, "?") for ch in exc.object[exc.start:exc.end]), exc.end


def degrade_console_encoding() -> None:
    """Point stdout and stderr at an error handler that writes ASCII fallbacks for what their
    encoding cannot hold (an ISO-8859-1 locale, ``PYTHONIOENCODING=cp1252``): a run that worked
    ends as one (docs/conventions.md §3), its tables readable; files are UTF-8 regardless."""
    import codecs

    try:
        codecs.lookup_error("imucal-ascii")
    except LookupError:
        codecs.register_error("imucal-ascii", _ascii_fallback)
    for stream in (sys.stdout, sys.stderr):
        enc = (getattr(stream, "encoding", None) or "").lower().replace("-", "").replace("_", "")
        reconfigure = getattr(stream, "reconfigure", None)
        if reconfigure is None or enc.startswith("utf"):
            continue
        with contextlib.suppress(Exception):  # a wrapped or closed stream: leave it as it is
            stream.flush()
            reconfigure(errors="imucal-ascii")


def main() -> None:
    """Entry point (:func:`_main`), SIGTERM taken as Ctrl-C while it runs (docs/conventions.md
    §3: the same clean-up and line, exit code 143; imucal.errors.Terminated)."""
    from imucal.errors import install_sigterm, restore_sigterm

    before = install_sigterm()
    try:
        _main()
    finally:
        restore_sigterm(before)


def _main() -> None:
    """Entry point: user errors become one line on stderr and exit code 2, never a traceback.

    The boundary (docs/conventions.md §3): ImucalError and usage errors are one line with exit
    code 2; OS errors (a missing folder, no permission, a full disk) are worded as such, not
    as internal errors; anything else is an internal error with a hint to report it."""
    import warnings

    degrade_console_encoding()
    click = _click_exceptions()
    debug = bool(os.environ.get("IMUCAL_DEBUG"))
    if not debug:
        warnings.showwarning = _show_warning
    try:
        rv = build_app(modules_for(sys.argv[1:]))(standalone_mode=False,
                                                  prog_name="imucal")
        if rv == 130:  # Typer's answer to a Ctrl-C outside a command (while parsing)
            _interrupted("")
        sys.exit(rv if isinstance(rv, int) else 0)
    except click.NoArgsIsHelpError as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except click.UsageError as exc:
        cmd = exc.ctx.command_path if exc.ctx is not None else _command_path(sys.argv[1:])
        choice = _not_a_choice(exc)
        if choice is not None:
            print(f"imucal: error: {choice}", file=sys.stderr)
        else:
            message = _pair_cut_short(exc, sys.argv[1:]) or \
                _one_line(exc.format_message()).replace(": Value error, ", ": ")
            print(f"imucal: error: {message} (`{cmd} --help` lists the options)",
                  file=sys.stderr)
        sys.exit(2)
    except click.ClickException as exc:
        print(f"imucal: error: {_one_line(exc.format_message())}", file=sys.stderr)
        sys.exit(exc.exit_code)
    except (getattr(click, "Abort", typer.Abort), typer.Abort):
        print("imucal: aborted", file=sys.stderr)
        sys.exit(1)
    except ImucalError as exc:
        if debug:
            raise
        print(f"imucal: error: {_one_line(exc)}", file=sys.stderr)
        sys.exit(2)
    except (KeyboardInterrupt, Interrupted) as exc:
        _interrupted(getattr(exc, "kept", ""))
    except (BrokenPipeError, OutputPipeClosed):
        _closed_pipe()
    except MemoryError:
        print("imucal: error: out of memory; process a shorter session or fewer samples",
              file=sys.stderr)
        sys.exit(1)
    except OSError as exc:
        from imucal.errors import is_closed_pipe
        from imucal.io.output import describe_os_error

        if is_closed_pipe(exc):
            _closed_pipe()
        if _terminal_gone(exc):
            _to_devnull()
            _interrupted("")
        if debug:
            raise

        print(f"imucal: error: {_one_line(describe_os_error(exc))}", file=sys.stderr)
        sys.exit(2)
    except RecursionError:
        if debug:
            raise
        print("imucal: error: an input is nested too deeply to read", file=sys.stderr)
        sys.exit(2)
    except Exception as exc:  # noqa: BLE001 - the promise is: no traceback for users
        if _caused_by_interrupt(exc):  # Ctrl-C inside an import: numpy/numba re-raise it
            _interrupted("")  # as ImportError("initialization failed")
        if debug:
            raise
        print(f"imucal: internal error: {type(exc).__name__}: {_one_line(exc)} "
              "(set IMUCAL_DEBUG=1 for a traceback, and please report it)", file=sys.stderr)
        sys.exit(1)
