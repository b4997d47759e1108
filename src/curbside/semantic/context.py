"""Auto-context features of the learned classifier's second stage (Tu and Bai 2010, "Auto-context
and its application to high-level vision tasks").

The first stage classes every voxel alone from its geometry. The second stage reads, for every
voxel, the first stage's class probabilities of its surroundings: their mean in bird's-eye-view
(BEV) windows of several sizes, and along the sensor's ray (nearer to and farther from the
sensor, in the voxel's azimuth). A voxel of road with sidewalk-like geometry is surrounded by
road; a sidewalk lies beyond a road seen from the sensor; a pole's foot has a pole above it.
None of these depend on the sensor's ring count: they are means of probabilities over metres.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from ..params import validate
from .features import plan_grid
from .labels import CLASS_NAMES, N_CLASSES, OTHER_GROUND, ROAD, SIDEWALK

#: Classes of the road-relative columns (ContextParams.relative_windows).
RELATIVE_CLASSES = (ROAD, SIDEWALK)
RELATIVE_CLASSES_NAMES = tuple(CLASS_NAMES[c] for c in RELATIVE_CLASSES)
#: Height above a class's mean where no voxel of the window is likely that class, m (a forest
#: splits it off; NaN would become -1, a plausible height).
NO_SURFACE = 5.0
#: Distance cap of the signed distances, m.
MAX_SIGNED_DISTANCE = 30.0

#: Shape columns of a voxel's object segment (ContextParams.segment_cell).
SEGMENT_SHAPE = ("segment_length", "segment_width", "segment_height", "segment_log_voxels", "segment_above_bottom",
                 "segment_below_top")
#: Ground classes: voxels the first stage most likely calls one of these belong to no segment.
GROUND_CLASSES = (ROAD, SIDEWALK, OTHER_GROUND)

#: Bumped whenever a context feature's definition changes: second stages stamped with another are refused.
CONTEXT_SET_VERSION = 1


@dataclass(frozen=True)
class ContextParams:
    """Auto-context features of the second stage."""

    bev_cell: float = field(default=0.5, metadata={"help": "cell of the bird's-eye-view probability grid, m", "range": (0.05, 5.0)})
    bev_windows: tuple = field(default=(1, 3, 5, 9, 17), metadata={"help": "BEV window sizes, cells (odd)"})
    ray_bins: int = field(default=360, metadata={"help": "azimuth bins of the along-the-ray features", "range": (8, 7200)})
    ray_cell: float = field(default=0.5, metadata={"help": "range bin of the along-the-ray features, m", "range": (0.05, 5.0)})
    ray_reaches: tuple = field(default=(4, 16), metadata={"help": "along-the-ray windows, range bins (nearer and farther)"})
    # off by default: leave one sequence out (benchmarks/real_scans.py --designs rf2_smooth,rf2_rel_smooth,
    # issue 14; smoothing chosen per fold on the others) road / sidewalk IoU stayed 0.762 / fell 0.429 -> 0.423,
    # the mean of the table's 10 columns 0.495 -> 0.492 (pole recall and wall precision rose, trunk recall fell)
    relative_windows: tuple = field(default=(), metadata={
        "help": "BEV windows (cells, odd) of each voxel's height above the road- and sidewalk-weighted mean "
                "height around it, and the signed distances to the road and sidewalk areas; () none"})
    segment_cell: float = field(default=0.0, metadata={
        "help": "cell of the object segments (voxels the first stage calls off the ground, joined where they touch "
                "in a grid of this cell): each voxel reads its segment's size and mean class probabilities; 0 none",
        "range": (0.0, 5.0), "strict_lower": False})

    def __post_init__(self):
        validate(self)
        from ..errors import ParameterError

        for name in ("bev_windows", "ray_reaches", "relative_windows"):
            value = getattr(self, name)
            if (not value and name != "relative_windows") or any(int(v) < 1 for v in value):
                raise ParameterError(f"ContextParams.{name} = {value!r}: give positive whole numbers")


def context_names(params: ContextParams = ContextParams()) -> tuple[str, ...]:
    """Names of the context columns for ``params``, in order.

    Parameters
    ----------
    params : ContextParams, optional
        The context settings.

    Returns
    -------
    tuple of str
    """
    names = [f"p_{c}" for c in CLASS_NAMES]
    names += [f"bev{w * params.bev_cell:g}m_{c}" for w in params.bev_windows for c in CLASS_NAMES]
    names += [f"ray_{side}{k * params.ray_cell:g}m_{c}" for k in params.ray_reaches for side in ("in", "out")
              for c in CLASS_NAMES]
    if params.relative_windows:
        names += [f"above_{c}{w * params.bev_cell:g}m" for c in RELATIVE_CLASSES_NAMES for w in params.relative_windows]
        names += [f"signed_distance_{c}" for c in RELATIVE_CLASSES_NAMES]
    if params.segment_cell:
        names += list(SEGMENT_SHAPE) + [f"segment_p_{c}" for c in CLASS_NAMES]
    return tuple(names)


def _bev_means(xy: np.ndarray, proba: np.ndarray, params: ContextParams, out: np.ndarray, col: int) -> int:
    """Write into ``out[:, col:]`` the mean probability of each class over the voxels of BEV windows
    around each voxel; return the next free column."""
    from ._kernels import cell_means  # numba: compiled (and cached) on first use

    flat, shape = plan_grid(xy, params.bev_cell)
    size = shape[0] * shape[1]
    grids = np.empty((1 + proba.shape[1], size))  # voxel count, then each class's probability sum
    grids[0] = np.bincount(flat, minlength=size)
    for c in range(proba.shape[1]):
        grids[1 + c] = np.bincount(flat, weights=proba[:, c], minlength=size)
    grids = grids.reshape((-1,) + shape)
    filtered = np.empty_like(grids)
    for w in params.bev_windows:
        # uniform_filter gives window means of sums and counts; their ratio is the voxels' mean
        # (a 1-cell window is the grid itself), read at the voxels' cells only
        if int(w) == 1:
            filtered[:] = grids
        else:
            for g in range(len(grids)):
                ndimage.uniform_filter(grids[g], size=int(w), output=filtered[g], mode="constant")
        cell_means(filtered.reshape(len(grids), -1), flat, out, col)
        col += proba.shape[1]
    return col


def _ray_means(xy: np.ndarray, proba: np.ndarray, params: ContextParams, out: np.ndarray, col: int) -> int:
    """Write into ``out[:, col:]`` the mean probability of each class nearer to and farther from the
    sensor in each voxel's azimuth (over 3 azimuth bins), within each reach; return the next free column."""
    from ._kernels import window_means  # numba: compiled (and cached) on first use

    rng = np.hypot(xy[:, 0], xy[:, 1])
    az = ((np.arctan2(xy[:, 1], xy[:, 0]) + np.pi) / (2 * np.pi) * params.ray_bins).astype(np.int64) % params.ray_bins
    rb = np.minimum((rng / params.ray_cell).astype(np.int64), int(1e6))
    n_r = int(rb.max()) + 2
    flat = az * n_r + rb
    size = params.ray_bins * n_r
    stack = np.empty((1 + proba.shape[1], size))  # (1 + classes, azimuth, range)
    stack[0] = np.bincount(flat, minlength=size)
    for c in range(proba.shape[1]):
        stack[1 + c] = np.bincount(flat, weights=proba[:, c], minlength=size)
    stack = ndimage.uniform_filter1d(stack.reshape(-1, params.ray_bins, n_r), size=3, axis=1, mode="wrap") * 3
    # cumulative sums along range (a leading zero) give every window's sum in O(1)
    cum = np.concatenate([np.zeros(stack.shape[:2] + (1,)), np.cumsum(stack, axis=2)], axis=2)
    cum = np.ascontiguousarray(cum.reshape(len(cum), -1).T)  # a cell's count and sums side by side: one read
    row = az * (n_r + 1)
    for k in params.ray_reaches:
        k = int(k)
        lo_in, hi_in = np.maximum(rb - k, 0), rb            # bins [rb - k, rb)
        lo_out, hi_out = rb + 1, np.minimum(rb + 1 + k, n_r)  # bins (rb, rb + k]
        for lo, hi in ((lo_in, hi_in), (lo_out, hi_out)):
            window_means(cum, row + lo, row + hi, out, col)
            col += proba.shape[1]
    return col


