"""Where tiles run: in this process, on a local process pool (the default), or on a Dask
distributed cluster.  All three take the same jobs and the same function and hand back, per job,
its result or the exception it ended with, so a failed tile never hides the others.

Dask is imported only here, inside functions, so ``curbside --help`` does not pay for it.
"""
from __future__ import annotations

import logging
import os
import re
from collections.abc import Callable, Iterable, Iterator

from ..errors import CurbsideError, ParameterError

log = logging.getLogger(__name__)

# A Dask scheduler address: [tcp|tls|ucx|ws|wss://]HOST:PORT (HOST a name, IPv4 or [IPv6]); what
# distributed's parse_host_port takes, checked here so a typo is one line at once, not a traceback
# after the connect timeout.
ADDRESS = re.compile(r"^(?:(?:tcp|tls|ucx|ws|wss)://)?(?:[A-Za-z0-9._-]+|\[[0-9A-Fa-f:.]+\]):(\d{1,5})$")

# A tile whose worker died (killed, out of memory) is run again this many times before it is
# reported as failed.
RETRIES = 1


class WorkerLost(CurbsideError):
    """A worker process died while it ran a job (killed, out of memory)."""


class SchedulerUnreachable(CurbsideError):
    """The Dask scheduler named by --scheduler / DASK_SCHEDULER_ADDRESS does not answer."""


# Modules the fork server imports once, so that each worker forked from it starts with them (the
# worker's own imports were most of a worker's start-up; a retried tile's fresh worker paid them
# again). None of them starts a thread on import.
FORKSERVER_PRELOAD = ("__main__", "numpy", "numba", "laspy", "curbside.pipeline.worker", "curbside.pipeline.spill",
                      "curbside.pipeline.tileio", "curbside.pipeline.stages")


