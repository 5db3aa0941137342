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


def terminated() -> bool:
    """Whether SIGTERM has interrupted this run."""
    import signal

    return signal.SIGTERM in _SIGNALS_SEEN


def interrupt_exit_code() -> int:
    """The exit code of an interrupted run: 143 (128 + SIGTERM) after SIGTERM, else 130
    (128 + SIGINT), as shells report a process either signal ends."""
    import signal

    return 128 + (signal.SIGTERM if terminated() else signal.SIGINT)


def _on_sigterm(signum: int, frame: object) -> None:
    first = not terminated()
    note_signal(signum)
    if first:  # a second SIGTERM while the first's clean-up runs would cut the clean-up short
        raise Terminated()


def install_sigterm() -> object:
    """Take SIGTERM as Ctrl-C (:class:`Terminated`) from here on, a new run (no signal seen
    yet), unless the parent set it ignored (then it stays ignored, as for any program). Only
    in the main thread (a signal handler lives there). Returns the handler it replaced, for
    :func:`restore_sigterm` (None: nothing was replaced)."""
    import signal
    import threading

    _SIGNALS_SEEN.clear()
    if threading.current_thread() is not threading.main_thread():
        return None
    before = signal.getsignal(signal.SIGTERM)
    if before == signal.SIG_IGN:
        return None
    signal.signal(signal.SIGTERM, _on_sigterm)
    return before


def restore_sigterm(before: object) -> None:
    """Put back the handler :func:`install_sigterm` replaced (a run inside another program,
    as the tests' in-process runs, leaves its SIGTERM as it was)."""
    import signal

    if before is not None:
        signal.signal(signal.SIGTERM, before)  # type: ignore[arg-type]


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
