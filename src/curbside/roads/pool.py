"""The ride's jobs in order, a few in flight, on the tile engine's worker pool.

The pool itself is :func:`curbside.pipeline.executor.worker_pool` (fresh forkserver workers), the
one the tile engine runs on; what the ride adds is reading its frames lazily and handing results
back in ride order, so a long ride never sits in memory.
"""
from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor

from ..pipeline.executor import worker_pool

#: Jobs in flight per worker: enough to keep each busy, few enough that a long ride never sits in memory.
IN_FLIGHT_PER_WORKER = 4


def in_order(function: Callable, jobs: Iterable[tuple], workers: int = 1) -> Iterator[tuple]:
    """Yield ``(context, function(job))`` for each ``(context, job)`` of ``jobs``, in order; with
    ``workers`` > 1 from a process pool (:func:`process_pool`) with a few jobs in flight, so a long
    ride never sits in memory (``jobs`` is read lazily either way).

    Parameters
    ----------
    function : callable
        Applied to each job (picklable where ``workers`` > 1).
    jobs : iterable of (context, job)
        Read lazily.
    workers : int, optional
        Processes.

    Yields
    ------
    (context, result)
    """
    # more processes than cores run no faster, and each one (and each job in flight) holds a
    # frame's arrays: --workers 1000000000 must not read the whole ride ahead
    workers = max(1, min(int(workers), os.cpu_count() or 1))
    if workers <= 1:
        for context, job in jobs:
            yield context, function(job)
        return
    pool = process_pool(workers)
    pending: deque = deque()
    try:
        for context, job in jobs:
            pending.append((context, pool.submit(function, job)))
            if len(pending) > IN_FLIGHT_PER_WORKER * workers:
                context0, future = pending.popleft()
                yield context0, future.result()
        while pending:
            context0, future = pending.popleft()
            yield context0, future.result()
    finally:
        pool.shutdown(cancel_futures=True)


def process_pool(workers: int) -> ProcessPoolExecutor:
    """The tile engine's worker pool (fresh forkserver workers: a fork would copy the LAZ codec's and
    numba's thread pools in whatever state their locks are).

    Parameters
    ----------
    workers : int
        Processes.

    Returns
    -------
    concurrent.futures.ProcessPoolExecutor
    """
    return worker_pool(workers)