def worker_pool(workers: int):
    """A process pool whose workers start from a fresh server process, not a fork of this one: a
    fork copies the LAZ codec's and numba's thread pools in whatever state their locks are, and a
    worker that then reads a LAZ file can hang for ever (seen under pytest). The server has
    imported FORKSERVER_PRELOAD before it forks any worker (where this process starts it).
    The ride (roads.pool) runs on it too.

    Parameters
    ----------
    workers : int
        Worker processes.

    Returns
    -------
    concurrent.futures.ProcessPoolExecutor
        The pool (the caller shuts it down).
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(list(FORKSERVER_PRELOAD))  # no effect once the server runs
    return ProcessPoolExecutor(workers, mp_context=context)


class InProcess:
    """Run jobs one after the other in this process (``--workers 1``)."""

    name = "in-process"
    slots = 1  # jobs that run at once

    def map(self, function: Callable, jobs: list) -> Iterator[tuple[int, object, BaseException | None]]:
        """Run ``function`` on each of ``jobs`` in turn, here; yields (job index, result, None) or (job index, None,
        the exception), so that one failing job does not stop the others.
        """
        for k, job in enumerate(jobs):
            try:
                yield k, function(job), None
            except (KeyboardInterrupt, SystemExit):
                raise
            except Exception as exc:  # reported per job: one bad tile must not stop the others
                yield k, None, exc

    def close(self) -> None:
        """Nothing to release: the jobs ran in this process."""
        pass


class LocalPool:
    """A local process pool of ``workers`` processes.

    A worker that dies (killed, out of memory) breaks the whole pool, so every job in flight is
    lost with it, not only the one that killed it.  Lost jobs are then run one at a time in a
    one-process pool, where a death names its job exactly; a job whose worker dies there
    ``RETRIES + 1`` times is reported as :class:`WorkerLost`, the others finish.

    The pool outlives one ``map``: a run's bucketing and its tiles share the same worker
    processes, which pay their start-up (imports, numba's cache) once; a broken pool is replaced."""

    def __init__(self, workers: int):
        self.workers = workers
        self.slots = workers
        self.name = f"local pool of {workers} processes"
        self._pool = None

    def map(self, function: Callable, jobs: list) -> Iterator[tuple[int, object, BaseException | None]]:
        """Run ``function`` on each of ``jobs`` in the process pool; yields (job index, result, None) or (job index,
        None, the exception) as they finish.  Jobs lost with a dead worker are rerun one at a time afterwards.
        """
        from concurrent.futures import as_completed
        from concurrent.futures.process import BrokenProcessPool

        lost: list[int] = []
        if self._pool is None:
            self._pool = worker_pool(self.workers)
        pool, finished = self._pool, False
        futures = {}
        try:
            futures = {pool.submit(function, job): k for k, job in enumerate(jobs)}
            for future in as_completed(futures):
                k = futures[future]
                try:
                    yield k, future.result(), None
                except BrokenProcessPool:
                    lost.append(k)
                except Exception as exc:
                    yield k, None, exc
            finished = True
        finally:
            if lost or not finished:  # broken, or the caller stopped early: no job of this map may linger
                for future in futures:
                    future.cancel()
                pool.shutdown(wait=True, cancel_futures=True)
                self._pool = None
        if lost:
            log.warning("a worker died; %d jobs that were in its pool are run again one at a time", len(lost))
            yield from self._one_at_a_time(function, jobs, sorted(lost))

    @staticmethod
    def _one_at_a_time(function: Callable, jobs: list, pending: list[int]):
        from concurrent.futures.process import BrokenProcessPool

        # the first pool's death is not charged: it took every job in flight with it, guilty or not
        deaths = {k: 0 for k in pending}
        pool = None
        try:
            while pending:
                k = pending[0]
                pool = pool or worker_pool(1)
                try:
                    result = pool.submit(function, jobs[k]).result()
                except BrokenProcessPool:
                    pool.shutdown(wait=True)
                    pool = None
                    deaths[k] += 1
                    if deaths[k] > RETRIES:
                        pending.pop(0)
                        yield k, None, WorkerLost(f"its worker died {deaths[k]} times (killed or out of memory)")
                    continue
                except Exception as exc:
                    result, exc_ = None, exc
                    pending.pop(0)
                    yield k, None, exc_
                    continue
                pending.pop(0)
                yield k, result, None
        finally:
            if pool is not None:
                pool.shutdown(wait=True)

    def close(self) -> None:
        """Shut the process pool down (waiting for its workers; pending jobs are cancelled)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskCluster:
    """Jobs on a Dask distributed scheduler (``tcp://host:port``); Dask reruns a job whose worker died
    (``retries``) and reports it as KilledWorker when it keeps dying."""

    def __init__(self, address: str, timeout: float = 10.0):
        try:
            from distributed import Client
        except ImportError:
            raise ParameterError("--scheduler needs Dask distributed: pip install 'dask[distributed]'") from None
        self.address = address
        try:
            self.client = Client(address, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:  # ValueError: an address Dask cannot parse
            raise SchedulerUnreachable(f"cannot reach the Dask scheduler at {address} within {timeout:g} s ({type(exc).__name__}); "
                                       "start it (dask scheduler) or fix --scheduler / DASK_SCHEDULER_ADDRESS") from None
        workers = self.client.scheduler_info().get("workers", {})
        n = len(workers)
        self.slots = max(1, sum(int(w.get("nthreads", 1)) for w in workers.values()))
        self.name = f"Dask scheduler {address} ({n} workers)"

    def map(self, function: Callable, jobs: list) -> Iterator[tuple[int, object, BaseException | None]]:
        """Run ``function`` on each of ``jobs`` on the Dask cluster; yields (job index, result, None) or (job index,
        None, the exception) in submission order; a job whose worker keeps dying yields a WorkerLost.
        """
        if not jobs:
            return
        futures = self.client.map(function, jobs, pure=False, retries=RETRIES)
        # collected in submission order: the jobs run in parallel all the same, and one that fails
        # is still reported on its own
        for k, future in enumerate(futures):
            try:
                yield k, future.result(), None
            except Exception as exc:
                if type(exc).__name__ == "KilledWorker":
                    exc = WorkerLost(f"its Dask worker died {RETRIES + 1} times (killed or out of memory)")
                yield k, None, exc
            finally:
                future.release()

    def close(self) -> None:
        """Close the Dask client (the scheduler and its workers keep running)."""
        self.client.close()


def check_scheduler_address(address: str | None, what: str = "--scheduler") -> None:
    """ParameterError in one line unless ``address`` is a Dask scheduler address (tcp://HOST:PORT); None passes."""
    if address is None:
        return
    match = ADDRESS.match(address.strip())
    if match is None or not 0 < int(match.group(1)) < 65536:
        raise ParameterError(f"{what} {address!r}: not a Dask scheduler address; give tcp://HOST:PORT "
                             "(e.g. tcp://10.0.0.5:8786, what `dask scheduler` prints)")


def make_executor(workers: int = 1, scheduler: str | None = None):
    """The executor a run asks for: Dask when a scheduler is named (or DASK_SCHEDULER_ADDRESS is
    set), else a local pool of ``workers`` processes (in this process for 1)."""
    address = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS")
    if address:
        check_scheduler_address(address, "--scheduler" if scheduler else "DASK_SCHEDULER_ADDRESS")
        return DaskCluster(address.strip())
    cores = os.cpu_count() or 1
    if workers < 1:
        raise ParameterError(f"--workers {workers}: use at least 1")
    if workers > cores:
        log.info("--workers %d is more than the %d cores; using %d", workers, cores, cores)
        workers = cores
    return InProcess() if workers == 1 else LocalPool(workers)


def run_all(executor, function: Callable, jobs: Iterable) -> list[tuple[object, BaseException | None]]:
    """(result, error) per job, in the jobs' order."""
    jobs = list(jobs)
    out: list = [None] * len(jobs)
    for k, result, error in executor.map(function, jobs):
        out[k] = (result, error)
    return out
