"""Pole feet found from geometry: control points a surveyor puts where a sign post meets the ground.

Marking corners are not the only features a GNSS survey of a street measures: the foot of a
sign or lamp post is a sharp, durable one. The phone sees the post's lower metre or two, from one
side per pass. A post is found as a thin vertical column: plan cells (``cell`` m) whose points of
one time window (``window`` s: one pass, so the passes' vertical drift does not stack them) span
``min_height`` m or more, grouped in plan, kept where the group is at most ``max_width`` m wide and
stands alone (every threshold is a ``pole_*`` field of :class:`.params.RegistrationParams`) (walls, cars and hedges are wider). Its axis is a circle fitted in plan to the points
of the pass that saw most of it, its foot's height the ground around it in that pass, its time the
median of those points, so a foot is an observation like a marking corner (:mod:`.core`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class PoleFeet:
    """Feet of the posts found in a scan (its local frame): ``xyz`` (P, 3), ``times`` (P,), the
    median time of the pass each was taken from, ``counts`` (P,) its points, ``radius`` (P,) the
    fitted post radius, m."""

    xyz: np.ndarray
    times: np.ndarray
    counts: np.ndarray
    radius: np.ndarray

    def __len__(self) -> int:
        return len(self.xyz)


def find_pole_feet(xyz: np.ndarray, t: np.ndarray, params=None) -> PoleFeet:
    """Feet of the thin vertical posts of a scan.

    Parameters
    ----------
    xyz : (N, 3) array
        The scan, local frame (drifted).
    t : (N,) array
        Each point's time, s.
    params : RegistrationParams, optional
        Its ``pole_*`` fields (cells, window, widths, rings, bands, radii) and ``min_pass_gap``
        (points this many seconds apart belong to different passes); default: the defaults.

    Returns
    -------
    PoleFeet
    """
    from .params import RegistrationParams

    p = RegistrationParams() if params is None else params
    xyz = np.asarray(xyz, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    lo = xyz[:, :2].min(axis=0)
    ij = np.floor((xyz[:, :2] - lo) / p.pole_cell).astype(np.int64)
    columns = _vertical_columns(xyz, t, ij, p)
    feet = []
    for centre, near in zip(columns, _points_near(xyz, ij, lo, columns, p)):
        foot = _foot(xyz, t, centre, near, p)
        if foot is not None:
            feet.append(foot)
    if not feet:
        return PoleFeet(np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0))
    xyz_f, t_f, n_f, r_f = (np.array(v) for v in zip(*feet))
    return PoleFeet(xyz_f.reshape(-1, 3), t_f, n_f.astype(np.int64), r_f)


def _vertical_columns(xyz, t, ij, p) -> list:
    """Plan centres (2,) of the isolated thin groups of vertical cells (``ij``: each point's cell)."""
    from scipy import ndimage

    lo = xyz[:, :2].min(axis=0)
    cell = p.pole_cell
    k = np.floor((t - t.min()) / p.pole_window).astype(np.int64)
    ni, nj = int(ij[:, 0].max()) + 1, int(ij[:, 1].max()) + 1
    key = (k * ni + ij[:, 0]) * nj + ij[:, 1]
    vertical = _vertical_keys(key, xyz[:, 2], p.pole_min_height, p.pole_cell_points)
    grid = np.zeros((ni, nj), dtype=bool)
    grid[(vertical // nj) % ni, vertical % nj] = True
    labels, n = ndimage.label(grid, structure=np.ones((3, 3)))
    if n == 0:
        return []
    boxes = ndimage.find_objects(labels)
    wide = int(np.ceil(p.pole_max_width / cell))
    # alone: no other vertical cell within pole_isolation (a wall, a car, a hedge, a fence; a
    # metre lost a post beside a bush)
    pad = int(np.ceil(p.pole_isolation / cell))
    out = []
    for lab, box in enumerate(boxes, start=1):
        if box[0].stop - box[0].start > wide or box[1].stop - box[1].start > wide:
            continue
        i0, i1 = max(box[0].start - pad, 0), box[0].stop + pad
        j0, j1 = max(box[1].start - pad, 0), box[1].stop + pad
        around = labels[i0:i1, j0:j1]
        if np.any((around != 0) & (around != lab)):
            continue
        ii, jj = np.nonzero(labels[box] == lab)
        out.append(lo + cell * (np.array([ii.mean() + box[0].start, jj.mean() + box[1].start]) + 0.5))
    return out


def _vertical_keys(key, z, min_height: float, min_points: int, dense_factor: float = 1.0) -> np.ndarray:
    """The (window, cell) keys, ascending, whose points span ``min_height`` or more in z with at
    least ``min_points`` points.

    Where the keys' range is at most ``dense_factor`` times the points, per-key max, min and count
    go into dense tables in one pass over the points (no more memory than the sort: 24 bytes a
    key against 24 a point); else the points are sorted by key (an argsort of every point was most
    of the post finder's time). The two give the same keys."""
    n_keys = int(key.max()) + 1
    if n_keys <= dense_factor * len(key):
        hi = np.full(n_keys, -np.inf)
        lo = np.full(n_keys, np.inf)
        np.maximum.at(hi, key, z)
        np.minimum.at(lo, key, z)
        count = np.bincount(key, minlength=n_keys)
        return np.flatnonzero((hi - lo >= min_height) & (count >= min_points))
    order = np.argsort(key, kind="stable")
    key_s = key[order]
    starts = np.flatnonzero(np.r_[True, key_s[1:] != key_s[:-1]])
    z = z[order]
    span = np.maximum.reduceat(z, starts) - np.minimum.reduceat(z, starts)
    count = np.diff(np.r_[starts, len(z)])
    return key_s[starts][(span >= min_height) & (count >= min_points)]


def _points_near(xyz, ij, lo, columns, p) -> list:
    """For each column centre, the indices (ascending) of the points within its reach
    (``pole_max_width + pole_ring`` in plan): one pass over the points' cells picks those in any
    column's square of cells, and only they are measured (not every point per column)."""
    if not columns:
        return []
    reach = p.pole_max_width + p.pole_ring
    ni, nj = int(ij[:, 0].max()) + 1, int(ij[:, 1].max()) + 1
    mark = np.zeros((ni, nj), dtype=bool)
    for c in columns:
        (i0, j0), (i1, j1) = (np.floor((c - reach - lo) / p.pole_cell).astype(int) - 1,
                              np.floor((c + reach - lo) / p.pole_cell).astype(int) + 2)
        mark[max(i0, 0):max(i1, 0), max(j0, 0):max(j1, 0)] = True
    cand = np.flatnonzero(mark[ij[:, 0], ij[:, 1]])
    out = []
    for c in columns:
        d = np.hypot(xyz[cand, 0] - c[0], xyz[cand, 1] - c[1])
        out.append(cand[d < reach])
    return out


def _foot(xyz, t, centre, near, p):
    """(foot xyz (3,), time, points, radius) of the post about plan ``centre``, or None (``near``:
    the points within its reach)."""
    width = p.pole_max_width
    if len(near) < p.pole_min_points:
        return None
    d = np.hypot(xyz[near, 0] - centre[0], xyz[near, 1] - centre[1])
    tn = t[near]
    s = np.argsort(tn)
    groups = np.split(s, np.flatnonzero(np.diff(tn[s]) > p.min_pass_gap) + 1)
    best = None
    for g in groups:
        post, ring = g[d[g] < width / 2], g[(d[g] >= width / 2) & (d[g] < width + p.pole_ring)]
        if len(ring) < p.pole_ring_points or len(post) < p.pole_min_points:
            continue
        zr = xyz[near[ring], 2]
        # the ring's lower half is its ground: the median splits the road from what stands on it
        # (kerb, grass, the post's own hits); not a parameter, pole_band_low is the margin above it
        ground = float(np.median(zr[zr < np.quantile(zr, 0.5)]))
        post = post[(xyz[near[post], 2] > ground + p.pole_band_low) & (xyz[near[post], 2] < ground + p.pole_band_high)]
        if len(post) >= p.pole_min_points and (best is None or len(post) > best[2]):
            best = (post, g, len(post))
    if best is None:
        return None
    post, g, n = best
    c, r = _fit_circle(xyz[near[post], :2])
    if c is None or not (p.pole_radius_min <= r <= p.pole_radius_max) or np.hypot(*(c - centre)) > width:
        return None
    # the foot's height from the ground right about the post (a kerb half a metre off is not its ground)
    dc = np.hypot(xyz[near[g], 0] - c[0], xyz[near[g], 1] - c[1])
    zr = xyz[near[g], 2][(dc > r + p.pole_ground_inner) & (dc < r + p.pole_ground_outer)]
    zr = zr[zr < xyz[near[post], 2].min() + p.pole_ground_slack]  # ground, not the post's lowest hits
    if len(zr) < p.pole_ground_points:
        return None
    return np.array([c[0], c[1], float(np.median(zr))]), float(np.median(t[near[post]])), n, r


def _fit_circle(xy: np.ndarray):
    """Centre (2,) and radius of the least-squares (Kasa) circle through plan points, or (None, nan)."""
    m = xy.mean(axis=0)
    q = xy - m
    A = np.column_stack([2 * q, np.ones(len(q))])
    b = (q ** 2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    r2 = sol[2] + sol[0] ** 2 + sol[1] ** 2
    if not np.isfinite(r2) or r2 <= 0:
        return None, float("nan")
    return m + sol[:2], float(np.sqrt(r2))
