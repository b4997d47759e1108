"""Side roads of a junction, for a frame split without a given axis (curbside.roads.split).

One PCA axis follows the main road; at a junction it leaves the side roads as other ground. Candidate
axes through the sensor every ``branch_step_deg`` are screened cheaply (:func:`road_like_axes`), the
promising ones ranked on an estimate of how far each stays on road (:class:`CandidateAxes`) and only the
best split in full; an axis that stays on road for ``branch_reach`` in a direction of its own
relabels the ground in that direction.
"""
from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import replace
from typing import NamedTuple

import numpy as np
from numba import njit

from .. import classes
from ..cloud import Cloud
from .strips import bucket_order
from .surface import fit_road_surface, surface_height

log = logging.getLogger(__name__)

def n_segments(p) -> int:
    """Segments along an axis over the split's extent (``2 max_along / segment_length``).

    Parameters
    ----------
    p : SplitParams
        Its ``max_along`` and ``segment_length``.

    Returns
    -------
    int
    """
    return int(np.ceil(2 * p.max_along / p.segment_length))


def segments_along(s: np.ndarray, d: np.ndarray, p):
    """Each point's segment along an axis (-1 off the analysed extent), and whether it lies within
    ``seed_band`` of the axis.

    Parameters
    ----------
    s, d : (N,) arrays
        Points along and across the axis, m.
    p : SplitParams
        Its extent, segment length and ``seed_band``.

    Returns
    -------
    seg : (N,) int array
    near : (N,) bool array
    """
    n_seg = n_segments(p)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(s) & (np.abs(s) < p.max_along)
        near = ok & (np.abs(d) < p.seed_band)
    seg = np.full(s.size, -1, np.int64)
    seg[ok] = np.clip(((s[ok] + p.max_along) / p.segment_length).astype(np.int64), 0, n_seg - 1)
    return seg, near


def segment_on_road(seg: np.ndarray, near: np.ndarray, cls: np.ndarray, p) -> np.ndarray:
    """Per segment of a split, whether its axis runs on road: most ground within ``seed_band`` of it
    is road (NaN: too few points to tell).

    Parameters
    ----------
    seg : (N,) int array
        Each ground point's segment (-1 off the extent).
    near : (N,) bool array
        Whether it lies within ``seed_band`` of the axis.
    cls : (N,) array
        Its class from the split.
    p : SplitParams
        The split's parameters.

    Returns
    -------
    (n_segments,) float array
        1, 0 or NaN.
    """
    n_seg = n_segments(p)
    total = np.bincount(seg[near], minlength=n_seg)
    road = np.bincount(seg[near], cls[near] == classes.ROAD, minlength=n_seg)
    return np.where(total >= 10, road >= 0.7 * total, np.nan)


def smooth_segments(s: np.ndarray, d: np.ndarray, z: np.ndarray, seg: np.ndarray, near: np.ndarray,
                     wanted: np.ndarray, p) -> np.ndarray:
    """Per segment (those ``wanted`` only), whether the ground within ``seed_band`` of the axis is a
    smooth surface: the robust spread of its heights about a plane fitted there below
    ``roughness_threshold``.

    Parameters
    ----------
    s, d, z : arrays (N,)
        The ground points along the axis and their heights.
    seg, near : arrays (N,)
        Their segment (-1 off the extent) and nearness to the axis.
    wanted : array (S,) of bool
        The segments to test.
    p : SplitParams

    Returns
    -------
    array (S,) of bool
    """
    wanted = np.asarray(wanted, bool)
    if not wanted.any():
        return np.zeros(n_segments(p), bool)
    return _smooth_kernel(np.ascontiguousarray(s, np.float64), np.ascontiguousarray(d, np.float64),
                          np.ascontiguousarray(z, np.float64), seg, near, wanted, float(p.roughness_threshold))


def reach_along(on_road: np.ndarray, p, joins: Callable | None = None) -> tuple[float, float]:
    """How far from the sensor an axis stays on road, forward (+s) and backward (-s). ``on_road`` is 1,
    0 or NaN (unseen: the blind circle under the sensor, a car); up to two unseen segments and, after
    the first road segment, one off-road segment are passed over, where ``joins(a, b, gap)`` (if
    given) says the road segments a and b either side of the off-road one ``gap`` are one surface.

    Parameters
    ----------
    on_road : (n_segments,) float array
        Per segment 1, 0 or NaN (:func:`segment_on_road`).
    p : SplitParams
        Its segment length.
    joins : callable, optional
        ``joins(a, b, gap) -> bool``.

    Returns
    -------
    forward, backward : float
        Reach, m.
    """
    return tuple(reach * p.segment_length for _, reach in _walk_out(on_road, stop_at_first_miss=True, joins=joins))


def reached_segments(on_road: np.ndarray) -> np.ndarray:
    """Segments :func:`reach_along` may look at: those up to the third unseen or second off-road one in a
    row on each side of the sensor (a superset is fine: it only decides what to compute).

    Parameters
    ----------
    on_road : (n_segments,) float array
        Per segment 1, 0 or NaN.

    Returns
    -------
    array of int
        Segment indices.
    """
    out = np.zeros(on_road.size, bool)
    for visited, _ in _walk_out(on_road, stop_at_first_miss=False):
        out[visited] = True
    return out


