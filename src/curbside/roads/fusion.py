"""Curb fusion over a ride: each frame's sidewalk and curb from every frame that saw its station.

A frame's own split (:func:`curbside.roads.split.split_frame`) sees a curb only where its rings
reach the ground: not beside the bicycle (a VLP-16's blind circle), not behind a parked car. With
poses, every frame's per-segment observations land on one arclength axis along the road's course
(:func:`curbside.roads.track.road_track`), and :func:`fuse_curbs` votes at each frame's station.
The ride keeps of each frame only a :class:`SplitSummary` (the per-segment observations and the
per-side results), never its per-point arrays.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .split import SIDES
from .strips import END_TERRAIN
from .track import road_track, weighted_median


@dataclass(frozen=True)
class SplitSummary:
    """What a ride keeps of a frame's :class:`~curbside.roads.split.FrameSplit`: its status, its
    per-side results and its per-segment observations (the fields of the same names)."""

    status: str
    sides: dict
    segment_centers: np.ndarray = field(default_factory=lambda: np.empty(0))
    segment_curb: dict = field(default_factory=dict)
    segment_present: dict = field(default_factory=dict)
    segment_observed: dict = field(default_factory=dict)
    segment_walk_extent: dict = field(default_factory=dict)
    segment_road_end: dict = field(default_factory=dict)
    segment_end_kind: dict = field(default_factory=dict)

    @classmethod
    def of(cls, split) -> "SplitSummary":
        """The summary of a :class:`~curbside.roads.split.FrameSplit` (which is left as it is).

        Parameters
        ----------
        split : FrameSplit
            The frame's split.

        Returns
        -------
        SplitSummary
        """
        return cls(split.status, split.sides, split.segment_centers, split.segment_curb, split.segment_present,
                   split.segment_observed, split.segment_walk_extent, split.segment_road_end, split.segment_end_kind)


@dataclass(frozen=True)
class FrameRecord:
    """One frame of a ride: its name and id, its split (a :class:`SplitSummary`), its pose and station."""

    name: str
    frame_id: int
    split: SplitSummary
    pose: np.ndarray | None
    arc: float = float("nan")
    # Height of the road below the sensor, in the sensor frame (the median of the frame's road points
    # within ride_products.ROAD_LEVEL_REACH of it; NaN where too few): curb lines and sidewalks lie
    # at the road's level, not at the sensor's.
    road_level: float = float("nan")


@dataclass(frozen=True)
class RideResult:
    """A ride's frames and, with poses, its fused curbs per side (``sidewalk``, ``curb_offset``,
    ``curb_height`` per frame), the frames' stations ``arc``, the trajectory the axes were drawn
    from, its :func:`~curbside.roads.track.road_track` and each frame's ``lateral`` position on it."""

    frames: list[FrameRecord]
    fused: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    arc: np.ndarray = field(default_factory=lambda: np.empty(0))
    crs: object = None
    trajectory: np.ndarray | None = None  # (T,4,4) the poses the axes were drawn from
    track: np.ndarray | None = None  # (T,3) their road_track
    lateral: np.ndarray | None = None  # (F,) each frame's lateral position on the road (road_track)

    def course(self) -> tuple[np.ndarray, np.ndarray]:
        """The poses the ride's axes were drawn from and their road track (the frames' own poses
        where the result does not carry them)."""
        if self.trajectory is not None and self.track is not None:
            return self.trajectory, self.track
        trajectory = np.array([r.pose for r in self.frames if r.pose is not None]).reshape(-1, 4, 4)
        return trajectory, road_track(trajectory)[0]


class _Observations(NamedTuple):
    """The segment observations of one side of a ride, sorted by station."""

    station: np.ndarray  # segment centre along the ride, m
    present: np.ndarray  # the segment saw a sidewalk
    start: np.ndarray  # stretch of ride the observation covers, m
    end: np.ndarray
    curb: np.ndarray  # curb offset across the road's course, m
    weight: np.ndarray  # nearer the observing sensor is denser
    height: np.ndarray  # the observing frame's curb height, m
    road_end: np.ndarray  # how far out the road was followed, m


