"""The road surface by locally fitted RANSAC planes (seed paper 002, section 3.4: "the road surface
is then separated from the elevation data ... using a locally fitted plane ... restricts the
subsequent RGB raster to the drivable surface").

Cells are square in plan (``cell_size``) and, where the cloud has ``gps_time``, also cut in time
(``time_slice``): a phone's IMU drift moves each pass up or down by tens of centimetres, so two
passes over the same spot would give two planes in one plan cell; within a couple of seconds the
drift barely changes.  Per cell, RANSAC (vectorised over all cells at once, seeded) keeps the
flattest-enough plane with most inliers that passes near the cell's low points, refits it to its
inliers by least squares, and its inliers are surface.  A cell whose plane stands more than
``max_step`` above a neighbouring plane of the same time slice (extrapolated to the cell's centre,
so a sloping road is no step) lies on a raised surface, a sidewalk, island or curb top, and is
left out: the carriageway is the lower side of a curb.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from ..errors import DataError
from ..params import validate

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class RoadSurfaceParams:
    """Road surface by local RANSAC planes (seed paper 002, section 3.4)."""

    cell_size: float = field(default=1.0, metadata={"help": "side of the plan cells, m", "range": (0, 100.0)})
    time_slice: float = field(default=2.0, metadata={
        "help": "length of the time slices where the cloud has gps_time, s (0: plan cells only)",
        "range": (0, 3600.0), "strict_lower": False})
    distance_threshold: float = field(default=0.03, metadata={
        "help": "points within this distance of their cell's plane are surface, m", "range": (0, 1.0)})
    iterations: int = field(default=40, metadata={"help": "RANSAC triples tried per cell", "range": (1, 10000)})
    score_points: int = field(default=256, metadata={
        "help": "points per cell that score a RANSAC plane (a random sample)", "range": (8, 100000)})
    max_slope_deg: float = field(default=12.0, metadata={
        "help": "steepest plane accepted as road, degrees", "range": (0, 90.0)})
    max_height_above_low: float = field(default=0.10, metadata={
        "help": "the plane must pass within this height of the cell's 5th-percentile point, m", "range": (0, 10.0)})
    min_points: int = field(default=20, metadata={"help": "fewest points to fit a cell's plane", "range": (3, None)})
    max_step: float = field(default=0.05, metadata={
        "help": "a plane this far above a neighbouring cell's plane is a raised surface (sidewalk, curb top), m "
                "(0: keep raised surfaces)", "range": (0, 10.0), "strict_lower": False})
    step_window: int = field(default=1, metadata={
        "help": "neighbouring cells on each side compared for a raised surface", "range": (1, 10)})
    seed: int = field(default=0, metadata={"help": "random seed of RANSAC"})

    def __post_init__(self):
        validate(self)


def _compact(key: np.ndarray):
    """Sorted distinct keys and each point's index among them; a dense lookup (O(N)) where the key
    space is small, a sort otherwise."""
    top = int(key.max()) + 1
    if top <= max(4 * len(key), 1 << 22):
        present = np.bincount(key, minlength=top) > 0
        lookup = np.cumsum(present) - 1
        return np.flatnonzero(present), lookup[key]
    keys, inverse = np.unique(key, return_inverse=True)
    return keys, inverse


def _cell_ids(xyz: np.ndarray, times, p: RoadSurfaceParams):
    """Compact cell id per point, with the cells' keys, centres and the grid width."""
    lo = xyz[:, :2].min(axis=0)
    w = p.step_window
    ix = ((xyz[:, 0] - lo[0]) / p.cell_size).astype(np.int64) + w  # a margin, so neighbour keys never wrap
    iy = ((xyz[:, 1] - lo[1]) / p.cell_size).astype(np.int64) + w
    nx, ny = int(ix.max()) + 1 + w, int(iy.max()) + 1 + w
    key = iy * nx + ix
    if times is not None and p.time_slice > 0:
        key += ((times - times.min()) / p.time_slice).astype(np.int64) * (nx * ny)
    keys, cell = _compact(key)
    centres = np.column_stack([lo[0] + (keys % nx - w + 0.5) * p.cell_size,
                               lo[1] + ((keys // nx) % ny - w + 0.5) * p.cell_size])
    return cell, keys, centres, nx


def _score_sample(cell: np.ndarray, n_cells: int, cap: int, rng):
    """About ``cap`` random points per cell (each kept with probability cap / cell count, O(N)),
    grouped by cell: (point index, its cell, points per cell, first position per cell)."""
    counts = np.bincount(cell, minlength=n_cells)
    keep = rng.random(len(cell)) < (cap / np.maximum(counts, 1))[cell]
    sample = np.flatnonzero(keep)
    sample = sample[np.argsort(cell[sample], kind="stable")]
    s_cell = cell[sample]
    n_s = np.bincount(s_cell, minlength=n_cells)
    return sample, s_cell, n_s, np.concatenate([[0], np.cumsum(n_s)[:-1]]), counts


def _ransac_planes(xyz, cell, centres, p: RoadSurfaceParams):
    """Best plane per cell as z = a (x - cx) + b (y - cy) + c, refitted to its inliers, and which
    cells have one (RANSAC on a random sample of each cell's points)."""
    # a stream of its own: data simulated with numpy's generator and the same seed would otherwise
    # draw the very numbers that placed the points
    rng = np.random.default_rng((p.seed, 0x5A3F))
    n_cells = len(centres)
    sample, s_cell, n_s, s_start, counts = _score_sample(cell, n_cells, p.score_points, rng)
    fit = (counts >= p.min_points) & (n_s >= 3)
    # each cell's 5th-percentile height, from its sample sorted by height
    by_z = sample[np.lexsort((xyz[sample, 2], s_cell))]
    low = xyz[by_z[np.minimum(s_start + (0.05 * np.maximum(n_s - 1, 0)).astype(np.int64), len(by_z) - 1)], 2]
    min_nz = np.cos(np.radians(p.max_slope_deg))
    rel = xyz[sample] - np.column_stack([centres[s_cell], np.zeros(len(sample))])
    best = np.full(n_cells, -1.0)
    plane = np.zeros((n_cells, 3))
    for _ in range(p.iterations):
        pick = [np.minimum(s_start + (rng.random(n_cells) * n_s).astype(np.int64), len(sample) - 1) for _ in range(3)]
        p1, p2, p3 = (rel[k] for k in pick)
        normal = np.cross(p2 - p1, p3 - p1)
        norm = np.linalg.norm(normal, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            ok = fit & (norm > 1e-12) & (np.abs(normal[:, 2]) >= min_nz * norm)
            a, b = -normal[:, 0] / normal[:, 2], -normal[:, 1] / normal[:, 2]
        a, b = np.where(ok, a, 0.0), np.where(ok, b, 0.0)
        c = p1[:, 2] - a * p1[:, 0] - b * p1[:, 1]
        ok &= c - low <= p.max_height_above_low
        resid = (rel[:, 2] - a[s_cell] * rel[:, 0] - b[s_cell] * rel[:, 1] - c[s_cell]) / np.sqrt(1 + a * a + b * b)[s_cell]
        score = np.bincount(s_cell, weights=np.abs(resid) <= p.distance_threshold, minlength=n_cells)
        better = ok & (score > best)
        best[better] = score[better]
        plane[better] = np.column_stack([a, b, c])[better]
    has = best >= 3
    return _refit(rel, s_cell, plane, has, p.distance_threshold), has


def _refit(rel, s_cell, plane, has, threshold):
    """Least-squares refit of each cell's plane to its sampled inliers (normal equations by bincount)."""
    n_cells = len(plane)
    dx, dy, z = rel[:, 0], rel[:, 1], rel[:, 2]
    a, b, c = plane[s_cell, 0], plane[s_cell, 1], plane[s_cell, 2]
    w = (has[s_cell] & (np.abs((z - a * dx - b * dy - c) / np.sqrt(1 + a * a + b * b)) <= threshold)).astype(np.float64)
    terms = [dx * dx, dx * dy, dx, dy * dy, dy, np.ones_like(dx), dx * z, dy * z, z]
    s = np.stack([np.bincount(s_cell, weights=w * t, minlength=n_cells) for t in terms], axis=1)
    ata = s[:, [0, 1, 2, 1, 3, 4, 2, 4, 5]].reshape(-1, 3, 3)
    good = has & (s[:, 5] >= 3) & (np.abs(np.linalg.det(ata)) > 1e-9)
    out = plane.copy()
    if good.any():
        out[good] = np.linalg.solve(ata[good], s[good][:, 6:9, None])[..., 0]
    return out


def _raised_cells(keys, nx, centres, plane, has, p: RoadSurfaceParams) -> np.ndarray:
    """Cells whose plane stands ``max_step`` above a neighbour's plane (same time slice) at its centre."""
    raised = np.zeros(len(keys), dtype=bool)
    if p.max_step <= 0:
        return raised
    w = p.step_window
    for di in range(-w, w + 1):
        for dj in range(-w, w + 1):
            if di == 0 and dj == 0:
                continue
            nb_key = keys + dj * nx + di
            j = np.clip(np.searchsorted(keys, nb_key), 0, len(keys) - 1)
            found = (keys[j] == nb_key) & has[j] & has
            # both planes at the midpoint between the centres: each extrapolates half the way only
            hx, hy = 0.5 * (centres[j, 0] - centres[:, 0]), 0.5 * (centres[j, 1] - centres[:, 1])
            own = plane[:, 2] + plane[:, 0] * hx + plane[:, 1] * hy
            other = plane[j, 2] - plane[j, 0] * hx - plane[j, 1] * hy
            raised |= found & (own - other > p.max_step)
    return raised


def road_surface(cloud, params: RoadSurfaceParams | None = None) -> np.ndarray:
    """Boolean mask of the carriageway points: inliers of the local RANSAC planes, raised surfaces out.

    ``cloud`` is a :class:`~curbside.cloud.Cloud` (its ``gps_time`` cuts cells in time) or an
    (N, 3) array.  Nothing is dropped; the caller combines the mask with others.
    """
    p = params or RoadSurfaceParams()
    xyz = cloud.xyz if hasattr(cloud, "xyz") else np.asarray(cloud, dtype=np.float64)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise DataError(f"road surface: expected a Cloud or an (N, 3) array; got shape {xyz.shape}")
    if len(xyz) < 3:
        raise DataError(f"road surface: the cloud has {len(xyz)} points; a plane needs at least 3")
    if not np.isfinite(xyz.sum()):
        raise DataError("road surface: the cloud has NaN or infinite coordinates; drop them first")
    times = cloud.get("gps_time") if hasattr(cloud, "get") else None
    cell, keys, centres, nx = _cell_ids(xyz, times, p)
    plane, has = _ransac_planes(xyz, cell, centres, p)
    raised = _raised_cells(keys, nx, centres, plane, has, p)
    a, b, c = plane[cell, 0], plane[cell, 1], plane[cell, 2]
    dz = xyz[:, 2] - a * (xyz[:, 0] - centres[cell, 0]) - b * (xyz[:, 1] - centres[cell, 1]) - c
    mask = has[cell] & ~raised[cell] & (np.abs(dz / np.sqrt(1 + a * a + b * b)) <= p.distance_threshold)
    logger.info("road surface: %d of %d points in %d cells (%d raised)", int(mask.sum()), len(mask),
                int(has.sum()), int(raised.sum()))
    return mask
