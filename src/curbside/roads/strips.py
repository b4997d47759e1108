"""Lateral strips: robust statistics of ground heights in cells (side, segment along the road, strip).

The bicycle paper (Bhatia et al. 2025, section 4.2) cuts each side of the road into strips of width
Δs at increasing lateral distance and fits a PCA plane to each. Here every strip is also cut along
the road into segments, so that curved roads, junctions and sidewalks that start or stop inside one
frame are resolved, and each cell is summarised with robust statistics (median, inlier band) so
that a cone or a pedestrian the ground filter left behind does not move a strip's level.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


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
    order: np.ndarray  # point indices sorted by (cell, h)
    starts: np.ndarray  # (2*S*K + 1,) slice bounds of each cell in ``order``
    sorted_h: np.ndarray  # h[order]


def cell_statistics(cell: np.ndarray, s: np.ndarray, d: np.ndarray, h: np.ndarray, shape: tuple[int, int, int],
                    outlier_k: float, min_band: float, min_points: int, max_outlier_fraction: float,
                    min_plane_extent: float) -> CellStats:
    """Robust per-cell statistics; ``cell`` is the flat cell index of each point (``-1`` = outside)."""
    n_cells = int(np.prod(shape))
    inside = cell >= 0
    idx = np.flatnonzero(inside)
    c = cell[idx]
    order_local = np.lexsort((h[idx], c))
    order = idx[order_local]
    cs = c[order_local]
    hs = h[order]
    counts = np.bincount(cs, minlength=n_cells)
    starts = np.zeros(n_cells + 1, dtype=np.int64)
    np.cumsum(counts, out=starts[1:])
    has = counts > 0
    last = np.maximum(counts - 1, 0)
    base = starts[:-1]
    med = np.full(n_cells, np.nan)
    q25 = np.full(n_cells, np.nan)
    q75 = np.full(n_cells, np.nan)
    if hs.size:
        med[has] = 0.5 * (hs[(base + last // 2)[has]] + hs[(base + (last + 1) // 2)[has]])
        q25[has] = hs[(base + (last * 1) // 4)[has]]
        q75[has] = hs[(base + (last * 3 + 3) // 4)[has]]
    sigma = (q75 - q25) / 1.349
    band = np.maximum(outlier_k * np.nan_to_num(sigma, nan=0.0), min_band)
    # Inlier test per point against its own cell's median and band.
    point_med = med[cs]
    inl = np.abs(hs - point_med) <= band[cs]
    w = inl.astype(np.float64)
    n_in = np.bincount(cs, weights=w, minlength=n_cells)
    ss = s[order]
    dd = d[order]
    sums = [np.bincount(cs, weights=w * v, minlength=n_cells) for v in (ss, dd, hs)]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.stack(sums, axis=-1) / n_in[:, None]
    # Centred second moments of the inliers (centring per point first keeps float64 precise).
    cen = np.stack([ss, dd, hs], axis=-1) - mean[cs]
    cov = np.zeros((n_cells, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            m = np.bincount(cs, weights=w * cen[:, i] * cen[:, j], minlength=n_cells)
            cov[:, i, j] = m
            cov[:, j, i] = m
    with np.errstate(invalid="ignore", divide="ignore"):
        cov /= np.maximum(n_in - 1, 1)[:, None, None]
        level = mean[:, 2]
        outlier_fraction = 1.0 - n_in / np.maximum(counts, 1)
    # Roughness is the height spread about the cell's own least-squares plane z = a + b s + c d, so a
    # sloped but smooth surface is not rough; the small ridge term keeps a single-ring cell (no
    # spread along s) well posed.
    eps = 1e-4
    a11, a12, a22 = cov[:, 0, 0] + eps, cov[:, 0, 1], cov[:, 1, 1] + eps
    b1, b2 = cov[:, 0, 2], cov[:, 1, 2]
    det = a11 * a22 - a12 * a12
    with np.errstate(invalid="ignore", divide="ignore"):
        explained = (a22 * b1 * b1 - 2 * a12 * b1 * b2 + a11 * b2 * b2) / det
    rough = np.sqrt(np.maximum(np.nan_to_num(cov[:, 2, 2] - explained, nan=0.0), 0.0))
    valid = (counts >= min_points) & (n_in >= max(3, min_points // 2)) & (outlier_fraction <= max_outlier_fraction)
    # A plane needs spread along the road as well as across it: a single ring crossing a cell is a
    # line, and its "normal" would be arbitrary.
    normal = np.full((n_cells, 3), np.nan)
    plane_ok = valid & (np.sqrt(np.maximum(cov[:, 0, 0], 0)) * 2.0 >= min_plane_extent)
    if plane_ok.any():
        _, vecs = np.linalg.eigh(cov[plane_ok])
        nrm = vecs[:, :, 0]
        nrm *= np.where(nrm[:, 2:3] < 0, -1.0, 1.0)
        normal[plane_ok] = nrm
    return CellStats(
        count=counts.reshape(shape), inliers=n_in.reshape(shape), level=level.reshape(shape),
        rough=rough.reshape(shape), outlier_fraction=outlier_fraction.reshape(shape), valid=valid.reshape(shape),
        normal=normal.reshape(shape + (3,)), order=order, starts=starts, sorted_h=hs,
    )


def adjacent_angles(normal: np.ndarray) -> np.ndarray:
    """Angle (radians) between each strip's normal and the previous strip's, along the last axis; NaN if unknown."""
    out = np.full(normal.shape[:-1], np.nan)
    dot = np.clip(np.sum(normal[..., 1:, :] * normal[..., :-1, :], axis=-1), -1.0, 1.0)
    out[..., 1:] = np.arccos(np.abs(dot))
    return out


def fraction_above(stats: CellStats, flat_cell: int, threshold: float) -> float:
    """Share of a cell's points whose height is above ``threshold`` (cells are sorted by height)."""
    a, b = stats.starts[flat_cell], stats.starts[flat_cell + 1]
    if b <= a:
        return float("nan")
    below = np.searchsorted(stats.sorted_h[a:b], threshold, side="right")
    return float(b - a - below) / float(b - a)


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
def _persists(valid, level, rough, k, n_more, lo, hi, rough_max):
    """True if strip k and the next ``n_more`` valid strips all have lo < level < hi (and rough < rough_max).

    Fewer strips ahead than asked still count when at least one confirms (the data end there).
    """
    K = level.shape[0]
    if not (lo < level[k] < hi and rough[k] < rough_max):
        return False
    seen = 0
    j = k + 1
    while j < K and seen < n_more:
        if valid[j]:
            if not (lo < level[j] < hi and rough[j] < rough_max):
                return False
            seen += 1
        j += 1
    return seen >= min(n_more, 1)


