"""SMRF's terrain-segment test (curbside extension): object regions that rise gently from the ground
around them are terrain, not buildings.

One global slope cannot serve both a vegetated embankment and a building: seen from the minimum
surface both are raised blocks a few metres high, and an embankment's flanks open away at the
slopes (0.2-0.6) at which a building's flat roof also opens away.  What tells them apart is how
the region meets the ground around it: a building's roof stands metres above the ground a few
metres away (its walls carry no points), an embankment's ground points climb its flanks.

The test, on the points SMRF calls ground at ``terrain_slope`` but not at ``slope``:

1. those points are linked into segments (connected components of the points within
   ``link`` times the point spacing of each other in plan; the spacing is the median distance
   from a point to its nearest neighbour in plan, over the whole cloud, or ``terrain_spacing``),
   only within square blocks of ``terrain_block`` m on SMRF's grid (the untiled grid on a tile);
2. each point gets its rise over run to the nearest ground point of the ``slope`` result within
   ``terrain_search`` m;
3. a segment's gradient is the median rise over run of its edge points: those within ``edge``
   times the spacing of the segment's closest approach to that ground;
4. segments whose gradient is at most ``gradient`` become ground.

Why blocks and a search bound: unbounded, a segment can span the whole cloud (a long embankment),
and no tile buffer bounds that.  Bounded, a tile whose core is whole blocks (the tile engine lays
tiles on multiples of the block, stages.GroundStage.grid_align) sees every segment of its core
whole, and every ground point within ``terrain_search`` of it exactly (the buffer adds
``terrain_search``), so a tiled run gives the untiled labels.  The airborne preset's 256 m and 16 m
are set by design (the widest segment taken on ISPRS spans 281 m, on samp61; the farthest edge
point lies 7.6 m from its ground), not tuned; blocks of 64-128 m cut samp61's embankments
(in-sample mean 3.0-3.4 % against 2.94 %).  Where the block lines fall matters: with the blocks
shifted by 64-192 m, in-sample samp11 moves between 7.87 and 8.95 %, samp61 between 0.98 and
1.71 %.

Measured on the five ISPRS samples, each scored with every tuned setting chosen on the other four
(``python benchmarks/ground_loo.py --steepness``; the slope, terrain slope, gradient, link and edge),
total error %:

    ==============================================  ======  ======  ======  ======  ======  =====
    held out                                        samp11  samp21  samp31  samp51  samp61  mean
    ==============================================  ======  ======  ======  ======  ======  =====
    slope alone (refinement 12)                       8.81    1.73    1.62    2.97    3.41   3.71
    segment test, absolute slope (--segments)        10.38    1.26    1.29    3.26    3.62   3.96
    segment test, slope = factor x steepness          8.85    1.70    1.59    2.57    1.95   3.33
    same, link = edge over 2-6 spacings, unbounded    8.50    1.84    1.60    2.39    1.42   3.15
    same, 256 m blocks, 16 m search (shipped)         8.16    1.84    1.60    2.38    1.42   3.08
    same, the blocks shifted 128 m (--block-shift)    8.91    1.80    1.68    2.46    1.63   3.30
    ==============================================  ======  ======  ======  ======  ======  =====

Rows 2-3 choose link and edge apart over 2, 2.5, 3 spacings (2,646 grid cells); rows 4-5 tie them
over 2, 2.5, 3, 3.5, 4, 5, 6 (2,058 cells), where every fold's choice lies inside the grid.  Rows
1-4 are session 18's (unbounded); rows 5-6 are session 19's, the blocks from each sample's corner
and from 128 m west and south of it: where the block lines fall moves the figure by 0.2 points.  The
absolute slope needs link and edge fixed by hand to score well (3.53 % at 2.5 spacings, over a
slope grid reaching 0.025); the measured-steepness slope does not (3.29 % with them fixed at 2.5).
The AHN tile in ../shared/data/ahn gets 0.72 % from the airborne default, bounded or not (0.81 %
for the previous airborne SMRF); nothing was fitted on it, but it has judged four designs since
session 17.
"""
from __future__ import annotations

import numpy as np

#: rise over run is taken over at least this plan distance (m): a point right above its nearest
#: ground point (a wall's foot) does not give an infinite gradient
MIN_RUN = 0.1


