"""A file lock around numba's on-disk cache, so processes that share a cache folder cannot corrupt it.

numba writes its cache without a lock (numba issues #4807 and #10128). Each jitted function has one
index file mapping signatures to numbered data files. To add an entry a process reads the index,
takes the first free number, writes the index, then writes the data file. Two processes that compile
*different* signatures of one function at once can both take number 1: the index then names the
second signature's file while the file holds the first's machine code, and the next process to load
it jumps into the wrong code and segfaults. curbside starts such processes itself (the tile engine's
pool, the ride's pool, Dask workers on one host), all sharing the package's ``__pycache__``.

numba calls :func:`install` through its ``numba_extensions`` entry point (``pyproject.toml``) in every
process before it compiles anything. It wraps the two cache-file operations, ``save`` (read index,
choose a name, write both files) and ``load`` (read index, read data), in an exclusive ``flock`` on
one lock file per function, so each runs whole or not at all as seen from other processes. The lock
is held only while cache files are read or written, never while compiling. Where ``fcntl`` is missing
(Windows) or numba's cache class has changed shape, nothing is patched and numba behaves as before.
"""
from __future__ import annotations

import contextlib
import functools
import os

_INSTALLED = False


@contextlib.contextmanager
def _locked(index_path: str, create_folder: bool):
    """Hold an exclusive lock on ``index_path + '.lock'`` (no lock when the cache folder is absent
    and ``create_folder`` is false: there is nothing to read then)."""
    import fcntl

    folder = os.path.dirname(index_path)
    if not os.path.isdir(folder) and not create_folder:
        yield
        return
    fd = None
    try:
        os.makedirs(folder, exist_ok=True)
        # read-only is enough for flock: a cache folder shared by several users (mode 1777) holds
        # lock files other users made, which this user may not open for writing
        fd = os.open(index_path + ".lock", os.O_RDONLY | os.O_CREAT, 0o666)
        fcntl.flock(fd, fcntl.LOCK_EX)
    except OSError:
        pass  # no lock to be had (a read-only cache, a file system without flock): numba's own behaviour
    try:
        yield
    finally:
        if fd is not None:
            os.close(fd)  # closing releases the lock


def _with_lock(method, create_folder: bool):
    @functools.wraps(method)
    def locked(self, *args, **kwargs):
        with _locked(self._index_path, create_folder):
            return method(self, *args, **kwargs)

    locked.__curbside_locked__ = True
    return locked


def install() -> None:
    """Patch numba's ``IndexDataCacheFile.save``/``load`` to run under a per-function file lock
    (idempotent; a no-op where ``fcntl`` or the expected numba internals are missing)."""
    global _INSTALLED
    if _INSTALLED:
        return
    _INSTALLED = True
    try:
        import fcntl  # noqa: F401  (POSIX only)

        from numba.core import caching
    except ImportError:
        return
    cache_file = getattr(caching, "IndexDataCacheFile", None)
    if cache_file is None or not all(hasattr(cache_file, name) for name in ("save", "load", "__init__")):
        return
    for name, create_folder in (("save", True), ("load", False)):
        method = getattr(cache_file, name)
        if not getattr(method, "__curbside_locked__", False):
            setattr(cache_file, name, _with_lock(method, create_folder))