@njit(cache=True)
def _rough_persists(valid, rough, k, n_more, thr):
    K = rough.shape[0]
    if rough[k] <= thr:
        return False
    seen = 0
    j = k + 1
    while j < K and seen < n_more:
        if valid[j]:
            if rough[j] <= thr:
                return False
            seen += 1
        j += 1
    return True


@njit(cache=True)
def scan_profile(valid, level, rough, angle, centers, min_step, max_curb, rough_thr, theta, persist, window, max_slope,
                 max_gap):
    """Walk a lateral profile outward from the axis.

    Returns (labels, curb_k, road_ref, walk_level, raised_start, curb_after_gap); labels per strip:
    0 empty, 1 road, 2 sidewalk, 3 other ground. A curb found just after more than ``max_gap``
    empty strips is real but its position is somewhere in the gap (``curb_after_gap``).
    """
    K = level.shape[0]
    labels = np.zeros(K, np.int8)
    bc = np.empty(K)
    bl = np.empty(K)
    nb = 0
    state = 0
    curb_k = -1
    road_ref = np.nan
    walk_level = np.nan
    raised_start = False
    road_level = 0.0
    after_gap = False
    last_valid = -1
    big = 1e9
    n_more = persist - 1
    for k in range(K):
        if not valid[k]:
            continue
        gap = last_valid >= 0 and k - last_valid - 1 > max_gap
        last_valid = k
        if state == 0:
            # The first surface seen: road unless it persists clearly raised above the road fit.
            if level[k] > min_step and _persists(valid, level, rough, k, n_more, min_step, max_curb, rough_thr):
                state = 2
                raised_start = True
                walk_level = level[k]
                road_ref = 0.0
            elif _rough_persists(valid, rough, k, n_more, rough_thr):
                state = 3
            else:
                state = 1
            nb = 0
        if state == 1:
            pred = _predict(bc, bl, nb, centers[k], window, max_slope, 0.0)
            jump = level[k] - pred
            up = jump > min_step or (angle[k] > theta and jump > 0.5 * min_step)
            if up and jump < max_curb and _persists(valid, level, rough, k, n_more, pred + 0.8 * min_step, pred + max_curb, big):
                state = 2
                curb_k = k
                after_gap = gap
                road_ref = pred
                # The sidewalk's level: the median of the plateau ahead (a ramp keeps rising for a while).
                vals = np.empty(persist)
                m = 0
                j = k
                while j < K and m < persist:
                    if valid[j]:
                        vals[m] = level[j]
                        m += 1
                    j += 1
                walk_level = np.median(vals[:m])
                nb = 0
                labels[k] = 2
                continue
            if up and jump >= max_curb and _persists(valid, level, rough, k, n_more, pred + max_curb, big, big):
                state = 3
                labels[k] = 3
                continue
            if jump < -min_step and _persists(valid, level, rough, k, n_more, -big, pred - min_step, big):
                state = 3
                labels[k] = 3
                continue
            if _rough_persists(valid, rough, k, n_more, rough_thr):
                state = 3
                labels[k] = 3
                continue
            labels[k] = 1
            road_level = pred
            # Only clearly level strips feed the road's extrapolation, so a ramp cannot drag it up.
            if abs(jump) <= 0.5 * min_step:
                bc[nb] = centers[k]
                bl[nb] = level[k]
                nb += 1
        elif state == 2:
            pred = _predict(bc, bl, nb, centers[k], window, max_slope, walk_level)
            jump = level[k] - pred
            if (jump < -min_step and _persists(valid, level, rough, k, n_more, -big, pred - min_step, big)) or (
                jump > 2.0 * min_step and _persists(valid, level, rough, k, n_more, pred + 2.0 * min_step, big, big)
            ) or _rough_persists(valid, rough, k, n_more, rough_thr):
                state = 3
                labels[k] = 3
                continue
            labels[k] = 2
            if abs(jump) <= 2.0 * min_step:
                bc[nb] = centers[k]
                bl[nb] = level[k]
                nb += 1
        else:
            # Beyond a verge or sidewalk the road surface may come back (a junction, a side street):
            # smooth ground at the road's level that persists is road again.
            if abs(level[k] - road_level) < min_step and _persists(valid, level, rough, k, n_more, road_level - min_step,
                                                                   road_level + min_step, rough_thr):
                state = 1
                nb = 0
                labels[k] = 1
                bc[nb] = centers[k]
                bl[nb] = level[k]
                nb += 1
                continue
            labels[k] = 3
    return labels, curb_k, road_ref, walk_level, raised_start, after_gap


