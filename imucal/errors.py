"""The one exception type the CLI turns into a one-line message and a non-zero exit code."""


class ImucalError(Exception):
    """A problem with the user's input or environment, stated with its fix.

    The message is shown to the user as it is, on one line, without a traceback.
    """


class ImucalWarning(UserWarning):
    """Something the user should know that does not stop the command (e.g. a truncated file)."""
