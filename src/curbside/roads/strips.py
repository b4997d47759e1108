"""Lateral strips: robust statistics of ground heights in cells (side, segment along the road, strip).

The bicycle paper (Bhatia et al. 2025, section 4.2) cuts each side of the road into strips of width
Δs at increasing lateral distance and fits a PCA plane to each. Here every strip is also cut along
the road into segments, so that curved roads, junctions and sidewalks that start or stop inside one
frame are resolved, and each cell is summarised with robust statistics (median, inlier band) so
that a cone or a pedestrian the ground filter left behind does not move a strip's level.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

import numpy as np
from numba import njit

from .. import classes


class StripLabel(IntEnum):
    """What the lateral scan calls a strip (cell) of a profile; numba reads these as constants."""

    EMPTY = 0  # no valid data
    ROAD = 1
    WALK = 2  # sidewalk
    OTHER = 3  # other ground: terrain, verge, obstacle


class WalkState(IntEnum):
    """Where the lateral scan (:func:`scan_profile`) is while it walks outward from the axis."""

    FIRST_SURFACE = 0  # nothing accepted yet
    ON_ROAD = 1
    ON_WALK = 2
    OFF_ROAD = 3  # other ground (or behind an interruption of a sidewalk)


class RoadEnd(IntEnum):
    """Why a segment's road ended without a sidewalk."""

    NONE = 0  # it did not, or the data ran out
    TERRAIN = 1  # a drop, rough ground, a verge
    OBSTACLE = 2  # something taller than a kerb (a parked car, a wall)


class ScanSettings(NamedTuple):
    """The lateral scan's rules (:func:`scan_profile`); lengths in m, counts in strips."""

    min_step: float  # a rise above the road that marks a sidewalk
    max_curb: float  # a rise above this is an obstacle, not a curb
    rough_thr: float  # a cell's height spread above this is rough
    theta: float  # the paper's normal angle between strips, rad
    persist: int  # strips a new level must persist over
    window: int  # strips the road's extrapolation looks back over
    max_slope: float  # steepest cross slope followed as one surface
    max_gap: int  # more unseen strips than this are a gap
    ramp_strips: int  # how far a bright ramp may run before its rise
    material_change: float  # relative intensity change that ends a sidewalk (0 = off)
    off_crown: bool  # the axis need not follow the road's crown (a side road's)


class ScanCells(NamedTuple):
    """The cells a scan reads, each shaped (sides, segments, strips)."""

    valid: np.ndarray
    level: np.ndarray
    rough: np.ndarray
    angle: np.ndarray  # the paper's angle to the strip inward, rad (NaN: not computed yet)
    bright: np.ndarray
    intensity: np.ndarray  # lower-quartile intensity (NaN: none)
    vegetation: np.ndarray


class LateralScan(NamedTuple):
    """What :func:`scan_all` returns: strip labels (sides, segments, strips) and per (side, segment)
    the rest (see :func:`scan_profile`); ``seen``: the segment held a valid strip."""

    labels: np.ndarray
    curb_k: np.ndarray
    road_ref: np.ndarray
    walk_level: np.ndarray
    raised_start: np.ndarray
    after_gap: np.ndarray
    seen: np.ndarray
    end_kind: np.ndarray
    road_end: np.ndarray
    by_step: np.ndarray
    face_k: np.ndarray


class PointRules(NamedTuple):
    """Settings of :func:`label_points` (see there)."""

    min_step: float
    max_curb: float
    face_tol: float
    obstacle: float
    dark_below: float
    bright_above: float
    grass_rule: bool
    n_seg: int
    curb_tol: float
    min_slope: float


class SegmentLevels(NamedTuple):
    """Per flat (side, segment) inputs of :func:`label_points`; made by :func:`segment_levels`."""

    curb_line: np.ndarray
    present_line: np.ndarray
    nb_walk: np.ndarray
    nb_road: np.ndarray
    nb_outer: np.ndarray
    road_ref: np.ndarray
    walk_level: np.ndarray
    behind: np.ndarray  # (n, 4)
    line: np.ndarray  # (n, 2)


class PointInputs(NamedTuple):
    """Per point inputs of :func:`label_points`; made by :func:`point_inputs` (an optional one is
    an empty array inside the kernel)."""

    ad: np.ndarray
    h: np.ndarray
    at_seg: np.ndarray
    lab: np.ndarray
    intensity: np.ndarray
    frac: np.ndarray
    paving: np.ndarray
    smooth: np.ndarray
    half_walk: np.ndarray


def _flat(grid, dtype=np.float64) -> np.ndarray:
    return np.ascontiguousarray(grid, dtype).reshape(-1)


def segment_levels(curb_line, present_line, nb_walk, nb_road, nb_outer, road_ref, walk_level, behind=None,
                   kerb_line=None) -> SegmentLevels:
    """:class:`SegmentLevels` from per (side, segment) grids (any shape; flattened).

    Parameters
    ----------
    curb_line, present_line : arrays
        The regularised curb offset (NaN = none) and whether the segment has a sidewalk.
    nb_walk, nb_road, nb_outer : arrays
        The neighbours' sidewalk and road levels and outer edge (``split._neighbour_walk``; NaN = none).
    road_ref, walk_level : arrays
        The segment's road reference and sidewalk level (NaN = none).
    behind : array (..., 4) or None
        :func:`walk_behind_obstacles`' bands; None = none.
    kerb_line : array (..., 2) or None
        The segments' own kerb lines (:func:`curb_lines`); None = none.

    Returns
    -------
    SegmentLevels
    """
    n = np.size(curb_line)
    return SegmentLevels(
        _flat(curb_line), _flat(present_line, np.bool_), _flat(nb_walk), _flat(nb_road), _flat(nb_outer),
        _flat(road_ref), _flat(walk_level),
        np.full((n, 4), np.nan) if behind is None else np.ascontiguousarray(behind, np.float64).reshape(-1, 4),
        np.full((n, 2), np.nan) if kerb_line is None else np.ascontiguousarray(kerb_line, np.float64).reshape(-1, 2))


def point_inputs(ad, h, at_seg, lab, intensity=None, frac=None, paving=None, smooth=None, half_walk=None) -> PointInputs:
    """:class:`PointInputs`; each optional input None = its rule is off.

    Parameters
    ----------
    ad, h : arrays (N,)
        Lateral distance from the axis and height above the road surface.
    at_seg, lab : arrays (N,)
        Flat (side, segment) index (-1 outside the grid) and strip label (empty strips filled).
    intensity, frac, paving, smooth, half_walk : arrays (N,) or None
        See :func:`label_points`.

    Returns
    -------
    PointInputs
    """
    def opt(v, dtype):
        return np.empty(0, dtype) if v is None else np.ascontiguousarray(v, dtype)

    return PointInputs(np.ascontiguousarray(ad, np.float64), np.ascontiguousarray(h, np.float64),
                       np.ascontiguousarray(at_seg, np.int64), np.ascontiguousarray(lab, np.int8),
                       opt(intensity, np.float64), opt(frac, np.float64), opt(paving, np.float64),
                       opt(smooth, np.bool_), opt(half_walk, np.bool_))


@dataclass
class CellStats:
    """Statistics of the cells of a (sides, segments, strips) grid, each array shaped (2, S, K).

    ``level`` is the mean height of the inliers (detrended height ``h``), ``rough`` their standard
    deviation, ``outlier_fraction`` the share of points outside the inlier band, ``valid`` whether
    the cell holds enough points and is not dominated by outliers, ``normal`` the PCA normal
    (eigenvector of the smallest eigenvalue, oriented up) where the cell's points span enough of
    the road direction to define a plane, NaN elsewhere.
    """

    count: np.ndarray
    inliers: np.ndarray
    level: np.ndarray
    rough: np.ndarray
    outlier_fraction: np.ndarray
    valid: np.ndarray
    normal: np.ndarray  # (2, S, K, 3)
    order: np.ndarray  # point indices sorted by (cell, h); by (cell, index) with sort_cells=False
    starts: np.ndarray  # (2*S*K + 1,) slice bounds of each cell in ``order``
    sorted_h: np.ndarray  # h[order]; empty with sort_cells=False
    intensity: np.ndarray  # lower quartile of intensity per cell (NaN without intensity)
    # With ``lazy_normals``: the cells that define a plane, their inlier covariance (xx xy xz yy yz zz)
    # and ``normal`` left NaN until :func:`settle_normals` computes it.
    plane: np.ndarray | None = None
    plane_cov: np.ndarray | None = None


def cell_statistics(cell: np.ndarray, s: np.ndarray, d: np.ndarray, h: np.ndarray, shape: tuple[int, int, int],
                    outlier_k: float, min_band: float, min_points: int, max_outlier_fraction: float,
                    min_plane_extent: float, intensity: np.ndarray | None = None, lazy_normals: bool = False,
                    sort_cells: bool = True) -> CellStats:
    """Robust per-cell statistics; ``cell`` is the flat cell index of each point (``-1`` = outside).

    One compiled pass (:func:`_cell_kernel`): a counting sort by cell, then per cell the median and
    quartiles of height, the inliers, their mean and covariance, the plane normal and the lower
    quartile of intensity. ``lazy_normals``: the normals are left to :func:`settle_normals` (an
    eigen-decomposition per cell was a third of the pass, and the scan reads few of them).
    ``sort_cells=False``: a cell's points are not sorted by height (``order`` holds them by index and
    ``sorted_h`` is empty); its median and quartiles come from selections. Sorting the whole-side
    strips of the pooled profile was half its cost, and only the per-point rules read the order.

    Parameters
    ----------
    cell : array (N,) of int
        Each point's flat cell (-1 outside).
    s, d, h : arrays (N,)
        Along-road, lateral coordinates and height above the road surface, m.
    shape : (int, int, int)
        The grid (sides, segments, strips).
    outlier_k, min_band : float
        The inlier band: ``outlier_k`` robust deviations, at least ``min_band`` m.
    min_points : int
        Points a valid cell needs.
    max_outlier_fraction : float
        Cells with more outliers are not valid.
    min_plane_extent : float
        Along-road extent a cell's points need for a plane normal, m.
    intensity : array (N,) or None
    lazy_normals, sort_cells : bool
        See above.

    Returns
    -------
    CellStats
    """
    n_cells = int(np.prod(shape))
    inten = np.full(0, np.nan) if intensity is None else np.ascontiguousarray(intensity, np.float64)
    (counts, starts, order, sorted_h, n_in, level, rough, out_frac, valid, normal, int_q, plane, plane_cov) = _cell_kernel(
        np.ascontiguousarray(cell, np.int64), np.ascontiguousarray(s, np.float64), np.ascontiguousarray(d, np.float64),
        np.ascontiguousarray(h, np.float64), inten, n_cells, float(outlier_k), float(min_band), int(min_points),
        float(max_outlier_fraction), float(min_plane_extent), bool(lazy_normals), bool(sort_cells))
    return CellStats(
        count=counts.reshape(shape), inliers=n_in.reshape(shape), level=level.reshape(shape),
        rough=rough.reshape(shape), outlier_fraction=out_frac.reshape(shape), valid=valid.reshape(shape),
        normal=normal.reshape(shape + (3,)), order=order, starts=starts, sorted_h=sorted_h,
        intensity=int_q.reshape(shape), plane=plane.reshape(shape) if lazy_normals else None,
        plane_cov=plane_cov if lazy_normals else None,
    )


def settle_normals(stats: CellStats, cells: np.ndarray) -> None:
    """Compute the lazy normals of the flat ``cells`` (those without a plane stay NaN), in place.

    Parameters
    ----------
    stats : CellStats
        The frame's strip cells (changed in place).
    cells : array of int
        Flat cell indices.
    """
    cells = np.ascontiguousarray(cells, np.int64)
    _plane_normals(stats.plane_cov, stats.plane.reshape(-1), cells, stats.normal.reshape(-1, 3))


