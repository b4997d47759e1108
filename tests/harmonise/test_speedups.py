"""The harmonisation's fast paths give what the plain ones give (Table 3 cells, point selection, the
producer thread ahead of the COPC writer)."""
from __future__ import annotations

import threading

import numpy as np
import pytest

from curbside.cloud import Cloud
from curbside.errors import DataError
from curbside.harmonise.engine import select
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


def test_select_is_subset():
    rng = np.random.default_rng(2)
    cloud = Cloud(rng.normal(size=(5_000, 3)), crs="EPSG:7415")
    cloud["rgb"] = rng.integers(0, 65535, (5_000, 3)).astype(np.uint16)
    cloud["gps_time"] = rng.random(5_000)
    cloud["classification"] = rng.integers(0, 20, 5_000).astype(np.uint8)
    mask = rng.random(5_000) > 0.3
    a, b = select(cloud, mask), cloud.subset(mask)
    assert np.array_equal(a.xyz, b.xyz) and a.columns.keys() == b.columns.keys() and a.crs == b.crs
    for name in a.columns:
        assert a[name].dtype == b[name].dtype and np.array_equal(a[name], b[name])
    assert len(select(cloud, np.zeros(5_000, bool))) == 0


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
