"""Lateral strips: robust statistics of ground heights in cells (side, segment along the road, strip).

The bicycle paper (Bhatia et al. 2025, section 4.2) cuts each side of the road into strips of width
Δs at increasing lateral distance and fits a PCA plane to each. Here every strip is also cut along
the road into segments, so that curved roads, junctions and sidewalks that start or stop inside one
frame are resolved, and each cell is summarised with robust statistics (median, inlier band) so
that a cone or a pedestrian the ground filter left behind does not move a strip's level.
"""
from __future__ import annotations

from dataclasses import dataclass

import math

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
    intensity: np.ndarray  # lower quartile of intensity per cell (NaN without intensity)


def cell_statistics(cell: np.ndarray, s: np.ndarray, d: np.ndarray, h: np.ndarray, shape: tuple[int, int, int],
                    outlier_k: float, min_band: float, min_points: int, max_outlier_fraction: float,
                    min_plane_extent: float, intensity: np.ndarray | None = None) -> CellStats:
    """Robust per-cell statistics; ``cell`` is the flat cell index of each point (``-1`` = outside).

    One compiled pass (:func:`_cell_kernel`): a counting sort by cell, then per cell the median and
    quartiles of height, the inliers, their mean and covariance, the plane normal and the lower
    quartile of intensity.
    """
    n_cells = int(np.prod(shape))
    inten = np.full(0, np.nan) if intensity is None else np.ascontiguousarray(intensity, np.float64)
    (counts, starts, order, sorted_h, n_in, level, rough, out_frac, valid, normal, int_q) = _cell_kernel(
        np.ascontiguousarray(cell, np.int64), np.ascontiguousarray(s, np.float64), np.ascontiguousarray(d, np.float64),
        np.ascontiguousarray(h, np.float64), inten, n_cells, float(outlier_k), float(min_band), int(min_points),
        float(max_outlier_fraction), float(min_plane_extent))
    return CellStats(
        count=counts.reshape(shape), inliers=n_in.reshape(shape), level=level.reshape(shape),
        rough=rough.reshape(shape), outlier_fraction=out_frac.reshape(shape), valid=valid.reshape(shape),
        normal=normal.reshape(shape + (3,)), order=order, starts=starts, sorted_h=sorted_h,
        intensity=int_q.reshape(shape),
    )


