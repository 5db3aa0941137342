"""The one exception type the CLI turns into a one-line message and a non-zero exit code."""


class ImucalError(Exception):
    """A problem with the user's input or environment, stated with its fix.

    The message is shown to the user as it is, on one line, without a traceback.
    """


class ImucalWarning(UserWarning):
    """Something the user should know that does not stop the command (e.g. a truncated file)."""


class Interrupted(BaseException):
    """Ctrl-C or SIGTERM, carrying what was kept ("the capture so far is saved in run.mcap"):
    the error boundary (imucal/cli.py) prints ``imucal: interrupted; <kept>`` and exits with
    130, or 143 after SIGTERM (:func:`interrupt_exit_code`).

    A BaseException, as KeyboardInterrupt is, so that no ``except Exception`` takes it for an
    error; and not a KeyboardInterrupt, which Typer turns into a silent exit code."""

    def __init__(self, kept: str = "") -> None:
        super().__init__(kept)
        self.kept = kept


class Terminated(KeyboardInterrupt):
    """SIGTERM (what ``timeout``, systemd, ``docker stop`` and batch schedulers send), raised in
    the main thread by the handler imucal.cli installs (:func:`install_sigterm`). A
    KeyboardInterrupt, so that every command takes it exactly as Ctrl-C — the same clean-up of
    its temporary outputs, the same ``imucal: interrupted; …`` line — and only the exit code
    differs: 143, 128 + SIGTERM (docs/conventions.md §3; :func:`interrupt_exit_code`)."""


_SIGNALS_SEEN: set[int] = set()
"""The interrupting signals this process received (:func:`note_signal`)."""


def note_signal(signum: int) -> None:
    """Remember that ``signum`` interrupted this run: the exit code says which (a command that
    takes SIGTERM itself, as capture's stop button, notes it here)."""
    _SIGNALS_SEEN.add(int(signum))


TERMINATING = ("SIGTERM", "SIGHUP")
"""The signals taken as Ctrl-C (:class:`Terminated`): SIGTERM (``timeout``, systemd, ``docker
stop``) and SIGHUP (the terminal or SSH session gone: `capture --duration 600` on a Raspberry Pi
over SSH when the connection drops; session 12 T12-2 addendum). Those the platform has."""


def terminating_signals() -> list[int]:
    """The numbers of :data:`TERMINATING` this platform has (Windows has no SIGHUP)."""
    import signal

    return [int(getattr(signal, n)) for n in TERMINATING if hasattr(signal, n)]


def terminating_signal() -> int | None:
    """Which of :data:`TERMINATING` interrupted this run (the first), or None."""
    for n in terminating_signals():
        if n in _SIGNALS_SEEN:
            return n
    return None


def terminated() -> bool:
    """Whether SIGTERM or SIGHUP has interrupted this run."""
    return terminating_signal() is not None


def signal_name(signum: int) -> str:
    """"SIGTERM", "SIGHUP" …"""
    import signal

    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def interrupt_exit_code() -> int:
    """The exit code of an interrupted run: 128 + the signal, as shells report a process it
    ends — 143 after SIGTERM, 129 after SIGHUP, else 130 (SIGINT, Ctrl-C)."""
    import signal

    return 128 + (terminating_signal() or int(signal.SIGINT))


def _on_sigterm(signum: int, frame: object) -> None:
    first = not terminated()
    note_signal(signum)
    if first:  # a second signal while the first's clean-up runs would cut the clean-up short
        raise Terminated()


def take_signals(handler: object) -> dict[int, object]:
    """Install ``handler`` for every signal of :data:`TERMINATING` that is not ignored (a
    parent's SIG_IGN stays: ``nohup imucal capture …`` keeps running when the terminal goes);
    main thread only. Returns what it replaced, for :func:`restore_signals`."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return {}
    before: dict[int, object] = {}
    for n in terminating_signals():
        old = signal.getsignal(n)
        if old == signal.SIG_IGN:
            continue
        signal.signal(n, handler)  # type: ignore[arg-type]
        before[n] = old
    return before


def restore_signals(before: dict[int, object]) -> None:
    """Put back the handlers :func:`take_signals` replaced."""
    import signal

    for n, old in before.items():
        signal.signal(n, old)  # type: ignore[arg-type]


def install_sigterm() -> dict[int, object]:
    """Take SIGTERM and SIGHUP as Ctrl-C (:class:`Terminated`) from here on, a new run (no
    signal seen yet), unless the parent set one ignored (then it stays ignored, as for any
    program). Only in the main thread (a signal handler lives there). Returns the handlers it
    replaced, for :func:`restore_sigterm`."""
    _SIGNALS_SEEN.clear()
    return take_signals(_on_sigterm)


def restore_sigterm(before: dict[int, object] | None) -> None:
    """Put back the handlers :func:`install_sigterm` replaced (a run inside another program,
    as the tests' in-process runs, leaves its signals as they were)."""
    if before:
        restore_signals(before)


class OutputPipeClosed(BaseException):
    """The reader of a pipe imucal writes to has gone (`imucal export X -o /dev/stdout |
    head`): the error boundary ends quietly with exit code 141 (imucal/cli.py). A
    BaseException, so that click, which ends a command on a broken pipe with exit code 1 of
    its own, and any ``except Exception`` leave it to the boundary."""


def is_closed_pipe(exc: BaseException) -> bool:
    """An error writing to a pipe whose reader has gone (``imucal export … -o /dev/stdout |
    head``): not the user's error, and no output of imucal's is at stake."""
    import errno

    return isinstance(exc, OSError) and (isinstance(exc, BrokenPipeError)
                                         or exc.errno == errno.EPIPE)


NOTHING_HALF_WRITTEN = ("no output is left half-written: each one is renamed into place only "
                        "when complete")
"""What every command keeps when interrupted, unless it says more (imucal.io.output)."""


def reissue_developer_warnings(caught: list) -> list:
    """The warnings of a ``catch_warnings(record=True)`` block that are the user's business;
    a ResourceWarning among them (the garbage collector finding a file some code left open —
    a developer's diagnostic, ignored by default outside tests) is issued again, to Python's
    own filters and handler, never worded as the input's warning."""
    import warnings

    kept = []
    for w in caught:
        if issubclass(w.category, ResourceWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)
        else:
            kept.append(w)
    return kept
