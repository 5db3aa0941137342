"""The one exception type the CLI turns into a one-line message and a non-zero exit code."""


class ImucalError(Exception):
    """A problem with the user's input or environment, stated with its fix.

    The message is shown to the user as it is, on one line, without a traceback.
    """


class ImucalWarning(UserWarning):
    """Something the user should know that does not stop the command (e.g. a truncated file)."""


class Interrupted(BaseException):
    """Ctrl-C, carrying what was kept ("the capture so far is saved in run.mcap"): the error
    boundary (imucal/cli.py) prints ``imucal: interrupted; <kept>`` and exits with 130.

    A BaseException, as KeyboardInterrupt is, so that no ``except Exception`` takes it for an
    error; and not a KeyboardInterrupt, which Typer turns into a silent exit code."""

    def __init__(self, kept: str = "") -> None:
        super().__init__(kept)
        self.kept = kept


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
