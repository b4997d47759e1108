"""The file lock around numba's on-disk cache (curbside.numba_cache): processes that compile
different signatures of one function into one fresh cache all keep their entry."""
from __future__ import annotations

import subprocess
import sys
import textwrap
import time
from importlib.metadata import entry_points
from multiprocessing import get_context
from pathlib import Path

import pytest

pytest.importorskip("fcntl")

# one signature per process; each is compiled once, at the same moment, into the same cache
TYPES = ("int64", "float64", "float32", "int32", "uint8", "int16")

KERNEL = textwrap.dedent("""
    import numba

    @numba.njit(cache=True)
    def twice_plus_one(x):
        return x * 2 + 1
""")


def _compile_one(folder: str, dtype: str, start: float) -> None:
    import numpy as np

    import curbside.numba_cache

    # no waiting for another process's compile of the function, so that all six compile and reach
    # numba's save together: this test is about the save/load lock
    curbside.numba_cache.COMPILE_WAIT_S = 0.0
    sys.path.insert(0, folder)
    import kernel_under_test

    while time.time() < start:  # all processes reach numba's save together
        pass
    kernel_under_test.twice_plus_one(np.array([1], dtype=dtype)[0])


def test_numba_runs_the_lock_in_every_process():
    """numba finds curbside's entry point, and any process that compiles gets the lock."""
    names = [ep.value for ep in entry_points().select(group="numba_extensions", name="init")]
    assert "curbside.numba_cache:install" in names
    probe = "import numba; numba.njit(lambda x: x)(1); from numba.core import caching; " \
            "print(caching.IndexDataCacheFile.save.__curbside_locked__, caching.IndexDataCacheFile.load.__curbside_locked__)"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "True"]


def test_concurrent_compiles_of_one_function_keep_every_entry(tmp_path: Path):
    """Without the lock two processes take the same data-file number, and the index that lands
    names only one of them (seen here in about half the runs): the next process then recompiles, or,
    when the data file holds the other signature's code, crashes. With it, all six load from cache."""
    (tmp_path / "kernel_under_test.py").write_text(KERNEL)
    start = time.time() + 3.0
    processes = [get_context("spawn").Process(target=_compile_one, args=(str(tmp_path), t, start)) for t in TYPES]
    for process in processes:
        process.start()
    for process in processes:
        process.join(120)
        assert process.exitcode == 0
    check = textwrap.dedent(f"""
        import sys, numpy as np
        sys.path.insert(0, {str(tmp_path)!r})
        import kernel_under_test as k
        for t in {TYPES!r}:
            value = np.array([3], dtype=t)[0]
            assert k.twice_plus_one(value) == value * 2 + 1, t
        print(sum(k.twice_plus_one.stats.cache_hits.values()), sum(k.twice_plus_one.stats.cache_misses.values()))
    """)
    out = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == [str(len(TYPES)), "0"]


def test_a_lock_that_cannot_be_had_leaves_numba_as_it_was(tmp_path: Path):
    """A lock file this process cannot open (another user's, on a shared cache; here a folder in its
    place) is no error: the cache is read and written unlocked, as numba does on its own."""
    (tmp_path / "kernel_under_test.py").write_text(KERNEL)
    cache = tmp_path / "cache"
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(tmp_path)!r})
        import kernel_under_test as k
        print(k.twice_plus_one(2), sum(k.twice_plus_one.stats.cache_hits.values()))
    """)
    env = {**__import__("os").environ, "NUMBA_CACHE_DIR": str(cache)}
    first = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env)
    assert first.returncode == 0 and first.stdout.split() == ["5", "0"], first.stderr[-2000:]
    for lock in cache.rglob("*.nbi.lock"):
        lock.unlink()
        lock.mkdir()  # os.open fails on it, as on a 644 file of another user
    second = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env)
    assert second.returncode == 0, second.stderr[-2000:]
    assert second.stdout.split() == ["5", "1"]  # loaded from the cache, unlocked


def _compile_slowly(folder: str, ready, go, queue) -> None:
    """Compile the kernel, holding numba's save for 2 s, as a long compile would; report the stats."""
    import numba.core.caching as caching

    save = caching.IndexDataCacheFile.save

    def slow_save(self, key, data):
        time.sleep(2.0)
        return save(self, key, data)

    caching.IndexDataCacheFile.save = slow_save
    sys.path.insert(0, folder)
    import kernel_under_test

    ready.put(True)
    go.wait(120)  # both processes imported everything: they reach the compile together
    kernel_under_test.twice_plus_one(3)
    stats = kernel_under_test.twice_plus_one.stats
    queue.put((sum(stats.cache_misses.values()), sum(stats.cache_hits.values())))


def test_two_processes_needing_one_kernel_at_once_compile_it_once(tmp_path: Path):
    """Both processes reach the compile together; the compile lock makes the second wait for the
    first's save and load it (1 miss + 1 hit), where unlocked both would compile (2 misses)."""
    (tmp_path / "kernel_under_test.py").write_text(KERNEL)
    context = get_context("spawn")
    ready, queue, go = context.Queue(), context.Queue(), context.Event()
    processes = [context.Process(target=_compile_slowly, args=(str(tmp_path), ready, go, queue)) for _ in range(2)]
    for process in processes:
        process.start()
    for _ in processes:
        ready.get(timeout=120)
    go.set()
    results = [queue.get(timeout=120) for _ in processes]
    for process in processes:
        process.join(60)
        assert process.exitcode == 0
    assert sorted(results) == [(0, 1), (1, 0)]