def point_spacing(xyz: np.ndarray) -> float:
    """Median plan distance from a point to its nearest neighbour (m).

    Parameters
    ----------
    xyz : (N, 3) array
        Points (only x and y are used).

    Returns
    -------
    float
        The spacing, m; 1.0 for fewer than two points or no two points apart.
    """
    return spacing_of(nearest_distances(xyz))


def nearest_distances(xyz: np.ndarray) -> np.ndarray:
    """Each point's plan distance to its nearest other point (m; empty for fewer than two points).

    Parameters
    ----------
    xyz : (N, 3) array
        Points (only x and y are used).

    Returns
    -------
    (N,) float array
        The distances.
    """
    from scipy.spatial import cKDTree

    if len(xyz) < 2:
        return np.zeros(0)
    return cKDTree(xyz[:, :2]).query(xyz[:, :2], k=2)[0][:, 1]


def spacing_of(dist: np.ndarray) -> float:
    """:func:`point_spacing` from the nearest distances: their median, that of the positive ones where it is 0.

    Parameters
    ----------
    dist : (M,) array
        Nearest-neighbour plan distances, m.

    Returns
    -------
    float
        The spacing, m; 1.0 without distances or none positive.
    """
    if not len(dist):
        return 1.0
    spacing = float(np.median(dist))
    # duplicated plan positions (several returns of one pulse) would give 0: take the positive ones then
    return spacing if spacing > 0 else float(np.median(dist[dist > 0])) if (dist > 0).any() else 1.0


def block_of(xy: np.ndarray, block: float, origin) -> np.ndarray:
    """Each point's square block of side ``block`` on the grid that starts at ``origin``, as one integer.

    Parameters
    ----------
    xy : (N, 2) array
        Plan coordinates, m.
    block : float
        Block side, m (> 0).
    origin : (float, float)
        The blocks' grid corner (SMRF's grid origin; a tiled run's untiled origin).

    Returns
    -------
    (N,) int64 array
        A block number, the same for every point of one block.
    """
    i = np.floor((xy[:, 0] - origin[0]) / block).astype(np.int64)
    j = np.floor((xy[:, 1] - origin[1]) / block).astype(np.int64)
    return i * (1 << 31) + j


