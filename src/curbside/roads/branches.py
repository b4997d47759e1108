"""Side roads of a junction, for a frame split without a given axis (curbside.roads.split).

One PCA axis follows the main road; at a junction it leaves the side roads as other ground. Candidate
axes through the sensor every ``branch_step`` are screened cheaply (:func:`_road_like_axes`), the
promising ones split in full, and an axis that stays on road for ``branch_reach`` in a direction of
its own relabels the ground in that direction.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .. import classes
from ..cloud import Cloud

def _segment_on_road(fs, ground: np.ndarray, p):
    """Per segment of a split, whether its axis runs on road (most ground within ``seed_band`` of it is road);
    also each point's segment (-1 off the analysed ground)."""
    n_seg = int(np.ceil(2 * p.max_along / p.segment_length))
    with np.errstate(invalid="ignore"):
        ok = ground & np.isfinite(fs.s) & (np.abs(fs.s) < p.max_along)
    seg = np.full(fs.s.size, -1, np.int64)
    seg[ok] = np.clip(((fs.s[ok] + p.max_along) / p.segment_length).astype(np.int64), 0, n_seg - 1)
    near = ok & (np.abs(fs.d) < p.seed_band)
    total = np.bincount(seg[near], minlength=n_seg)
    road = np.bincount(seg[near], fs.classification[near] == classes.ROAD, minlength=n_seg)
    on = np.where(total >= 10, road >= 0.7 * total, np.nan)  # NaN: too few points to tell
    return on, seg


def _smooth_segments(fs, seg: np.ndarray, z: np.ndarray, p) -> np.ndarray:
    """Per segment, whether the ground within ``seed_band`` of the axis is a smooth surface: the robust
    spread of its heights about a plane fitted there below ``roughness_threshold``."""
    n_seg = int(np.ceil(2 * p.max_along / p.segment_length))
    out = np.zeros(n_seg, bool)
    near = (seg >= 0) & (np.abs(np.nan_to_num(fs.d, nan=np.inf)) < p.seed_band)
    idx = np.flatnonzero(near)
    order = idx[np.argsort(seg[idx], kind="stable")]
    bounds = np.searchsorted(seg[order], np.arange(n_seg + 1))
    for g in range(n_seg):
        k = order[bounds[g]:bounds[g + 1]]
        if k.size < 10:
            continue
        A = np.column_stack([np.ones(k.size), fs.s[k], fs.d[k]])
        coef, *_ = np.linalg.lstsq(A, z[k], rcond=None)
        r = z[k] - A @ coef
        out[g] = 1.4826 * np.median(np.abs(r - np.median(r))) < p.roughness_threshold
    return out


def _main_along(fs, seg: np.ndarray, main_cls: np.ndarray, p):
    """Per segment of a candidate axis, what the main axis found along it: sidewalk or curb (a plateau
    beside the main road is smooth too, and a run along it would call it road), or mostly road."""
    n_seg = int(np.ceil(2 * p.max_along / p.segment_length))
    near = (seg >= 0) & (np.abs(np.nan_to_num(fs.d, nan=np.inf)) < p.seed_band)
    total = np.maximum(np.bincount(seg[near], minlength=n_seg), 1)
    raised = np.bincount(seg[near], np.isin(main_cls[near], (classes.SIDEWALK, classes.CURB)), minlength=n_seg)
    road = np.bincount(seg[near], main_cls[near] == classes.ROAD, minlength=n_seg)
    return raised > 0.3 * total, road > 0.5 * total


