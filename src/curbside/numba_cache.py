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
one lock file per function, so each runs whole or not at all as seen from other processes.

It also wraps ``Dispatcher.compile`` of a cached function called from outside any compile in a second
lock per function (``.compile.lock``): two processes that need the same kernel at once (the test
suite's two workers, the tile engine's pool) then compile it once, the second loading what the first
saved, instead of both spending the compile (curbside's road split alone takes about 100 s to compile
into an empty cache). Compiles nested inside another compile take no lock, so the in-process
``global_compiler_lock`` is never awaited while one is held; a compile lock not had within
``COMPILE_WAIT_S`` is given up and the kernel compiled unlocked, as numba does on its own. Where
``fcntl`` is missing (Windows) or numba's classes have changed shape, nothing is patched and numba
behaves as before.
"""
from __future__ import annotations

import contextlib
import functools
import os
import threading
import time

_INSTALLED = False
# longest wait for another process's compile of the same kernel before compiling it here as well
COMPILE_WAIT_S = 600.0
_COMPILING = threading.local()  # set while this thread runs a top-level compile


def _flock(fd: int, wait_s: float | None) -> bool:
    """Take an exclusive flock on ``fd``, waiting at most ``wait_s`` seconds (None: no limit)."""
    import fcntl

    if wait_s is None:
        fcntl.flock(fd, fcntl.LOCK_EX)
        return True
    deadline = time.monotonic() + wait_s
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.05)


@contextlib.contextmanager
def _locked(index_path: str, create_folder: bool, suffix: str = ".lock", wait_s: float | None = None):
    """Hold an exclusive lock on ``index_path + suffix`` (no lock when the cache folder is absent
    and ``create_folder`` is false: there is nothing to read then; none either when ``wait_s``
    passes without it)."""
    folder = os.path.dirname(index_path)
    if not os.path.isdir(folder) and not create_folder:
        yield
        return
    fd = None
    try:
        os.makedirs(folder, exist_ok=True)
        # read-only is enough for flock: a cache folder shared by several users (mode 1777) holds
        # lock files other users made, which this user may not open for writing
        fd = os.open(index_path + suffix, os.O_RDONLY | os.O_CREAT, 0o666)
        if not _flock(fd, wait_s):
            os.close(fd)
            fd = None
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


def _with_compile_lock(compile_method):
    """Wrap ``Dispatcher.compile`` so a top-level compile of a cached kernel holds its compile lock."""

    @functools.wraps(compile_method)
    def locked(self, sig):
        index_path = getattr(getattr(getattr(self, "_cache", None), "_cache_file", None), "_index_path", None)
        if index_path is None or getattr(_COMPILING, "active", False):
            return compile_method(self, sig)  # not cached, or nested in a compile this thread holds
        _COMPILING.active = True
        try:
            with _locked(index_path, True, ".compile.lock", COMPILE_WAIT_S):
                return compile_method(self, sig)
        finally:
            _COMPILING.active = False

    locked.__curbside_locked__ = True
    return locked


def install() -> None:
    """Patch numba's ``IndexDataCacheFile.save``/``load`` to run under a per-function file lock, and
    ``Dispatcher.compile`` under a per-function compile lock (idempotent; a no-op where ``fcntl`` or
    the expected numba internals are missing)."""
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
    try:
        from numba.core.dispatcher import Dispatcher
    except ImportError:
        return
    compile_method = getattr(Dispatcher, "compile", None)
    if compile_method is not None and not getattr(compile_method, "__curbside_locked__", False):
        Dispatcher.compile = _with_compile_lock(compile_method)