def _walk_out(on_road: np.ndarray, stop_at_first_miss: bool, joins: Callable | None = None):
    """Forward then backward from the sensor: the segments visited and the reach (in segments) of
    the walk that passes up to two unseen segments and, after the first road segment (or from the
    start, unless ``stop_at_first_miss``), one off-road segment (across which the road must
    ``joins``, see :func:`reach_along`)."""
    n_seg = on_road.size
    mid = n_seg // 2
    for idx in (range(mid, n_seg), range(mid - 1, -1, -1)):
        visited, reach, miss, unseen = [], 0, 0, 0
        last_road = gap = -1
        for k, g in enumerate(idx):
            visited.append(g)
            if not np.isfinite(on_road[g]):
                unseen += 1
                if unseen > 2:
                    break
                continue
            unseen = 0
            if on_road[g] > 0.5:
                if joins is not None and miss and last_road >= 0 and not joins(last_road, g, gap):
                    break
                reach, miss, last_road = k + 1, 0, g
            else:
                miss += 1
                gap = g
                if miss > 1 or (stop_at_first_miss and reach == 0):
                    break
        yield visited, reach


class SegmentJoins:
    """:func:`reach_along`'s ``joins`` along one axis: whether the road's planes either side of a segment
    passed over meet at its middle within ``min_step``. A road leaving the main one runs on at its
    level (or its grade); an axis that leaves the main road up a kerb onto a plateau passes the kerb
    in the segment skipped, and a split along it may fit its surface to the plateau and call that
    road (a plateau the main axis left as other ground)."""

    def __init__(self, s, d, z, seg, near, p):
        self.args = (np.ascontiguousarray(s, np.float64), np.ascontiguousarray(d, np.float64),
                     np.ascontiguousarray(z, np.float64), seg, near)
        self.p = p
        self.planes = {}

    def _height(self, g: int, at: float) -> float:
        if g not in self.planes:
            wanted = np.zeros(n_segments(self.p), bool)
            wanted[g] = True
            self.planes[g] = _plane_kernel(*self.args, wanted)[g]
        a, b, _ = self.planes[g]
        return a + b * at

    def __call__(self, a: int, b: int, gap: int) -> bool:
        p = self.p
        mid = -p.max_along + (gap + 0.5) * p.segment_length
        step = abs(self._height(a, mid) - self._height(b, mid))
        return not step > p.min_step  # NaN (too few points to fit): no evidence of a step


def _clear_of(angle: float, chosen, sep: float) -> bool:
    """Whether a ray's direction is more than ``sep`` from every chosen ray's."""
    return all(abs(np.angle(np.exp(1j * (angle - c)))) > sep for c, _ in chosen)


class SideRoads(NamedTuple):
    """What :func:`side_roads` found: the frame's classification relabelled from the side roads'
    splits, and the side roads' axis directions (rad, sensor frame)."""

    classification: np.ndarray
    angles: tuple[float, ...]


def side_roads(cloud: Cloud, ground: np.ndarray, p, b, main, split_along: Callable) -> SideRoads | None:
    """Side roads of a junction: axes through the sensor every ``branch_step_deg``; one whose axis stays
    on road for ``branch_reach`` (and is the best within 2.5 steps of the others) is a side road. Ground
    the main axis left as other ground, or read from a segment whose axis is off the road, is
    relabelled from the side roads' splits (:func:`merge_branches`).

    Parameters
    ----------
    cloud : Cloud
        The frame, sensor at the origin.
    ground : array of bool (N,)
        Its ground points.
    p : SplitParams
        The split's parameters (the segments, the surface fit, the steps).
    b : BranchParams
        The search's.
    main : FrameSplit
        The split along the main axis (not changed).
    split_along : callable
        ``split_along(p, direction)``: a side road's split along a unit 2-vector
        (:func:`curbside.roads.split.split_side_road` of the frame).

    Returns
    -------
    SideRoads or None
        None where no side road was found (or none was searched: little ground left over).

    How far an axis stays on road is what a split along it calls road near it; a full split per
    candidate costs as much as the frame's own, so the candidates are ranked on an estimate
    (:class:`CandidateAxes`, which errs high) and only the best are split, their reach then replacing the
    estimate, until each side road chosen has been split and wins against its rivals within 2.5
    steps on measured reach (its own and, where they could turn the choice, its neighbours'): the
    choice of splitting every candidate, at 1-13 splits a junction frame instead of up to 17.
    """
    cls = main.classification.copy()
    left = ground & (cls == classes.GROUND)
    if left.sum() <= b.branch_leftover * ground.sum():
        return None
    a0 = float(np.arctan2(main.axis_direction[1], main.axis_direction[0]))
    seg0, near0 = segments_along(main.s, main.d, p)
    near0 &= ground
    seg0[~ground] = -1
    on0 = segment_on_road(seg0, near0, cls, p)
    trusted = (seg0 >= 0) & (on0[np.maximum(seg0, 0)] > 0.5)
    deltas = np.deg2rad(np.arange(b.branch_step_deg, 180.0 - 1e-9, b.branch_step_deg))
    road = cls == classes.ROAD
    worth = road_like_axes(cloud.xyz, cloud.get("intensity"), left, road, a0 + deltas, p, b.branch_reach) > 0
    if not worth.any():
        return None
    axes = CandidateAxes(cloud, ground, cls, p)
    cand = _candidates(axes, a0 + deltas, worth, p)
    if not cand:
        return None
    search = _Search(cand, a0, a0 + deltas, axes, _MainRoad(cloud.xyz[road]), b, p)
    chosen = search.run(split_along)
    if len(chosen) == _N_MAIN:
        return None
    # The main axis's runs read the labels as merge_branches relabels them (its sidewalk rule reads
    # them after the side roads' sectors are relabelled).
    main = replace(main, classification=cls)
    runs = [main, main] + [cand[k]["split"] for _, k in chosen[_N_MAIN:]]
    owns = np.array([r >= b.branch_reach for r in reach_along(on0, p)] + [True] * (len(chosen) - _N_MAIN))
    merge_branches(cloud.xyz, ground, cls, left | (ground & ~trusted), [a for a, _ in chosen], runs, owns, _N_MAIN, p)
    return SideRoads(cls, tuple(float(np.angle(np.exp(1j * a))) for a, _ in chosen[_N_MAIN:]))