def fuse_curbs(records: list[FrameRecord], arc: np.ndarray, params, margin: float = 0.25,
               short_by: float = 1.0, none_margin: float = 0.5, lateral: np.ndarray | None = None) -> dict:
    """Each frame's sidewalk presence and curb offset from every frame's segment observations at its station.

    A segment observation covers its stretch of the ride (frame arclength + segment bounds). A frame's
    station is voted on by every observation covering it, weighted by how close to its own sensor it
    was measured (nearer is denser): a segment says "sidewalk here" only within the along-road extent
    of its sidewalk points (plus ``margin``), so where a sidewalk starts or ends inside a segment the
    rest of that segment votes "none" - the start is a real edge, not smeared over the segment.
    With ``lateral`` (each frame's lateral position on the road, :func:`road_track`) the offsets are
    pooled across the road's course, not from each observing frame's own sensor: a rider who drifts
    or swerves between two frames sees the same curb nearer from one than from the other.

    Parameters
    ----------
    records : list of FrameRecord
        The ride's frames in order, each with its station ``arc`` and split summary.
    arc : (F,) array
        The frames' stations along the road's course, m.
    params : RoadParams
        ``split.segment_length`` and ``fusion.curb_smoothing`` are read (:mod:`curbside.roads.params`).
    margin : float
        How far past its sidewalk points' extent a segment's "sidewalk" reaches, m.
    short_by : float
        A "none" whose road ended this much short of the others' curb did not see that far, m.
    none_margin : float
        How far a "none" beside a segment with a sidewalk keeps off their boundary, m.
    lateral : (F,) array, optional
        Each frame's lateral position on the road (+ left).

    Returns
    -------
    dict
        Per side (``left``, ``right``): ``sidewalk`` (F,) bool, ``curb_offset`` (F,) m from each
        frame's own sensor, ``curb_height`` (F,) m.
    """
    half = 0.5 * params.split.segment_length
    fused = {}
    lateral = np.zeros(len(records)) if lateral is None else np.asarray(lateral, float)
    for side, sign in zip(SIDES, (1.0, -1.0)):
        obs = _side_observations(records, side, sign * lateral, half, margin, short_by, none_margin)
        out = _vote(records, side, sign * lateral, arc, obs, half, margin, short_by)
        # Smoothed across the road's course, then back to each frame's own sensor.
        out["curb_offset"] = running_median(out["curb_offset"], out["sidewalk"], arc, params.fusion.curb_smoothing) - sign * lateral
        fused[side] = out
    return fused


def _side_observations(records, side: str, shifts: np.ndarray, half: float, margin: float, short_by: float,
                       none_margin: float) -> _Observations | None:
    """Every frame's segment observations of one side on the ride's axis (None: no frame saw it)."""
    parts = []
    for r, shift in zip(records, shifts):
        fs = r.split
        if fs.status != "ok" or fs.sides[side].status != "ok" or side not in fs.segment_observed:
            continue
        seen = fs.segment_observed[side]
        present = fs.segment_present[side] > 0.5
        all_centers = fs.segment_centers
        e0, e1 = _segment_cover(fs, side, seen, present, half, margin, none_margin)
        centers = all_centers[seen]
        weight = 1.0 / (1.0 + (np.abs(centers) / 10.0) ** 2)
        road_end = fs.segment_road_end.get(side, np.full(len(all_centers), np.nan))
        # A sidewalk found only after the road had ended at terrain (grass, rough ground) and come
        # back is beyond that terrain, not behind this road's curb: it does not vote.
        kind = fs.segment_end_kind.get(side, np.zeros(len(all_centers), np.int64))
        with np.errstate(invalid="ignore"):
            beyond = present & (kind == END_TERRAIN) & (fs.segment_curb[side] - road_end > short_by)
        parts.append((r.arc + centers, present[seen], r.arc + e0, r.arc + e1, fs.segment_curb[side][seen] + shift,
                      np.where(beyond[seen], 0.0, weight), np.full(seen.sum(), fs.sides[side].curb_height),
                      road_end[seen] + shift))
    if not parts:
        return None
    columns = [np.concatenate(v) for v in zip(*parts)]
    order = np.argsort(columns[0])
    return _Observations(*(c[order] for c in columns))


def _segment_cover(fs, side: str, seen: np.ndarray, present: np.ndarray, half: float, margin: float,
                   none_margin: float) -> tuple[np.ndarray, np.ndarray]:
    """The stretch (start, end) along its frame's axis each seen segment's observation covers."""
    all_centers = fs.segment_centers
    extent = fs.segment_walk_extent.get(side, np.full((len(all_centers), 2), np.nan))
    # Where the sidewalk starts (ends) inside a segment - its neighbour behind (ahead) was seen
    # without one - it covers only from its first (to its last) sidewalk point; elsewhere the
    # whole segment (sparse rings leave gaps between sidewalk points that are no edge).
    none_behind = np.concatenate([[False], seen[:-1] & ~present[:-1]])
    none_ahead = np.concatenate([seen[1:] & ~present[1:], [False]])
    e0 = np.where(none_behind & np.isfinite(extent[:, 0]), extent[:, 0] - margin, all_centers - half)
    e1 = np.where(none_ahead & np.isfinite(extent[:, 1]), extent[:, 1] + margin, all_centers + half)
    # Likewise a "none" beside a segment with a sidewalk covers only from ``none_margin`` past
    # their boundary: a 4 m cell whose intensity and levels are the verge's or the junction
    # mouth's may still begin (end) with the last of the sidewalk.
    walk_behind = np.concatenate([[False], seen[:-1] & present[:-1]])
    walk_ahead = np.concatenate([seen[1:] & present[1:], [False]])
    e0 = np.where(~present & walk_behind, e0 + none_margin, e0)[seen]
    e1 = np.where(~present & walk_ahead, e1 - none_margin, e1)[seen]
    return e0, e1


