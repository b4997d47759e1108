"""Pole feet found from geometry: control points a surveyor puts where a sign post meets the ground.

Marking corners are not the only features a GNSS survey of a street measures: the foot of a
sign or lamp post is a sharp, durable one. The phone sees the post's lower metre or two, from one
side per pass. A post is found as a thin vertical column: plan cells (``cell`` m) whose points of
one time window (``window`` s: one pass, so the passes' vertical drift does not stack them) span
``min_height`` m or more, grouped in plan, kept where the group is at most ``max_width`` m wide and
stands alone (walls, cars and hedges are wider). Its axis is a circle fitted in plan to the points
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


def find_pole_feet(xyz: np.ndarray, t: np.ndarray, min_gap: float = 5.0, cell: float = 0.1, window: float = 4.0,
                   min_height: float = 0.2, max_width: float = 0.35, min_points: int = 20,
                   radius_range: tuple = (0.015, 0.2)) -> PoleFeet:
    """Feet of the thin vertical posts of a scan.

    Parameters
    ----------
    xyz : (N, 3) array
        The scan, local frame (drifted).
    t : (N,) array
        Each point's time, s.
    min_gap : float, optional
        Points this many seconds apart belong to different passes, s.
    cell, window : float, optional
        Plan cell (m) and time window (s) of the vertical-extent test.
    min_height : float, optional
        Least height a cell's points of one window span to count as vertical, m.
    max_width : float, optional
        Widest plan extent of a post's vertical cells, m.
    min_points : int, optional
        Fewest points of the post in the pass it is taken from.
    radius_range : (float, float), optional
        Fitted radii outside it are refused (a wall corner, a trunk, noise), m.

    Returns
    -------
    PoleFeet
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    columns = _vertical_columns(xyz, t, cell, window, min_height, max_width)
    feet = []
    for centre in columns:
        foot = _foot(xyz, t, centre, max_width, min_gap, min_points, radius_range)
        if foot is not None:
            feet.append(foot)
    if not feet:
        return PoleFeet(np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0))
    xyz_f, t_f, n_f, r_f = (np.array(v) for v in zip(*feet))
    return PoleFeet(xyz_f.reshape(-1, 3), t_f, n_f.astype(np.int64), r_f)


def _vertical_columns(xyz, t, cell, window, min_height, max_width) -> list:
    """Plan centres (2,) of the isolated thin groups of vertical cells."""
    from scipy import ndimage

    lo = xyz[:, :2].min(axis=0)
    ij = np.floor((xyz[:, :2] - lo) / cell).astype(np.int64)
    k = np.floor((t - t.min()) / window).astype(np.int64)
    ni, nj = int(ij[:, 0].max()) + 1, int(ij[:, 1].max()) + 1
    key = (k * ni + ij[:, 0]) * nj + ij[:, 1]
    order = np.argsort(key, kind="stable")
    key_s = key[order]
    starts = np.flatnonzero(np.r_[True, key_s[1:] != key_s[:-1]])
    z = xyz[order, 2]
    span = np.maximum.reduceat(z, starts) - np.minimum.reduceat(z, starts)
    count = np.diff(np.r_[starts, len(z)])
    vertical = key_s[starts][(span >= min_height) & (count >= 5)]
    grid = np.zeros((ni, nj), dtype=bool)
    grid[(vertical // nj) % ni, vertical % nj] = True
    labels, n = ndimage.label(grid, structure=np.ones((3, 3)))
    if n == 0:
        return []
    boxes = ndimage.find_objects(labels)
    wide = int(np.ceil(max_width / cell))
    out = []
    for lab, box in enumerate(boxes, start=1):
        if box[0].stop - box[0].start > wide or box[1].stop - box[1].start > wide:
            continue
        # alone: no other vertical cell within half a metre (a wall, a car, a hedge, a fence; a
        # metre lost a post beside a bush)
        pad = int(np.ceil(0.5 / cell))
        i0, i1 = max(box[0].start - pad, 0), box[0].stop + pad
        j0, j1 = max(box[1].start - pad, 0), box[1].stop + pad
        around = labels[i0:i1, j0:j1]
        if np.any((around != 0) & (around != lab)):
            continue
        ii, jj = np.nonzero(labels[box] == lab)
        out.append(lo + cell * (np.array([ii.mean() + box[0].start, jj.mean() + box[1].start]) + 0.5))
    return out


def _foot(xyz, t, centre, max_width, min_gap, min_points, radius_range):
    """(foot xyz (3,), time, points, radius) of the post about plan ``centre``, or None."""
    near = np.flatnonzero(np.hypot(xyz[:, 0] - centre[0], xyz[:, 1] - centre[1]) < max_width + 0.5)
    if len(near) < min_points:
        return None
    d = np.hypot(xyz[near, 0] - centre[0], xyz[near, 1] - centre[1])
    tn = t[near]
    s = np.argsort(tn)
    groups = np.split(s, np.flatnonzero(np.diff(tn[s]) > min_gap) + 1)
    best = None
    for g in groups:
        post, ring = g[d[g] < max_width / 2], g[(d[g] >= max_width / 2) & (d[g] < max_width + 0.5)]
        if len(ring) < 10 or len(post) < min_points:
            continue
        zr = xyz[near[ring], 2]
        ground = float(np.median(zr[zr < np.quantile(zr, 0.5)]))
        post = post[(xyz[near[post], 2] > ground + 0.05) & (xyz[near[post], 2] < ground + 2.0)]
        if len(post) >= min_points and (best is None or len(post) > best[2]):
            best = (post, g, len(post))
    if best is None:
        return None
    post, g, n = best
    c, r = _fit_circle(xyz[near[post], :2])
    if c is None or not (radius_range[0] <= r <= radius_range[1]) or np.hypot(*(c - centre)) > max_width:
        return None
    # the foot's height from the ground right about the post (a kerb half a metre off is not its ground)
    dc = np.hypot(xyz[near[g], 0] - c[0], xyz[near[g], 1] - c[1])
    zr = xyz[near[g], 2][(dc > r + 0.03) & (dc < r + 0.25)]
    zr = zr[zr < xyz[near[post], 2].min() + 0.03]
    if len(zr) < 5:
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