_N_MAIN = 2  # the rays of the main axis (its two directions), first in every ray list


def _candidates(axes: CandidateAxes, angles: np.ndarray, worth: np.ndarray, p) -> dict:
    """Per candidate axis (index into ``angles``) worth a look: what does not depend on a split along
    it (where it runs smooth and clear of the main road's sidewalks, whether it starts at the main
    road's level) and the estimated reach both ways."""
    cand = {}
    for k in np.flatnonzero(worth):
        a = angles[k]
        s, d, seg, near = axes.along(np.array([np.cos(a), np.sin(a)]))
        if near.sum() < 10:
            continue
        # The split calls whatever lies along its axis road; a side road must also be smooth there
        # (asphalt, not the rough terrain or grass beside the main road).
        raised, main_along = axes.main_along(seg, near)
        on = axes.likely_road(s, d, seg, near)
        wanted = reached_segments(on) & ~main_along & ~raised
        smooth = smooth_segments(s, d, axes.xyz[:, 2], seg, near, wanted, p)
        good = main_along | (smooth & ~raised)
        cand[k] = {"s": s, "d": d, "seg": seg, "near": near, "good": good, "wanted": wanted, "raised": raised,
                   "meets": [None, None], "split": None,
                   "reach": reach_along(np.where(np.isfinite(on), (on > 0.5) & good, np.nan), p)}
    return cand