@njit(cache=True)
def _cell_kernel(cell, s, d, h, inten, n_cells, outlier_k, min_band, min_points, max_out, min_extent):
    n = cell.shape[0]
    counts = np.zeros(n_cells, np.int64)
    for i in range(n):
        if cell[i] >= 0:
            counts[cell[i]] += 1
    starts = np.zeros(n_cells + 1, np.int64)
    for c in range(n_cells):
        starts[c + 1] = starts[c] + counts[c]
    fill = starts[:-1].copy()
    order = np.empty(starts[n_cells], np.int64)
    for i in range(n):
        c = cell[i]
        if c >= 0:
            order[fill[c]] = i
            fill[c] += 1
    sorted_h = np.empty(order.shape[0])
    n_in = np.zeros(n_cells)
    level = np.full(n_cells, np.nan)
    rough = np.zeros(n_cells)
    out_frac = np.zeros(n_cells)
    valid = np.zeros(n_cells, np.bool_)
    normal = np.full((n_cells, 3), np.nan)
    int_q = np.full(n_cells, np.nan)
    has_int = inten.shape[0] == n
    cov = np.zeros((3, 3))
    scratch = np.empty(counts.max() if n_cells > 0 else 0)
    for c in range(n_cells):
        a, b = starts[c], starts[c + 1]
        m = b - a
        if m == 0:
            continue
        _sort_by_key(order, h, a, b)
        for j in range(a, b):
            sorted_h[j] = h[order[j]]
        idx = order[a:b]
        hv = sorted_h[a:b]
        last = m - 1
        med = 0.5 * (hv[last // 2] + hv[(last + 1) // 2])
        sigma = (hv[(last * 3 + 3) // 4] - hv[last // 4]) / 1.349
        band = max(outlier_k * sigma, min_band)
        ms = 0.0
        md = 0.0
        mh = 0.0
        k = 0
        for j in range(m):
            if abs(hv[j] - med) <= band:
                p = idx[j]
                ms += s[p]
                md += d[p]
                mh += hv[j]
                k += 1
        n_in[c] = k
        out_frac[c] = 1.0 - k / m
        if has_int:
            for j in range(m):
                scratch[j] = inten[idx[j]]
            int_q[c] = _kth_smallest(scratch[:m], last // 4)
        if k == 0:
            continue
        ms /= k
        md /= k
        mh /= k
        level[c] = mh
        cov[:, :] = 0.0
        for j in range(m):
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
        # Roughness: height spread about the cell's own plane z = a + b s + c d (a sloped but smooth
        # surface is not rough); the small ridge keeps a single-ring cell (no spread along s) posed.
        eps = 1e-4
        a11 = cov[0, 0] + eps
        a22 = cov[1, 1] + eps
        a12 = cov[0, 1]
        b1 = cov[0, 2]
        b2 = cov[1, 2]
        det = a11 * a22 - a12 * a12
        explained = (a22 * b1 * b1 - 2 * a12 * b1 * b2 + a11 * b2 * b2) / det if det > 0 else 0.0
        rough[c] = math.sqrt(max(cov[2, 2] - explained, 0.0))
        valid[c] = m >= min_points and k >= max(3, min_points // 2) and out_frac[c] <= max_out
        # A plane needs spread along the road as well as across it: one ring crossing a cell is a line.
        if valid[c] and 2.0 * math.sqrt(max(cov[0, 0], 0.0)) >= min_extent:
            w, vecs = np.linalg.eigh(cov)
            sign = -1.0 if vecs[2, 0] < 0 else 1.0
            for r in range(3):
                normal[c, r] = sign * vecs[r, 0]
    return counts, starts, order, sorted_h, n_in, level, rough, out_frac, valid, normal, int_q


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
def _kth_smallest(v, k):
    """The k-th smallest entry of ``v`` (reordered in place)."""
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
    return np.partition(v, k)[k]


@njit(cache=True)
def project_to_polyline(xy, line):
    """(arclength, signed lateral offset (+ left), segment index) of points on a polyline (M, 2).

    The nearest segment is found by a walk from a first guess (the vertex nearest in x where the line
    runs monotone in x, as the trajectory does in its own sensor frame), checked against every
    segment only when the walk's answer is far from the point.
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
    K = flag.shape[0]
    seen = 0
    j = k + 1
    while j < K and seen < n_more:
        if valid[j]:
            if not flag[j]:
                return False
            seen += 1
        j += 1
    return True


@njit(cache=True)
def _any_flagged(valid, flag, k, n_more):
    """True if strip k or one of the next ``n_more`` valid strips is flagged."""
    K = flag.shape[0]
    if flag[k]:
        return True
    seen = 0
    j = k + 1
    while j < K and seen < n_more:
        if valid[j]:
            if flag[j]:
                return True
            seen += 1
        j += 1
    return False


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
def _obstacle_ahead(valid, level, k, n_look, max_curb):
    """True if one of strip k and the next ``n_look`` valid strips stands higher than any curb."""
    K = level.shape[0]
    seen = 0
    j = k
    while j < K and seen <= n_look:
        if valid[j]:
            if level[j] > max_curb:
                return True
            seen += 1
        j += 1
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
            if labels[i] != 1 or level[i] > level[j] - min_rise:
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


#: Why a lateral profile's road ended: it did not (data ran out on the road), at terrain (a drop,
#: rough or grass-bright ground), or at something taller than a curb (a wall, a parked car).
END_NONE, END_TERRAIN, END_OBSTACLE = 0, 1, 2


@njit(cache=True)
def scan_profile(valid, level, rough, angle, centers, min_step, max_curb, rough_thr, theta, persist, window, max_slope,
                 max_gap, bright, ramp_strips, inten, material_change, vegetation):
    """Walk a lateral profile outward from the axis.

    Returns (labels, curb_k, road_ref, walk_level, raised_start, curb_after_gap, end_kind, road_end);
    labels per strip: 0 empty, 1 road, 2 sidewalk, 3 other ground. A curb found just after more
    than ``max_gap`` empty strips is real but its position is somewhere in the gap
    (``curb_after_gap``). ``end_kind`` says why the road ended without a sidewalk (END_*),
    ``road_end`` is the outer edge of the road's first run, before anything ended it (m; -1
    without road), ``by_step`` whether the curb was found by a height step (not by a bright ramp),
    ``face_k`` the first strip of the curb face (its foot found inward of ``curb_k`` on a road
    falling to its gutter; -1 without curb).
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
    bc_i = np.empty(K)
    ni = 0
    end_kind = END_NONE
    by_step = False
    road_end = -1.0
    resume_walk = False  # the sidewalk was interrupted (rough patch, obstacle), not ended
    face_k = -1  # first strip of the curb face (curb_k is where the raised level was found)
    walk_resume_level = 0.0
    for k in range(K):
        if not valid[k]:
            continue
        gap = last_valid >= 0 and k - last_valid - 1 > max_gap
        last_valid = k
        if state == 0:
            # An obstacle the ground filter let through (far above any curb) is not the first surface.
            if level[k] > max_curb:
                continue
            # The first surface seen: road unless it persists clearly raised above the road fit.
            if level[k] > min_step and _persists(valid, level, rough, k, n_more, min_step, max_curb, rough_thr):
                state = 2
                raised_start = True
                walk_level = level[k]
                road_ref = 0.0
            elif _rough_persists(valid, rough, k, n_more, rough_thr):
                state = 3
                if end_kind == END_NONE:
                    end_kind = END_OBSTACLE if _obstacle_ahead(valid, level, k, persist, max_curb) else END_TERRAIN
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
                by_step = True
                road_ref = pred
                walk_level = _plateau_level(valid, level, k, persist)
                # The kerb rises from its foot (the gutter): where the step is found only once the rise
                # clears the road extrapolated from strips back, the foot lies inward.
                foot = _kerb_foot(valid, level, labels, k, ramp_strips, 0.25 * min_step)
                face_k = k
                if foot >= 0:
                    road_ref = min(road_ref, level[foot])
                    j = foot + 1
                    while not valid[j]:
                        j += 1
                    face_k = j
                    labels[j:k] = 2
                nb = 0
                ni = 0
                labels[k] = 2
                continue
            if up and jump >= max_curb and _persists(valid, level, rough, k, n_more, pred + max_curb, big, big):
                state = 3
                labels[k] = 3
                if end_kind == END_NONE:
                    end_kind = END_OBSTACLE
                continue
            if jump < -min_step and _persists(valid, level, rough, k, n_more, -big, pred - min_step, big):
                state = 3
                labels[k] = 3
                if end_kind == END_NONE:
                    end_kind = END_TERRAIN
                continue
            if _rough_persists(valid, rough, k, n_more, rough_thr):
                state = 3
                labels[k] = 3
                if end_kind == END_NONE:
                    end_kind = END_OBSTACLE if _obstacle_ahead(valid, level, k, persist, max_curb) else END_TERRAIN
                continue
            if bright[k] and _flag_persists(valid, bright, k, n_more):
                # Not asphalt any more: a ramp up to a sidewalk, or the end of the road.
                rise_at = -1
                j = k
                while j < K and j <= k + ramp_strips:
                    if valid[j] and level[j] - pred > min_step and level[j] - pred < max_curb and _persists(
                            valid, level, rough, j, n_more, pred + 0.8 * min_step, pred + max_curb, big):
                        rise_at = j
                        break
                    j += 1
                if rise_at >= 0:
                    state = 2
                    curb_k = k
                    face_k = k
                    after_gap = gap
                    by_step = False
                    road_ref = pred
                    walk_level = _plateau_level(valid, level, rise_at, persist)
                    nb = 0
                    ni = 0
                    labels[k] = 2
                    continue
                state = 3
                labels[k] = 3
                if end_kind == END_NONE:
                    end_kind = END_OBSTACLE if _obstacle_ahead(valid, level, k, persist, max_curb) else END_TERRAIN
                continue
            labels[k] = 1
            if end_kind == END_NONE:  # how far the road ran before anything first ended it
                road_end = centers[k] + 0.5 * (centers[1] - centers[0]) if K > 1 else centers[k]
            road_level = pred
            # Only clearly level strips feed the road's extrapolation, so a ramp cannot drag it up.
            if abs(jump) <= 0.5 * min_step:
                bc[nb] = centers[k]
                bl[nb] = level[k]
                nb += 1
        elif state == 2:
            pred = _predict(bc, bl, nb, centers[k], window, max_slope, walk_level)
            jump = level[k] - pred
            if jump < -min_step and _persists(valid, level, rough, k, n_more, -big, pred - min_step, big):
                # Smooth ground of the sidewalk's own material still clearly above the road: the same
                # paving, whose level was set by something standing on it (a pedestrian, a pole's
                # base by the kerb) or which steps down; its level restarts here.
                if (material_change > 0 and ni >= 2 and _persists(valid, level, rough, k, n_more, road_ref + max(
                            min_step, 0.5 * (walk_level - road_ref)), pred - min_step, rough_thr)
                        and not _material_changes(valid, inten, bc_i, ni, k, n_more, window, material_change)):
                    labels[k] = 2
                    if np.isfinite(inten[k]):
                        bc_i[ni] = inten[k]
                        ni += 1
                    nb = 0
                    bc[nb] = centers[k]
                    bl[nb] = level[k]
                    nb += 1
                    continue
                state = 3
                labels[k] = 3
                continue
            if (jump > 2.0 * min_step and _persists(valid, level, rough, k, n_more, pred + 2.0 * min_step, big, big)
                    ) or _rough_persists(valid, rough, k, n_more, rough_thr):
                # Something standing on the sidewalk or a rough patch in it (a tree pit, a bike rack,
                # a parked car's shadow): the paving may resume behind it at its own level.
                state = 3
                resume_walk = True
                walk_resume_level = pred
                labels[k] = 3
                continue
            if material_change > 0 and _material_changes(valid, inten, bc_i, ni, k, n_more, window, material_change):
                state = 3
                labels[k] = 3
                continue
            labels[k] = 2
            if np.isfinite(inten[k]):
                bc_i[ni] = inten[k]
                ni += 1
            if abs(jump) <= 2.0 * min_step:
                bc[nb] = centers[k]
                bl[nb] = level[k]
                nb += 1
        else:
            # The same sidewalk resumed behind an interruption: smooth, at its level, same material.
            if resume_walk and abs(level[k] - walk_resume_level) < min_step and _persists(
                    valid, level, rough, k, n_more, walk_resume_level - min_step, walk_resume_level + min_step,
                    rough_thr) and not (material_change > 0 and _material_changes(
                        valid, inten, bc_i, ni, k, n_more, window, material_change)):
                state = 2
                labels[k] = 2
                if np.isfinite(inten[k]):
                    bc_i[ni] = inten[k]
                    ni += 1
                continue
            # Beyond a verge or sidewalk the road surface may come back (a junction, a side street):
            # smooth ground at the road's level that persists, and is not as bright as vegetation
            # (a grass verge is level and smooth too), is road again.
            if abs(level[k] - road_level) < min_step and _persists(valid, level, rough, k, n_more, road_level - min_step,
                                                                   road_level + min_step, rough_thr) and not _any_flagged(
                                                                       valid, vegetation, k, n_more):
                state = 1
                resume_walk = False
                nb = 0
                labels[k] = 1
                bc[nb] = centers[k]
                bl[nb] = level[k]
                nb += 1
                continue
            labels[k] = 3
    return labels, curb_k, road_ref, walk_level, raised_start, after_gap, end_kind, road_end, by_step, face_k




@njit(cache=True)
def scan_all(side_ok, valid, level, rough, angle, centers, min_step, max_curb, rough_thr, theta, persist, window,
             max_slope, max_gap, bright, ramp_strips, inten, material_change, vegetation):
    """:func:`scan_profile` over every (side, segment) of the grid (arrays shaped (2, S, K)) in one call.

    Returns strip labels (2, S, K) and per (side, segment): curb strip (-1 none), road reference and
    sidewalk level, raised start, curb after a gap, whether the segment held any valid strip, why
    its road ended (END_*) and where (m), whether its curb is a height step, and the first strip of
    its curb face.
    """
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
                valid[side, g], level[side, g], rough[side, g], angle[side, g], centers, min_step, max_curb, rough_thr,
                theta, persist, window, max_slope, max_gap, bright[side, g], ramp_strips, inten[side, g],
                material_change, vegetation[side, g])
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
    """Per row, empty (0) entries take the nearest non-empty entry before them (else the first after)."""
    out = rows.copy()
    R, K = rows.shape
    for r in range(R):
        first = 0
        for k in range(K):
            if rows[r, k] != 0:
                first = rows[r, k]
                break
        if first == 0:
            continue
        cur = first
        for k in range(K):
            if rows[r, k] != 0:
                cur = rows[r, k]
            else:
                out[r, k] = cur
    return out
