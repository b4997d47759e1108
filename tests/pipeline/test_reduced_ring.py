"""The reduced ring: beyond a stage's point reach only the lowest point per cell is spilled, and
SMRF's core labels stay those of a run that reads the whole buffer."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

import curbside
from curbside.pipeline import make_stage, run_tiled
from curbside.pipeline.run import stage_ring
from curbside.pipeline.spill import reduce_ring
from curbside.pipeline.stages import GroundStage

from .conftest import ORIGIN, by_key, terrain, write_sheets


@dataclass(frozen=True)
class WholeSMRF(GroundStage):
    """SMRF reading its whole buffer whole (no reduced ring)."""

    def point_reach(self):
        return None


@dataclass(frozen=True)
class RingSMRF(GroundStage):
    """SMRF declaring the reach of its per-point steps (what stages.GroundStage.point_reach gives)."""

    def point_reach(self) -> float:
        return 2.0 * self.params.window + 3.0 * self.params.cell


def test_reduce_ring_keeps_each_cells_lowest_point_and_every_inner_point():
    rng = np.random.default_rng(0)
    n = 60000
    x = ORIGIN[0] + rng.uniform(0, 100, n)
    y = ORIGIN[1] + rng.uniform(0, 100, n)
    x[:200] = ORIGIN[0] + np.round(x[:200] - ORIGIN[0])  # points on cell lines
    z = rng.normal(0, 1, n)
    sel = reduce_ring(x, y, z, None, 0, 0, ORIGIN[:2], 40.0, (10.0, 1.0))
    assert np.all(np.diff(sel) > 0)  # file order
    u, v = x - ORIGIN[0], y - ORIGIN[1]
    inner = (u < 50) & (v < 50)
    assert set(np.flatnonzero(inner)) <= set(sel.tolist())
    assert set(range(200)) <= set(sel.tolist())  # on a cell line: kept whatever corner a stage counts from
    # the lowest point of every outer cell is kept, so the cell minima over what is kept are the true ones
    cells = np.floor(u).astype(int) * 1000 + np.floor(v).astype(int)
    outer = ~inner
    kept = np.zeros(n, bool)
    kept[sel] = True

    def cell_minima(mask):
        order = np.lexsort((z[mask], cells[mask]))
        c = cells[mask][order]
        first = np.flatnonzero(np.r_[True, c[1:] != c[:-1]])
        return c[first], z[mask][order][first]

    # every outer cell, in one sort: its lowest kept point is its lowest point
    all_cells, all_min = cell_minima(outer)
    kept_cells, kept_min = cell_minima(outer & kept)
    assert np.array_equal(all_cells, kept_cells) and np.array_equal(all_min, kept_min)
    assert kept[outer].sum() < 0.35 * outer.sum()


def test_smrf_with_a_reduced_ring_equals_the_whole_buffer(tmp_path):
    """A wide buffer (hole term) read whole or as the inner reach + lowest points: same labels everywhere."""
    cloud = terrain(n_per_m2=1.5, size=(256.0, 192.0), seed=11)  # 1.5 points per 1 m cell: some cells empty
    # a large building across the tile border x = 128 m: its inside is a hole the fill bridges from afar
    xy = cloud.xyz[:, :2] - ORIGIN
    big = (np.abs(xy[:, 0] - 128) < 35) & (np.abs(xy[:, 1] - 96) < 30)
    cloud.xyz[big, 2] += 12.0
    folder = tmp_path / "in"
    write_sheets(cloud, folder)
    params = {"slope": 0.1, "window": 6.0}
    stage = make_stage("ground.smrf", params)
    fields = {f.name: getattr(stage, f.name) for f in dataclasses.fields(stage)}
    whole, ring = WholeSMRF(**fields), RingSMRF(**fields)
    # plain SMRF needs whole points only in the core (its grid sees the lowest point per cell)
    assert stage_ring(stage) == (0.0, 1.0) and stage_ring(whole) is None and stage_ring(ring) == (15.0, 1.0)
    a = run_tiled(folder, whole, tmp_path / "whole.laz", tile_size=64)
    b = run_tiled(folder, ring, tmp_path / "ring.laz", tile_size=64)
    c = run_tiled(folder, stage, tmp_path / "core.laz", tile_size=64)
    assert a.points == b.points == c.points == len(cloud) and not a.failed and not b.failed and not c.failed
    read_a, read_b, read_c = (sum(e["buffer_points"] for e in _manifest(tmp_path / f"{n}.laz.tiles").values())
                              for n in ("whole", "ring", "core"))
    assert read_c < read_b < 0.6 * read_a
    la, lb, lc = (by_key(curbside.read(tmp_path / f"{n}.laz")) for n in ("whole", "ring", "core"))
    assert np.array_equal(la, lb) and np.array_equal(la, lc)
    assert 0.2 < (la == 2).mean() < 0.99


def test_plane_refinement_keeps_whole_points_around_the_core():
    """SMRF's plane refinement fits each point to its nearest ground points: they are read whole."""
    stage = make_stage("ground.smrf", {"window": 6.0, "refine_neighbours": 12})
    assert stage_ring(stage) == (15.0, 1.0)