def _segments(xy: np.ndarray, radius: float, block: float = 0.0, origin=(0.0, 0.0)) -> np.ndarray:
    """Connected-component label of each point, points within ``radius`` in plan linked (with ``block`` > 0,
    only points of one block: a segment never leaves its block)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    from ..params import check_memory

    tree = cKDTree(xy)
    # the pairs are held at once (16 bytes each, twice over with the block test and the graph): count a
    # sample's neighbours first, so an absurd link is one line, not an exhausted memory
    sample = xy[::max(1, len(xy) // 500)]
    per_point = float(tree.query_ball_point(sample, radius, return_length=True).mean()) if len(sample) else 0.0
    check_memory(len(xy) * per_point * 24.0, f"the terrain-segment test: linking {len(xy):,} points within {radius:g} m "
                 f"(about {per_point:,.0f} each)", "give a smaller --smrf-terrain-link or --smrf-terrain-spacing "
                 "(the airborne preset: 4 spacings of the measured spacing)")
    pairs = tree.query_pairs(radius, output_type="ndarray")
    if block > 0 and len(pairs):
        blocks = block_of(xy, block, origin)
        pairs = pairs[blocks[pairs[:, 0]] == blocks[pairs[:, 1]]]
    graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(len(xy), len(xy)))
    return connected_components(graph, directed=False)[1]


def group_medians(labels: np.ndarray, values: np.ndarray, n_groups: int) -> np.ndarray:
    """Median of ``values`` per label 0 .. n_groups - 1 (NaN for a label without values), as np.median
    gives it (the mean of the two middle values for an even count).

    Parameters
    ----------
    labels : (N,) int array
        Each value's group, 0 .. n_groups - 1.
    values : (N,) float array
        The values.
    n_groups : int
        Number of groups.

    Returns
    -------
    (n_groups,) float array
        The median per group.
    """
    out = np.full(n_groups, np.nan)
    if not len(values):
        return out
    order = np.lexsort((values, labels))
    sorted_labels, sorted_values = labels[order], values[order]
    present, start, count = np.unique(sorted_labels, return_index=True, return_counts=True)
    low = sorted_values[start + (count - 1) // 2]
    high = sorted_values[start + count // 2]
    out[present] = 0.5 * (low + high)
    return out


def terrain_segments(xyz: np.ndarray, ground: np.ndarray, steep_ground: np.ndarray, link: float, edge: float,
                     gradient: float, **bounds) -> np.ndarray:
    """The points of ``steep_ground & ~ground`` whose segment rises gently from ``ground``.

    Parameters
    ----------
    xyz : (n, 3) array
        Points.
    ground : (n,) bool array
        Ground at SMRF's own slope.
    steep_ground : (n,) bool array
        Ground at the steeper ``terrain_slope``.
    link : float
        Points within this many point spacings of each other in plan share a segment.
    edge : float
        A segment's edge points lie within this many spacings of its closest approach to ``ground``.
    gradient : float
        Largest median rise over run from a segment's edge to the ground for it to be terrain.
    **bounds
        ``spacing``, ``block``, ``origin``, ``search``: as :func:`segment_gradients`.

    Returns
    -------
    (n,) bool array
        The points to add to ``ground``.
    """
    out = np.zeros(len(xyz), dtype=bool)
    candidates, per_point = segment_gradients(xyz, ground, steep_ground, link, edge, **bounds)
    out[candidates[per_point <= gradient]] = True
    return out


def segment_gradients(xyz: np.ndarray, ground: np.ndarray, steep_ground: np.ndarray, link: float, edge: float,
                      spacing: float = 0.0, block: float = 0.0, origin=(0.0, 0.0), search: float = 0.0):
    """The candidate points (``steep_ground & ~ground``) and, per candidate, its segment's gradient
    (:func:`terrain_segments` takes those at most ``gradient``; the benchmark scores many at once).

    Parameters
    ----------
    xyz : (n, 3) array
        Points.
    ground, steep_ground : (n,) bool arrays
        Ground at SMRF's slope and at the steeper ``terrain_slope``.
    link, edge : float
        As :func:`terrain_segments`.
    spacing : float
        The point spacing, m; 0 measures it on ``xyz`` (:func:`point_spacing`).
    block : float
        > 0: segments are linked only within square blocks of this side on the grid from ``origin``
        (a segment never leaves its block, so a tile of whole blocks sees whole segments); 0: anywhere.
    origin : (float, float)
        The blocks' grid corner.
    search : float
        > 0: a candidate's nearest ground point is searched within this plan distance, m (a candidate
        without one is no edge point; a segment without any gets no gradient, NaN, and stays out); 0:
        anywhere.

    Returns
    -------
    candidates : (m,) int array
        Indices of the candidate points.
    gradients : (m,) float array
        Each candidate's segment gradient (rise over run; NaN for a segment without ground in reach).
    """
    from .neighbours import PlanNeighbours

    candidates = np.flatnonzero(steep_ground & ~ground)
    if not len(candidates) or not ground.any():
        return candidates[:0], np.zeros(0)
    spacing = spacing or point_spacing(xyz)
    labels = _segments(xyz[candidates, :2], link * spacing, block, origin)
    n_segments = int(labels.max()) + 1
    base = np.flatnonzero(ground)
    nearest = PlanNeighbours(xyz, base).query(xyz[candidates, :2], 1)[:, 0]
    step = xyz[candidates, :2] - xyz[base[nearest], :2]
    squared = step[:, 0] * step[:, 0] + step[:, 1] * step[:, 1]
    found = squared < search * search if search > 0 else np.ones(len(candidates), dtype=bool)
    run = np.where(found, np.sqrt(squared), np.inf)
    rise = np.full(len(candidates), np.nan)
    rise[found] = xyz[candidates[found], 2] - xyz[base[nearest[found]], 2]
    slope = rise / np.maximum(run, MIN_RUN)
    # a segment's edge: its points within edge spacings of its own closest approach to the ground (a
    # segment need not touch the ground: the ring beside a wall can be object at SMRF's slope too)
    closest = np.full(n_segments, np.inf)
    np.minimum.at(closest, labels, run)
    at_edge = run < closest[labels] + edge * spacing
    per_segment = group_medians(labels[at_edge], slope[at_edge], n_segments)
    return candidates, per_segment[labels]