def context_features(xyz: np.ndarray, proba: np.ndarray, params: ContextParams = ContextParams()) -> np.ndarray:
    """(m, len(context_names)) context features of voxel centroids ``xyz`` (sensor at the origin)
    from their first-stage class probabilities ``proba`` (m, N_CLASSES).

    Parameters
    ----------
    xyz : (m, 3) array
        Voxel centroids, sensor at the origin.
    proba : (m, N_CLASSES) array
        Their first-stage class probabilities.
    params : ContextParams, optional
        The context settings.

    Returns
    -------
    (m, len(context_names(params))) float32 array
    """
    out = np.empty((len(xyz), len(context_names(params))), dtype=np.float32)
    _write_context(xyz, proba, params, out)
    return out


def _write_context(xyz, proba, params: ContextParams, out: np.ndarray) -> None:
    """Fill ``out`` (m, len(context_names)), any float dtype, with the context features (each value
    computed in float64 and rounded once into ``out``)."""
    proba = np.asarray(proba, dtype=np.float64)
    if proba.shape != (len(xyz), N_CLASSES):
        raise ValueError(f"proba has shape {proba.shape}, expected ({len(xyz)}, {N_CLASSES})")
    xy = np.asarray(xyz, dtype=np.float64)[:, :2]
    out[:, :N_CLASSES] = proba
    col = _bev_means(xy, proba, params, out, N_CLASSES)
    col = _ray_means(xy, proba, params, out, col)
    if params.relative_windows:
        col = _relative_to_road(np.asarray(xyz, dtype=np.float64), proba, params, out, col)
    if params.segment_cell:
        _segment_context(np.asarray(xyz, dtype=np.float64), proba, params.segment_cell, out, col)


