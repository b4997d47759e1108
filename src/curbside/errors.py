"""One errors module: every problem a user can act on is a CurbsideError subclass.

The CLI catches CurbsideError, prints its one-line message and exits with code 2.
"""


class CurbsideError(Exception):
    """Base class: the message names the problem and, where possible, the fix.

    The message is one line: a library's multi-line reason quoted in it (a ROS bag reader's) is
    joined, so the command line's error stays one line."""

    def __init__(self, *args):
        if len(args) == 1 and isinstance(args[0], str) and ("\n" in args[0] or "\r" in args[0]):
            args = (" ".join(args[0].split()),)
        super().__init__(*args)


class InputFileError(CurbsideError):
    """A file is missing, empty, truncated, corrupt or of an unknown kind."""


class FormatError(InputFileError):
    """The file's contents do not match its format."""


class CRSError(CurbsideError):
    """A CRS string cannot be parsed or a CRS is missing where one is needed."""


class ParameterError(CurbsideError, ValueError):
    """A stage parameter is out of its allowed range."""


class DataError(CurbsideError, ValueError):
    """The data are unusable for a stage: NaN coordinates, no ground, too few points ..."""


class ModelError(CurbsideError):
    """A persisted model cannot be loaded (other version, other features, corrupt)."""


class OutputError(CurbsideError):
    """An output cannot be written: no space left, a read-only folder, no permission, a folder busy
    with another run."""


class RunBudgetError(ParameterError):
    """A run would need more memory (or work) than its limit allows; the message gives the estimate."""


class Interrupted(KeyboardInterrupt):
    """The run was stopped by a signal (SIGINT as Ctrl-C, or SIGTERM); ``signum`` names it."""

    def __init__(self, signum: int = 2):
        super().__init__(signum)
        self.signum = signum