def test_chunk_candidates_equal_the_per_tile_search():
    """The ring candidates found once per chunk keep, for every tile, the points the tile's own search keeps;
    off the cells' lines (a reach of 2.5 cells) the per-tile search is used."""
    from curbside.pipeline.spill import ChunkLowest

    rng = np.random.default_rng(5)
    n = 80000
    x, y = ORIGIN[0] + rng.uniform(-40, 140, n), ORIGIN[1] + rng.uniform(-40, 140, n)
    x[:300] = ORIGIN[0] + np.round(x[:300] - ORIGIN[0])
    z = np.round(rng.normal(0, 1, n), 2)  # ties
    for ring in ((0.0, 1.0), (10.0, 1.0), (2.5, 1.0)):
        lowest = ChunkLowest(x, y, z, ORIGIN[:2], 64.0, 32.0, ring)
        assert lowest.usable == (ring[0] != 2.5)
        for col, row in ((0, 0), (1, 0), (0, 1), (1, 1)):
            x0, y0 = ORIGIN[0] + col * 64 - 32, ORIGIN[1] + row * 64 - 32
            sel = np.flatnonzero((x >= x0) & (x < x0 + 128) & (y >= y0) & (y < y0 + 128))
            own = reduce_ring(x, y, z, sel, col, row, ORIGIN[:2], 64.0, ring)
            shared = reduce_ring(x, y, z, sel, col, row, ORIGIN[:2], 64.0, ring, lowest)
            assert np.array_equal(own, shared)


def _manifest(folder):
    import json

    return json.loads((folder / "manifest.json").read_text())["tiles"]


def test_ring_kernel_dense_grid_and_sort_agree():
    """The dense-grid and the sorted way to find each cell's lowest point keep the same points."""
    from curbside.pipeline._kernels import ring_lowest
    from curbside.pipeline.spill import RING_EDGE_CELLS

    rng = np.random.default_rng(3)
    fu, fv = rng.uniform(0, 60, 4000), rng.uniform(0, 60, 4000)
    fu[:50] = np.round(fu[:50])
    z = np.round(rng.normal(0, 1, 4000), 1)  # ties
    dense = ring_lowest(fu, fv, z, RING_EDGE_CELLS)
    # one more point far away: the dense grid would be too large, the sort is used
    sorted_way = ring_lowest(np.append(fu, 1e6 + 0.5), np.append(fv, 0.5), np.append(z, 0.0), RING_EDGE_CELLS)
    assert np.array_equal(dense, sorted_way[:-1]) and sorted_way[-1]
    assert np.array_equal(dense, ring_lowest.py_func(fu, fv, z, RING_EDGE_CELLS))  # numba = plain Python
    assert set(range(50)) <= set(np.flatnonzero(dense))
