"""curbside: street LiDAR to maps people use."""
__version__ = "0.1.0"

from .cloud import Cloud  # noqa: E402
from .errors import CurbsideError  # noqa: E402
from .io import iter_chunks, read, write  # noqa: E402

__all__ = ["Cloud", "CurbsideError", "read", "write", "iter_chunks", "__version__"]
