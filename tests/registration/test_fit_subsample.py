"""The drift fit's subsample: its paint-edge cells cost memory by the points, not by the scan's area."""
from __future__ import annotations

import tracemalloc

import numpy as np

from curbside.cloud import Cloud
from curbside.registration.core import fit_subsample


def _diagonal_walk(n: int, side: float) -> Cloud:
    """A 10 m wide walk along the diagonal of a ``side`` m square, half the points white paint."""
    rng = np.random.default_rng(0)
    t = rng.uniform(0, 1, n)
    xyz = np.column_stack([t * side, t * side + rng.uniform(0, 10, n), np.zeros(n)])
    white = rng.integers(0, 2, n).astype(bool)
    rgb = np.where(white[:, None], 230, 40).astype(np.uint16) * np.ones((1, 3), dtype=np.uint16)
    return Cloud(xyz, {"rgb": rgb})


def test_edge_cells_cost_memory_by_points_not_by_area():
    """A 600 m diagonal holds 3.6e7 cells of 0.1 m in its bounding box: a table over the box took
    0.58 GB; the occupied cells (at most one per fourth point) take a few MB."""
    cloud = _diagonal_walk(40_000, 600.0)
    tracemalloc.start()
    try:
        idx = fit_subsample(cloud, 20_000, 0.5, seed=1)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 50e6
    assert len(idx) <= 20_000 and np.all(np.diff(idx) > 0)
    # paint meets road everywhere along this walk: the edge half is drawn from the edge cells
    assert len(idx) > 15_000


def test_a_scan_without_colour_is_subsampled_uniformly():
    cloud = Cloud(_diagonal_walk(5_000, 50.0).xyz)
    idx = fit_subsample(cloud, 1_000, 0.5, seed=2)
    assert len(idx) == 1_000 and len(np.unique(idx)) == 1_000
