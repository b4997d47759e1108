"""The harmonisation's fast paths give what the plain ones give (Table 3 cells, point selection, the
producer thread ahead of the COPC writer)."""
from __future__ import annotations

import threading

import numpy as np
import pytest

from curbside.cloud import Cloud
from curbside.errors import DataError
from curbside.harmonise.pipeline import run_ahead
from curbside.harmonise.stats import DensityStats


def _walk(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xyz = np.cumsum(rng.normal(0, 0.02, (n, 3)), axis=0) + [121_000.0, 487_000.0, 0.0]
    xyz[::9] -= [300.3, -0.7, 0]  # jumps: runs of one key are short there
    xyz[100:110, 0] = -12_345.678  # negative cell indices
    return xyz


@pytest.mark.parametrize("cell", [1.0, 0.37])
def test_density_cells_of_the_kernel_are_the_unique_keys(cell):
    xyz = _walk(150_000, 4)  # above the kernel's threshold
    stats = DensityStats(cell)
    stats.add(xyz[:70_000])
    stats.add(xyz[70_000:])  # below the threshold: the numpy path, same keys
    np.testing.assert_array_equal(stats.cells, np.unique(stats.cell_keys(xyz)))
    assert stats.points == len(xyz)


def test_run_ahead_keeps_order_and_raises_the_producers_error():
    assert list(run_ahead(iter(range(50)))) == list(range(50))

    def failing():
        yield 1
        raise DataError("no overlap")

    got = []
    with pytest.raises(DataError, match="no overlap"):
        for item in run_ahead(failing()):
            got.append(item)
    assert got == [1]


def test_run_ahead_closes_the_producer_when_the_caller_stops():
    closed = threading.Event()

    def endless():
        try:
            k = 0
            while True:
                yield k
                k += 1
        finally:
            closed.set()

    items = run_ahead(endless())
    assert [next(items) for _ in range(3)] == [0, 1, 2]
    items.close()
    assert closed.wait(5)
    assert not [t for t in threading.enumerate() if t.name == "curbside-harmonise-ahead"]


def test_harmonise_forks_its_laz_decoder_before_its_threads_start(tmp_path, monkeypatch):
    """The scan's first chunk is read before run_ahead's thread runs, so the LAZ decoder is forked
    (io.las forks only while no other thread runs) and the output is the in-process decoding's."""
    import curbside
    from curbside.harmonise.engine import HarmoniseParams
    from curbside.harmonise.pipeline import FileInputs, harmonise_files
    from curbside.io import las as las_io

    from .synthetic import national_cloud, scan_cloud

    scan, nat = tmp_path / "scan.laz", tmp_path / "ahn.laz"
    curbside.write(scan_cloud(), scan)  # 22 500 points: 5 chunks of 5 000
    curbside.write(national_cloud(), nat)
    forks = []
    forking = las_io._prefetched_records

    def spy(*args):
        forks.append(threading.active_count())
        return forking(*args)

    monkeypatch.setattr(las_io, "_prefetched_records", spy)
    params = HarmoniseParams(chunk_points=5_000)
    harmonise_files(FileInputs(scan, [nat]), tmp_path / "forked", params=params)
    assert forks == [1]
    monkeypatch.setattr(las_io, "_fork_unsafe", lambda: "told not to")
    harmonise_files(FileInputs(scan, [nat]), tmp_path / "in_process", params=params)
    assert len(forks) == 1
    a, b = (curbside.read(tmp_path / d / "harmonised.copc.laz") for d in ("forked", "in_process"))
    assert np.array_equal(a.xyz, b.xyz) and np.array_equal(a["source_id"], b["source_id"])