def _meets_main_road(xyz, fs, seg: np.ndarray, main_cls: np.ndarray, angle: float, sign: float,
                     p) -> bool:
    """Whether a candidate axis starts at the main road's level: its first seen segment on that side,
    against the main road's points at the same range and within 30 degrees of its direction (a plateau
    at sidewalk height beyond the main road is smooth too, but raised)."""
    n_seg = int(np.ceil(2 * p.max_along / p.segment_length))
    near = (seg >= 0) & (np.abs(np.nan_to_num(fs.d, nan=np.inf)) < p.seed_band) & (sign * np.nan_to_num(fs.s) > 0)
    if near.sum() < 10:
        return False
    order = range(n_seg // 2, n_seg) if sign > 0 else range(n_seg // 2 - 1, -1, -1)
    for g in order:
        first = near & (seg == g)
        if first.sum() >= 10:
            break
    else:
        return False
    r = np.hypot(xyz[:, 0], xyz[:, 1])
    lo, hi = r[first].min(), r[first].max()
    az = np.arctan2(xyz[:, 1], xyz[:, 0])
    road = (main_cls == classes.ROAD) & (r >= lo - 1.0) & (r <= hi + 1.0) & (np.abs(np.angle(np.exp(1j * (az - angle)))) < np.deg2rad(30))
    if road.sum() < 10:
        return False
    return abs(float(np.median(xyz[first, 2]) - np.median(xyz[road, 2]))) < p.min_step


def _reach(on_road: np.ndarray, p) -> tuple[float, float]:
    """How far from the sensor an axis stays on road, forward (+s) and backward (-s). ``on_road`` is 1,
    0 or NaN (unseen: the blind circle under the sensor, a car); up to two unseen segments and, after
    the first road segment, one off-road segment are passed over."""
    n_seg = on_road.size
    mid = n_seg // 2
    out = []
    for idx in (range(mid, n_seg), range(mid - 1, -1, -1)):
        reach, miss, unseen = 0.0, 0, 0
        for k, g in enumerate(idx):
            if not np.isfinite(on_road[g]):
                unseen += 1
                if unseen > 2:
                    break
                continue
            unseen = 0
            if on_road[g] > 0.5:
                reach, miss = (k + 1) * p.segment_length, 0
            else:
                miss += 1
                if miss > 1 or reach == 0.0:
                    break
        out.append(reach)
    return out[0], out[1]


def add_branches(cloud: Cloud, ground: np.ndarray, p, main, split_axis: Callable) -> None:
    """Side roads of a junction: axes through the sensor every ``branch_step``; one whose axis stays on
    road for ``branch_reach`` (and is the best within 2.5 steps of the others) is a side road. Ground
    the main axis left as other ground, or read from a segment whose axis is off the road, takes the
    label of the side road whose direction is nearest its azimuth. Updates ``main`` in place."""
    cls = main.classification
    left = ground & (cls == classes.GROUND)
    if left.sum() <= p.branch_leftover * ground.sum():
        return
    a0 = float(np.arctan2(main.axis_direction[1], main.axis_direction[0]))
    on0, seg0 = _segment_on_road(main, ground, p)
    trusted = (seg0 >= 0) & (on0[np.maximum(seg0, 0)] > 0.5)
    rays, runs = [], {}
    deltas = np.deg2rad(np.arange(p.branch_step, 180.0 - 1e-9, p.branch_step))
    worth = _road_like_axes(cloud.xyz, cloud.get("intensity"), left, cls == classes.ROAD, a0 + deltas, p) > 0
    for k, delta in enumerate(deltas):
        if not worth[k]:
            continue  # no smooth ground at road level along this axis: a full split would find nothing
        a = a0 + delta
        run = split_axis(cloud, ground, p, np.array([np.cos(a), np.sin(a)]))
        if run.status != "ok":
            continue
        runs[k] = run
        on, seg = _segment_on_road(run, ground, p)
        # The run calls whatever lies along its axis road; a side road must also be smooth there
        # (asphalt, not the rough terrain or grass beside the main road).
        raised, main_road = _main_along(run, seg, cls, p)
        good = main_road | (_smooth_segments(run, seg, cloud.xyz[:, 2], p) & ~raised)
        fwd, back = _reach(np.where(np.isfinite(on), (on > 0.5) & good, np.nan), p)
        for ang, reach, sign in ((a, fwd, 1.0), (a + np.pi, back, -1.0)):
            meets = reach >= p.branch_reach and _meets_main_road(cloud.xyz, run, seg, cls, ang, sign, p)
            rays.append((ang, reach, k, meets))
    # A side road must leave the main axis at an angle; a main direction that runs off the road soon
    # (the far side of a junction) owns no points.
    chosen = [(a0, None), (a0 + np.pi, None)]
    n_main = len(chosen)
    main_owns = [r >= p.branch_reach for r in _reach(on0, p)]
    sep = 2.5 * np.deg2rad(p.branch_step)
    # Rank by the reach with half the neighbours' reach added: the axis nearest a side road's centre
    # line wins over one that grazes its corner.
    angles = np.array([x[0] for x in rays])
    reach = np.array([x[1] for x in rays])
    score = reach.copy()
    step = np.deg2rad(p.branch_step)
    for i, a in enumerate(angles):
        gap = np.abs(np.angle(np.exp(1j * (angles - a))))
        score[i] += 0.5 * reach[(gap > 0.5 * step) & (gap < 1.5 * step)].sum()
    for i in np.lexsort((-reach, -score)):
        a, r, k, meets = rays[i]
        if not meets:
            continue
        if all(abs(np.angle(np.exp(1j * (a - c)))) > sep for c, _ in chosen):
            chosen.append((a, k))
    if len(chosen) == n_main:
        return
    az = np.arctan2(cloud.xyz[:, 1], cloud.xyz[:, 0])
    gaps = np.array([np.abs(np.angle(np.exp(1j * (az - c)))) for c, _ in chosen])
    gaps[:n_main][~np.asarray(main_owns)] = np.inf
    owner = np.argmin(gaps, axis=0)
    take = left | (ground & ~trusted)
    for i, (a, k) in enumerate(chosen[n_main:], start=n_main):
        m = take & (owner == i)
        cls[m] = runs[k].classification[m]
        main.branches.append(float(np.angle(np.exp(1j * a))))


def _road_like_axes(xyz: np.ndarray, intensity, left: np.ndarray, road: np.ndarray, angles: np.ndarray,
                    p) -> np.ndarray:
    """Cheap screen before the full split per candidate axis (each costs a whole split): the
    number of road-like points supporting each axis (0 = not worth a split).

    An axis is worth splitting along when, in either direction, the ground the main axis left
    over forms a band at the main road's level that is smooth and, where intensity exists, not
    much brighter than the main road: what a side road looks like. Terrain a curb-height above
    the road, rough ground and bright grass verges are screened out.
    """
    out = np.zeros(len(angles), dtype=np.int64)
    near_road = road & (np.hypot(xyz[:, 0], xyz[:, 1]) < 15.0)
    if near_road.sum() < 10 or left.sum() < 10:
        return out
    z_road = float(np.median(xyz[near_road, 2]))
    bright = None
    if intensity is not None:
        road_intensity = float(np.median(intensity[near_road]))
        if road_intensity > 0:
            bright = intensity[left].astype(np.float64) / road_intensity
    pts = xyz[left]
    r = np.hypot(pts[:, 0], pts[:, 1])
    az = np.arctan2(pts[:, 1], pts[:, 0])
    level = max(2.0 * p.min_step, 0.1)
    for k, a in enumerate(angles):
        for direction in (a, a + np.pi):
            off = az - direction
            t, perp = r * np.cos(off), r * np.sin(off)
            band = (np.abs(perp) < 1.5) & (t > 3.0) & (t < p.branch_reach + 10.0)
            if band.sum() < 20:
                continue
            if bright is not None and float(np.median(bright[band])) > 1.5:
                continue  # much brighter than the road: grass or paving, not asphalt
            z, tt = pts[band, 2], t[band]
            if abs(float(np.median(z)) - z_road) > level + 0.02 * float(np.median(tt)):  # allow a 2 % grade
                continue
            slope, icept = np.polyfit(tt, z, 1)
            resid = z - (slope * tt + icept)
            if 1.4826 * float(np.median(np.abs(resid - np.median(resid)))) < 2.0 * p.roughness_threshold:
                out[k] = max(out[k], int(band.sum()))
    return out