@njit(cache=True)
def _plane_normals(plane_cov, plane, cells, normal):
    """The normals :func:`_cell_kernel` computes, from the stored covariances (the same matrix, so the
    same eigenvectors bit for bit)."""
    cov = np.empty((3, 3))
    for c in cells:
        if not plane[c]:
            continue
        cov[0, 0], cov[0, 1], cov[0, 2] = plane_cov[c, 0], plane_cov[c, 1], plane_cov[c, 2]
        cov[1, 1], cov[1, 2], cov[2, 2] = plane_cov[c, 3], plane_cov[c, 4], plane_cov[c, 5]
        cov[1, 0], cov[2, 0], cov[2, 1] = cov[0, 1], cov[0, 2], cov[1, 2]
        _, vecs = np.linalg.eigh(cov)
        sign = -1.0 if vecs[2, 0] < 0 else 1.0
        for r in range(3):
            normal[c, r] = sign * vecs[r, 0]


@njit(cache=True)
def bucket_order(key, n_keys):
    """Counting sort of the indices whose ``key`` is >= 0: (starts (n_keys + 1), order), the indices
    of key k being ``order[starts[k]:starts[k + 1]]`` in increasing order.

    Parameters
    ----------
    key : (n,) int array
        Each index's key (below 0: left out).
    n_keys : int
        Keys run 0..n_keys - 1.

    Returns
    -------
    starts : (n_keys + 1,) int array
    order : int array
    """
    counts = np.zeros(n_keys, np.int64)
    for i in range(key.shape[0]):
        if key[i] >= 0:
            counts[key[i]] += 1
    starts = np.zeros(n_keys + 1, np.int64)
    for c in range(n_keys):
        starts[c + 1] = starts[c] + counts[c]
    fill = starts[:-1].copy()
    order = np.empty(starts[n_keys], np.int64)
    for i in range(key.shape[0]):
        c = key[i]
        if c >= 0:
            order[fill[c]] = i
            fill[c] += 1
    return starts, order