def _vote(records, side: str, shifts: np.ndarray, arc: np.ndarray, obs: _Observations | None, half: float,
          margin: float, short_by: float) -> dict[str, np.ndarray]:
    """Sidewalk, curb offset (across the road's course) and curb height at each frame's station:
    the weighted vote of the observations covering it; a station none reaches keeps its frame's own."""
    n = len(records)
    out = {"sidewalk": np.zeros(n, bool), "curb_offset": np.full(n, np.nan), "curb_height": np.full(n, np.nan)}
    if obs is None:
        return out
    lo = np.searchsorted(obs.station, arc - half - margin)  # a sidewalk extent may reach its margin past the segment
    hi = np.searchsorted(obs.station, arc + half + margin)
    for i in range(n):
        a, b = lo[i], hi[i]
        own = records[i].split.sides[side]
        if b <= a:
            out["sidewalk"][i] = own.sidewalk
            out["curb_offset"][i] = own.curb_offset + shifts[i]
            out["curb_height"][i] = own.curb_height
            continue
        covers = (obs.start[a:b] <= arc[i]) & (obs.end[a:b] >= arc[i])
        w = obs.weight[a:b] * covers
        here = obs.present[a:b] & covers
        curb = obs.curb[a:b]
        # A "none" whose road ended well short of the curb the others see (a car, the rings'
        # reach) did not see that far: it does not vote.
        c_here = curb[here & np.isfinite(curb)]
        if c_here.size:
            reach_out = obs.road_end[a:b]
            with np.errstate(invalid="ignore"):
                short = ~obs.present[a:b] & np.isfinite(reach_out) & (reach_out < np.median(c_here) - short_by)
            w = np.where(short, 0.0, w)
        present = np.sum(w * here) > 0.5 * np.sum(w)
        out["sidewalk"][i] = present
        if present:
            ok = np.isfinite(curb) & here
            if ok.any():
                out["curb_offset"][i] = weighted_median(curb[ok], w[ok])
            height = obs.height[a:b]
            hh = height[ok & np.isfinite(height)] if ok.any() else np.empty(0)
            out["curb_height"][i] = float(np.median(hh)) if hh.size else own.curb_height
    return out


def running_median(offset: np.ndarray, present: np.ndarray, arc: np.ndarray, half_window: float) -> np.ndarray:
    """Median of each frame's curb offset over the frames within ``half_window`` metres of ride
    (where a sidewalk is present): one frame's outlier does not make a hook in the curb line, while a
    real change of the kerb's position over more than the window is kept.

    Parameters
    ----------
    offset : (F,) array
        Each frame's curb offset, m (NaN: none).
    present : (F,) bool array
        Where a sidewalk is present (the others are left as they are).
    arc : (F,) array
        The frames' stations, m, non-decreasing.
    half_window : float
        Half-length of the window, m; 0 or less returns ``offset`` itself.

    Returns
    -------
    (F,) array
        The smoothed offsets.
    """
    if half_window <= 0:
        return offset
    out = offset.copy()
    ok = present & np.isfinite(offset)
    idx = np.flatnonzero(ok)
    if idx.size < 3:
        return out
    a = arc[idx]
    lo = np.searchsorted(a, a - half_window)
    hi = np.searchsorted(a, a + half_window, side="right")
    vals = offset[idx]
    out[idx] = [np.median(vals[l:h]) for l, h in zip(lo, hi)]
    return out


# ---------------------------------------------------------------------------------------------
# a frame classified point by point (``--method learned``): the same summary from its labels

#: Fewest sidewalk points of a segment's side that make it "sidewalk here" (a learned label on a
#: few stray points of a wall's foot is no sidewalk).
LEARNED_MIN_WALK_POINTS = 20
#: Fewest ground points (road, sidewalk, other ground) on a side for it to be analysed.
LEARNED_MIN_SIDE_POINTS = 50
#: How far inside (road) and behind (sidewalk) the curb the curb height is measured, m.
LEARNED_HEIGHT_BAND = 1.0