def _segment_context(xyz, proba, cell: float, out: np.ndarray, col: int) -> int:
    """Write into ``out[:, col:]`` each voxel's object segment: its plan length and width (from
    the spread of its voxels: sqrt(12 variance) along its principal axes, a box's sides), height,
    log voxel count, the voxel's height above its bottom and below its top, and the segment's mean
    class probabilities. A segment joins the voxels the first stage calls off the ground (ground
    classes below 1/2) whose ``cell`` grid cells touch (26 neighbours); ground voxels get 0 and
    their own probabilities. Return the next free column."""
    off = proba[:, list(GROUND_CLASSES)].sum(axis=1) < 0.5
    n_cols = len(SEGMENT_SHAPE)
    out[:, col:col + n_cols] = 0.0
    out[:, col + n_cols:col + n_cols + N_CLASSES] = proba
    if off.sum() == 0:
        return col + n_cols + N_CLASSES
    pts = xyz[off]
    seg, n = touching_cells(np.floor((pts - pts.min(axis=0)) / cell).astype(np.int64))
    count = np.bincount(seg, minlength=n).astype(np.float64)
    mean = lambda v: np.bincount(seg, weights=v, minlength=n) / count  # noqa: E731 (per-segment means)
    mx, my = mean(pts[:, 0]), mean(pts[:, 1])
    cxx = mean(pts[:, 0] ** 2) - mx ** 2
    cyy = mean(pts[:, 1] ** 2) - my ** 2
    cxy = mean(pts[:, 0] * pts[:, 1]) - mx * my
    half_trace, det = (cxx + cyy) / 2, cxx * cyy - cxy ** 2
    root = np.sqrt(np.maximum(half_trace ** 2 - det, 0.0))
    major, minor = np.maximum(half_trace + root, 0.0), np.maximum(half_trace - root, 0.0)
    top, bottom = np.full(n, -np.inf), np.full(n, np.inf)
    np.maximum.at(top, seg, pts[:, 2])
    np.minimum.at(bottom, seg, pts[:, 2])
    rows = np.flatnonzero(off)
    out[rows, col] = np.sqrt(12 * major)[seg]
    out[rows, col + 1] = np.sqrt(12 * minor)[seg]
    out[rows, col + 2] = (top - bottom)[seg]
    out[rows, col + 3] = np.log(count)[seg]
    out[rows, col + 4] = pts[:, 2] - bottom[seg]
    out[rows, col + 5] = top[seg] - pts[:, 2]
    for c in range(N_CLASSES):
        out[rows, col + n_cols + c] = mean(proba[off, c])[seg]
    return col + n_cols + N_CLASSES


