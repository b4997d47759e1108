"""One errors module: every problem a user can act on is a CurbsideError subclass.

The CLI catches CurbsideError, prints its one-line message and exits with code 2.
"""


class CurbsideError(Exception):
    """Base class: the message names the problem and, where possible, the fix."""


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