def learned_summary(xyz: np.ndarray, codes: np.ndarray, axis, params) -> SplitSummary:
    """A ride's :class:`SplitSummary` of a frame the learned classifier labelled (curbside codes).

    The learned model gives every point a class but no curb: per segment of the frame's road axis
    (the split's ``segment_length`` within ``max_along``) and side, the curb is the inner edge of
    the side's sidewalk points (their 5th percentile of lateral distance), present where it holds
    :data:`LEARNED_MIN_WALK_POINTS`; the road's end is the outer edge of its road points. The fusion
    (:func:`fuse_curbs`) then reads these observations as it reads the paper split's.

    Parameters
    ----------
    xyz : (N,3) array
        The frame's points, sensor frame.
    codes : (N,) array
        Their curbside class codes (:func:`curbside.semantic.classify`).
    axis : (M,2) array or None
        The frame's road axis in its sensor frame (:meth:`curbside.roads.track.RoadAxes.axis`);
        None: the sensor's x axis.
    params : SplitParams
        ``segment_length``, ``max_along`` and ``max_lateral`` are read.

    Returns
    -------
    SplitSummary
        Status, per-side results and per-segment observations.
    """
    from .. import classes
    from .split import SideResult, road_coordinates

    ground = np.isin(codes, (classes.ROAD, classes.SIDEWALK, classes.GROUND))
    s, d, _, _ = road_coordinates(xyz[:, :2], np.array([1.0, 0.0]) if axis is None else axis)
    keep = ground & (np.abs(s) <= params.max_along) & (np.abs(d) <= params.max_lateral)
    n_seg = int(np.ceil(2 * params.max_along / params.segment_length))
    centers = -params.max_along + (np.arange(n_seg) + 0.5) * params.segment_length
    if keep.sum() < LEARNED_MIN_SIDE_POINTS:
        return SplitSummary("no_ground", {side: SideResult(side, "no_ground") for side in SIDES}, centers)
    seg = np.clip(((s[keep] + params.max_along) / params.segment_length).astype(np.int64), 0, n_seg - 1)
    fields: dict[str, dict] = {k: {} for k in ("curb", "present", "observed", "extent", "road_end", "kind")}
    sides = {}
    for side, sign in zip(SIDES, (1.0, -1.0)):
        lat = sign * d[keep]
        on = lat > 0
        obs = _learned_segments(seg[on], s[keep][on], lat[on], xyz[keep, 2][on], codes[keep][on], n_seg, classes)
        for key, value in zip(fields, obs[:6]):
            fields[key][side] = value
        sides[side] = _learned_side(side, centers, obs, int(on.sum()), params.segment_length, SideResult)
    return SplitSummary("ok", sides, centers, fields["curb"], fields["present"], fields["observed"],
                        fields["extent"], fields["road_end"], fields["kind"])


def _learned_segments(seg, s, lat, z, codes, n_seg: int, classes) -> tuple:
    """Per segment of one side: curb offset, sidewalk present, observed, sidewalk extent along,
    road end, end kind (0), curb height and sidewalk width."""
    curb, height, width, road_end = (np.full(n_seg, np.nan) for _ in range(4))
    present = np.zeros(n_seg)
    observed = np.bincount(seg, minlength=n_seg) > 0
    extent = np.full((n_seg, 2), np.nan)
    walk, road = codes == classes.SIDEWALK, codes == classes.ROAD
    for k in np.flatnonzero(observed):
        here = seg == k
        w, r = here & walk, here & road
        if r.sum() >= 5:
            road_end[k] = float(np.percentile(lat[r], 95))
        if w.sum() < LEARNED_MIN_WALK_POINTS:
            continue
        inner, outer = np.percentile(lat[w], [5, 95])
        curb[k], present[k], width[k] = inner, 1.0, outer - inner
        extent[k] = (s[w].min(), s[w].max())
        near_walk = w & (lat < inner + LEARNED_HEIGHT_BAND)
        near_road = r & (lat > inner - LEARNED_HEIGHT_BAND) & (lat <= inner)
        if near_walk.sum() >= 5 and near_road.sum() >= 5:
            height[k] = float(np.median(z[near_walk]) - np.median(z[near_road]))
    return curb, present, observed, extent, road_end, np.zeros(n_seg, np.int64), height, width


def _learned_side(side: str, centers, obs: tuple, n_points: int, segment_length: float, side_result):
    """One side's result at the sensor: the segments within one segment length of it."""
    if n_points < LEARNED_MIN_SIDE_POINTS:
        return side_result(side, "too_few_points")
    curb, present, _, _, road_end, _, height, width = obs
    near = np.abs(centers) <= segment_length
    found = near & (present > 0.5)
    if not found.any():
        road = road_end[near][np.isfinite(road_end[near])]
        return side_result(side, "ok", road_width=float(np.median(road)) if road.size else float("nan"))

    def median(values):
        v = values[found][np.isfinite(values[found])]
        return float(np.median(v)) if v.size else float("nan")

    return side_result(side, "ok", sidewalk=True, curb_offset=median(curb), curb_height=median(height),
                       road_width=median(road_end), sidewalk_width=median(width))