def touching_cells(ijk: np.ndarray) -> tuple[np.ndarray, int]:
    """(segment of each point, segment count): the points' grid cells joined where they touch
    (26 neighbours), labelled over the occupied cells only, so memory follows the points, not the
    grid's extent (a dense grid of 0.05 m cells over an 80 x 80 x 20 m scan is 10^9 cells).

    Parameters
    ----------
    ijk : (n, 3) int array
        Each point's cell, non-negative.

    Returns
    -------
    segment : (n,) int array
        0 .. count - 1.
    count : int
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    dims = ijk.max(axis=0) + 3  # a margin of one cell either side: a neighbour's key never wraps
    stride = np.array([dims[1] * dims[2], dims[2], 1], dtype=np.int64)
    keys, point_cell = np.unique((ijk + 1) @ stride, return_inverse=True)
    rows, cols = [], []
    for offset in np.argwhere(np.ones((3, 3, 3), dtype=bool)) - 1:
        if tuple(offset) <= (0, 0, 0):  # each pair once: the 13 offsets after (0, 0, 0) in order
            continue
        at = np.searchsorted(keys, keys + offset @ stride)
        hit = np.flatnonzero(keys[np.minimum(at, len(keys) - 1)] == keys + offset @ stride)
        rows.append(hit)
        cols.append(at[hit])
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(len(keys), len(keys)))
    count, cell_segment = connected_components(graph, directed=False)
    return cell_segment[point_cell.ravel()], int(count)


def _relative_to_road(xyz, proba, params: ContextParams, out: np.ndarray, col: int) -> int:
    """Write into ``out[:, col:]``, for each class of RELATIVE_CLASSES, each voxel's height above
    that class's probability-weighted mean height over each of ``relative_windows`` (a sidewalk
    sits a kerb above the road beside it), then the signed plan distance to the cells whose mean
    probability of it exceeds 1/2 (negative inside); return the next free column."""
    flat, shape = plan_grid(xyz[:, :2], params.bev_cell)
    size = shape[0] * shape[1]
    z = xyz[:, 2]
    for c in RELATIVE_CLASSES:
        weight = np.bincount(flat, weights=proba[:, c], minlength=size).reshape(shape)
        height = np.bincount(flat, weights=proba[:, c] * z, minlength=size).reshape(shape)
        for w in params.relative_windows:
            # window means of the weights and of weight x height; their ratio is the weighted mean
            wsum = ndimage.uniform_filter(weight, size=int(w), mode="constant").ravel()[flat]
            hsum = ndimage.uniform_filter(height, size=int(w), mode="constant").ravel()[flat]
            seen = wsum > 1e-3 / (int(w) * int(w))
            out[:, col] = NO_SURFACE
            out[seen, col] = z[seen] - hsum[seen] / wsum[seen]
            col += 1
    counts = np.bincount(flat, minlength=size)
    for c in RELATIVE_CLASSES:
        mean = np.bincount(flat, weights=proba[:, c], minlength=size) / np.maximum(counts, 1)
        inside = ((mean > 0.5) & (counts > 0)).reshape(shape)
        if inside.any() and not inside.all():
            signed = ndimage.distance_transform_edt(~inside) - ndimage.distance_transform_edt(inside)
            out[:, col] = np.clip(signed.ravel()[flat] * params.bev_cell, -MAX_SIGNED_DISTANCE, MAX_SIGNED_DISTANCE)
        else:
            out[:, col] = MAX_SIGNED_DISTANCE if not inside.any() else -MAX_SIGNED_DISTANCE
        col += 1
    return col


def stage_two_inputs(X: np.ndarray, xyz: np.ndarray, proba: np.ndarray, params: ContextParams = ContextParams()) -> np.ndarray:
    """The second stage's rows: the voxel features ``X`` followed by their context features.

    Parameters
    ----------
    X : (m, F) array
        First-stage voxel features.
    xyz : (m, 3) array
        Voxel centroids, sensor at the origin.
    proba : (m, N_CLASSES) array
        First-stage class probabilities of those voxels.
    params : ContextParams
        Context feature parameters.

    Returns
    -------
    (m, F + len(context_names)) float32 array
    """
    X = np.asarray(X)
    out = np.empty((len(X), X.shape[1] + len(context_names(params))), dtype=np.float32)
    out[:, :X.shape[1]] = X
    _write_context(xyz, proba, params, out[:, X.shape[1]:])
    return out
