"""Ground connectivity from the sensor ("reach"): how hard the ground under a voxel is to reach
from the ground under the sensor without climbing a kerb.

The scanner rides on the road. On a bird's-eye-view grid of the lowest height per cell, every
cell is joined to its 8 neighbours; a path from the cells under the sensor costs the height
steps it crosses beyond a small tolerance (a road's grade and noise cost nothing, a kerb does).
One Dijkstra search from the sensor's cells gives, per cell, along its cheapest path:

* ``reach_cost``: the accumulated step height beyond the tolerance, m;
* ``reach_steps``: the number of steps higher than ``reach_step`` crossed;
* ``reach_detour``: the path's length over the straight distance to where it starts (a sidewalk
  behind a kerb is reached round its end, or not cheaply at all);
* ``reach_rise``: the path's total climb and descent beyond the height difference it bridges;
* ``reach_height``: the cell's lowest height above the ground under the sensor, m.

Nothing reads the sensor's ring count: the grid holds heights in metres, and the empty cells
between a sparse sensor's rings take their nearest occupied cell's height (up to ``reach_fill``;
every ``reach_*`` setting is a field of ``FeatureParams``).
The sensor is at the origin and drives along x (KITTI's and curbside's sensor frames): its cells
are those of a strip ``reach_source_half_width`` either side of the x axis, within ``reach_source_reach``
ahead and behind, at the strip's median height (within ``reach_source_tolerance``).

Dijkstra by hand (``_kernels.grid_reach``) rather than ``scipy.sparse.csgraph.dijkstra``: one
search carries the step count, length, climb and starting cell along each cheapest path, where
csgraph gives the cost alone (and needs the sparse graph assembled first). On SemanticKITTI
00/000000's grid (78,720 cells) the kernel took 0.011 s CPU for all five against csgraph's 0.031 s
for the graph and the cost (2.9x; ``benchmarks/semantic_speed_bench.py --reach-only``, load 10 on 2
cores: the wall times, 0.043 and 0.137 s, carry the load).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

if TYPE_CHECKING:  # features imports this module (its columns' names): no import back at run time
    from .features import FeatureParams

#: Names of the reach columns, in order.
REACH_FEATURES = ("reach_cost", "reach_steps", "reach_detour", "reach_rise", "reach_height")
#: Value of every column where a cell is out of the grid's range or cannot be reached.
UNREACHED = 30.0
#: Tie-break cost per metre of path (favours the shortest of equally cheap paths; 40 m of path
#: adds 4 mm, less than any step that counts).
LENGTH_COST = 1e-4


def lowest_grid(xyz: np.ndarray, cell: float, max_range: float):
    """(lowest height per cell (H, W) with NaN where empty, grid origin (2,)) of the points within
    ``max_range`` of the sensor in plan; the grid spans those points' extent.

    Parameters
    ----------
    xyz : (n, 3) array
        The scan, sensor at the origin.
    cell : float
        Cell side, m.
    max_range : float
        Points farther than this in plan are left out, m.

    Returns
    -------
    grid : (H, W) float64 array
    lo : (2,) array
        Plan coordinates of the grid's corner.
    """
    near = xyz[np.hypot(xyz[:, 0], xyz[:, 1]) < max_range]
    if len(near) == 0:
        near = xyz[:1]
    lo = near[:, :2].min(axis=0)
    ij = np.floor((near[:, :2] - lo) / cell).astype(np.int64)
    shape = (int(ij[:, 0].max()) + 1, int(ij[:, 1].max()) + 1)
    grid = np.full(shape[0] * shape[1], np.inf)
    np.minimum.at(grid, ij[:, 0] * shape[1] + ij[:, 1], near[:, 2])
    grid = grid.reshape(shape)
    grid[~np.isfinite(grid)] = np.nan
    return grid, lo


def fill_gaps(grid: np.ndarray, cells: int) -> np.ndarray:
    """``grid`` with each empty cell within ``cells`` of an occupied one given that cell's height
    (the gaps between a sensor's rings); farther empty cells stay NaN.

    Parameters
    ----------
    grid : (H, W) array
        Lowest heights, NaN where empty.
    cells : int
        Farthest an empty cell takes an occupied cell's height, cells.

    Returns
    -------
    (H, W) array
    """
    empty = np.isnan(grid)
    if not empty.any() or empty.all():
        return grid
    dist, (ii, jj) = ndimage.distance_transform_edt(empty, return_indices=True)
    out = grid[ii, jj]
    out[dist > cells] = np.nan
    return out


def source_cells(grid: np.ndarray, lo: np.ndarray, cell: float, params: FeatureParams) -> tuple[np.ndarray, float]:
    """(flat indices of the cells paths start from, their ground height): the occupied cells of
    the sensor's strip within ``reach_source_tolerance`` of the strip's median height; where the strip is
    empty, the occupied cell nearest the sensor. ``grid``: lowest heights before the gaps are
    filled (a filled cell holds a neighbour's height, not its own).

    Parameters
    ----------
    grid : (H, W) array
        Lowest heights, NaN where empty.
    lo : (2,) array
        Plan coordinates of the grid's corner.
    cell : float
        Cell side, m.
    params : FeatureParams
        Its ``reach_source_*`` fields: the strip's half width across the driving direction (y), its
        reach along it (x), and the height tolerance round its median, m (required: importing
        FeatureParams here would make features <-> reach an import cycle).

    Returns
    -------
    start : (s,) int array
    height : float
    """
    h, w = grid.shape
    x = (np.arange(h) + 0.5) * cell + lo[0]
    y = (np.arange(w) + 0.5) * cell + lo[1]
    strip = ((np.abs(x)[:, None] < params.reach_source_reach) & (np.abs(y)[None, :] < params.reach_source_half_width)
             & ~np.isnan(grid))
    if strip.sum() >= 5:
        height = float(np.median(grid[strip]))
        start = np.flatnonzero((strip & (np.abs(grid - height) < params.reach_source_tolerance)).ravel())
        if len(start):
            return start, height
    r = np.hypot(x[:, None], y[None, :])
    r[np.isnan(grid)] = np.inf
    k = int(np.argmin(r))
    return np.array([k]), float(grid.ravel()[k])


def reach_features(xyz: np.ndarray, query: np.ndarray, params: FeatureParams) -> np.ndarray:
    """(len(query), 5) reach columns (:data:`REACH_FEATURES`) at the plan positions ``query`` of
    a scan ``xyz`` with its sensor at the origin.

    Parameters
    ----------
    xyz : (n, 3) array
        The scan's points (the grid's lowest heights).
    query : (m, 2 or 3) array
        Where the columns are read (voxel centroids).
    params : FeatureParams
        Its ``reach_*`` fields: the grid cell, the height change between neighbouring cells that
        costs nothing (grade and noise), the change that counts as a step crossed, the range in
        plan beyond which points and queries are left out (UNREACHED), and how far an empty cell
        takes its nearest occupied cell's height, m; and the sensor's strip the paths start from
        (``reach_source_*``).

    Returns
    -------
    (m, 5) float64 array
    """
    from ._kernels import grid_reach  # numba: compiled (and cached) on first use

    cell, max_range = params.reach_cell, params.reach_max_range
    xyz = np.asarray(xyz, dtype=np.float64)
    grid, lo = lowest_grid(xyz, cell, max_range)
    start, height = source_cells(grid, lo, cell, params)
    grid = fill_gaps(grid, int(round(params.reach_fill / cell)))
    z = np.ascontiguousarray(grid.ravel())
    cost, steps, length, rise, origin = grid_reach(z, grid.shape[1], start, cell, params.reach_tolerance,
                                                   params.reach_step, LENGTH_COST)
    h, w = grid.shape
    oi, oj = np.divmod(np.maximum(origin, 0), w)
    ci, cj = np.divmod(np.arange(h * w), w)
    straight = np.hypot(ci - oi, cj - oj) * cell
    reached = origin >= 0
    detour = np.where(reached, length / np.maximum(straight, 1.0), UNREACHED)
    excess = rise - np.abs(z - z[np.maximum(origin, 0)])
    columns = np.stack([cost, steps, detour, excess, z - height], axis=1)
    columns[~reached] = UNREACHED
    query = np.asarray(query, dtype=np.float64)
    qij = np.floor((query[:, :2] - lo) / cell).astype(np.int64)
    inside = ((qij >= 0) & (qij < np.array(grid.shape))).all(axis=1)
    inside &= np.hypot(query[:, 0], query[:, 1]) < max_range
    out = np.full((len(query), len(REACH_FEATURES)), UNREACHED)
    out[inside] = columns[qij[inside, 0] * w + qij[inside, 1]]
    out[~np.isfinite(out)] = UNREACHED
    return np.minimum(out, UNREACHED)
