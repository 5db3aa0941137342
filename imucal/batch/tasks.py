"""One file of a batch: the single-file command run in its ``--json`` mode, as a Dask task.

A task runs the command's own function (``imucal.commands.<name>``) with ``json_out=True`` and
takes the one JSON object it prints on stdout (docs/conventions.md §3: with ``--json`` a command
prints exactly one JSON object and nothing else). So a batch row holds exactly what
``imucal <command> FILE --json`` prints — same options, same library call, same numbers — and
the command stays the only place its options and its JSON are defined.

Every task runs with one BLAS/OpenMP thread (threadpoolctl) and one numba thread: one task per
core is the batch's parallelism, more threads per task only oversubscribe the cores (≈ 50 %
slower with two workers on two cores), and a fixed thread count fixes BLAS's summation order, so
a row has the same digits serially, on local workers and on any cluster — those of the
single-file command run with one BLAS thread (``OPENBLAS_NUM_THREADS=1``; with more threads a
fit's last digits, ≈ 1e-12 relative, can differ).

A bad file is not an exception of the task: it becomes a row with ``ok: false`` and the one-line
message the command would have printed (the same wording as the error boundary, imucal/cli.py).
Only a dead worker fails a task, and Dask then retries it elsewhere (imucal/batch/runner.py).

A task first gives its process glibc's usual large-allocation thresholds if the environment took
them away, as Dask's nanny does on every worker (imucal/batch/malloc.py).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import time
import warnings
from pathlib import Path
from typing import Any

COMMANDS: dict[str, tuple[str, str]] = {
    "calibrate": ("imucal.commands.calibrate", "calibrate_cmd"),
    "drift": ("imucal.commands.drift", "drift_cmd"),
    "fuse": ("imucal.commands.fuse", "fuse_cmd"),
    "tempcal": ("imucal.commands.tempcal", "tempcal_cmd"),
    "report": ("imucal.commands.report", "report_cmd"),
}
"""The commands a batch runs: module and function of each single-file command."""

PER_FILE_OUTPUTS: dict[str, tuple[str, ...]] = {
    "calibrate": ("output",),
    "drift": ("kalibr",),
    "fuse": ("output",),
    "tempcal": ("output", "ardupilot", "px4"),
    "report": ("output", "summary"),
}
"""Options that name one output file: a batch cannot give every file the same one, so they are
not batch options (``batch report`` writes each board's report into ``--report-dir``)."""


ROW_KEYS = frozenset({"file", "ok", "error", "batch"})
"""A batch row's own keys; the rest of the row is the command's JSON object."""


def command_function(command: str):
    """The single-file command's function (its signature holds the command's options)."""
    import importlib

    if command not in COMMANDS:
        from imucal.errors import ImucalError

        raise ImucalError(f"batch runs {', '.join(COMMANDS)}, not {command!r}")
    module, name = COMMANDS[command]
    return getattr(importlib.import_module(module), name)


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _error_text(exc: BaseException) -> str:
    """The one line the error boundary (imucal/cli.py) prints for this exception."""
    from imucal.errors import ImucalError

    if isinstance(exc, ImucalError):
        return _one_line(exc)
    if isinstance(exc, OSError):
        from imucal.io.output import describe_os_error

        return _one_line(describe_os_error(exc))
    if isinstance(exc, MemoryError):
        return "out of memory; process a shorter session or fewer samples"
    if isinstance(exc, RecursionError):
        return "an input is nested too deeply to read"
    click_error = _click_message(exc)
    if click_error is not None:
        return click_error
    return f"internal error: {type(exc).__name__}: {_one_line(exc)}"


def _click_message(exc: BaseException) -> str | None:
    try:
        from typer._click import exceptions
    except ImportError:  # Typer that uses click itself
        from click import exceptions  # type: ignore[no-redef]
    if isinstance(exc, exceptions.ClickException):
        return _one_line(exc.format_message())
    return None


def run_file(command: str, path: str, options: dict[str, Any],
             report_path: str | None = None) -> dict[str, Any]:
    """Run ``imucal <command> path --json`` with ``options`` (the command function's keyword
    arguments) in this process; the batch row for the file.

    The row: ``file``, ``ok``, ``error`` (the one-line message, or None), ``batch``
    (``board``: see :func:`imucal.batch.identity.board_identity`; ``warnings``: what the
    command printed on stderr, one line each; ``seconds``: the task's own time; ``worker``: its
    process id), and then the keys of the command's JSON object (for ``report``: ``report``, the
    report file, and ``summary``, its summary numbers)."""
    t0 = time.perf_counter()
    from imucal.batch.malloc import restore_malloc

    restore_malloc()  # a Dask worker's MALLOC_TRIM_THRESHOLD_ halves the speed (malloc.py)
    out, err = io.StringIO(), io.StringIO()
    obj: dict[str, Any] = {}
    error: str | None = None
    notes: list[str] = []
    caught: list[warnings.WarningMessage] = []
    try:
        fn = command_function(command)
        kwargs = dict(options)
        if command == "report":
            if report_path is None:
                raise ValueError("batch report needs a report path per file")
            from imucal.batch.runner import report_summary_path

            summary = str(report_summary_path(report_path))
            kwargs.update(output=Path(report_path), summary=Path(summary))
        else:
            kwargs["json_out"] = True
        from threadpoolctl import threadpool_limits

        with warnings.catch_warnings(record=True) as caught, threadpool_limits(limits=1), \
                _one_numba_thread(), contextlib.redirect_stdout(out), \
                contextlib.redirect_stderr(err):
            warnings.simplefilter("always")
            fn(Path(path), **kwargs)
        notes = _notes(err.getvalue(), caught)
        if command == "report":
            obj = {"report": report_path, "summary": read_summary(summary)}
        else:
            obj = _the_json_object(out.getvalue())
    except Exception as exc:  # noqa: BLE001 - every failure of a file is its row's error
        error = _error_text(exc)
        notes = _notes(err.getvalue(), caught)  # a failure's row keeps what it warned first
    from imucal.batch.identity import board_identity

    board = board_identity(path, options)  # a file the command refused may name its board
    clash = ROW_KEYS.intersection(obj)
    if clash:  # never: the commands' JSON has none of these keys
        raise RuntimeError(f"{command} --json has the batch row's keys {sorted(clash)}")
    return {"file": path, "ok": error is None, "error": error,
            "batch": {"board": board, "warnings": notes,
                      "seconds": time.perf_counter() - t0, "worker": os.getpid()},
            **obj}


def command_json(row: dict[str, Any]) -> dict[str, Any]:
    """What ``imucal <command> FILE --json`` printed, from a batch row."""
    return {k: v for k, v in row.items() if k not in ROW_KEYS}


@contextlib.contextmanager
def _one_numba_thread():
    """numba's parallel kernels (the Allan sums) on one thread, like BLAS: one task per core."""
    try:
        import numba
    except ImportError:
        yield
        return
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(before)


def _notes(stderr: str, caught: list[warnings.WarningMessage]) -> list[str]:
    """What the command warned: its stderr lines, then the user warnings it issued."""
    return _stderr_lines(stderr) + [_one_line(w.message) for w in caught
                                    if _is_user_warning(w.category)]


def _is_user_warning(category: type[Warning]) -> bool:
    from imucal.errors import ImucalWarning

    return issubclass(category, ImucalWarning)


def _stderr_lines(text: str) -> list[str]:
    lines = [_one_line(s) for s in text.splitlines() if s.strip()]
    return [s.removeprefix("warning: ") for s in lines]


def _the_json_object(text: str) -> dict[str, Any]:
    text = text.strip()
    obj = json.loads(text)
    if not isinstance(obj, dict):
        raise ValueError("the command printed JSON that is not one object")
    return obj


def read_summary(path: str) -> dict[str, float | str]:
    """The numbers of a report's ``--summary`` CSV (imucal/report/session_report.py), keyed
    ``table.name[.axis]``; the gain-sweep grid is left out (its best value is kept)."""
    out: dict[str, float | str] = {}
    with open(path, newline="", encoding="utf-8") as f:
        for r in csv.DictReader(f):
            if r["table"] == "sweep" and "=" in r["name"]:
                continue
            key = f"{r['table']}.{r['name']}" + (f".{r['axis']}" if r["axis"] else "")
            try:
                out[key] = float(r["value"])
            except ValueError:
                out[key] = r["value"]
    return out
