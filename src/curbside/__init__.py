"""curbside: street LiDAR to maps people use."""
import logging

from ._version import __version__

# A library logs, it does not configure logging: without a handler of the application's, nothing
# is printed (the CLI installs its own).
logging.getLogger(__name__).addHandler(logging.NullHandler())

from .cloud import Cloud  # noqa: E402
from .errors import CurbsideError  # noqa: E402
from .io import iter_chunks, read, write  # noqa: E402

__all__ = ["Cloud", "CurbsideError", "read", "write", "iter_chunks", "__version__"]