class _Search:
    """The verify loop of :func:`side_roads` over the candidates' rays (each axis both ways)."""

    def __init__(self, cand: dict, a0: float, axis_angles: np.ndarray, axes: CandidateAxes, main_road: _MainRoad, b, p):
        self.cand, self.axis_angles, self.axes, self.main_road, self.b, self.p = cand, axis_angles, axes, main_road, b, p
        self.ks = list(cand)
        self.a0 = a0  # the main axis's direction
        self.angles = np.array([axis_angles[k] + off for k in self.ks for off in (0.0, np.pi)])
        step = np.deg2rad(b.branch_step_deg)
        self.sep = 2.5 * step
        gap = np.abs(np.angle(np.exp(1j * (self.angles[:, None] - self.angles[None, :]))))
        self.neighbour = (gap > 0.5 * step) & (gap < 1.5 * step)

    def run(self, split_along: Callable) -> list:
        """The chosen rays ``(angle, candidate)``, the main axis's two first (candidate None)."""
        while True:
            chosen, estimated, reach, meets = self._rank()
            if estimated is None:
                break
            # Split along the best candidate still estimated; its own reach replaces the estimate.
            self._split(estimated, split_along)
        cand, ks = self.cand, self.ks
        log.debug("side-road rays (deg, reach m, meets, split): %s",
                  [(round(float(np.rad2deg(self.angles[i])), 1), reach[i], bool(meets[i]),
                    cand[ks[i // 2]]["split"] is not None) for i in range(len(self.angles))])
        return chosen

    def _meets(self, reach: np.ndarray) -> np.ndarray:
        """Per ray, whether it starts at the main road's level (asked only of rays long enough: it costs)."""
        meets = np.zeros(reach.size, bool)
        for i in np.flatnonzero(reach >= self.b.branch_reach):
            c = self.cand[self.ks[i // 2]]
            if c["meets"][i % 2] is None:
                sign = 1.0 if i % 2 == 0 else -1.0
                c["meets"][i % 2] = self.main_road.meets(self.axes.xyz, c["s"], c["seg"], c["near"], self.angles[i],
                                                         sign, self.p)
            meets[i] = c["meets"][i % 2]
        return meets

    def _rank(self):
        """(chosen rays, the candidate to split next or None, reach per ray, meets per ray)."""
        cand, ks, angles, neighbour, sep = self.cand, self.ks, self.angles, self.neighbour, self.sep
        reach = np.array([cand[k]["reach"][j] for k in ks for j in (0, 1)])
        meets = self._meets(reach)
        # Rank by the reach with half the neighbours' reach added: the axis nearest a side road's
        # centre line wins over one that grazes its corner. Unsplit rays count with their estimate
        # (``score``, an upper bound: the estimate errs high) or with nothing (``low``).
        split = np.array([cand[k]["split"] is not None for k in ks for _ in (0, 1)])
        score = reach + 0.5 * (neighbour * reach[None, :]).sum(axis=1)
        low = reach + 0.5 * (neighbour * np.where(split, reach, 0.0)[None, :]).sum(axis=1)
        exact = split & ~(neighbour & ~split[None, :] & (reach[None, :] > 0)).any(axis=1)
        # A side road must leave the main axis at an angle; a main direction that runs off the road
        # soon (the far side of a junction) owns no points.
        chosen = [(self.a0, None), (self.a0 + np.pi, None)]
        order = np.lexsort((-reach, -score))
        for n, i in enumerate(order):
            if not meets[i] or not _clear_of(angles[i], chosen, sep):
                continue
            if not split[i]:
                return chosen, ks[i // 2], reach, meets
            # The rays it competes with (ranked below it, within ``sep``, not yet shut out): it wins
            # once its score, counting unsplit neighbours as nothing, beats theirs on estimates, or
            # both are exact. Otherwise split what is still estimated in either, largest first.
            rivals = [j for j in order[n + 1:] if meets[j] and not (exact[i] and exact[j]) and low[i] <= score[j]
                      and abs(np.angle(np.exp(1j * (angles[j] - angles[i])))) <= sep and _clear_of(angles[j], chosen, sep)]
            if rivals:
                unknown = [j for j in range(len(angles)) if not split[j] and reach[j] > 0 and (
                    j in rivals or neighbour[i, j] or any(neighbour[r, j] for r in rivals))]
                return chosen, ks[max(unknown, key=lambda j: reach[j]) // 2], reach, meets
            chosen.append((angles[i], ks[i // 2]))
        return chosen, None, reach, meets

    def _split(self, k, split_along: Callable) -> None:
        """Split along candidate ``k``; its measured reach replaces the estimate."""
        c, p, axes = self.cand[k], self.p, self.axes
        a = self.axis_angles[k]
        c["split"] = split_along(p, np.array([np.cos(a), np.sin(a)]))
        if c["split"].status != "ok":
            c["reach"] = (0.0, 0.0)
            return
        on = segment_on_road(c["seg"], c["near"], c["split"].classification[axes.gidx], p)
        # Smoothness was only computed where the estimate reached; the split may reach farther.
        more = reached_segments(on) & ~c["wanted"] & ~c["good"] & ~c["raised"]
        if more.any():
            c["good"] |= smooth_segments(c["s"], c["d"], axes.xyz[:, 2], c["seg"], c["near"], more, p)
        c["reach"] = reach_along(np.where(np.isfinite(on), (on > 0.5) & c["good"], np.nan), p,
                            joins=SegmentJoins(c["s"], c["d"], axes.xyz[:, 2], c["seg"], c["near"], p))


# How far behind a run's curb its sidewalk is believed where the run owning the point saw only other
# ground there: about a sidewalk's width (a plateau that far behind a curb found along the run's own
# axis is that road's sidewalk; farther out it may be a lawn or a plaza at the same height).
WALK_BEHIND_CURB = 4.0


def band_distance(run, sign: float, p) -> np.ndarray:
    """Per point, its lateral distance outside a run's road band: |d| beyond the run's curb offset on
    that side at the point's segment (0 inside the road; the axis itself where no curb was found);
    inf behind the ray (``sign * s <= 0``) and off the run's analysed ground.

    Parameters
    ----------
    run : object
        A run along a candidate axis (its points' s, d, segments and curb offsets).
    sign : float
        +1 forward along the axis, -1 backward.
    p : SplitParams
        The split's parameters.

    Returns
    -------
    (N,) float array
        m.
    """
    s, d = run.s, run.d
    n_seg = n_segments(p)
    seg, _ = segments_along(s, d, p)
    width = np.zeros(s.size)
    for side, on_side in (("left", d >= 0), ("right", d < 0)):
        curb = np.abs(np.asarray(run.segment_curb.get(side, ()), np.float64))
        if curb.size == n_seg:
            width = np.where(on_side & (seg >= 0), np.nan_to_num(curb, nan=0.0)[np.maximum(seg, 0)], width)
    with np.errstate(invalid="ignore"):
        out = np.maximum(np.abs(d) - width, 0.0)
        return np.where(np.isfinite(out) & (sign * s > 0), out, np.inf)


def merge_branches(xyz: np.ndarray, ground: np.ndarray, cls: np.ndarray, take: np.ndarray, angles, runs, owns,
                   n_main: int, p) -> np.ndarray:
    """Relabel the ``take`` points of ``cls`` (in place) from the side roads' runs; returns each point's
    owner (index into ``angles``).

    ``angles[i]`` is ray i's direction and ``runs[i]`` the split along it (the first ``n_main`` are the
    main axis's two directions; ``owns`` says whether each ray may own points). A point takes the
    label of the ray nearest its azimuth; in a side ray's sector its run's road also replaces a
    sidewalk or curb label outside ``take``. Where that run saw only other ground, a sidewalk is kept
    that the run whose road band the point lies nearest (:func:`band_distance`) found, or any run
    found within ``WALK_BEHIND_CURB`` of its own road band: the run along the road a sidewalk
    borders sees its curb, a run crossing it at an angle does not. (Owning the points by road band
    outright, labels and all, gained more sidewalk on SemanticKITTI but, on the simulator's
    junctions, gave sidewalk and curb points to runs that called them road: a curb found too far
    out puts them inside that run's road band.)

    Parameters
    ----------
    xyz : array (N, 3)
        The frame's points.
    ground, cls, take : arrays (N,)
        The ground mask, the main split's classes (relabelled in place) and the points to relabel.
    angles : sequence of float
        Each ray's direction, rad.
    runs : sequence of splits
        The split along each ray (FrameSplit or SideRoadSplit).
    owns : sequence of bool
        Whether each ray may own points.
    n_main : int
        How many rays (first) are the main axis's.
    p : SplitParams

    Returns
    -------
    array (N,) of int
    """
    az = np.arctan2(xyz[:, 1], xyz[:, 0])
    owns = np.asarray(owns, bool)
    dist = np.full((len(angles), az.size), np.inf)
    for i, run in enumerate(runs):
        if owns[i]:
            # A ray looks along +s of its run's axis or (the axis's other direction) along -s.
            sign = 1.0 if np.cos(angles[i]) * run.axis_direction[0] + np.sin(angles[i]) * run.axis_direction[1] > 0 else -1.0
            dist[i] = band_distance(run, sign, p)
    owner, band_owner = owners(az, np.asarray(angles, np.float64), owns, dist)
    for i in range(n_main, len(runs)):
        m = take & (owner == i)
        cls[m] = runs[i].classification[m]
        # In a side road's own sector its run, which looks along it, decides between road and a
        # raised edge: the main axis crosses that road at an angle, and whether it calls its surface
        # a raised plateau (sidewalk, curb) turns on a few points of its per-segment fits.
        flip = ground & (owner == i) & np.isin(cls, (classes.SIDEWALK, classes.CURB)) & (runs[i].classification == classes.ROAD)
        cls[flip] = classes.ROAD
    walk = np.zeros(cls.size, bool)
    for i, run in enumerate(runs):
        if owns[i]:
            walk |= (run.classification == classes.SIDEWALK) & ((band_owner == i) | (dist[i] < WALK_BEHIND_CURB))
    cls[take & ground & (cls == classes.GROUND) & walk] = classes.SIDEWALK
    return owner


class CandidateAxes:
    """One frame's ground seen along candidate axes through the sensor.

    What a full split along an axis would call road within ``seed_band`` of it is estimated per
    segment (:meth:`likely_road`): ground at the level of the surface under the axis (a lower
    envelope fitted along it, as the split's road surface is). The estimate ranks the axes and
    must err high (the verify loop leaves an axis unsplit only when its estimate is already too
    short), so intensity is not used: the split's bright-cell rule normalises by range, pools its
    reference and noise over the whole frame, and a local copy of it called road near the sensor
    bright that the split keeps (SemanticKITTI and simulated junctions lost side roads that way).
    """

    def __init__(self, cloud: Cloud, ground: np.ndarray, main_cls: np.ndarray, p):
        self.p = p
        self.gidx = np.flatnonzero(ground)
        self.xyz = cloud.xyz[self.gidx]
        self.main_cls = main_cls[self.gidx]
        self._x, self._y, self._z = (np.ascontiguousarray(self.xyz[:, i], np.float64) for i in range(3))
        self._raised = np.isin(self.main_cls, (classes.SIDEWALK, classes.CURB))
        self._road = self.main_cls == classes.ROAD

    def along(self, direction: np.ndarray):
        """(s, d, segment, near the axis) of the ground points along an axis (as :func:`segments_along`).

        Parameters
        ----------
        direction : (2,) array
            Unit plan direction of the axis through the sensor.

        Returns
        -------
        s, d : (N,) arrays
        seg : (N,) int array
        near : (N,) bool array
        """
        p = self.p
        return _along_kernel(self._x, self._y, float(direction[0]), float(direction[1]), float(p.max_along),
                             float(p.segment_length), n_segments(p), float(p.seed_band))

    def main_along(self, seg: np.ndarray, near: np.ndarray):
        """Per segment of an axis, what the main axis found along it: sidewalk or curb (a plateau
        beside the main road is smooth too, and a run along it would call it road), or mostly road.

        Parameters
        ----------
        seg : (N,) int array
            Each ground point's segment along the axis.
        near : (N,) bool array
            Whether it lies near the axis.

        Returns
        -------
        raised, road : (n_segments,) bool arrays
        """
        total, raised, road = _near_counts(seg, near, self._raised, self._road, n_segments(self.p))
        total = np.maximum(total, 1)
        return raised > 0.3 * total, road > 0.5 * total

    def likely_road(self, s: np.ndarray, d: np.ndarray, seg: np.ndarray, near: np.ndarray) -> np.ndarray:
        """Per segment, the estimate of :func:`segment_on_road` for a split along the axis: cells of
        ``segment_length`` by 0.5 m whose median height is at the split's road surface. Cells of a
        few points count as road: the estimate errs on the side of a split, which then decides.

        Parameters
        ----------
        s, d : arrays
            The ground points' coordinates along the axis (:meth:`along`).
        seg, near : arrays
            Their segment (-1 off the extent) and whether they lie within ``seed_band``.

        Returns
        -------
        array (S,)
            1 road, 0 not, NaN too few points.
        """
        p = self.p
        idx = np.flatnonzero(near)
        if idx.size < 30:
            return np.full(n_segments(p), np.nan)
        ss, dd, zz = s[idx], d[idx], self._z[idx]
        h = zz - surface_height(fit_road_surface(ss, dd, zz, p.seed_band), ss, dd)
        n_lat = max(int(np.ceil(2 * p.seed_band / 0.5)), 1)
        # Up to half a curb above the surface: the split's per-point rule calls dark ground that
        # low road, so a lower bar would miss side roads a split finds.
        return likely_road_kernel(seg[idx], np.ascontiguousarray(dd, np.float64), np.ascontiguousarray(h, np.float64),
                                   n_segments(p), n_lat, float(p.seed_band), int(p.min_strip_points),
                                   float(max(p.min_step, 0.5 * p.max_curb_height)), float(p.max_curb_height))


class _MainRoad:
    """The main axis's road points in polar form, for :meth:`meets`."""

    def __init__(self, road_xyz: np.ndarray):
        self.r = np.hypot(road_xyz[:, 0], road_xyz[:, 1])
        self.az = np.arctan2(road_xyz[:, 1], road_xyz[:, 0])
        self.z = np.ascontiguousarray(road_xyz[:, 2], np.float64)

    def meets(self, xyz: np.ndarray, s: np.ndarray, seg: np.ndarray, near: np.ndarray, angle: float,
              sign: float, p) -> bool:
        """Whether a candidate axis starts at the main road's level: its first seen segment on that side
        (points ``xyz`` with along-axis ``s``), against the main road's points at the same range and
        within 30 degrees of its direction (a plateau at sidewalk height beyond the main road is
        smooth too, but raised).

        Parameters
        ----------
        xyz : array (M, 3)
            The ground points.
        s, seg, near : arrays (M,)
            Their coordinate along the axis, segment and nearness to it.
        angle : float
            The ray's direction, rad.
        sign : float
            +1 along the axis, -1 against it.
        p : SplitParams

        Returns
        -------
        bool
        """
        first = _first_segment(s, seg, near, float(sign), n_segments(p))
        if first.size == 0:
            return False
        r = np.hypot(xyz[first, 0], xyz[first, 1])
        lo, hi = r.min(), r.max()
        road = (self.r >= lo - 1.0) & (self.r <= hi + 1.0) & (_angle_gap(self.az, angle) < np.deg2rad(30))
        if road.sum() < 10:
            return False
        return abs(float(np.median(xyz[first, 2]) - np.median(self.z[road]))) < p.min_step


def road_like_axes(xyz: np.ndarray, intensity, left: np.ndarray, road: np.ndarray, angles: np.ndarray,
                    p, reach: float) -> np.ndarray:
    """Cheap screen before the split per candidate axis: the number of road-like points supporting
    each axis (0 = not worth a split).

    An axis is worth splitting along when, in either direction, the ground the main axis left
    over forms a band at the main road's level that is smooth and, where intensity exists, not
    much brighter than the main road: what a side road looks like. Terrain a curb-height above
    the road, rough ground and bright grass verges are screened out.

    Parameters
    ----------
    xyz : array (N, 3)
        The frame's points.
    intensity : array (N,) or None
    left, road : arrays (N,) of bool
        The ground the main axis left as other ground, and its road.
    angles : array
        The candidate axes' directions, rad.
    p : SplitParams
    reach : float
        How far a side road must be seen, m (``branch_reach``).

    Returns
    -------
    array of int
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
    # Only points that can fall in some band (|perp| < 1.5 m, 3 m < t < branch_reach + 10 m).
    r = np.hypot(pts[:, 0], pts[:, 1])
    keep = (r > 3.0) & (r < np.hypot(reach + 10.0, 1.5))
    pts, r = pts[keep], r[keep]
    if bright is not None:
        bright = bright[keep]
    level = max(2.0 * p.min_step, 0.1)
    angles = np.asarray(angles, np.float64)
    return _band_support(np.ascontiguousarray(pts[:, 0], np.float64), np.ascontiguousarray(pts[:, 1], np.float64),
                         np.ascontiguousarray(pts[:, 2], np.float64),
                         np.empty(0) if bright is None else np.ascontiguousarray(bright, np.float64),
                         np.cos(angles), np.sin(angles), float(reach), z_road, float(level),
                         float(p.roughness_threshold))


# ---------------------------------------------------------------------------------------------
# compiled kernels


def _angle_gap(az: np.ndarray, angle: float) -> np.ndarray:
    """|az - angle| wrapped to [0, pi]."""
    return np.abs(np.remainder(az - angle + np.pi, 2.0 * np.pi) - np.pi)


@njit(cache=True)
def owners(az, angles, owns, dist):
    """Per point, the owning ray nearest its azimuth, and the ray whose road band (``dist``, rays x
    points) it lies nearest (azimuth breaking ties; the azimuth owner where no band is finite).

    Parameters
    ----------
    az : array (N,)
        The points' azimuths, rad.
    angles : array (R,)
        The rays' directions.
    owns : array (R,) of bool
        Rays that may own points.
    dist : array (R, N)
        Each point's distance outside each ray's road band (:func:`band_distance`).

    Returns
    -------
    (array (N,), array (N,))
        The owner by azimuth and the owner by road band.
    """
    n_ray, n = dist.shape
    owner = np.zeros(n, np.int64)
    band_owner = np.zeros(n, np.int64)
    two_pi = 2.0 * np.pi
    for q in range(n):
        best_gap = np.inf
        best_band = np.inf
        finite = False
        for i in range(n_ray):
            gap = abs((az[q] - angles[i] + np.pi) % two_pi - np.pi) if owns[i] else np.inf
            if gap < best_gap:
                best_gap = gap
                owner[q] = i
            if dist[i, q] < np.inf:
                finite = True
            v = dist[i, q] + 1e-3 * gap
            if v < best_band:
                best_band = v
                band_owner[q] = i
        if not finite:
            band_owner[q] = owner[q]
    return owner, band_owner


@njit(cache=True)
def _along_kernel(x, y, c, sn, max_along, seg_len, n_seg, seed_band):
    """(s, d, segment, near) of points along the axis (c, sn) through the sensor, as :func:`segments_along`."""
    n = x.shape[0]
    s = np.empty(n)
    d = np.empty(n)
    seg = np.full(n, -1, np.int64)
    near = np.zeros(n, np.bool_)
    for i in range(n):
        si = x[i] * c + y[i] * sn
        di = c * y[i] - sn * x[i]
        s[i] = si
        d[i] = di
        if abs(si) < max_along:
            seg[i] = min(max(int((si + max_along) / seg_len), 0), n_seg - 1)
            near[i] = abs(di) < seed_band
    return s, d, seg, near


@njit(cache=True)
def _near_counts(seg, near, flag_a, flag_b, n_seg):
    """Per segment, the points near the axis, and those of them flagged ``flag_a`` / ``flag_b``."""
    total = np.zeros(n_seg, np.int64)
    a = np.zeros(n_seg, np.int64)
    b = np.zeros(n_seg, np.int64)
    for i in range(seg.shape[0]):
        if near[i]:
            g = seg[i]
            total[g] += 1
            a[g] += flag_a[i]
            b[g] += flag_b[i]
    return total, a, b


@njit(cache=True)
def likely_road_kernel(seg, dd, h, n_seg, n_lat, seed_band, min_points, hi, max_curb):
    """:meth:`CandidateAxes.likely_road` after the surface fit: per segment x 0.5 m cell, the lower median of
    ``h``; cells of fewer than ``min_points`` or with -max_curb < median < hi are road; per segment,
    road when 70 % of its (at least 10) points are (NaN: fewer).

    Parameters
    ----------
    seg : array (M,)
        Segment of each point near the axis.
    dd, h : arrays (M,)
        Lateral offset and height above the surface.
    n_seg, n_lat : int
        Segments, and lateral cells across the seed band.
    seed_band : float
    min_points : int
    hi, max_curb : float
        Heights a road cell may stand above the surface, and a kerb's.

    Returns
    -------
    array (n_seg,)
    """
    m = seg.shape[0]
    n_cell = n_seg * n_lat
    cell = np.empty(m, np.int64)
    count = np.zeros(n_cell, np.int64)
    for i in range(m):
        lat = min(max(int((dd[i] + seed_band) / 0.5), 0), n_lat - 1)
        cell[i] = seg[i] * n_lat + lat
        count[cell[i]] += 1
    start = np.zeros(n_cell + 1, np.int64)
    for c in range(n_cell):
        start[c + 1] = start[c] + count[c]
    fill = start[:-1].copy()
    vals = np.empty(m)
    for i in range(m):
        vals[fill[cell[i]]] = h[i]
        fill[cell[i]] += 1
    level = np.ones(n_cell, np.bool_)
    for c in range(n_cell):
        k = count[c]
        if k >= min_points:
            v = vals[start[c]:start[c + 1]]
            med = np.partition(v, (k - 1) // 2)[(k - 1) // 2]
            level[c] = med < hi and med > -max_curb
    total = np.zeros(n_seg, np.int64)
    road = np.zeros(n_seg, np.int64)
    for i in range(m):
        total[seg[i]] += 1
        road[seg[i]] += level[cell[i]]
    out = np.full(n_seg, np.nan)
    for g in range(n_seg):
        if total[g] >= 10:
            out[g] = 1.0 if road[g] >= 0.7 * total[g] else 0.0
    return out


@njit(cache=True)
def _segment_buckets(seg, near, wanted):
    """(start, members) of the points near the axis in each wanted segment (counting sort by segment)."""
    n_seg = wanted.shape[0]
    key = np.full(seg.shape[0], -1, np.int64)
    for i in range(seg.shape[0]):
        if near[i] and wanted[seg[i]]:
            key[i] = seg[i]
    return bucket_order(key, n_seg)


@njit(cache=True)
def _plane_rows(s, d, z, members, lo, hi):
    """Design matrix [1, s, d] and heights of the points ``members[lo:hi]``, for a plane z = a + b s + c d."""
    k = hi - lo
    A = np.empty((k, 3))
    b = np.empty(k)
    for j in range(k):
        i = members[lo + j]
        A[j, 0] = 1.0
        A[j, 1] = s[i]
        A[j, 2] = d[i]
        b[j] = z[i]
    return A, b


@njit(cache=True)
def _segment_plane(s, d, z, members, start, g):
    """Least-squares plane of segment g's points: (rows, heights, coefficients, residuals, median residual)."""
    A, b = _plane_rows(s, d, z, members, start[g], start[g + 1])
    coef = np.linalg.lstsq(A, b, rcond=np.finfo(np.float64).eps * max(b.shape[0], 3))[0]
    r = b - A @ coef
    return A, b, coef, r, np.median(r)


@njit(cache=True)
def _smooth_kernel(s, d, z, seg, near, wanted, rough_max):
    """:func:`smooth_segments`: per wanted segment of 10 points or more near the axis, whether the
    robust spread of their heights about a least-squares plane z = a + b s + c d is below ``rough_max``."""
    n_seg = wanted.shape[0]
    start, members = _segment_buckets(seg, near, wanted)
    out = np.zeros(n_seg, np.bool_)
    for g in range(n_seg):
        if not wanted[g] or start[g + 1] - start[g] < 10:
            continue
        _, _, _, r, med = _segment_plane(s, d, z, members, start, g)
        out[g] = 1.4826 * np.median(np.abs(r - med)) < rough_max
    return out


@njit(cache=True)
def _plane_kernel(s, d, z, seg, near, wanted):
    """Per wanted segment of 10 points or more near the axis, the plane z = a + b s + c d fitted to
    them by least squares and refitted to those within 2.5 robust sigmas (at least 2 cm) of it, so
    that a strip of kerb or verge in the band does not tilt it; NaN elsewhere."""
    n_seg = wanted.shape[0]
    out = np.full((n_seg, 3), np.nan)
    start, members = _segment_buckets(seg, near, wanted)
    eps = np.finfo(np.float64).eps
    for g in range(n_seg):
        k = start[g + 1] - start[g]
        if not wanted[g] or k < 10:
            continue
        A, b, coef, r, med = _segment_plane(s, d, z, members, start, g)
        tol = max(2.5 * 1.4826 * np.median(np.abs(r - med)), 0.02)
        keep = np.abs(r - med) <= tol
        m = int(keep.sum())
        if m >= 10 and m < k:
            coef = np.linalg.lstsq(A[keep], b[keep], rcond=eps * max(m, 3))[0]
        out[g, 0], out[g, 1], out[g, 2] = coef[0], coef[1], coef[2]
    return out


@njit(cache=True)
def _first_segment(s, seg, near, sign, n_seg):
    """Indices of the points near the axis in the first segment outward from the sensor (``sign``: +s
    or -s) that holds 10 of them; empty where there is none (or fewer than 10 such points in all)."""
    counts = np.zeros(n_seg, np.int64)
    n_on = 0
    for i in range(seg.shape[0]):
        if near[i] and sign * (s[i] if math.isfinite(s[i]) else 0.0) > 0:
            counts[seg[i]] += 1
            n_on += 1
    hit = -1
    if n_on >= 10:
        mid = n_seg // 2
        if sign > 0:
            for g in range(mid, n_seg):
                if counts[g] >= 10:
                    hit = g
                    break
        else:
            for g in range(mid - 1, -1, -1):
                if counts[g] >= 10:
                    hit = g
                    break
    if hit < 0:
        return np.empty(0, np.int64)
    out = np.empty(counts[hit], np.int64)
    k = 0
    for i in range(seg.shape[0]):
        if near[i] and seg[i] == hit and sign * (s[i] if math.isfinite(s[i]) else 0.0) > 0:
            out[k] = i
            k += 1
    return out


@njit(cache=True)
def _band_support(x, y, z, bright, cos_a, sin_a, reach, z_road, level, rough_max):
    """:func:`road_like_axes` per candidate axis: the largest band (either way along it) of points
    within 1.5 m of the axis, 3 m to ``reach`` + 10 m out, at the road's level (a 2 % grade allowed),
    not much brighter than the road (``bright``, relative; empty: no intensity) and smooth about a
    line along it; 0 where none."""
    n = x.shape[0]
    out = np.zeros(cos_a.shape[0], np.int64)
    has_bright = bright.shape[0] == n
    t_band = np.empty(n)
    z_band = np.empty(n)
    b_band = np.empty(n)
    for k in range(cos_a.shape[0]):
        c, sn = cos_a[k], sin_a[k]
        for sign in (1.0, -1.0):
            m = 0
            for i in range(n):
                t = sign * (x[i] * c + y[i] * sn)
                if abs(y[i] * c - x[i] * sn) < 1.5 and t > 3.0 and t < reach + 10.0:
                    t_band[m] = t
                    z_band[m] = z[i]
                    if has_bright:
                        b_band[m] = bright[i]
                    m += 1
            if m < 20:
                continue
            if has_bright and np.median(b_band[:m]) > 1.5:
                continue  # much brighter than the road: grass or paving, not asphalt
            tt = t_band[:m]
            zz = z_band[:m]
            if abs(np.median(zz) - z_road) > level + 0.02 * np.median(tt):  # allow a 2 % grade
                continue
            # A line z = slope t + icept by least squares (as numpy.polyfit: scaled columns).
            A = np.empty((m, 2))
            s0 = 0.0
            for j in range(m):
                A[j, 0] = tt[j]
                A[j, 1] = 1.0
                s0 += tt[j] * tt[j]
            s0 = math.sqrt(s0)
            s1 = math.sqrt(float(m))
            for j in range(m):
                A[j, 0] /= s0
                A[j, 1] /= s1
            coef = np.linalg.lstsq(A, zz, rcond=m * np.finfo(np.float64).eps)[0]
            slope = coef[0] / s0
            icept = coef[1] / s1
            resid = np.empty(m)
            for j in range(m):
                resid[j] = zz[j] - (slope * tt[j] + icept)
            med = np.median(resid)
            if 1.4826 * np.median(np.abs(resid - med)) < 2.0 * rough_max:
                out[k] = max(out[k], m)
    return out
