"""Regression tests for session 14's review findings, each fixed by its owner (the reproductions
are in /work/notes/requests.md, '[review -> ...]' lines). Each test fails on the code before the fix."""
from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from curbside.cloud import Cloud
from curbside.errors import ParameterError


def test_a_too_large_tile_is_told_the_upper_bound():
    """scale, 7a61b9b: --tile 1e6 was told 'give --tile 64 or more'."""
    from curbside.pipeline.tiles import MAX_TILING_M, check_tile_size

    with pytest.raises(ParameterError, match=rf"--tile 1e\+06: .* give --tile {MAX_TILING_M:g} or less") as err:
        check_tile_size(1e6, 64.0, "--tile", "ground.smrf")
    assert "64 or more" not in str(err.value)


def test_fit_subsample_memory_does_not_grow_with_the_scan_bounding_box():
    """reg, 874db4f: the paint-edge cells were counted in two float64 tables over the whole bounding
    box at 0.1 m (a 600 m diagonal: 3.6e7 cells, 0.58 GB for 40 k points)."""
    from curbside.registration.core import fit_subsample

    n, side = 40_000, 600.0
    rng = np.random.default_rng(0)
    t = rng.uniform(0, 1, n)
    xyz = np.column_stack([t * side, t * side + rng.uniform(0, 10, n), np.zeros(n)])
    rgb = rng.integers(0, 255, (n, 3)).astype(np.uint16)  # every cell an "edge": the edge draw is exercised
    cloud = Cloud(xyz, {"rgb": rgb, "gps_time": t * 100})
    tracemalloc.start()
    try:
        idx = fit_subsample(cloud, 30_000, 0.5, seed=0)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert 0 < len(idx) <= 30_000 and np.all(np.diff(idx) > 0)
    assert peak < 50e6, f"{peak / 1e6:.0f} MB for {n} points"