@njit(cache=True)
def _cell_kernel(cell, s, d, h, inten, n_cells, outlier_k, min_band, min_points, max_out, min_extent, lazy, sort_cells):
    """:func:`cell_statistics`' compiled pass (its arguments, as arrays and scalars)."""
    n = cell.shape[0]
    starts, order = bucket_order(cell, n_cells)
    counts = starts[1:] - starts[:-1]
    sorted_h = np.empty(order.shape[0] if sort_cells else 0)
    cell_h = np.empty(0 if sort_cells else (counts.max() if n_cells > 0 else 0))
    n_in = np.zeros(n_cells)
    level = np.full(n_cells, np.nan)
    rough = np.zeros(n_cells)
    out_frac = np.zeros(n_cells)
    valid = np.zeros(n_cells, np.bool_)
    normal = np.full((n_cells, 3), np.nan)
    int_q = np.full(n_cells, np.nan)
    plane = np.zeros(n_cells, np.bool_)
    plane_cov = np.empty((n_cells if lazy else 0, 6))
    has_int = inten.shape[0] == n
    cov = np.zeros((3, 3))
    scratch = np.empty(counts.max() if n_cells > 0 else 0)
    for c in range(n_cells):
        a, b = starts[c], starts[c + 1]
        m = b - a
        if m == 0:
            continue
        last = m - 1
        idx = order[a:b]
        if sort_cells:
            _sort_by_key(order, h, a, b)
            for j in range(a, b):
                sorted_h[j] = h[order[j]]
            hv = sorted_h[a:b]
            q1, m1, m2, q3 = hv[last // 4], hv[last // 2], hv[(last + 1) // 2], hv[(last * 3 + 3) // 4]
        else:
            hv = cell_h[:m]
            for j in range(m):
                hv[j] = h[idx[j]]
            q1, m1, m2, q3 = _four_ranks(hv, last // 4, last // 2, (last + 1) // 2, (last * 3 + 3) // 4)
            for j in range(m):  # the selections reordered the copy
                hv[j] = h[idx[j]]
        med = 0.5 * (m1 + m2)
        sigma = (q3 - q1) / 1.349
        band = max(outlier_k * sigma, min_band)
        ms, md, mh, k = _inlier_sums(idx, hv, s, d, med, band)
        n_in[c] = k
        out_frac[c] = 1.0 - k / m
        if has_int:
            for j in range(m):
                scratch[j] = inten[idx[j]]
            int_q[c] = kth_smallest(scratch[:m], last // 4)
        if k == 0:
            continue
        ms /= k
        md /= k
        mh /= k
        level[c] = mh
        _inlier_covariance(idx, hv, s, d, med, band, ms, md, mh, k, cov)
        rough[c] = _rough_about_plane(cov)
        valid[c] = m >= min_points and k >= max(3, min_points // 2) and out_frac[c] <= max_out
        # A plane needs spread along the road as well as across it: one ring crossing a cell is a line.
        if valid[c] and 2.0 * math.sqrt(max(cov[0, 0], 0.0)) >= min_extent:
            plane[c] = True
            if lazy:
                plane_cov[c, 0], plane_cov[c, 1], plane_cov[c, 2] = cov[0, 0], cov[0, 1], cov[0, 2]
                plane_cov[c, 3], plane_cov[c, 4], plane_cov[c, 5] = cov[1, 1], cov[1, 2], cov[2, 2]
                continue
            w, vecs = np.linalg.eigh(cov)
            sign = -1.0 if vecs[2, 0] < 0 else 1.0
            for r in range(3):
                normal[c, r] = sign * vecs[r, 0]
    return counts, starts, order, sorted_h, n_in, level, rough, out_frac, valid, normal, int_q, plane, plane_cov


@njit(cache=True)
def _inlier_sums(idx, hv, s, d, med, band):
    """(sum s, sum d, sum h, count) of a cell's inliers: points ``idx`` (heights ``hv``) within ``band`` of ``med``."""
    ms = 0.0
    md = 0.0
    mh = 0.0
    k = 0
    for j in range(idx.shape[0]):
        if abs(hv[j] - med) <= band:
            p = idx[j]
            ms += s[p]
            md += d[p]
            mh += hv[j]
            k += 1
    return ms, md, mh, k


@njit(cache=True)
def _inlier_covariance(idx, hv, s, d, med, band, ms, md, mh, k, cov):
    """The (s, d, h) covariance of a cell's ``k`` inliers about their means, into ``cov`` (3 x 3)."""
    cov[:, :] = 0.0
    for j in range(idx.shape[0]):
        if abs(hv[j] - med) <= band:
            p = idx[j]
            v0 = s[p] - ms
            v1 = d[p] - md
            v2 = hv[j] - mh
            cov[0, 0] += v0 * v0
            cov[0, 1] += v0 * v1
            cov[0, 2] += v0 * v2
            cov[1, 1] += v1 * v1
            cov[1, 2] += v1 * v2
            cov[2, 2] += v2 * v2
    den = max(k - 1, 1)
    for r in range(3):
        for q in range(r, 3):
            cov[r, q] /= den
            cov[q, r] = cov[r, q]


@njit(cache=True)
def _rough_about_plane(cov):
    """Height spread about the cell's own plane z = a + b s + c d (a sloped but smooth surface is not
    rough); the small ridge keeps a single-ring cell (no spread along s) posed."""
    eps = 1e-4
    a11 = cov[0, 0] + eps
    a22 = cov[1, 1] + eps
    a12 = cov[0, 1]
    b1 = cov[0, 2]
    b2 = cov[1, 2]
    det = a11 * a22 - a12 * a12
    explained = (a22 * b1 * b1 - 2 * a12 * b1 * b2 + a11 * b2 * b2) / det if det > 0 else 0.0
    return math.sqrt(max(cov[2, 2] - explained, 0.0))


# Cells of a few points are most cells: an insertion sort in place (no allocation) for those. It is
# the permutation np.argsort gives them (numba's quicksort insertion-sorts fewer than 16 items,
# stably), so the statistics summed in that order come out bit for bit the same.
_SMALL_SORT = 15


@njit(cache=True)
def _lt(a, b):
    """numba's sort order for floats: NaN last."""
    return a < b or (math.isnan(b) and not math.isnan(a))


@njit(cache=True)
def _sort_by_key(order, key, a, b):
    """Sort ``order[a:b]`` by ``key[order]`` in place, as ``order[a:b][np.argsort(key[order[a:b]])]``."""
    if b - a <= _SMALL_SORT:
        for i in range(a + 1, b):
            k = order[i]
            v = key[k]
            j = i
            while j > a and _lt(v, key[order[j - 1]]):
                order[j] = order[j - 1]
                j -= 1
            order[j] = k
    else:
        idx = order[a:b].copy()
        srt = np.argsort(key[idx])
        for j in range(b - a):
            order[a + j] = idx[srt[j]]


@njit(cache=True)
def _four_ranks(v, k1, k2, k3, k4):
    """The entries of ranks k1 <= k2 <= k3 <= k4 of ``v`` (reordered in place): each selection leaves
    the smaller entries before its rank, so the next one searches only the part after it."""
    a = kth_smallest(v, k1)
    b = a if k2 == k1 else kth_smallest(v[k1 + 1:], k2 - k1 - 1)
    c = b if k3 == k2 else kth_smallest(v[k2 + 1:], k3 - k2 - 1)
    d = c if k4 == k3 else kth_smallest(v[k3 + 1:], k4 - k3 - 1)
    return a, b, c, d


@njit(cache=True)
def kth_smallest(v, k):
    """The k-th smallest entry of ``v`` (reordered in place).

    Parameters
    ----------
    v : 1-D array
        Reordered in place.
    k : int
        0-based rank.

    Returns
    -------
    float
    """
    m = v.shape[0]
    if m <= _SMALL_SORT:
        for i in range(1, m):
            x = v[i]
            j = i
            while j > 0 and _lt(x, v[j - 1]):
                v[j] = v[j - 1]
                j -= 1
            v[j] = x
        return v[k]
    # Quickselect in place (np.partition would copy the cell twice); the k-th value is the same.
    lo, hi = 0, m - 1
    while lo < hi:
        pivot = v[(lo + hi) // 2]
        i, j = lo, hi
        while i <= j:
            while _lt(v[i], pivot):
                i += 1
            while _lt(pivot, v[j]):
                j -= 1
            if i <= j:
                v[i], v[j] = v[j], v[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return v[k]
    return v[k]


@njit(cache=True)
def project_to_polyline(xy, line):
    """(arclength, signed lateral offset (+ left), segment index) of points on a polyline (M, 2).

    The nearest segment is found by a walk from a first guess (the vertex nearest in x where the line
    runs monotone in x, as the trajectory does in its own sensor frame), checked against every
    segment only when the walk's answer is far from the point.

    Parameters
    ----------
    xy : (N, 2) array
        Plan points.
    line : (M, 2) array
        The polyline.

    Returns
    -------
    arclength, offset : (N,) arrays
    segment : (N,) int array
    """
    M = line.shape[0]
    nseg = M - 1
    arc = np.zeros(M)
    for i in range(nseg):
        arc[i + 1] = arc[i] + math.hypot(line[i + 1, 0] - line[i, 0], line[i + 1, 1] - line[i, 1])
    mono = True
    for i in range(nseg):
        if line[i + 1, 0] <= line[i, 0]:
            mono = False
            break
    n = xy.shape[0]
    s = np.empty(n)
    d = np.empty(n)
    which = np.empty(n, np.int64)
    for p in range(n):
        px, py = xy[p, 0], xy[p, 1]
        if mono:
            g = np.searchsorted(line[:, 0], px) - 1
            g = min(max(g, 0), nseg - 1)
        else:
            g = 0
        best = _seg_dist2(line, g, px, py)
        moved = True
        while moved:
            moved = False
            if g > 0:
                v = _seg_dist2(line, g - 1, px, py)
                if v < best:
                    best, g, moved = v, g - 1, True
                    continue
            if g < nseg - 1:
                v = _seg_dist2(line, g + 1, px, py)
                if v < best:
                    best, g, moved = v, g + 1, True
        if not mono or best > 400.0:
            for j in range(nseg):
                v = _seg_dist2(line, j, px, py)
                if v < best:
                    best, g = v, j
        ax, ay = line[g, 0], line[g, 1]
        tx, ty = line[g + 1, 0] - ax, line[g + 1, 1] - ay
        L = math.hypot(tx, ty)
        tx /= L
        ty /= L
        rx, ry = px - ax, py - ay
        s[p] = arc[g] + rx * tx + ry * ty
        d[p] = tx * ry - ty * rx
        which[p] = g
    return s, d, which


@njit(cache=True)
def _seg_dist2(line, g, px, py):
    ax, ay = line[g, 0], line[g, 1]
    tx, ty = line[g + 1, 0] - ax, line[g + 1, 1] - ay
    L2 = tx * tx + ty * ty
    u = ((px - ax) * tx + (py - ay) * ty) / L2 if L2 > 0 else 0.0
    u = min(max(u, 0.0), 1.0)
    ex, ey = ax + u * tx - px, ay + u * ty - py
    return ex * ex + ey * ey


def adjacent_angles(normal: np.ndarray) -> np.ndarray:
    """Angle (radians) between each strip's normal and the previous strip's, along the last axis; NaN if unknown.

    Parameters
    ----------
    normal : (..., K, 3) array
        Strip normals.

    Returns
    -------
    (..., K) array
    """
    out = np.full(normal.shape[:-1], np.nan)
    dot = np.clip(np.sum(normal[..., 1:, :] * normal[..., :-1, :], axis=-1), -1.0, 1.0)
    out[..., 1:] = np.arccos(np.abs(dot))
    return out


# ---------------------------------------------------------------------------------------------
# the lateral scan (one side of one segment), compiled: used by curbside.roads.split


@njit(cache=True)
def _predict(bc, bl, nb, at, window, max_slope, default):
    if nb == 0:
        return default
    lo = max(0, nb - window)
    m = nb - lo
    vals = np.empty(m)
    cs = np.empty(m)
    for i in range(m):
        vals[i] = bl[lo + i]
        cs[i] = bc[lo + i]
    med = np.median(vals)
    if m < 3:
        return med
    cm = cs.mean()
    num = 0.0
    den = 0.0
    for i in range(m):
        num += (cs[i] - cm) * (vals[i] - med)
        den += (cs[i] - cm) ** 2
    slope = num / den if den > 0 else 0.0
    slope = min(max(slope, -max_slope), max_slope)
    return med + slope * (at - cm)


@njit(cache=True)
def _ahead_end(valid, start, n):
    """The end (exclusive) of a look-ahead: strips ``start`` .. end - 1 hold the first ``n`` valid
    strips from ``start`` (all there are, where the data end first)."""
    K = valid.shape[0]
    seen = 0
    j = start
    while j < K and seen < n:
        if valid[j]:
            seen += 1
        j += 1
    return j


@njit(cache=True)
def _persists(valid, level, rough, k, n_more, lo, hi, rough_max):
    """True if strip k and the next ``n_more`` valid strips all have lo < level < hi (and rough < rough_max).

    Fewer strips ahead than asked still count when at least one confirms (the data end there).
    """
    if not (lo < level[k] < hi and rough[k] < rough_max):
        return False
    seen = 0
    for j in range(k + 1, _ahead_end(valid, k + 1, n_more)):
        if valid[j]:
            if not (lo < level[j] < hi and rough[j] < rough_max):
                return False
            seen += 1
    return seen >= min(n_more, 1)


@njit(cache=True)
def _material_changes(valid, inten, ref_vals, n_ref, k, n_more, window, thr):
    """True if strip k and the next ``n_more`` valid strips differ in intensity from the median of the
    last ``window`` reference strips by more than ``thr`` (relative), all in the same direction."""
    if n_ref < 2 or not np.isfinite(inten[k]):
        return False
    lo = max(0, n_ref - window)
    window_vals = ref_vals[lo:n_ref]
    ref = np.median(window_vals)
    if ref <= 0:
        return False
    # Noisy intensity (strips that scatter among themselves) cannot show a change of material.
    thr = max(thr, 3.0 * np.median(np.abs(window_vals - ref)) / ref)
    rel = inten[k] / ref - 1.0
    if abs(rel) <= thr:
        return False
    K = inten.shape[0]
    seen = 0
    j = k + 1
    while j < K and seen < n_more:
        if valid[j] and np.isfinite(inten[j]):
            r = inten[j] / ref - 1.0
            if abs(r) <= thr or r * rel < 0:
                return False
            seen += 1
        j += 1
    return seen >= 1


@njit(cache=True)
def _flag_persists(valid, flag, k, n_more):
    """True if strip k and the next ``n_more`` valid strips are all flagged (fewer ahead: the data end)."""
    for j in range(k + 1, _ahead_end(valid, k + 1, n_more)):
        if valid[j] and not flag[j]:
            return False
    return True


@njit(cache=True)
def _any_flagged(valid, flag, k, n_more):
    """True if strip k or one of the next ``n_more`` valid strips is flagged."""
    if flag[k]:
        return True
    for j in range(k + 1, _ahead_end(valid, k + 1, n_more)):
        if valid[j] and flag[j]:
            return True
    return False


@njit(cache=True)
def _rough_persists(valid, rough, k, n_more, thr):
    """True if strip k and the next ``n_more`` valid strips are all rougher than ``thr`` (fewer ahead: the data end)."""
    if rough[k] <= thr:
        return False
    for j in range(k + 1, _ahead_end(valid, k + 1, n_more)):
        if valid[j] and rough[j] <= thr:
            return False
    return True


@njit(cache=True)
def _obstacle_ahead(valid, level, k, n_look, max_curb):
    """True if one of strip k and the next ``n_look`` valid strips stands higher than any curb."""
    for j in range(k, _ahead_end(valid, k, n_look + 1)):
        if valid[j] and level[j] > max_curb:
            return True
    return False


@njit(cache=True)
def _kerb_foot(valid, level, labels, k, max_back, min_rise):
    """The gutter before a kerb found at strip k: walking inward from k while each valid road strip
    is at least ``min_rise`` below the one outside it (the face, or cells it crosses, still rising),
    the lowest strip reached (at most ``max_back`` back); -1 where the strip just inside k is it
    already (a sharp step found at its face).

    A crowned road falls to its gutter faster than the road's extrapolation (fed by level strips
    only) follows, and a kerb curving through a cell spreads its rise over several strips: the step
    is then found part-way up the face. The gutter is where the face starts and its level is the
    road's there (the kerb's upstand is measured from it).
    """
    j = k
    foot = -1
    back = 0
    i = k - 1
    while i >= 0 and back < max_back:
        if valid[i]:
            if labels[i] != StripLabel.ROAD or level[i] > level[j] - min_rise:
                break
            foot = i
            j = i
            back += 1
        i -= 1
    return foot if 0 <= foot < k - 1 else -1


@njit(cache=True)
def _plateau_level(valid, level, start, n):
    """Median level of the first ``n`` valid strips from ``start``: a sidewalk's level, read on the
    plateau ahead of its kerb (a ramp keeps rising for a while)."""
    K = level.shape[0]
    vals = np.empty(n)
    m = 0
    j = start
    while j < K and m < n:
        if valid[j]:
            vals[m] = level[j]
            m += 1
        j += 1
    return np.median(vals[:m])


#: Widest bright lane of the road's own surface followed out to its kerb (m).
BRIGHT_LANE = 4.0


@njit(cache=True)
def _kerb_beyond_bright(valid, level, rough, bright, centers, k, pred, slope, min_step, max_curb, rough_thr, n_more):
    """Where a bright run starting at strip k is still the road: the strip of the kerb that ends it, or
    the first of ``n_more`` + 1 dark strips that end it at the road's level, found within
    ``BRIGHT_LANE`` over smooth strips that stay on the road's surface
    (``pred`` at strip k, falling at most ``slope`` per metre beyond it, to a crown's gutter); -1
    where neither is (the bright ground is the end of the road).

    The kerb is a rise of more than ``min_step`` (and under ``max_curb``) over the lowest strip of the
    run (the gutter) that persists over the next ``n_more`` strips, as the scan's own step. Asphalt
    patched or relaid in one lane, a concrete gutter: a bright surface at the road's level that a
    kerb or the road's dark asphalt ends is road (SemanticKITTI 00/000000's side road is bright over
    its far half; its cells are as bright as the vegetation rule's bar, so that rule is not used here).
    """
    K = level.shape[0]
    width = centers[1] - centers[0] if K > 1 else 1.0
    low = level[k]
    slope = min(slope, 0.0)
    j = k
    while j < K and centers[j] - centers[k] <= BRIGHT_LANE:
        if valid[j]:
            if rough[j] > rough_thr:
                return -1
            if level[j] < pred + slope * (centers[j] - centers[k]) - min_step - 0.5 * width * abs(slope):
                return -1  # a drop off the road's surface: terrain
            if level[j] - low > max_curb:
                return -1  # a wall, a car: not a kerb
            if level[j] - low > min_step and _persists(valid, level, rough, j, n_more, low + 0.8 * min_step,
                                                        low + max_curb, 1e9):
                return j if j > k else -1
            if not bright[j] and level[j] - low < 0.5 * min_step and _dark_persists(valid, level, bright, j, n_more,
                                                                                    low + 0.5 * min_step):
                return j
            low = min(low, level[j])
        j += 1
    return -1


@njit(cache=True)
def _dark_persists(valid, level, bright, k, n_more, hi):
    """True if strip k and the next ``n_more`` valid strips are all not bright and below ``hi``."""
    seen = 0
    for j in range(k, _ahead_end(valid, k, n_more + 1)):
        if valid[j]:
            if bright[j] or level[j] >= hi:
                return False
            seen += 1
    return seen >= 1


@njit(cache=True)
def _lowest_valid(valid, level, k0, k1):
    """Lowest level of the valid strips k0 <= k < k1."""
    low = np.inf
    for k in range(k0, k1):
        if valid[k] and level[k] < low:
            low = level[k]
    return low


#: Why a lateral profile's road ended: it did not (data ran out on the road), at terrain (a drop,
#: rough or grass-bright ground), or at something taller than a curb (a wall, a parked car).
END_NONE, END_TERRAIN, END_OBSTACLE = RoadEnd.NONE, RoadEnd.TERRAIN, RoadEnd.OBSTACLE  # older names
# A point near the curb line between the road's and the sidewalk's levels is on the kerb face, all
# but the step's top and bottom quarter, which are left to the flat surfaces (their noise, and on a
# 64-beam scan a thinner face band moves which side-road run owns the corner: 0.1 was +0.002 road
# IoU on the simulated rides but -0.03 to -0.05 on perturbed SemanticKITTI ground).
FACE_MARGIN = 0.25
# How far past the end of a sidewalk's band behind an obstacle (``walk_behind_obstacles``, which
# stops at the first mixed cell: a car's wheel on a parking bay's edge) a point in a smooth cell
# within a step of the band's extrapolated surface is still that paving, m (SemanticKITTI 00/0:
# sidewalk IoU 0.741 -> 0.747; rough cells too: 0.758, but lawn at the paving's level came with it).
BEHIND_REACH = 2.0


# The walk's scalar state (one record, shared by the step kernels below; see scan_profile).
WALK_STATE = np.dtype([
    ("state", np.int64),  # WalkState
    ("nb", np.int64),  # strips feeding the level's extrapolation (bc, bl)
    ("ni", np.int64),  # sidewalk intensities so far (bc_i)
    ("curb_k", np.int64),
    ("face_k", np.int64),  # first strip of the curb face (curb_k is where the raised level was found)
    ("road_ref", np.float64),
    ("walk_level", np.float64),
    ("raised_start", np.bool_),
    ("road_level", np.float64),
    ("after_gap", np.bool_),
    ("last_valid", np.int64),
    ("end_kind", np.int64),  # RoadEnd
    ("by_step", np.bool_),
    ("road_end", np.float64),
    ("resume_walk", np.bool_),  # the sidewalk was interrupted (rough patch, obstacle), not ended
    ("walk_resume_level", np.float64),
    ("bright_until", np.int64),  # strips before this are a bright lane of the road (see _kerb_beyond_bright)
    ("lane_low", np.float64),
    ("lane_kerb", np.bool_),
    ("last_road_k", np.int64),  # the last strip labelled road, and its level
    ("last_road_level", np.float64),
])
BIG = 1e9  # an open bound of _persists


@njit(cache=True)
def scan_profile(valid, level, rough, angle, bright, inten, vegetation, centers, settings, need):
    """Walk a lateral profile outward from the axis (one (side, segment) row of :class:`ScanCells`,
    ``settings`` a :class:`ScanSettings`), a state machine over :class:`WalkState`: each valid strip
    is read by the step of the state the walk is in (:func:`_first_surface`, :func:`_on_road`,
    :func:`_on_walk`, :func:`_off_road`).

    An ``angle`` of NaN is one not computed yet: where the walk asks for it, ``need[k]`` is set, the
    walk goes on as if it were below ``theta`` and its result is to be redone.

    Returns (labels, curb_k, road_ref, walk_level, raised_start, curb_after_gap, end_kind, road_end,
    by_step, face_k); labels per strip are :class:`StripLabel`. A curb found just after more
    than ``max_gap`` empty strips is real but its position is somewhere in the gap
    (``curb_after_gap``). ``end_kind`` says why the road ended without a sidewalk (:class:`RoadEnd`),
    ``road_end`` is the outer edge of the road's first run, before anything ended it (m; -1
    without road), ``by_step`` whether the curb was found by a height step (not by a bright ramp),
    ``face_k`` the first strip of the curb face (its foot found inward of ``curb_k`` on a road
    falling to its gutter; -1 without curb).

    ``off_crown``: the axis need not follow the road's crown (a side road's axis, through the
    sensor at an angle to the road): the road may rise to a crown and fall beyond it, and a lane
    of it may be bright (relaid asphalt, a concrete gutter) up to its kerb. Along the main axis or
    the trajectory the crown's fall is taken out of the heights beforehand, and on the simulated
    rides these two rules cost frame precision (a verge at road level read as a bright lane).

    Parameters
    ----------
    valid, level, rough, angle, bright, inten, vegetation : arrays (K,)
        One row of :class:`ScanCells`.
    centers : array (K,)
        The strips' lateral centres, m.
    settings : ScanSettings
    need : array (K,) of bool
        Set where the walk asked for an angle not computed yet.

    Returns
    -------
    tuple
        As above.
    """
    K = level.shape[0]
    row = (valid, level, rough, angle, bright, inten, vegetation, centers)
    buf = (np.zeros(K, np.int8), np.empty(K), np.empty(K), np.empty(K))  # labels, bc, bl, bc_i
    # The walk's state lives in ``walk``'s buffer. A numba record (``w``) is a bare pointer into its
    # array and holds no reference to it, so ``walk`` is read again after the loop: that keeps the
    # buffer alive while ``w`` is used. (``w = np.zeros(1, WALK_STATE)[0]`` freed it at once, and the
    # walk read and wrote freed heap memory: the test workers' segfaults and malloc aborts; numba
    # issues #7599, #9698.)
    walk = np.zeros(1, WALK_STATE)
    w = walk[0]
    w.state = WalkState.FIRST_SURFACE
    w.curb_k = -1
    w.face_k = -1
    w.road_ref = np.nan
    w.walk_level = np.nan
    w.last_valid = -1
    w.end_kind = RoadEnd.NONE
    w.road_end = -1.0
    w.bright_until = -1
    w.last_road_k = -1
    for k in range(K):
        if not valid[k]:
            continue
        gap = w.last_valid >= 0 and k - w.last_valid - 1 > settings.max_gap
        w.last_valid = k
        if w.state == WalkState.FIRST_SURFACE and _first_surface(w, buf, row, settings, k):
            continue
        if w.state == WalkState.ON_ROAD:
            _on_road(w, buf, row, settings, need, k, gap)
        elif w.state == WalkState.ON_WALK:
            _on_walk(w, buf, row, settings, k)
        else:
            _off_road(w, buf, row, settings, k)
    w = walk[0]  # see above: walk (w's storage) stays alive up to here
    return buf[0], w.curb_k, w.road_ref, w.walk_level, w.raised_start, w.after_gap, w.end_kind, w.road_end, w.by_step, w.face_k


@njit(cache=True)
def _strip_edge(centers, k):
    """The outer edge of strip k."""
    K = centers.shape[0]
    return centers[k] + 0.5 * (centers[1] - centers[0]) if K > 1 else centers[k]


@njit(cache=True)
def _feed(buf, w, centers, level, k):
    """Strip k feeds the level's extrapolation."""
    _, bc, bl, _ = buf
    bc[w.nb] = centers[k]
    bl[w.nb] = level[k]
    w.nb += 1


@njit(cache=True)
def _end_at(w, valid, level, k, persist, max_curb):
    """The road ends (other ground) at strip k: why, the first time (an obstacle ahead or terrain)."""
    if w.end_kind == RoadEnd.NONE:
        w.end_kind = RoadEnd.OBSTACLE if _obstacle_ahead(valid, level, k, persist, max_curb) else RoadEnd.TERRAIN


@njit(cache=True)
def _first_surface(w, buf, row, settings, k):
    """The walk's first valid strip: road unless it persists clearly raised above the road fit, or is
    rough (other ground). True: the strip is done (skipped as an obstacle, or off the crown's first
    road strip); False: the state's own step reads it too."""
    valid, level, rough, angle, bright, inten, vegetation, centers = row
    labels, bc, bl, bc_i = buf
    min_step, max_curb, rough_thr, n_more = settings.min_step, settings.max_curb, settings.rough_thr, settings.persist - 1
    # An obstacle the ground filter let through (far above any curb) is not the first surface.
    if level[k] > max_curb:
        return True
    if level[k] > min_step and _persists(valid, level, rough, k, n_more, min_step, max_curb, rough_thr):
        w.state = WalkState.ON_WALK
        w.raised_start = True
        w.walk_level = level[k]
        w.road_ref = 0.0
    elif _rough_persists(valid, rough, k, n_more, rough_thr):
        w.state = WalkState.OFF_ROAD
        _end_at(w, valid, level, k, settings.persist, max_curb)
    else:
        w.state = WalkState.ON_ROAD
        if settings.off_crown and abs(level[k]) <= min_step:
            # Off the crown the fit may sit a few cm off the road out here: its first strip
            # sets the level, so a strip just over min_step above the fit is no kerb by itself
            # (a first strip farther off is read against the fit: a kerb's top, a ramp).
            bc[0] = centers[k]
            bl[0] = level[k]
            w.nb = 1
            labels[k] = StripLabel.ROAD
            w.last_road_k = k
            w.last_road_level = level[k]
            w.road_end = _strip_edge(centers, k)
            w.road_level = level[k]
            return True
    w.nb = 0
    return False


@njit(cache=True)
def _on_road(w, buf, row, settings, need, k, gap):
    """On the road: strip k is a kerb's rise (-> sidewalk), an obstacle, a drop or rough ground (->
    other ground), the start of something bright (:func:`_bright_on_road`), or road."""
    valid, level, rough, angle, bright, inten, vegetation, centers = row
    labels, bc, bl, bc_i = buf
    min_step, max_curb, rough_thr = settings.min_step, settings.max_curb, settings.rough_thr
    window, max_slope, n_more = settings.window, settings.max_slope, settings.persist - 1
    pred = _predict(bc, bl, w.nb, centers[k], window, max_slope, 0.0)
    jump = level[k] - pred
    if k < w.bright_until:
        # The bright lane up to its kerb or its end (:func:`_kerb_beyond_bright`) is road; its
        # level strips feed the extrapolation (a crown's gutter flattening does not).
        labels[k] = StripLabel.ROAD
        w.last_road_k = k
        w.last_road_level = level[k]
        if w.end_kind == RoadEnd.NONE:
            w.road_end = _strip_edge(centers, k)
        if abs(jump) <= 0.5 * min_step:
            _feed(buf, w, centers, level, k)
        return
    if k == w.bright_until and w.lane_kerb:
        pred = w.lane_low  # the kerb rises from the lane's gutter
        jump = level[k] - pred
    # A crown: the road rose and now falls, smoothly from the last road strip and no steeper
    # than a cross-fall. The extrapolation (still rising) restarts there instead of reading
    # the fall as a drop to terrain (an axis off the crown: a side road's).
    lk = w.last_road_k
    if (settings.off_crown and w.nb >= 3 and lk >= 0 and jump < -0.5 * min_step and rough[k] < rough_thr
            and pred > _predict(bc, bl, w.nb, centers[k] - 1.0, window, max_slope, 0.0)
            and 0.0 <= w.last_road_level - level[k] <= max_slope * (centers[k] - centers[lk]) + 0.25 * min_step):
        bc[0] = centers[lk]
        bl[0] = w.last_road_level
        w.nb = 1
        pred = w.last_road_level
        jump = level[k] - pred
    up = jump > min_step or (angle[k] > settings.theta and jump > 0.5 * min_step)
    if not up and jump > 0.5 * min_step and math.isnan(angle[k]):
        need[k] = True
    if up and jump < max_curb and _persists(valid, level, rough, k, n_more, pred + 0.8 * min_step, pred + max_curb, BIG):
        _kerb_at(w, buf, row, settings, k, gap, pred)
        return
    if up and jump >= max_curb and _persists(valid, level, rough, k, n_more, pred + max_curb, BIG, BIG):
        w.state = WalkState.OFF_ROAD
        labels[k] = StripLabel.OTHER
        if w.end_kind == RoadEnd.NONE:
            w.end_kind = RoadEnd.OBSTACLE
        return
    if jump < -min_step and _persists(valid, level, rough, k, n_more, -BIG, pred - min_step, BIG):
        w.state = WalkState.OFF_ROAD
        labels[k] = StripLabel.OTHER
        if w.end_kind == RoadEnd.NONE:
            w.end_kind = RoadEnd.TERRAIN
        return
    if _rough_persists(valid, rough, k, n_more, rough_thr):
        w.state = WalkState.OFF_ROAD
        labels[k] = StripLabel.OTHER
        _end_at(w, valid, level, k, settings.persist, max_curb)
        return
    if bright[k] and k >= w.bright_until and _flag_persists(valid, bright, k, n_more):
        if _bright_on_road(w, buf, row, settings, k, gap, pred):
            return
    labels[k] = StripLabel.ROAD
    w.last_road_k = k
    w.last_road_level = level[k]
    if w.end_kind == RoadEnd.NONE:  # how far the road ran before anything first ended it
        w.road_end = _strip_edge(centers, k)
    w.road_level = pred
    # Only clearly level strips feed the road's extrapolation, so a ramp cannot drag it up.
    if abs(jump) <= 0.5 * min_step:
        _feed(buf, w, centers, level, k)


@njit(cache=True)
def _kerb_at(w, buf, row, settings, k, gap, pred):
    """A kerb's rise found at strip k over the road's extrapolation ``pred``: the sidewalk starts."""
    valid, level, rough, angle, bright, inten, vegetation, centers = row
    labels = buf[0]
    w.state = WalkState.ON_WALK
    w.curb_k = k
    w.after_gap = gap
    w.by_step = True
    w.road_ref = pred
    w.walk_level = _plateau_level(valid, level, k, settings.persist)
    # The kerb rises from its foot (the gutter): where the step is found only once the rise
    # clears the road extrapolated from strips back, the foot lies inward.
    foot = _kerb_foot(valid, level, labels, k, settings.ramp_strips, 0.25 * settings.min_step)
    w.face_k = k
    if foot >= 0:
        w.road_ref = min(w.road_ref, level[foot])
        j = foot + 1
        while not valid[j]:
            j += 1
        w.face_k = j
        labels[j:k] = StripLabel.WALK
    w.nb = 0
    w.ni = 0
    labels[k] = StripLabel.WALK


@njit(cache=True)
def _bright_on_road(w, buf, row, settings, k, gap, pred):
    """A bright strip on the road (not asphalt any more): a ramp up to a sidewalk, the end of the
    road, or (off the crown) a bright lane of the road's own running on to a kerb. True: strip k is
    done; False: it is road."""
    valid, level, rough, angle, bright, inten, vegetation, centers = row
    labels, bc, bl, bc_i = buf
    min_step, max_curb, n_more = settings.min_step, settings.max_curb, settings.persist - 1
    K = level.shape[0]
    rise_at = -1
    j = k
    while j < K and j <= k + settings.ramp_strips:
        if valid[j] and level[j] - pred > min_step and level[j] - pred < max_curb and _persists(
                valid, level, rough, j, n_more, pred + 0.8 * min_step, pred + max_curb, BIG):
            rise_at = j
            break
        j += 1
    if rise_at >= 0:
        w.state = WalkState.ON_WALK
        w.curb_k = k
        w.face_k = k
        w.after_gap = gap
        w.by_step = False
        w.road_ref = pred
        w.walk_level = _plateau_level(valid, level, rise_at, settings.persist)
        w.nb = 0
        w.ni = 0
        labels[k] = StripLabel.WALK
        return True
    # Bright but still the road's own surface (a patched or concrete lane, a gutter strip)
    # running on to a kerb: road up to that kerb, which the scan then finds as usual.
    lane_end = -1
    if settings.off_crown:
        lane_end = _kerb_beyond_bright(valid, level, rough, bright, centers, k, pred,
                                       _predict(bc, bl, w.nb, centers[k] + 1.0, settings.window, settings.max_slope,
                                                0.0) - pred,
                                       min_step, max_curb, settings.rough_thr, n_more)
    w.lane_kerb = lane_end >= 0 and bright[lane_end]
    if lane_end < 0:
        w.state = WalkState.OFF_ROAD
        labels[k] = StripLabel.OTHER
        _end_at(w, valid, level, k, settings.persist, max_curb)
        return True
    w.bright_until = lane_end
    w.lane_low = _lowest_valid(valid, level, k, lane_end)
    return False


@njit(cache=True)
def _walk_strip(w, buf, inten, k):
    """Strip k is sidewalk; its intensity joins the run's."""
    labels, bc, bl, bc_i = buf
    labels[k] = StripLabel.WALK
    if np.isfinite(inten[k]):
        bc_i[w.ni] = inten[k]
        w.ni += 1


@njit(cache=True)
def _on_walk(w, buf, row, settings, k):
    """On the sidewalk: strip k ends it (a drop, another material: other ground), interrupts it
    (something standing on it, a rough patch: it may resume), restarts its level, or is sidewalk."""
    valid, level, rough, angle, bright, inten, vegetation, centers = row
    labels, bc, bl, bc_i = buf
    min_step, rough_thr, window, material_change = settings.min_step, settings.rough_thr, settings.window, settings.material_change
    n_more = settings.persist - 1
    pred = _predict(bc, bl, w.nb, centers[k], window, settings.max_slope, w.walk_level)
    jump = level[k] - pred
    if jump < -min_step and _persists(valid, level, rough, k, n_more, -BIG, pred - min_step, BIG):
        # Smooth ground of the sidewalk's own material still clearly above the road: the same
        # paving, whose level was set by something standing on it (a pedestrian, a pole's
        # base by the kerb) or which steps down; its level restarts here.
        if (material_change > 0 and w.ni >= 2 and _persists(valid, level, rough, k, n_more, w.road_ref + max(
                    min_step, 0.5 * (w.walk_level - w.road_ref)), pred - min_step, rough_thr)
                and not _material_changes(valid, inten, bc_i, w.ni, k, n_more, window, material_change)):
            _walk_strip(w, buf, inten, k)
            w.nb = 0
            _feed(buf, w, centers, level, k)
            return
        w.state = WalkState.OFF_ROAD
        labels[k] = StripLabel.OTHER
        return
    if (jump > 2.0 * min_step and _persists(valid, level, rough, k, n_more, pred + 2.0 * min_step, BIG, BIG)
            ) or _rough_persists(valid, rough, k, n_more, rough_thr):
        # Something standing on the sidewalk or a rough patch in it (a tree pit, a bike rack,
        # a parked car's shadow): the paving may resume behind it at its own level.
        w.state = WalkState.OFF_ROAD
        w.resume_walk = True
        w.walk_resume_level = pred
        labels[k] = StripLabel.OTHER
        return
    if material_change > 0 and _material_changes(valid, inten, bc_i, w.ni, k, n_more, window, material_change):
        w.state = WalkState.OFF_ROAD
        labels[k] = StripLabel.OTHER
        return
    _walk_strip(w, buf, inten, k)
    if abs(jump) <= 2.0 * min_step:
        _feed(buf, w, centers, level, k)


@njit(cache=True)
def _off_road(w, buf, row, settings, k):
    """On other ground: the interrupted sidewalk resumes, the road surface comes back, or strip k is
    other ground."""
    valid, level, rough, angle, bright, inten, vegetation, centers = row
    labels, bc, bl, bc_i = buf
    min_step, rough_thr, material_change = settings.min_step, settings.rough_thr, settings.material_change
    n_more = settings.persist - 1
    # The same sidewalk resumed behind an interruption: smooth, at its level, same material.
    lv = w.walk_resume_level
    if w.resume_walk and abs(level[k] - lv) < min_step and _persists(
            valid, level, rough, k, n_more, lv - min_step, lv + min_step, rough_thr) and not (
                material_change > 0 and _material_changes(valid, inten, bc_i, w.ni, k, n_more, settings.window,
                                                          material_change)):
        w.state = WalkState.ON_WALK
        _walk_strip(w, buf, inten, k)
        return
    # Beyond a verge or sidewalk the road surface may come back (a junction, a side street):
    # smooth ground at the road's level that persists, and is not as bright as vegetation
    # (a grass verge is level and smooth too), is road again.
    rl = w.road_level
    if abs(level[k] - rl) < min_step and _persists(valid, level, rough, k, n_more, rl - min_step, rl + min_step,
                                                   rough_thr) and not _any_flagged(valid, vegetation, k, n_more):
        w.state = WalkState.ON_ROAD
        w.resume_walk = False
        w.nb = 0
        labels[k] = StripLabel.ROAD
        _feed(buf, w, centers, level, k)
        return
    labels[k] = StripLabel.OTHER


@njit(cache=True)
def scan_all(side_ok, cells, centers, settings, need):
    """:func:`scan_profile` over every (side, segment) of the grid (:class:`ScanCells`, arrays shaped
    (2, S, K)) in one call; ``centers`` the strips' lateral centres, ``settings`` a :class:`ScanSettings`.
    ``need`` (2, S, K): where a walk asked for an angle not computed yet (NaN), see :func:`scan_profile`.

    Returns strip labels (2, S, K) and per (side, segment): curb strip (-1 none), road reference and
    sidewalk level, raised start, curb after a gap, whether the segment held any valid strip, why
    its road ended (:class:`RoadEnd`) and where (m), whether its curb is a height step, and the first strip of
    its curb face.

    Parameters
    ----------
    side_ok : array (sides,) of bool
        The sides to scan (the others stay empty).
    cells : ScanCells
    centers : array (K,)
    settings : ScanSettings
    need : array (2, S, K) of bool

    Returns
    -------
    tuple
        The fields of :class:`LateralScan`, in order.
    """
    valid, level, rough, angle, bright, inten, vegetation = cells
    n_side, S, K = level.shape
    labels = np.zeros((n_side, S, K), np.int8)
    curb_k = np.full((n_side, S), -1, np.int64)
    road_ref = np.full((n_side, S), np.nan)
    walk_level = np.full((n_side, S), np.nan)
    raised = np.zeros((n_side, S), np.bool_)
    after_gap = np.zeros((n_side, S), np.bool_)
    seen = np.zeros((n_side, S), np.bool_)
    end_kind = np.zeros((n_side, S), np.int64)
    road_end = np.full((n_side, S), -1.0)
    by_step = np.zeros((n_side, S), np.bool_)
    face_k = np.full((n_side, S), -1, np.int64)
    for side in range(n_side):
        if not side_ok[side]:
            continue
        for g in range(S):
            if not valid[side, g].any():
                continue
            seen[side, g] = True
            lab, ck, rr, wl, rs, ag, ek, re, st, fk = scan_profile(
                valid[side, g], level[side, g], rough[side, g], angle[side, g], bright[side, g], inten[side, g],
                vegetation[side, g], centers, settings, need[side, g])
            labels[side, g] = lab
            curb_k[side, g] = ck
            road_ref[side, g] = rr
            walk_level[side, g] = wl
            raised[side, g] = rs
            after_gap[side, g] = ag
            end_kind[side, g] = ek
            road_end[side, g] = re
            by_step[side, g] = st
            face_k[side, g] = fk
    return labels, curb_k, road_ref, walk_level, raised, after_gap, seen, end_kind, road_end, by_step, face_k


@njit(cache=True)
def fill_empty_inward(rows):
    """Per row, empty (:attr:`StripLabel.EMPTY`) entries take the nearest non-empty entry before them (else the first after).

    Parameters
    ----------
    rows : (R, K) int array
        Strip labels.

    Returns
    -------
    (R, K) int array
        A filled copy.
    """
    out = rows.copy()
    R, K = rows.shape
    for r in range(R):
        first = 0
        for k in range(K):
            if rows[r, k] != StripLabel.EMPTY:
                first = rows[r, k]
                break
        if first == StripLabel.EMPTY:
            continue
        cur = first
        for k in range(K):
            if rows[r, k] != StripLabel.EMPTY:
                cur = rows[r, k]
            else:
                out[r, k] = cur
    return out


# ---------------------------------------------------------------------------------------------
# per-segment rules of curbside.roads.split, compiled (each gives what its numpy rule gave, bit for bit)


@njit(cache=True)
def _quantile_sorted(v, q):
    """``np.quantile(v, q)`` (linear method) of a sorted, NaN-free ``v``, with numpy's own arithmetic."""
    n = v.shape[0]
    virtual = (n - 1) * q
    if virtual >= n - 1:
        return v[n - 1]
    prev = int(math.floor(virtual))
    a, b = v[prev], v[prev + 1]
    t = virtual - prev
    diff = b - a
    # numpy's lerp: from the upper neighbour when the weight is past one half
    return b - diff * (1.0 - t) if t >= 0.5 else a + diff * t


@njit(cache=True)
def _kerb_edge(low, n_low, high, n_high):
    """Midway between the 95th percentile lateral distance of the ``n_low`` points below a kerb's
    middle height and the 5th of the ``n_high`` at or above it (each ring crosses the step at its own
    place, so the pair brackets the face)."""
    # sorted by np.argsort, not np.sort: the same values, and the quicksort _sort_by_key compiles anyway
    # (each of numba's sorts compiles for itself: a second one is about 2 s more of a cold compile)
    lo, hi = low[:n_low], high[:n_high]
    return 0.5 * (_quantile_sorted(lo[np.argsort(lo)], 0.95) + _quantile_sorted(hi[np.argsort(hi)], 0.05))


@njit(cache=True)
def refine_curbs(starts, order, sorted_h, ad, base, face_k, threshold, width):
    """Curb position per found segment (``split._refine_curb``'s rule): in strips k-1..k of the cell row
    starting at flat cell ``base``, midway between the 95th percentile lateral distance of the points
    below ``threshold`` and the 5th of those at or above it.

    Parameters
    ----------
    starts, order, sorted_h : arrays
        The cells' points (:class:`CellStats`).
    ad : array (N,)
        The points' lateral distance, m.
    base : array of int
        Flat index of each found segment's first cell.
    face_k : array of int
        Each one's curb face strip.
    threshold : array
        Each one's height between kerb foot and top.
    width : float
        Strip width, m.

    Returns
    -------
    array
        The curb offsets, m.
    """
    out = np.empty(base.shape[0])
    for i in range(base.shape[0]):
        k = face_k[i]
        a = starts[base[i] + max(k - 1, 0)]
        b = starts[base[i] + k + 1]
        if b <= a:
            out[i] = k * width
            continue
        low = np.empty(b - a)
        high = np.empty(b - a)
        # int64 from the start: a literal 0 has numba compile _kerb_edge once more, for Literal[int](0)
        n_low = np.int64(0)
        n_high = np.int64(0)
        for j in range(a, b):
            if sorted_h[j] < threshold[i]:
                low[n_low] = ad[order[j]]
                n_low += 1
            else:
                high[n_high] = ad[order[j]]
                n_high += 1
        if n_low < 3 or n_high < 3:
            out[i] = k * width + 0.5 * width
            continue
        edge = _kerb_edge(low, n_low, high, n_high)
        out[i] = min(max(edge, max(k - 1, 0) * width), (k + 1) * width)
    return out


@njit(cache=True)
def curb_lines(starts, order, sorted_h, ad, frac, base, n_strip, threshold, curb, width, reach, n_bins, max_resid):
    """Per found segment, its curb as a line across the segment: (intercept, slope per segment length)
    at ``frac`` (each point's position along its segment, -0.5..0.5), NaN where none fits. The
    segment is cut into ``n_bins`` along its length; in each, within ``reach`` of the segment's curb
    ``curb`` in the cell row starting at flat cell ``base``, the edge is midway between the 95th
    percentile lateral distance of the points below ``threshold`` and the 5th of those at or above
    it (:func:`refine_curbs`' rule, on a wider window: an oblique kerb crosses more strips than its
    face's two). A line through at least n_bins - 1 edges, none off it by ``max_resid``, is kept.

    Parameters
    ----------
    starts, order, sorted_h : arrays
        The cells' points (:class:`CellStats`).
    ad, frac : arrays (N,)
        The points' lateral distance (m) and position along their segment.
    base, n_strip : array of int, int
        Flat index of each segment's first cell; cells a row.
    threshold, curb : arrays
        Each segment's height between kerb foot and top, and its curb offset.
    width, reach : float
        Strip width and how far from the curb points count, m.
    n_bins, max_resid : int, float
        Pieces of the segment's length the edges are found in; the largest residual of a line, m.

    Returns
    -------
    array (n, 2)
        (intercept, slope per segment length); NaN where no line fits.
    """
    n = base.shape[0]
    out = np.full((n, 2), np.nan)
    for i in range(n):
        c = curb[i]
        if not np.isfinite(c):
            continue
        k0 = max(int((c - reach) / width), 0)
        k1 = min(int((c + reach) / width), n_strip - 1)
        a = starts[base[i] + k0]
        b = starts[base[i] + k1 + 1]
        if b - a < 6 * n_bins:
            continue
        m = b - a
        low = np.empty((n_bins, m))
        high = np.empty((n_bins, m))
        n_low = np.zeros(n_bins, np.int64)
        n_high = np.zeros(n_bins, np.int64)
        for j in range(a, b):
            p = order[j]
            x = ad[p]
            if abs(x - c) > reach:
                continue
            q = min(max(int((frac[p] + 0.5) * n_bins), 0), n_bins - 1)
            if sorted_h[j] < threshold[i]:
                low[q, n_low[q]] = x
                n_low[q] += 1
            else:
                high[q, n_high[q]] = x
                n_high[q] += 1
        xs = np.empty(n_bins)
        ys = np.empty(n_bins)
        nv = 0
        for q in range(n_bins):
            if n_low[q] < 3 or n_high[q] < 3:
                continue
            xs[nv] = (q + 0.5) / n_bins - 0.5
            ys[nv] = _kerb_edge(low[q], n_low[q], high[q], n_high[q])
            nv += 1
        if nv < max(n_bins - 1, 2):
            continue
        mx = np.mean(xs[:nv])
        my = np.mean(ys[:nv])
        sxx = np.sum((xs[:nv] - mx) ** 2)
        slope = np.sum((xs[:nv] - mx) * (ys[:nv] - my)) / sxx
        icpt = my - slope * mx
        if np.max(np.abs(ys[:nv] - icpt - slope * xs[:nv])) > max_resid:
            continue
        out[i, 0] = icpt
        out[i, 1] = slope
    return out


@njit(cache=True)
def neighbour_medians(has, skip, walk_level, road_ref, outer, reach):
    """Per (side, segment) not skipped, the median walk level and road reference and the largest outer
    edge over the segments within ``reach`` that ``has`` a sidewalk (NaN where none does).

    Parameters
    ----------
    has, skip : arrays (2, S) of bool
        Segments with a sidewalk behind a curb; segments not to fill.
    walk_level, road_ref, outer : arrays (2, S)
    reach : int

    Returns
    -------
    (array (2, S), array (2, S), array (2, S))
    """
    n_side, n_seg = has.shape
    level = np.full((n_side, n_seg), np.nan)
    road = np.full((n_side, n_seg), np.nan)
    edge = np.full((n_side, n_seg), np.nan)
    wl = np.empty(2 * reach + 1)
    rr = np.empty(2 * reach + 1)
    for side in range(n_side):
        for g in range(n_seg):
            if skip[side, g]:
                continue
            m = 0
            top = -np.inf
            for j in range(max(g - reach, 0), min(g + reach + 1, n_seg)):
                if has[side, j]:
                    wl[m] = walk_level[side, j]
                    rr[m] = road_ref[side, j]
                    top = max(top, outer[side, j])
                    m += 1
            if m:
                level[side, g] = np.median(wl[:m])
                road[side, g] = np.median(rr[:m])
                edge[side, g] = top
    return level, road, edge


@njit(cache=True)
def walk_extents(s, key, walk, n_keys):
    """(n_keys, 2) smallest and largest ``s`` of the ``walk`` points per key (side and segment; NaN = none).

    Parameters
    ----------
    s : array (N,)
    key : array (N,) of int
    walk : array (N,) of bool
    n_keys : int

    Returns
    -------
    array (n_keys, 2)
    """
    out = np.full((n_keys, 2), np.nan)
    for i in range(s.shape[0]):
        if walk[i]:
            c = key[i]
            if not out[c, 0] <= s[i]:  # NaN (none yet) or larger
                out[c, 0] = s[i]
            if not out[c, 1] >= s[i]:
                out[c, 1] = s[i]
    return out


@njit(cache=True)
def dark_walks_to_road(labels, valid, inten, curb_k, dark):
    """``split._asphalt_walks_are_road``'s rule: a (side, segment)'s sidewalk run whose valid cells (at
    least 3) have a median intensity under ``dark`` becomes road and loses its curb.

    Parameters
    ----------
    labels : array (2, S, K)
        Strip labels (:class:`StripLabel`).
    valid, inten : arrays (2, S, K)
        Valid cells and their intensity per asphalt.
    curb_k : array (2, S)
        Each segment's curb strip (-1 none).
    dark : float
        Intensity below which a run is asphalt.

    Returns
    -------
    (labels, curb_k)
    """
    walk, road = StripLabel.WALK, StripLabel.ROAD
    out = labels.copy()
    curb_out = curb_k.copy()
    n_side, S, K = labels.shape
    vals = np.empty(K)
    for side in range(n_side):
        for g in range(S):
            m = 0
            for k in range(K):
                if labels[side, g, k] == walk and valid[side, g, k] and np.isfinite(inten[side, g, k]):
                    vals[m] = inten[side, g, k]
                    m += 1
            if m >= 3 and np.median(vals[:m]) < dark:
                for k in range(K):
                    if out[side, g, k] == walk:
                        out[side, g, k] = road
                curb_out[side, g] = -1
    return out, curb_out


@njit(cache=True)
def end_walks_at_grass(labels, grass, valid, curb_k):
    """``split._end_walk_at``'s rule: per (side, segment), the sidewalk run ends (``other``) at its first
    grass strip beyond the curb that the next valid strip confirms; a run all grass, or with grass
    within two strips of its curb and no paving between, was a verge and loses its curb too.

    Parameters
    ----------
    labels, valid, curb_k : arrays
        As :func:`dark_walks_to_road` takes them.
    grass : array (2, S, K) of bool
        Grass-bright cells.

    Returns
    -------
    (labels, curb_k)
    """
    walk, other = StripLabel.WALK, StripLabel.OTHER
    out = labels.copy()
    curb_out = curb_k.copy()
    n_side, S, K = labels.shape
    ok = np.empty(K, np.int64)
    for side in range(n_side):
        for g in range(S):
            row = out[side, g]
            m = 0
            n_walk = 0
            all_grass = True
            for k in range(K):
                if valid[side, g, k]:
                    ok[m] = k
                    m += 1
                    if row[k] == walk:
                        n_walk += 1
                        all_grass = all_grass and grass[side, g, k]
            has_walk = False
            for k in range(K):
                has_walk = has_walk or row[k] == walk
            if not has_walk:
                continue
            ck = curb_k[side, g]
            verge = n_walk > 0 and all_grass
            hit = -1
            if not verge:
                for i in range(m):
                    k = ok[i]
                    confirmed = i == m - 1 or (grass[side, g, ok[i + 1]] and ok[i + 1] > ck)
                    if grass[side, g, k] and k > ck and confirmed and row[k] == walk:
                        hit = k
                        break
                if hit >= 0 and ck >= 0 and hit - ck <= 2:
                    paving = False
                    for i in range(m):
                        k = ok[i]
                        paving = paving or (ck < k < hit and row[k] == walk)
                    verge = not paving
            if verge:
                for k in range(K):
                    if row[k] == walk:
                        row[k] = other
                curb_out[side, g] = -1
            elif hit >= 0:
                for k in range(hit, K):
                    if row[k] == walk:
                        row[k] = other
    return out, curb_out


@njit(cache=True)
def walk_behind_obstacles(labels, valid, level, rough, inten, starts, sorted_h, centers, settings):
    """Per (side, segment), where the sidewalk's own surface runs on behind whatever interrupted its
    run (a car parked on it, a hedge or a bike rack standing on it): (from, to, level at ``from``,
    slope per metre) of the lateral band beyond the run's last sidewalk strip (NaN where none).

    The scan ends a sidewalk run at such an obstacle (rough cells, or cells raised well above the
    sidewalk) and resumes it only at the run's flat level, so a sidewalk that keeps rising or falling
    away from its kerb is lost behind it; and a cell shared by the obstacle and the paving it stands
    on is rough as a whole though most of its points lie on the paving. The band is the run's
    surface extrapolated outward (its last ``window`` strips' median and slope, as the scan's own
    extrapolation) over the ``other`` strips behind it while each is an obstruction (rough, or
    raised more than two steps, with fewer than half as many of its points (``starts``,
    ``sorted_h``: the cells' heights in order) half a step below the surface as above it) or,
    once one was passed, smooth paving at the extrapolated level
    (within ``min_step``; with ``material_change`` > 0, of the run's intensity within it). It ends
    at the first strip that is neither (a drop to terrain, a step to another level, another
    material: the sidewalk's real end), at a gap of more than ``max_gap`` strips, or at a strip the
    scan labelled otherwise. A run that no obstruction follows gets no band: the scan saw its end;
    nor does a run of fewer than ``persist`` valid strips (a kerb's face, not a surface to follow).

    Parameters
    ----------
    labels, valid, level, rough, inten : arrays (2, S, K)
        Strip labels (:class:`StripLabel`) and the cells.
    starts, sorted_h : arrays
        The cells' points by height (:class:`CellStats`).
    centers : array (K,)
    settings : ScanSettings

    Returns
    -------
    array (2, S, 4)
    """
    max_slope, window, persist = settings.max_slope, settings.window, settings.persist
    walk = StripLabel.WALK
    n_side, S, K = labels.shape
    out = np.full((n_side, S, 4), np.nan)
    bc = np.empty(K)
    bl = np.empty(K)
    bi = np.empty(K)
    width = centers[1] - centers[0] if K > 1 else 1.0
    for side in range(n_side):
        for g in range(S):
            row = labels[side, g]
            # int64 from the start: literals have numba compile _predict and _band_reach once more for them
            last = np.int64(-1)
            for k in range(K):
                if row[k] == walk:
                    last = k
            if last < 0:
                continue
            # The run's valid strips inward of its last one, up to the first non-sidewalk strip.
            nb = np.int64(0)
            first = last
            while first > 0 and (row[first - 1] == walk or not valid[side, g, first - 1]):
                first -= 1
            ni = 0
            for k in range(first, last + 1):
                if valid[side, g, k] and row[k] == walk:
                    bc[nb] = centers[k]
                    bl[nb] = level[side, g, k]
                    nb += 1
                    if np.isfinite(inten[side, g, k]):
                        bi[ni] = inten[side, g, k]
                        ni += 1
            if nb < persist:
                continue  # a surface the scan itself would not have taken for a level
            ref_i = np.median(bi[:ni]) if ni >= 2 else np.nan
            at = centers[last] + 0.5 * width
            p0 = _predict(bc, bl, nb, at, window, max_slope, bl[nb - 1])
            slope = _predict(bc, bl, nb, at + 1.0, window, max_slope, bl[nb - 1]) - p0
            obstructed, reach = _band_reach((row, valid[side, g], level[side, g], rough[side, g], inten[side, g]),
                                            starts, sorted_h, (side * S + g) * K, centers, last, at, p0, slope, ref_i,
                                            settings)
            if obstructed and reach > last:
                out[side, g, 0] = at
                out[side, g, 1] = centers[reach] + 0.5 * width
                out[side, g, 2] = p0
                out[side, g, 3] = slope
    return out


@njit(cache=True)
def _band_reach(row, starts, sorted_h, base, centers, last, at, p0, slope, ref_i, settings):
    """:func:`walk_behind_obstacles` along one (side, segment) ``row`` (labels, valid, level, rough,
    intensity) beyond its last sidewalk strip ``last``: (whether an obstruction was passed, the last
    strip of the band, -1 none). The surface is ``p0`` at ``at`` rising ``slope`` per metre; ``base``
    the row's first flat cell in ``starts``; ``ref_i`` the run's median intensity (NaN: unknown)."""
    labels, valid, level, rough, inten = row
    min_step, rough_thr, max_gap, material_change = settings.min_step, settings.rough_thr, settings.max_gap, settings.material_change
    K = level.shape[0]
    obstructed = False
    reach = -1
    prev = last
    for k in range(last + 1, K):
        if not valid[k]:
            continue
        if k - prev - 1 > max_gap or labels[k] != StripLabel.OTHER:
            break
        prev = k
        pred = p0 + slope * (centers[k] - at)
        if rough[k] > rough_thr or level[k] - pred > 2.0 * min_step:
            # Something standing on the paving leaves nothing below it; rough ground (a lawn,
            # gravel at the paving's height) scatters as far below its level as above.
            a, b = starts[base + k], starts[base + k + 1]
            cell = sorted_h[a:b]
            below = np.searchsorted(cell, pred - 0.5 * min_step)
            above = b - a - np.searchsorted(cell, pred + 0.5 * min_step, side="right")
            if below > 0.5 * above:
                break
            obstructed = True
            reach = k
            continue
        same = abs(level[k] - pred) < min_step
        if same and material_change > 0 and np.isfinite(ref_i) and ref_i > 0 and np.isfinite(inten[k]):
            same = abs(inten[k] / ref_i - 1.0) <= material_change
        if not (same and obstructed):
            break
        reach = k
    return obstructed, reach


@njit(cache=True)
def rough_after_walk(labels, valid, rough, rough_thr):
    """Per (side, segment, strip), the valid rough ``other`` cells that follow a row's last sidewalk
    strip outward one after another (empty strips between them skipped), up to the first valid cell
    that is not one.

    Parameters
    ----------
    labels, valid, rough : arrays (2, S, K)
    rough_thr : float

    Returns
    -------
    array (2, S, K) of bool
    """
    walk, other = StripLabel.WALK, StripLabel.OTHER
    n_side, S, K = labels.shape
    out = np.zeros((n_side, S, K), np.bool_)
    for side in range(n_side):
        for g in range(S):
            last = -1
            for k in range(K):
                if labels[side, g, k] == walk:
                    last = k
            if last < 0:
                continue
            for k in range(last + 1, K):
                if not valid[side, g, k]:
                    continue
                if labels[side, g, k] != other or rough[side, g, k] <= rough_thr:
                    break
                out[side, g, k] = True
    return out


@njit(cache=True)
def rough_walk_surface(labels, valid, level, rough, rough_thr):
    """Per (side, segment, strip), the paving's own level under a rough sidewalk cell (NaN elsewhere):
    its run's smooth sidewalk strips' levels interpolated across it (held flat beyond the first or
    last), where the row has at least two.

    A sidewalk run that passes over a hedge's base or a kerb-side cell shared with a lower surface
    keeps that cell, whose median is not the paving's: the points a step above the paving stand on
    it, those a step below lie on the surface beside it (the road, a parking bay).

    Parameters
    ----------
    labels, valid, level, rough : arrays (2, S, K)
    rough_thr : float

    Returns
    -------
    array (2, S, K)
    """
    walk = StripLabel.WALK
    n_side, S, K = labels.shape
    out = np.full((n_side, S, K), np.nan)
    ks = np.empty(K, np.int64)
    for side in range(n_side):
        for g in range(S):
            n = 0
            for k in range(K):
                if labels[side, g, k] == walk and valid[side, g, k] and rough[side, g, k] <= rough_thr:
                    ks[n] = k
                    n += 1
            if n < 2:
                continue
            for k in range(K):
                if not (labels[side, g, k] == walk and valid[side, g, k] and rough[side, g, k] > rough_thr):
                    continue
                j = 0
                while j < n and ks[j] < k:
                    j += 1
                if j == 0:
                    out[side, g, k] = level[side, g, ks[0]]
                elif j == n:
                    out[side, g, k] = level[side, g, ks[n - 1]]
                else:
                    a, b = ks[j - 1], ks[j]
                    t = (k - a) / (b - a)
                    out[side, g, k] = (1.0 - t) * level[side, g, a] + t * level[side, g, b]
    return out


# Point classes written by label_points (curbside.classes; plain ints for the compiled code).
_UNCLASSIFIED, _GROUND, _ROAD_PT, _SIDEWALK_PT, _CURB_PT = (classes.UNCLASSIFIED, classes.GROUND, classes.ROAD,
                                                            classes.SIDEWALK, classes.CURB)


@njit(cache=True)
def curb_at(curb_line, present_line, g, n_seg, frac, tol, slope=np.nan, min_slope=np.inf):
    """The curb line at a point ``frac`` segment lengths from its segment's centre (-0.5..0.5):
    linear between this segment's curb and the neighbour's on that side where the neighbour has one
    within ``tol`` (an oblique or curving kerb), or farther off but the segment's own kerb line
    (``slope``, per segment length, :func:`curb_lines`; NaN = none) drifts toward it by ``min_slope``
    or more and the step is under twice that drift (a kerb running obliquely into the neighbour's), else
    the segment's own (a step in the line is a real change of the edge: a mouth, a parking bay,
    where a sidewalk starts).

    Parameters
    ----------
    curb_line, present_line : arrays (flat segments,)
    g, n_seg : int
        The point's flat segment and the segments a side.
    frac : float
    tol : float
        The curb tolerance, m.
    slope, min_slope : float
        The segment's own kerb line's slope and the drift that counts.

    Returns
    -------
    float
    """
    c = curb_line[g]
    if frac == 0.0 or not np.isfinite(c):
        return c
    seg = g % n_seg
    if frac > 0.0:
        if seg + 1 >= n_seg:
            return c
        j = g + 1
    else:
        if seg == 0:
            return c
        j = g - 1
    nb = curb_line[j]
    if not (present_line[j] and np.isfinite(nb)):
        return c
    step = nb - c
    toward = np.isfinite(slope) and abs(slope) >= min_slope and (slope > 0.0) == ((step > 0.0) == (frac > 0.0))
    if abs(step) < tol or (toward and abs(step) < 2.0 * abs(slope)):
        return c + abs(frac) * step
    return c


@njit(cache=True)
def label_points(points, levels, rules):
    """Per-point classes (:class:`PointInputs` ``points``, :class:`SegmentLevels` ``levels``,
    :class:`PointRules` ``rules``) from the strip labels (``lab``: each point's strip label, empty strips filled)
    and its (side, segment)'s curb line and levels (flat index ``at_seg``, -1 outside the grid).

    Road up to the curb line, sidewalk from it where the segment has a sidewalk; ground behind the
    curb at the neighbours' sidewalk level out to their outer edge is sidewalk (``nb_*``: a segment
    blind to its own kerb); with intensity (``intensity`` non-empty), dark asphalt at road level is
    road and (``grass_rule``) grass-bright points off the curb are not sidewalk, unless that rule
    would take the paving just behind the curbs too; then the curb face, and points standing above
    their surface are unclassified. ``behind`` (per (side, segment): from, to, level, slope; NaN =
    none, :func:`walk_behind_obstacles`): other-ground points in that band within half a step of
    the sidewalk's extrapolated surface are its paving, seen between the legs of what stands on it,
    and up to ``BEHIND_REACH`` past the band's end within a step of it where ``smooth`` (per point,
    empty = none: its cell is smooth).
    ``frac`` (per point, empty = none): its position along its segment, for the curb line read
    between segment centres (:func:`curb_at`, ``n_seg`` segments a side, ``curb_tol``).
    ``paving`` (per point, empty = none; NaN off rough sidewalk cells, :func:`rough_walk_surface`):
    in a rough sidewalk strip, only points within ``min_step`` of the paving's level are sidewalk.
    ``line`` (per (side, segment): intercept, slope per segment length; NaN = none, :func:`curb_lines`):
    where the segment's own kerb drifts by ``min_slope`` or more toward a neighbour whose curb steps
    farther than ``curb_tol``, the curb is still read between their centres (:func:`curb_at`).
    ``half_walk`` (per point, empty = none): other-ground points that their row scanned again in
    half-segments calls paving (:func:`curbside.roads.split._half_segment_walk`): sidewalk where not road.
    Returns (classes, points just behind a curb, of them bright).

    Parameters
    ----------
    points : PointInputs
        Per point inputs.
    levels : SegmentLevels
        Per (side, segment) levels and curb lines.
    rules : PointRules
        The rules' thresholds.

    Returns
    -------
    classes : (N,) array
    behind : int
    bright : int
    """
    road, walk, on_paving, point_curb, n_behind, n_bright = _geometry_labels(points, levels, rules)
    # A point's intensity scatters more than its cell's (a 64-beam scanner's lasers differ in gain).
    grass_ok = rules.grass_rule and (n_behind < 20 or n_bright / n_behind < 0.1)
    out = _final_classes(points, levels, rules, road, walk, on_paving, point_curb, grass_ok)
    return out, n_behind, n_bright


@njit(cache=True)
def _geometry_labels(points, levels, rules):
    """:func:`label_points`' first pass: per point road / sidewalk from the strip labels and the curb
    line, the neighbours' sidewalk, the paving behind obstacles and the half-segment rescan; the
    curb read at each point, and how many of the sidewalk points just behind a curb are bright."""
    ad, h, at_seg, lab, intensity, frac, paving, smooth, half_walk = points
    curb_line, present_line, nb_walk, nb_road, nb_outer, road_ref, walk_level, behind, line = levels
    min_step, max_curb, face_tol, obstacle, dark_below, bright_above, grass_rule, n_seg, curb_tol, min_slope = rules
    n = ad.shape[0]
    road = np.zeros(n, np.bool_)
    walk = np.zeros(n, np.bool_)
    on_paving = np.zeros(n, np.bool_)
    has_int = intensity.shape[0] == n
    has_frac = frac.shape[0] == n
    has_paving = paving.shape[0] == n
    has_smooth = smooth.shape[0] == n
    has_half = half_walk.shape[0] == n
    n_behind = 0
    n_bright = 0
    point_curb = np.full(n, np.nan)
    for i in range(n):
        g = at_seg[i]
        if g < 0:
            continue
        curb = curb_at(curb_line, present_line, g, n_seg, frac[i], curb_tol, line[g, 1], min_slope) if has_frac else curb_line[g]
        point_curb[i] = curb
        has_curb = present_line[g] and np.isfinite(curb)
        li = lab[i]
        r = (li == StripLabel.ROAD and not (has_curb and ad[i] >= curb)) or (has_curb and ad[i] < curb and li != StripLabel.OTHER)
        w = (li == StripLabel.WALK and not (has_curb and ad[i] < curb)) or (has_curb and ad[i] >= curb and li == StripLabel.ROAD and h[i] > 0.5 * min_step)
        w = w and not r
        if w and li == StripLabel.WALK and has_paving and np.isfinite(paving[i]) and abs(h[i] - paving[i]) >= min_step:
            w = False
        lvl = nb_walk[g]
        if (has_curb and not r and not w and ad[i] >= curb and ad[i] <= nb_outer[g] and abs(h[i] - lvl) < min_step
                and h[i] > 0.5 * (lvl + nb_road[g])):
            w = True
        # Past the band's end only in a smooth cell: rough ground there is terrain (a lawn) at its level.
        past = ad[i] > behind[g, 1]
        if (not r and not w and li == StripLabel.OTHER and ad[i] > behind[g, 0] and ad[i] <= behind[g, 1] + BEHIND_REACH
                and (not past or (has_smooth and smooth[i]))
                and abs(h[i] - behind[g, 2] - behind[g, 3] * (ad[i] - behind[g, 0])) < (1.0 if past else 0.5) * min_step):
            w = True
            on_paving[i] = True
        if has_half and half_walk[i] and not r and li == StripLabel.OTHER and has_curb and ad[i] >= curb:
            w = True
        road[i] = r
        walk[i] = w
        if has_int and w and has_curb and ad[i] - curb > 0.3 and ad[i] - curb < 1.5:
            n_behind += 1
            n_bright += intensity[i] > bright_above
    return road, walk, on_paving, point_curb, n_behind, n_bright


@njit(cache=True)
def _final_classes(points, levels, rules, road, walk, on_paving, point_curb, grass_ok):
    """:func:`label_points`' second pass: materials (dark asphalt is road; grass-bright points are not
    sidewalk where ``grass_ok``), the curb face, and points standing above their surface."""
    ad, h, at_seg, lab, intensity, frac, paving, smooth, half_walk = points
    curb_line, present_line, nb_walk, nb_road, nb_outer, road_ref, walk_level, behind, line = levels
    min_step, max_curb, face_tol, obstacle, dark_below, bright_above, grass_rule, n_seg, curb_tol, min_slope = rules
    n = ad.shape[0]
    out = np.full(n, _GROUND, np.uint8)
    has_int = intensity.shape[0] == n
    for i in range(n):
        g = at_seg[i]
        if g < 0:
            continue
        curb = point_curb[i]
        has_curb = present_line[g] and np.isfinite(curb)
        rr = road_ref[g] if np.isfinite(road_ref[g]) else 0.0
        r = road[i]
        w = walk[i]
        if has_int:
            if intensity[i] < dark_below and h[i] - rr < 0.5 * max_curb and h[i] - rr > -max_curb and not r:
                r = True
                w = False
            if grass_ok and intensity[i] > bright_above and not (has_curb and abs(ad[i] - curb) < face_tol + 0.1):
                w = False
        if r:
            out[i] = _ROAD_PT
        if w:
            out[i] = _SIDEWALK_PT
        wl = walk_level[g]
        if (has_curb and abs(ad[i] - curb) < face_tol and np.isfinite(wl) and wl - rr > min_step
                and h[i] > rr + FACE_MARGIN * (wl - rr) and h[i] < wl - FACE_MARGIN * (wl - rr)):
            out[i] = _CURB_PT
        level = (wl if np.isfinite(wl) else 0.0) if out[i] == _SIDEWALK_PT else rr
        if h[i] - level > obstacle and not (on_paving[i] and out[i] == _SIDEWALK_PT):
            out[i] = _UNCLASSIFIED
    return out


@njit(cache=True)
def binned_medians(key, vals, n_bins, min_count):
    """Median of ``vals`` per bin ``key`` (0..n_bins-1, -1 = none); NaN for bins of fewer than ``min_count``.

    Parameters
    ----------
    key : array (N,) of int
    vals : array (N,)
    n_bins, min_count : int

    Returns
    -------
    array (n_bins,)
    """
    starts, order = bucket_order(key, n_bins)
    out = np.full(n_bins, np.nan)
    for k in range(n_bins):
        if starts[k + 1] - starts[k] >= min_count:
            out[k] = np.median(vals[order[starts[k]:starts[k + 1]]])
    return out


@njit(cache=True)
def road_run_to_kerb(level, valid, centers, min_step, max_gap, persist, grass):
    """``split.crown_fall``'s road run: the valid strips outward from the axis up to the first rise of
    more than half ``min_step`` over the lowest of the metre before it that holds over the next
    ``persist`` valid strips, stopping at a gap of more than ``max_gap`` strips. Returns (run strips,
    whether it ended at a kerb: a rise over ``persist`` strips none of which is ``grass``).

    Parameters
    ----------
    level, valid : arrays (K,)
    centers : array (K,)
    min_step : float
    max_gap, persist : int
    grass : array (K,) of bool

    Returns
    -------
    (array of int, bool)
        The run's strips and whether it ends at a kerb.
    """
    K = level.shape[0]
    seen = np.empty(K, np.int64)
    n_seen = 0
    for k in range(K):
        if valid[k]:
            seen[n_seen] = k
            n_seen += 1
    ks = np.empty(K, np.int64)
    n = 0
    last = -1
    kerb = False
    for i in range(n_seen):
        k = seen[i]
        if last >= 0 and k - last - 1 > max_gap:
            break
        low_back = np.inf
        for j in range(n):
            if centers[k] - centers[ks[j]] <= 1.0:
                low_back = min(low_back, level[ks[j]])
        n_ahead = min(persist, n_seen - i)
        low_ahead = np.inf
        for j in range(i, i + n_ahead):
            low_ahead = min(low_ahead, level[seen[j]])
        if low_back < np.inf and low_ahead - low_back > 0.5 * min_step:
            kerb = n_ahead == persist
            for j in range(i, i + n_ahead):
                kerb = kerb and not grass[seen[j]]
            break
        ks[n] = k
        n += 1
        last = k
    return ks[:n].copy(), kerb


@njit(cache=True)
def lower_envelope(s, d, z, frac):
    """Per 2 m x 0.5 m cell of (s, d) (key ``floor(s / 2) * 1000 + floor(d / 0.5)``), in increasing key
    order, the index of its point of rank ``int((count - 1) * frac)`` by height, ties by index:
    ``order[starts + ((ends - starts - 1) * frac)]`` of ``order = np.lexsort((z, key))`` (a stable sort
    by cell, then height), without sorting the whole seed (counting sort by key; a cell's few
    points in order by height).

    Parameters
    ----------
    s, d, z : arrays (N,)
    frac : float
        The quantile per cell.

    Returns
    -------
    array of int
    """
    n = s.shape[0]
    if n == 0:
        return np.empty(0, np.int64)
    # The key packed densely (the same order as the decimal key while |d| < 250 m): the counting sort
    # then clears a few hundred buckets, not tens of thousands.
    ks_ = np.empty(n, np.int64)
    kd_ = np.empty(n, np.int64)
    for i in range(n):
        ks_[i] = np.int64(math.floor(s[i] / 2.0))
        kd_[i] = np.int64(math.floor(d[i] / 0.5))
    d_lo = kd_.min()
    n_d = kd_.max() - d_lo + 1
    key = (ks_ - ks_.min()) * n_d + (kd_ - d_lo)
    lo, hi = key.min(), key.max()
    if hi - lo <= 4 * n + 100000:
        # Counting sort by key (stable: the indices of one key stay increasing).
        starts, order = bucket_order(key - lo, hi - lo + 1)
    else:
        # stable; on float64 copies of the keys (exact below 2**53) to share the one mergesort numba
        # compiles for the heights below, not compile a second one for int64
        order = np.argsort(key.astype(np.float64), kind="mergesort")
        ks = key[order]
        m = 1
        for j in range(1, n):
            m += ks[j] != ks[j - 1]
        starts = np.empty(m + 1, np.int64)
        starts[0] = 0
        c = 1
        for j in range(1, n):
            if ks[j] != ks[j - 1]:
                starts[c] = j
                c += 1
        starts[m] = n
    out = np.empty(starts.shape[0] - 1, np.int64)
    m = 0
    for c in range(starts.shape[0] - 1):
        a, b = starts[c], starts[c + 1]
        if b == a:
            continue
        # Rank r of the cell by (height, index): stable sort of its indices (already increasing) by height.
        r = int((b - a - 1) * frac)
        if b - a <= _SMALL_SORT:
            _sort_by_key(order, z, a, b)  # insertion sort: stable
            out[m] = order[a + r]
        else:
            idx = order[a:b]
            out[m] = idx[np.argsort(z[idx], kind="mergesort")[r]]
        m += 1
    return out[:m].copy()


@njit(cache=True)
def median(v):
    """``np.median`` of a NaN-free 1-D array (the same value: the middle one, or the mean of the two
    middle ones), without numpy's per-call overhead on the small arrays of the robust fits.

    Parameters
    ----------
    v : 1-D array
        NaN-free.

    Returns
    -------
    float
    """
    return np.median(v)


@njit(cache=True)
def neighbour_intensity_noise(valid, level, inten):
    """``split._intensity_noise``'s rule on rows of strips (R, K): (pairs, median) of the relative
    intensity difference between neighbouring valid strips of the same level (within 2 cm).

    Parameters
    ----------
    valid : (R, K) bool array
        Strips with cells.
    level : (R, K) array
        Their levels, m.
    inten : (R, K) array
        Their intensities.

    Returns
    -------
    pairs : int
    median : float
    """
    R, K = inten.shape
    rel = np.empty(R * max(K - 1, 0))
    m = 0
    for r in range(R):
        for k in range(1, K):
            a, b = inten[r, k - 1], inten[r, k]
            if (valid[r, k] and valid[r, k - 1] and np.isfinite(b) and np.isfinite(a) and a > 0
                    and abs(level[r, k] - level[r, k - 1]) < 0.02):
                rel[m] = abs(b - a) / a
                m += 1
    return m, np.median(rel[:m]) if m else np.nan


@njit(cache=True)
def road_cell_intensity(valid, level, inten, near_axis, min_step):
    """(cells, median intensity) of the level cells (|level| < ``min_step``) of strips ``near_axis``:
    the road's own intensity (``split._bright_cells`` and ``split._material_refs``); rows (R, K).

    Parameters
    ----------
    valid, level, inten : arrays (rows, K)
    near_axis : array (K,) of bool
    min_step : float

    Returns
    -------
    (int, float)
    """
    R, K = inten.shape
    vals = np.empty(R * K)
    m = 0
    for r in range(R):
        for k in range(K):
            if near_axis[k] and valid[r, k] and abs(level[r, k]) < min_step and np.isfinite(inten[r, k]):
                vals[m] = inten[r, k]
                m += 1
    return m, np.median(vals[:m]) if m else np.nan
