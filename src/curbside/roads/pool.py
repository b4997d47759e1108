"""The ride's process pool: jobs run in order, a few in flight, in fresh worker processes.

A stand-in until the tile/pipeline executor of the scale work replaces it (issue 17).
"""
from __future__ import annotations

import multiprocessing
import os
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor

#: Jobs in flight per worker: enough to keep each busy, few enough that a long ride never sits in memory.
IN_FLIGHT_PER_WORKER = 4


def in_order(function: Callable, jobs: Iterable[tuple], workers: int = 1) -> Iterator[tuple]:
    """Yield ``(context, function(job))`` for each ``(context, job)`` of ``jobs``, in order; with
    ``workers`` > 1 from a process pool (:func:`process_pool`) with a few jobs in flight, so a long
    ride never sits in memory (``jobs`` is read lazily either way)."""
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
    """A process pool whose workers start from a fresh server process, not a fork of this one: a
    fork copies the LAZ codec's and numba's thread pools in whatever state their locks are, and a
    worker that then reads a LAZ file can hang for ever (seen under pytest)."""
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("forkserver"))
