"""What a job reports of the process it ran in: the tile jobs (:mod:`curbside.pipeline.worker`) and the
bucketing jobs (:mod:`curbside.pipeline.spill`) both hand it back, so a run can add up each
process's CPU once, start-up included; and :func:`settle_allocator`, which both call first."""
from __future__ import annotations

import os
import time


def process_usage() -> tuple[int, float]:
    """(pid, CPU seconds this process has used since it started)."""
    return os.getpid(), time.process_time()


# glibc mallopt parameters (malloc.h) and the values set by settle_allocator: the steady state glibc's
# dynamic thresholds reach by themselves (the mmap threshold grows to at most 32 MiB on 64-bit
# systems, and the trim threshold follows at twice it)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_TRIM_BYTES, _MMAP_BYTES = 64 << 20, 32 << 20
_SETTLED = []


def settle_allocator() -> bool:
    """Undo distributed's ``MALLOC_TRIM_THRESHOLD_=65536`` in this process (once; True if it did).

    Why: a Dask nanny starts every worker with that variable (config
    ``distributed.nanny.pre-spawn-environ``), so that freed memory goes back to the system at once.
    Setting any trim threshold also turns off glibc's dynamic mmap threshold, so every array over
    128 KiB is a fresh mmap whose pages fault in (and are zeroed) on first touch: a tile job, which
    makes hundreds of such temporaries, then used about 1.4x the CPU time of the same job in a local
    pool process (measured: a fixed numpy job's own thread 1.27 s in a pool, 3.27 s with the variable
    set, 3.10 s in a Dask worker as started, 1.31 s with it unset). A tile's memory is bounded by
    its tile either way. Only Dask's own value is undone; a value the user chose is left alone, and
    so is any system whose C library is not glibc.

    Returns
    -------
    bool
        True where the thresholds were set now; False where there was nothing to undo (no Dask
        value, not glibc) or it was done before in this process.
    """
    if _SETTLED or os.environ.get("MALLOC_TRIM_THRESHOLD_") != "65536":
        return False
    _SETTLED.append(True)
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        return bool(libc.mallopt(_M_MMAP_THRESHOLD, _MMAP_BYTES)) and bool(libc.mallopt(_M_TRIM_THRESHOLD, _TRIM_BYTES))
    except (OSError, AttributeError):  # not glibc: nothing to undo
        return False
