"""Per-frame road / sidewalk split: PCA road axis, lateral strips, transitions (Bhatia et al. 2025, 4.2).

The paper: PCA of the ground points gives the road's main direction; each side (left = +y of the
axis, right) is cut into strips of width Δs at increasing lateral distance; the PCA normal of each
strip is compared with its neighbour's and an angle above a threshold marks the road-to-sidewalk
transition.

Where the paper failed (its section 7) this stage goes further:

* smooth transitions (ramps, low curbs): the strip's height above the road surface extrapolated
  from the strips already accepted as road is tested as well as the normal angle, and a rise has
  to persist over several strips (a sidewalk is a plateau, not a bump);
* cones and pedestrians left on the ground: each cell keeps only the points inside a robust band
  around its median height, and cells dominated by outliers are skipped;
* curved roads: the axis may be a polyline (the trajectory, from poses); without one, the strips are
  also cut along the road into segments and the curb offsets of the segments are fitted with a
  smooth curve, so a bend does not smear the step;
* frames with no sidewalk, junctions: a side whose road surface runs on without a step is road up to
  where the surface ends or turns rough (other ground);
* what was not seen is not "none": a segment whose road ended at something taller than a kerb (a
  parked or passing car) or ran out of data short of ``open_road`` says nothing about a sidewalk, and
  with poses the ride's fusion (curbside.roads.ride) ignores "none" votes whose road ended well short
  of the kerb other frames see;
* materials: intensity is divided by the road's own at the same range (the return falls with range
  and incidence), so asphalt, paving and grass keep their ratios across the frame; grass-bright
  "sidewalks" are verges.

Codes written: road 11, sidewalk 64, curb 65 (points on the curb face), ground 2 (other ground);
points that are not ground keep their class (ground-family codes become unclassified, 1).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from functools import lru_cache, partial

import numpy as np

from .. import classes
from ..cloud import Cloud
from ..errors import DataError, ParameterError
from ..params import validate
from .surface import crown_fall, fit_road_surface, surface_design, surface_height  # noqa: F401 (surface_design: re-exported)

log = logging.getLogger(__name__)

SIDES = ("left", "right")
# Strip labels used inside the scan.
_EMPTY, _ROAD, _WALK, _OTHER = 0, 1, 2, 3
# The ground family this split writes (it resets those codes off the ground), by uint8 class code.
_IS_GROUND_FAMILY = np.isin(np.arange(256), classes.SPLIT_GROUND_FAMILY)
INTENSITY_NOISE_MAX = 0.10
# Neighbouring segments' curbs closer than this are one kerb (read between them), farther apart a
# change of the road's edge; also how far a segment's curb may lie off the fitted curb line, m.
CURB_TOLERANCE = 0.4
# A segment's kerb fitted as a line along it (strips.curb_lines): points within LINE_REACH of its
# curb, edges in LINE_BINS pieces of its length, none off the line by LINE_RESIDUAL. Where it drifts
# OBLIQUE_SLOPE or more across the segment toward a neighbour whose curb steps farther than
# CURB_TOLERANCE (under twice the drift), the curb is still read between their centres (strips._curb_at).
LINE_REACH = 1.0
LINE_BINS = 4
LINE_RESIDUAL = 0.15
OBLIQUE_SLOPE = 0.4
# A rough cell is two surfaces one after the other along the road (cut in two halves along it) where
# the halves' levels differ by more than this many steps (min_step), or the other half is rough
# beyond twice the roughness threshold ...
SURFACES_APART = 0.5
# ... and one of them is paving-smooth: its spread under this fraction of the roughness threshold.
PAVING_SPREAD = 0.5
# A side with under this share of the frame's ground near the axis is too few points to split.
ONE_SIDED_FRACTION = 0.05
# The ground within this reach of the sensor (m) must lie below GROUND_ABOVE_SENSOR (m, sensor frame).
GROUND_CHECK_REACH = 10.0
GROUND_ABOVE_SENSOR = 0.5


@dataclass(frozen=True)
class RoadParams:
    """Road / sidewalk split (Bhatia et al. 2025, ISPRS Archives XLVIII-G-2025, section 4.2).

    The paper gives the method but not its numbers; the defaults below are those that resolve a
    10-20 cm curb with a VLP-16 at 1-2 m height. Angles are in degrees (the user's edge).
    """

    strip_width: float = field(default=0.25, metadata={"help": "strip width Δs across the road, m", "range": (0.01, 2.0)})
    angle_threshold: float = field(default=15.0, metadata={"help": "normal angle between adjacent strips that marks a transition, degrees", "range": (0, 90)})
    min_step: float = field(default=0.05, metadata={"help": "height rise above the road that marks a sidewalk, m", "range": (0, 1.0)})
    max_curb_height: float = field(default=0.40, metadata={"help": "a rise above this is an obstacle or wall, not a curb, m", "range": (0, 2.0)})
    persist_strips: int = field(default=3, metadata={"help": "strips a new level must persist over (rejects cones, pedestrians)", "range": (1, 20)})
    roughness_threshold: float = field(default=0.025, metadata={"help": "height spread of a strip above which it is rough terrain, m", "range": (0, 1.0)})
    segment_length: float = field(default=4.0, metadata={"help": "length of the road segments the strips are cut into, m", "range": (0.1, 50.0)})
    max_lateral: float = field(default=20.0, metadata={"help": "lateral extent analysed on each side, m", "range": (0, 100.0)})
    max_along: float = field(default=50.0, metadata={"help": "extent analysed along the road, each way, m", "range": (0, 500.0)})
    frame_window: float = field(default=12.0, metadata={"help": "along-road window that decides a frame's sidewalk presence, m", "range": (0, 100.0)})
    min_strip_points: int = field(default=4, metadata={"help": "points a cell needs to count", "range": (1, 10000)})
    outlier_k: float = field(default=3.0, metadata={"help": "inlier band in robust standard deviations", "range": (0, 20.0)})
    min_band: float = field(default=0.03, metadata={"help": "narrowest inlier band around a cell's median height, m", "range": (0, 1.0)})
    max_outlier_fraction: float = field(default=0.4, metadata={"help": "cells with more outliers than this are skipped", "range": (0, 1.0)})
    seed_band: float = field(default=1.5, metadata={"help": "half-width around the axis assumed to be road for the surface fit, m", "range": (0, 20.0)})
    max_cross_slope: float = field(default=0.06, metadata={"help": "steepest cross slope followed as the same surface", "range": (0, 1.0)})
    curb_face_tolerance: float = field(default=0.15, metadata={"help": "lateral half-width of the curb face band, m", "range": (0, 1.0)})
    obstacle_height: float = field(default=0.25, metadata={"help": "ground points this far above their surface are left unlabelled, m", "range": (0, 5.0)})
    road_intensity_ratio: float = field(default=2.0, metadata={"help": "a strip this many times brighter than the road's asphalt (lower-quartile intensity) is not road; 0 = ignore intensity", "range": (0, 100.0), "strict_lower": False})
    material_change: float = field(default=0.25, metadata={"help": "relative change of intensity that ends a sidewalk (paving to grass at the same height); 0 = ignore. Above the 8-bit step of a dark surface (1/255 of 0.13 is 3 percent)", "range": (0, 10.0), "strict_lower": False})
    grass_contrast: float = field(default=0.3, metadata={"help": "a sidewalk cell or point this much brighter (relative) than the frame's paving (the cells just behind its curbs) is other ground (grass); 0 = ignore", "range": (0, 10.0), "strict_lower": False})
    branch_step: float = field(default=10.0, metadata={"help": "without a given axis, angle between the candidate axes tried for side roads of a junction, degrees; 0 = one PCA axis (the paper)", "range": (0, 90.0), "strict_lower": False})
    branch_reach: float = field(default=20.0, metadata={"help": "distance from the sensor a candidate axis must stay on road over to count as a side road, m", "range": (0, 200.0)})
    branch_leftover: float = field(default=0.1, metadata={"help": "side roads are searched when more than this fraction of the ground is left as other ground by the main axis", "range": (0, 1.0), "strict_lower": False})
    open_road: float = field(default=12.0, metadata={"help": "a side whose road runs this far without an edge has no sidewalk; short of it with no edge seen, presence is unknown, m", "range": (0, 100.0)})
    curb_smoothing: float = field(default=1.0, metadata={"help": "with poses, half-length of ride over which each frame's fused curb offset is a running median (removes one-frame hooks), m; 0 = none", "range": (0, 50.0), "strict_lower": False})
    min_points: int = field(default=50, metadata={"help": "ground points a frame needs to be split", "range": (1, None)})

    def __post_init__(self):
        validate(self)
        if 0 < self.branch_step < MIN_BRANCH_STEP:
            # Each candidate axis may cost a split: 0.01 degrees would be 18,000 of them a frame.
            raise ParameterError(f"RoadParams.branch_step = {self.branch_step!r} is out of range: must be 0 (off) "
                                 f"or >= {MIN_BRANCH_STEP:g} degrees")
        self._check_budget()

    def _check_budget(self) -> None:
        """Refuse a strip-by-segment grid that would not fit in memory (a 1 um strip), before a frame is read."""
        from ..params import check_memory

        strips = math.ceil(self.max_lateral / self.strip_width)
        segments = math.ceil(2 * self.max_along / self.segment_length)
        cells = 2 * strips * segments
        check_memory(BYTES_PER_CELL * cells, f"the road split: {strips} strips (--strip-width {self.strip_width:g}) x "
                     f"{segments} segments (--segment-length {self.segment_length:g}) a side",
                     "use wider strips, longer segments or a smaller --max-lateral / --max-along")


MIN_BRANCH_STEP = 2.0  # degrees between side-road candidate axes, at the finest
# Memory per strip-by-segment cell and side: a few dozen float64 / int64 per-cell arrays (heights,
# counts, bands, labels, the surface fit's grids) with their temporaries.
BYTES_PER_CELL = 400


@dataclass
class SideResult:
    """One side of one frame: what a row of frames.csv says."""

    side: str
    status: str  # ok | no_points | too_few_points | no_ground
    sidewalk: bool = False
    curb_offset: float = float("nan")  # lateral distance sensor -> curb line at the sensor, m
    curb_height: float = float("nan")
    road_width: float = float("nan")  # road surface extent from the axis on this side (if it ends), m
    sidewalk_width: float = float("nan")
    paper_sidewalk: bool = False  # the paper's normal-angle rule alone, for comparison
    paper_offset: float = float("nan")


@dataclass
class FrameSplit:
    """Result of :func:`split_frame`."""

    classification: np.ndarray  # (N,) uint8 per input point, same order
    status: str  # ok | no_ground | too_few_points
    sides: dict[str, SideResult]
    s: np.ndarray  # (N,) along-road coordinate (NaN off the analysed ground)
    d: np.ndarray  # (N,) lateral coordinate, + left
    axis_origin: np.ndarray
    axis_direction: np.ndarray
    segment_centers: np.ndarray = field(default_factory=lambda: np.empty(0))
    segment_curb: dict[str, np.ndarray] = field(default_factory=dict)  # curb offset per segment (NaN = none)
    segment_outer: dict[str, np.ndarray] = field(default_factory=dict)  # sidewalk outer edge per segment
    segment_present: dict[str, np.ndarray] = field(default_factory=dict)  # sidewalk in the segment (smoothed)
    segment_observed: dict[str, np.ndarray] = field(default_factory=dict)  # the segment held ground data
    # Along-road extent (s0, s1) of the sidewalk points of each segment (NaN = none): where in the
    # segment a sidewalk starts or ends, finer than the segment itself.
    segment_walk_extent: dict[str, np.ndarray] = field(default_factory=dict)
    # How far out the road was followed in each segment before it ended (m; NaN = no road seen): a
    # segment without a sidewalk whose road ended short of where other frames see the curb saw too
    # little to say "none" there.
    segment_road_end: dict[str, np.ndarray] = field(default_factory=dict)
    segment_end_kind: dict[str, np.ndarray] = field(default_factory=dict)  # why that road ended (strips.END_*)
    strip_angles: dict[str, np.ndarray] = field(default_factory=dict)  # the paper's adjacent-normal angles, rad
    branches: list[float] = field(default_factory=list)  # side-road axis directions found (rad, sensor frame)

    def apply(self, cloud: Cloud) -> Cloud:
        """A copy of ``cloud`` with the new classification."""
        out = cloud.copy()
        out["classification"] = self.classification
        out.meta["classes_by"] = "curbside"  # the written file names the classes as curbside does
        return out


# ---------------------------------------------------------------------------------------------
# road axis and coordinates


def pca_axis(xy: np.ndarray) -> np.ndarray:
    """Main direction (unit 2-vector) of the points, oriented along +x of the sensor."""
    c = xy - xy.mean(axis=0)
    cov = c.T @ c / max(len(c) - 1, 1)
    _, vecs = np.linalg.eigh(cov)
    v = vecs[:, -1]
    if v[0] < 0 or (v[0] == 0 and v[1] < 0):
        v = -v
    return v / np.linalg.norm(v)


def road_coordinates(xy: np.ndarray, axis) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(s, d, origin, direction) of points: along the axis and lateral (+ left), sensor at s = d = 0.

    ``axis`` is a unit 2-vector through the sensor, or a polyline (M, 2|3) in the cloud's frame
    (the trajectory near this frame); for a polyline, (s, d) are curvilinear.
    """
    axis = np.asarray(axis, dtype=np.float64)
    if axis.ndim == 1:
        t = axis[:2] / np.linalg.norm(axis[:2])
        s = xy @ t
        d = t[0] * xy[:, 1] - t[1] * xy[:, 0]
        return s, d, np.zeros(2), t
    line = _densify(axis[:, :2], 0.5)
    from .strips import project_to_polyline

    s, d, k0 = project_to_polyline(np.ascontiguousarray(xy, np.float64), line)
    s0, d0, n0 = project_to_polyline(np.zeros((1, 2)), line)
    seg = np.diff(line, axis=0)
    t0 = seg[min(int(n0[0]), len(seg) - 1)]
    return s - s0[0], d - d0[0], line[int(n0[0])], t0 / np.linalg.norm(t0)


def _densify(line: np.ndarray, step: float) -> np.ndarray:
    keep = np.concatenate([[True], np.linalg.norm(np.diff(line, axis=0), axis=1) > 1e-6])
    line = line[keep]
    if len(line) < 2:
        raise DataError("the road axis polyline needs at least two distinct vertices")
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
    n = max(int(np.ceil(arc[-1] / step)) + 1, 2)
    a = np.linspace(0.0, arc[-1], n)
    return np.column_stack([np.interp(a, arc, line[:, 0]), np.interp(a, arc, line[:, 1])])


# ---------------------------------------------------------------------------------------------
# the stage


def _check_inputs(cloud: Cloud, ground_mask) -> np.ndarray:
    if not isinstance(cloud, Cloud):
        raise DataError(f"split_frame needs a curbside Cloud; got {type(cloud).__name__}")
    cloud.check_finite("road split input")
    from ..crs import require_projected

    require_projected(cloud, "the road split")  # strips, steps and offsets are in metres
    mask = np.asarray(ground_mask)
    if mask.shape != (len(cloud),):
        raise DataError(f"ground mask has shape {mask.shape} for a cloud of {len(cloud)} points; pass one boolean per point")
    if mask.dtype != bool:
        if not np.isin(mask, (0, 1)).all():
            raise DataError("ground mask must be boolean (or 0/1); got other values")
        mask = mask.astype(bool)
    return mask


@dataclass
class _FrameInput:
    """What every split of one frame shares (the main axis and each side road's): inputs checked, the
    ground picked and its intensity read once per frame, not once per axis."""

    ground: np.ndarray  # (N,) bool
    labels: np.ndarray  # (N,) uint8 classes before the split (copied by each split)
    gidx: np.ndarray
    xyz: np.ndarray  # ground points
    intensity: np.ndarray | None  # ground points' raw intensity (None if absent)
    range_xy: np.ndarray  # ground points' horizontal distance from the sensor
    ground_above_sensor: bool = False  # the ground near the origin is above it: no street to split


def _frame_input(cloud: Cloud, ground_mask) -> _FrameInput:
    ground = _check_inputs(cloud, ground_mask)
    gidx = np.flatnonzero(ground)
    xyz = cloud.xyz[gidx]
    range_xy = np.hypot(xyz[:, 0], xyz[:, 1])
    # A scanner on a bicycle or a car sees the road below it: "ground" half a metre above the origin
    # is a roof, a wall's top or a cloud not in the sensor frame (a georeferenced tile), not a street.
    near = range_xy < GROUND_CHECK_REACH
    above = near.sum() >= 10 and float(np.median(xyz[near, 2])) > GROUND_ABOVE_SENSOR
    if above:
        log.warning("the ground near the origin lies %.2f m above it: not a street seen from a sensor at the origin "
                    "(frames must be in the sensor frame); the frame is not split", float(np.median(xyz[near, 2])))
    return _FrameInput(ground, _base_classes(cloud, ground), gidx, xyz, _intensity(cloud, gidx) if gidx.size else None,
                       range_xy, above)


def _base_classes(cloud: Cloud, ground: np.ndarray) -> np.ndarray:
    """Non-ground points keep their class; this stage owns the ground family, so those reset."""
    cls = cloud.get("classification")
    out = np.full(len(cloud), classes.UNCLASSIFIED, np.uint8) if cls is None else np.asarray(cls, np.uint8).copy()
    out[_IS_GROUND_FAMILY[out] & ~ground] = classes.UNCLASSIFIED
    out[out == 0] = classes.UNCLASSIFIED  # LAS "never classified", as the ground stage writes it
    out[ground] = classes.GROUND
    return out


def split_frame(cloud: Cloud, ground_mask, params: RoadParams = RoadParams(), axis=None) -> FrameSplit:
    """Split one frame's ground into road, sidewalk, curb and other ground; per side, the curb.

    ``cloud`` is in the sensor frame (x forward, y left, z up) or any frame where the sensor sits at
    the origin; ``ground_mask`` marks its ground points (e.g. ``classify_ground(cloud).mask``);
    ``axis`` is None (PCA of the ground, the paper), a direction 2-vector, or a polyline of the
    trajectory near this frame in the same coordinates.

    With ``axis`` None the frame may be a junction, where one axis leaves the side roads as other
    ground; then the side roads are searched (:func:`curbside.roads.branches.add_branches`). The sides, curbs and segments
    reported stay those of the main axis.
    """
    frame = _frame_input(cloud, ground_mask)
    main = _split_axis(cloud, ground_mask, params, axis, frame)
    if axis is None and params.branch_step > 0 and main.status == "ok":
        from .branches import add_branches

        add_branches(cloud, frame.ground, params, main, partial(_split_axis, frame=frame, side_road=True))
    return main


def _split_axis(cloud: Cloud, ground_mask, params: RoadParams, axis, frame: _FrameInput | None = None,
                side_road: bool = False) -> FrameSplit:
    """:func:`split_frame` along one axis; ``frame`` is the frame's checked input, when already made.

    ``side_road``: a candidate side road's split for the junction search, through the sensor at an
    angle to that road, so off its crown (the lateral scan's ``off_crown`` rules). It reads only its
    labels, coordinates, axis and per-segment curbs (:func:`curbside.roads.branches.merge_branches`):
    the paper's pooled angles, sidewalk widths and the other per-segment outputs are left out (empty).
    """
    from .strips import (END_NONE, END_TERRAIN, adjacent_angles, cell_statistics, curb_lines,  # numba: loaded on first use
                         refine_curbs, walk_behind_obstacles, walk_extents)

    if frame is None:
        frame = _frame_input(cloud, ground_mask)
    n = len(cloud)
    labels = frame.labels.copy()
    nan_n = np.full(n, np.nan)
    gidx = frame.gidx
    p = params

    def unsplit(status: str, side_status: dict[str, str] | None = None) -> FrameSplit:
        sides = {sd: SideResult(sd, (side_status or {}).get(sd, status)) for sd in SIDES}
        return FrameSplit(labels, status, sides, nan_n, nan_n.copy(), np.zeros(2), np.array([1.0, 0.0]))

    if gidx.size == 0:
        return unsplit("no_ground")
    if gidx.size < p.min_points:
        return unsplit("too_few_points")
    xyz = frame.xyz
    if frame.ground_above_sensor:
        return unsplit("no_ground")
    if axis is None:
        near = np.sqrt(xyz[:, 0] * xyz[:, 0] + xyz[:, 1] * xyz[:, 1]) < p.max_along  # np.linalg.norm's sum, cheaper
        axis = pca_axis(np.compress(near, xyz[:, :2], axis=0) if near.sum() >= 2 else xyz[:, :2])  # = xyz[near, :2]
    s, d, origin, direction = road_coordinates(xyz[:, :2], axis)
    z = xyz[:, 2]
    s_all = nan_n.copy()
    d_all = nan_n.copy()
    s_all[gidx] = s
    d_all[gidx] = d

    ad = np.abs(d)
    inside = (np.abs(s) < p.max_along) & (ad < p.max_lateral)
    side_of = np.where(d >= 0, 0, 1)
    n_side = np.array([np.sum(inside & (side_of == 0)), np.sum(inside & (side_of == 1))])
    side_status = {}
    for i, sd in enumerate(SIDES):
        # A side that holds a sliver of the frame's ground (the scan cut, occluded, or the axis tilted
        # toward a one-sided cloud) cannot show a road and what lies beyond it.
        few = n_side[i] < max(p.min_points, ONE_SIDED_FRACTION * n_side.sum())
        side_status[sd] = "ok" if not few else ("no_points" if n_side[i] == 0 else "too_few_points")
    if all(v != "ok" for v in side_status.values()):
        return unsplit("too_few_points", side_status)

    coef = fit_road_surface(s[inside], d[inside], z[inside], p.seed_band)
    h = z - surface_height(coef, s, d)

    n_strip = int(np.ceil(p.max_lateral / p.strip_width))
    n_seg = int(np.ceil(2 * p.max_along / p.segment_length))
    strip = np.minimum((ad / p.strip_width).astype(np.int64), n_strip - 1)
    centers = centers_of(n_strip, p.strip_width)
    max_gap = max(int(round(1.0 / p.strip_width)), 1)
    # Twice as bright again as road_intensity_ratio: vegetation (grass is some five times as bright
    # as asphalt in the near infrared, paving two to three times).
    vegetation_params = _vegetation_params(p)
    # The fit's lateral term is the road's slope near the axis; a crowned road falls the other way
    # beyond its crown, so the far side's road drifts below the reference until the scan takes it
    # for a drop. Per side, the road's own cross-fall beyond the crown (from the frame window's
    # pooled profile, up to its first rise) is taken out of the heights.
    # A rise onto grass as bright as vegetation is a verge's terrain, not a kerb.
    inten = frame.intensity
    road_median = np.nan  # the road's median point intensity (1 once normalised per range)
    if inten is not None:
        near_road = inside & (ad < p.seed_band) & (np.abs(h) < 0.5 * p.min_step)
        inten = _per_asphalt(inten, frame.range_xy, near_road)
        road_median = float(np.median(inten[near_road])) if near_road.any() else np.nan
    pooled_cell = np.where(inside & (np.abs(s) < p.frame_window), side_of * n_strip + strip, -1)
    pooled = cell_statistics(pooled_cell, s, ad, h, (2, 1, n_strip), p.outlier_k, p.min_band,
                             p.min_strip_points, p.max_outlier_fraction, min_plane_extent=1.0, intensity=inten,
                             lazy_normals=side_road, sort_cells=False)  # its normals: the paper's angles only
    grassy = _bright_cells(pooled, centers, vegetation_params, _intensity_noise(pooled))
    hinged = np.zeros(2, bool)
    for side in range(2):
        hinge = crown_fall(pooled.level[side, 0], pooled.valid[side, 0], centers, p.seed_band, p.min_step,
                           p.max_cross_slope, max_gap, p.persist_strips, grassy[side, 0])
        if hinge is not None:
            d0, d1, fall = hinge
            on = side_of == side
            h[on] -= fall * np.clip(np.abs(d[on]) - d0, 0.0, d1 - d0)
            hinged[side] = True
    seg = np.clip(((s + p.max_along) / p.segment_length).astype(np.int64), 0, n_seg - 1)
    cell = np.where(inside, (side_of * n_seg + seg) * n_strip + strip, -1)
    stats = cell_statistics(cell, s, ad, h, (2, n_seg, n_strip), p.outlier_k, p.min_band,
                            p.min_strip_points, p.max_outlier_fraction, min_plane_extent=1.0, intensity=inten,
                            lazy_normals=True)
    noise = _intensity_noise(stats)
    bright = _bright_cells(stats, centers, p, noise)
    vegetation = _bright_cells(stats, centers, vegetation_params, noise)  # never turns back into road
    # Intensity whose neighbouring strips of one surface scatter by more than 10 % (uncalibrated,
    # random) cannot show where a material changes.
    material_change = p.material_change if noise < INTENSITY_NOISE_MAX else 0.0
    ramp_strips = max(int(round(1.5 / p.strip_width)), 1)
    seg_centers = -p.max_along + (np.arange(n_seg) + 0.5) * p.segment_length
    theta = np.deg2rad(p.angle_threshold)
    window = max(int(round(2.0 / p.strip_width)), 3)

    # The paper's strips: one lateral profile per side over the frame window, PCA normals, angles
    # (again, on the heights with the crown's fall taken out).
    # Each cell's statistics depend on its own points only, so only a side whose heights the crown's
    # fall changed needs its cells again (normals do not depend on intensity).
    pooled_normal = pooled.normal
    if hinged.any() and not side_road:
        again = cell_statistics(np.where(hinged[side_of], pooled_cell, -1), s, ad, h, (2, 1, n_strip),
                                p.outlier_k, p.min_band, p.min_strip_points, p.max_outlier_fraction, min_plane_extent=1.0,
                                sort_cells=False)
        pooled_normal = np.where(hinged[:, None, None, None], again.normal, pooled.normal)
    pooled_angles = adjacent_angles(pooled_normal)[:, 0, :] if not side_road else None

    seg_curb = np.full((2, n_seg), np.nan)
    seg_curb_height = np.full((2, n_seg), np.nan)
    seg_road_ref = np.full((2, n_seg), np.nan)
    seg_walk_level = np.full((2, n_seg), np.nan)
    seg_present = np.full((2, n_seg), np.nan)  # 1 sidewalk, 0 none, NaN unknown
    side_ok = np.array([side_status[sd] == "ok" for sd in SIDES])

    def scan(cells, sides_ok, bright_cells, vegetation_cells):
        """The lateral scan with this split's settings (its own cells, and the half-cells rescanned below)."""
        return _scan_with_normals(cells, sides_ok, bright_cells, vegetation_cells, centers, p.min_step, p.max_curb_height,
                                  p.roughness_threshold, theta, p.persist_strips, window, p.max_cross_slope, max_gap,
                                  ramp_strips, material_change, side_road)

    (strip_labels, curb_k, road_ref, walk_level, seg_raised, after_gap, seen, end_kind, road_end, by_step,
     face_k) = scan(stats, side_ok, bright, vegetation)
    # Materials: with intensity that tells asphalt from paving, a "sidewalk" as bright as grass is
    # grass (the first surface a segment sees may be the terrain beyond a sidewalk), and the
    # per-point labels below use the same references.
    materials = _material_refs(stats, strip_labels, np.where(by_step, curb_k, -1), seen, centers, p, noise,
                               road_median)
    if materials is not None and p.grass_contrast > 0:
        grass = stats.valid & np.isfinite(stats.intensity) & (stats.intensity > materials[1] * (1.0 + p.grass_contrast))
        had_walk = (strip_labels == _WALK).any(axis=-1)
        strip_labels, curb_k = _end_walk_at(strip_labels, grass, stats.valid, curb_k)
        # A run that was a grass verge: the road ended at terrain there, not at an unseen edge, so the
        # segment says "no sidewalk" rather than "unknown".
        verge = had_walk & ~(strip_labels == _WALK).any(axis=-1) & (end_kind == END_NONE)
        end_kind = np.where(verge, END_TERRAIN, end_kind)
        strip_labels, curb_k = _asphalt_walks_are_road(strip_labels, stats, curb_k, materials[0] * p.road_intensity_ratio)
    seg_present[seen] = np.where((strip_labels == _WALK).any(axis=-1), 1.0, 0.0)[seen]
    seg_present[_ended_in_gap(strip_labels, stats.valid, seen, max_gap)] = np.nan
    seg_present[_hidden_edge(strip_labels, seen, end_kind, road_end, p)] = np.nan
    seg_walk_level[seen] = walk_level[seen]
    found = seen & (curb_k >= 0) & ~after_gap
    seg_road_ref[found] = road_ref[found]
    seg_curb_height[found] = walk_level[found] - road_ref[found]
    face_middle = road_ref + 0.5 * (walk_level - road_ref)  # the height that parts a kerb's foot from its top
    seg_curb[found] = refine_curbs(stats.starts, stats.order, stats.sorted_h, ad, np.flatnonzero(found) * n_strip,
                                   np.maximum(face_k[found], 0), face_middle[found], p.strip_width)

    sides: dict[str, SideResult] = {}
    curb_line = np.full((2, n_seg), np.nan)
    present_line = np.zeros((2, n_seg), bool)
    for side in range(2):
        sd = SIDES[side]
        res = SideResult(sd, side_status[sd])
        # The paper's rule on the pooled strips, kept for comparison.
        hit = np.flatnonzero(pooled_angles[side] > theta) if not side_road else ()
        if len(hit):
            res.paper_sidewalk = True
            res.paper_offset = float(centers[hit[0]] - 0.5 * p.strip_width)
        if side_status[sd] == "ok":
            present = _smooth_presence(seg_present[side])
            curve = _fit_curb_curve(seg_centers, seg_curb[side], present, follows_road=np.ndim(axis) == 2,
                                   confirmed_core=not side_road)
            curb = seg_curb[side].copy()
            if curve is not None:
                fitted = _curve_along(curve, seg_centers, seg_curb[side], present)
                bad = (~np.isfinite(curb) | (np.abs(curb - fitted) > CURB_TOLERANCE)) & ~_consistent_curb_runs(curb)
                if side_road:
                    curb = _side_road_curbs(curb, fitted, bad & present)
                else:
                    curb[bad & present] = fitted[bad & present]
            curb[~present] = np.nan
            curb_line[side] = curb
            present_line[side] = present
            near = (np.abs(seg_centers) < p.frame_window) & np.isfinite(seg_present[side])
            if near.any():
                w = 1.0 / (1.0 + np.abs(seg_centers[near]) / 5.0)
                res.sidewalk = bool(np.sum(w * present[near]) > 0.5 * np.sum(w))
            if res.sidewalk:
                if curve is not None:
                    res.curb_offset = float(np.polyval(curve, 0.0))
                else:
                    vals = curb[near & np.isfinite(curb)]
                    res.curb_offset = float(np.median(vals)) if vals.size else float("nan")
                hs_ = seg_curb_height[side][near & np.isfinite(seg_curb_height[side])]
                res.curb_height = float(np.median(hs_)) if hs_.size else float("nan")
        sides[sd] = res

    # Per-point labels from the strip labels, with each segment's curb replaced by the regularised line;
    # the paving a sidewalk run was interrupted by (a parked car, a hedge) runs on under and behind it.
    behind = walk_behind_obstacles(strip_labels, stats.valid, stats.level, stats.rough, stats.intensity, stats.starts,
                                   stats.sorted_h, centers, p.min_step, p.roughness_threshold, p.max_cross_slope,
                                   window, max_gap, material_change, p.persist_strips, _WALK, _OTHER)
    # Each point reads the curb line where it lies along its segment, not the segment's one value.
    frac = (s + p.max_along) / p.segment_length - seg - 0.5
    # A kerb running obliquely across its segment (where the road widens or narrows, at a corner)
    # steps between segment centres by more than the tolerance: where the line steps, fit the
    # segment's own kerb as a line along it, to tell that from a change of the edge.
    with np.errstate(invalid="ignore"):
        step = np.abs(np.diff(curb_line, axis=1)) >= CURB_TOLERANCE
    stepped = np.zeros((2, n_seg), bool)
    stepped[:, 1:] |= step
    stepped[:, :-1] |= step
    fit = np.flatnonzero(found & stepped & np.isfinite(seg_curb))
    seg_line = np.full((2, n_seg, 2), np.nan)
    if fit.size:
        seg_line.reshape(-1, 2)[fit] = curb_lines(
            stats.starts, stats.order, stats.sorted_h, ad, frac, fit * n_strip, n_strip,
            face_middle.reshape(-1)[fit], seg_curb.reshape(-1)[fit], p.strip_width,
            LINE_REACH, LINE_BINS, LINE_RESIDUAL)
    # Rough cells right behind a sidewalk run whose roughness is two surfaces one after the other along
    # the road (the paving, then a lower parking bay or a parked car's edge in the same 4 m): the run's
    # row again in half-segments, where the paving's half is smooth.
    halves = _half_segment_walk(strip_labels, stats, s, ad, h, inten, strip, frac, side_ok, centers, p, noise, scan, window)
    lab_pts = _label_points(s, d, h, side_of, seg, strip, inside, strip_labels, curb_line, present_line,
                            seg_road_ref, seg_walk_level, p, inten if materials is not None else None, materials, behind,
                            frac, stats, seg_line, halves)
    labels[gidx] = lab_pts
    if side_road:
        return FrameSplit(labels, "ok", sides, s_all, d_all, origin, direction, seg_centers,
                          segment_curb={SIDES[i]: _own_curbs(seg_curb[i], curb_line[i], present_line[i]) for i in range(2)})
    walk_extent = walk_extents(s, side_of * n_seg + seg, inside & (lab_pts == classes.SIDEWALK), 2 * n_seg).reshape(2, n_seg, 2)
    for side in range(2):
        sd = SIDES[side]
        res = sides[sd]
        m = (side_of == side) & inside & (np.abs(s) < p.frame_window)
        if res.sidewalk and np.isfinite(res.curb_offset):
            walk = m & (lab_pts == classes.SIDEWALK)
            if walk.any():
                res.sidewalk_width = float(np.quantile(np.abs(d[walk]), 0.95) - res.curb_offset)
            res.road_width = res.curb_offset
        else:
            other = m & (lab_pts == classes.GROUND) & (ad > 1.0)
            road = m & (lab_pts == classes.ROAD)
            if other.any() and road.any():
                res.road_width = float(np.quantile(np.abs(d[road]), 0.98))
    return FrameSplit(labels, "ok", sides, s_all, d_all, origin, direction, seg_centers,
                      segment_curb={SIDES[i]: _own_curbs(seg_curb[i], curb_line[i], present_line[i]) for i in range(2)},
                      segment_outer={SIDES[i]: _outer_edges(strip_labels[i], centers, p.strip_width) for i in range(2)},
                      segment_present={SIDES[i]: np.maximum(np.nan_to_num(seg_present[i]), present_line[i]) for i in range(2)},
                      segment_observed={SIDES[i]: np.isfinite(seg_present[i]) for i in range(2)},
                      segment_walk_extent={SIDES[i]: walk_extent[i] for i in range(2)},
                      segment_road_end={SIDES[i]: np.where(road_end[i] >= 0, road_end[i], np.nan) for i in range(2)},
                      segment_end_kind={SIDES[i]: end_kind[i] for i in range(2)},
                      strip_angles={SIDES[i]: pooled_angles[i] for i in range(2)})


def _half_segment_walk(strip_labels, stats, s, ad, h, inten, strip, frac, side_ok, centers, p: RoadParams,
                       noise: float, scan, window: int):
    """Points (bool per ground point, or None) of the rough other-ground cells right behind a sidewalk
    run (:func:`curbside.roads.strips.rough_after_walk`) whose half-cell the run's row, scanned again
    in half-segments, calls sidewalk, where that half is paving and the cell two surfaces.

    A 4 m cell that holds the paving in one half and a parking bay or a parked car's edge in the other
    is rough as a whole, so the scan ends the sidewalk at it; cut in two along the road, the paving's
    half is a smooth level of its own. Paving: a spread under ``PAVING_SPREAD`` of the roughness
    threshold over at least twice ``min_strip_points`` inliers. Two surfaces: the other half's level
    more than ``SURFACES_APART`` steps off, or that half rough beyond twice the threshold (terrain rough
    all over, a lawn, gives halves both rougher than paving at one level). Only the rows where a
    sidewalk run meets a rough cell are scanned again (the cells' own statistics, angles and bright
    flags at half length; the asphalt's intensity is the frame's) by ``scan``, the split's own lateral
    scan; ``window`` its look-ahead in strips.
    """
    from .strips import cell_statistics, rough_after_walk

    K = strip_labels.shape[-1]
    target = rough_after_walk(strip_labels, stats.valid, stats.rough, p.roughness_threshold, _WALK, _OTHER)
    target &= np.asarray(side_ok, bool)[:, None, None]
    if not target.any():
        return None
    # The points of a run of cells: stats.order sorted by flat cell, stats.starts its slice bounds.
    def points_of(first, stop):
        return np.concatenate([stats.order[stats.starts[a]:stats.starts[b]] for a, b in zip(first, stop)])

    # First the rough cells' own halves: only rows where one holds a candidate paving half are scanned.
    t_cells = np.flatnonzero(target.reshape(-1))
    own = points_of(t_cells, t_cells + 1)
    t_id = np.repeat(np.arange(t_cells.size), stats.starts[t_cells + 1] - stats.starts[t_cells])
    halves = cell_statistics(t_id * 2 + (frac[own] >= 0.0), s[own], ad[own], h[own], (1, t_cells.size, 2),
                             p.outlier_k, p.min_band, p.min_strip_points, p.max_outlier_fraction,
                             min_plane_extent=1.0, lazy_normals=True)
    paving = _paving_halves(halves.level[0], halves.rough[0], halves.valid[0], halves.inliers[0], p)  # (cells, 2)
    target.reshape(-1)[t_cells[~paving.any(axis=1)]] = False
    rows = target.any(axis=-1)
    n_rows = int(rows.sum())
    if n_rows == 0:
        return None
    # The rows scanned again, compacted: half-cell (row, half, strip) of a grid (1, 2 * n_rows, K), out
    # to the row's last rough cell and the walk's look-ahead (its persist and window strips) beyond.
    row_cells = np.flatnonzero(rows.reshape(-1)) * K
    last = (K - 1 - np.argmax(target[..., ::-1], axis=-1)).reshape(-1)[np.flatnonzero(rows.reshape(-1))]
    reach = np.minimum(last + p.persist_strips + window, K - 1)
    pts = points_of(row_cells, row_cells + reach + 1)
    rid = np.repeat(np.arange(n_rows), stats.starts[row_cells + reach + 1] - stats.starts[row_cells])
    sub_cell = (rid * 2 + (frac[pts] >= 0.0)) * K + strip[pts]
    sub = cell_statistics(sub_cell, s[pts], ad[pts], h[pts], (1, 2 * n_rows, K), p.outlier_k, p.min_band,
                          p.min_strip_points, p.max_outlier_fraction, min_plane_extent=1.0,
                          intensity=None if inten is None else inten[pts], lazy_normals=True)
    road = _road_intensity(stats, centers, p) if np.isfinite(stats.intensity).any() else None
    bright = _bright_cells(sub, centers, p, noise, road=road)
    vegetation = _bright_cells(sub, centers, _vegetation_params(p), noise, road=road)
    labels = scan(sub, np.ones(1, bool), bright, vegetation)[0].reshape(n_rows, 2, K)
    # The half-cells: sidewalk where the rescan says so and the half is paving of a two-surface cell.
    ok = np.zeros(target.shape + (2,), bool)
    ok.reshape(-1, 2)[t_cells] = paving
    ok = ok.reshape(-1, K, 2)[np.flatnonzero(rows)].transpose(0, 2, 1)  # (rows, half, strip)
    walk = ((labels == _WALK) & sub.valid.reshape(n_rows, 2, K) & ok).reshape(-1)
    hit = np.zeros(s.shape, bool)
    hit[pts] = walk[sub_cell]
    return hit if hit.any() else None


def _paving_halves(level, rough, valid, inliers, p: RoadParams) -> np.ndarray:
    """Per cell (rows) and half (columns), whether the half is paving of a cell that holds two surfaces
    one after the other: the half's spread under ``PAVING_SPREAD`` of the roughness threshold over at
    least twice ``min_strip_points`` inliers (a spread from a handful of points says little), and the
    other half's level more than ``SURFACES_APART`` steps off or that half rough beyond twice the
    threshold (terrain rough all over, a lawn, gives halves both rougher than paving at one level)."""
    with np.errstate(invalid="ignore"):
        apart = valid.all(axis=1)[:, None] & ((np.abs(level - level[:, ::-1]) > SURFACES_APART * p.min_step)
                                              | (rough[:, ::-1] > 2.0 * p.roughness_threshold))
    return (rough <= PAVING_SPREAD * p.roughness_threshold) & apart & (inliers >= 2 * p.min_strip_points)


def _scan_with_normals(stats, side_ok, bright, vegetation, centers, min_step, max_curb, rough_thr, theta, persist,
                       window, max_slope, max_gap, ramp_strips, material_change, off_crown=False):
    """:func:`curbside.roads.strips.scan_all` on the cells of ``stats`` (made with lazy normals).

    The walk reads a strip's normal angle only for a rise between half a step and a step, so the
    normals (an eigen-decomposition per cell) are computed only for the cells some walk asks about,
    and the walks that asked are redone until none asks for one not computed: the angles read are
    those of all normals computed at once (adjacent_angles on the same array), so are the labels.
    """
    from .strips import adjacent_angles, scan_all, settle_normals

    def scan(side_ok, valid, level, rough, angle, bright, intensity, vegetation, need):
        return scan_all(side_ok, valid, level, rough, angle, centers, min_step, max_curb, rough_thr, theta, persist,
                        window, max_slope, max_gap, bright, ramp_strips, intensity, material_change, vegetation, off_crown,
                        need)

    settled = ~stats.plane  # no plane: the normal stays NaN (the angle 0)
    out = rows = None
    while True:
        known = settled.copy()
        known[..., 1:] &= settled[..., :-1]  # a strip's angle is to the strip inward of it
        known[..., 0] = True
        angle = np.where(known, np.nan_to_num(adjacent_angles(stats.normal), nan=0.0), np.nan)
        grids = (stats.valid, stats.level, stats.rough, angle, bright, stats.intensity, vegetation)
        need = np.zeros(known.shape, bool)
        if rows is None:
            out = scan(side_ok, *grids, need)
        else:
            # A walk depends on its own (side, segment) only: redo just those that asked, as one side
            # of as many segments.
            sel = np.nonzero(rows)
            part_need = np.zeros((1, sel[0].size, known.shape[-1]), bool)
            part = scan(np.ones(1, bool), *[g[sel][None] for g in grids], part_need)
            for whole, new in zip(out, part):
                whole[sel] = new[0]
            need[sel] = part_need[0]
        if not need.any():
            return out
        rows = need.any(axis=-1)
        ask = need.copy()
        ask[..., :-1] |= need[..., 1:]
        ask &= ~settled
        settle_normals(stats, np.flatnonzero(ask))
        settled |= ask


@lru_cache(maxsize=8)
def _vegetation_params(p: RoadParams) -> RoadParams:
    """``p`` with twice the road intensity ratio, made once per parameter set (``replace`` validates
    every field again, a measurable cost at several splits a frame)."""
    return replace(p, road_intensity_ratio=2.0 * p.road_intensity_ratio)


def _own_curbs(raw: np.ndarray, line: np.ndarray, present: np.ndarray, tolerance: float = CURB_TOLERANCE) -> np.ndarray:
    """Per segment, the curb a ride's fusion takes: the segment's own where a neighbouring segment's
    own agrees with it (within ``tolerance``), else the frame's regularised line. The line's fit
    smooths over a narrowing the frame sees in only two or three segments ahead, where the fusion
    over many frames needs the segments' own curbs; a lone outlier keeps the line's."""
    with np.errstate(invalid="ignore"):
        prev = np.abs(raw - np.r_[np.nan, raw[:-1]]) <= tolerance
        nxt = np.abs(raw - np.r_[raw[1:], np.nan]) <= tolerance
    return np.where(np.isfinite(raw) & present & (prev | nxt), raw, line)


def _ended_in_gap(strip_labels: np.ndarray, valid: np.ndarray, seen: np.ndarray, max_gap: int) -> np.ndarray:
    """(side, segment) whose road ended at other ground seen only after more than ``max_gap`` unseen
    strips: the ring gaps of a far side hide whatever lies there (often the curb and the sidewalk),
    so the segment cannot tell "no sidewalk" and its presence is unknown."""
    out = np.zeros(seen.shape, bool)
    K = strip_labels.shape[-1]
    idx = np.arange(K)
    for side, g in zip(*np.nonzero(seen & ~(strip_labels == _WALK).any(axis=-1))):
        row, ok = strip_labels[side, g], valid[side, g]
        other = np.flatnonzero(ok & (row == _OTHER))
        if other.size == 0:
            continue
        before = idx[ok & (idx < other[0])]
        out[side, g] = before.size > 0 and other[0] - before[-1] - 1 > max_gap
    return out


def _hidden_edge(strip_labels: np.ndarray, seen: np.ndarray, end_kind: np.ndarray, road_end: np.ndarray,
                 p: RoadParams) -> np.ndarray:
    """(side, segment) seen without a sidewalk whose road edge was never seen: the road ended at
    something taller than a curb (a parked or passing car, a wall: a sidewalk may lie behind it), or
    the data ran out while still on the road short of ``open_road`` metres. Their presence is unknown,
    not "none"; neighbouring segments and frames decide."""
    from .strips import END_NONE, END_OBSTACLE

    none = seen & ~(strip_labels == _WALK).any(axis=-1)
    return none & ((end_kind == END_OBSTACLE) | ((end_kind == END_NONE) & (road_end < p.open_road)))


def centers_of(n_strip: int, width: float) -> np.ndarray:
    return (np.arange(n_strip) + 0.5) * width


def _intensity(cloud: Cloud, gidx: np.ndarray) -> np.ndarray | None:
    """Return intensity of the ground points as float (reflectance if the cloud has it), None if absent."""
    for name in ("reflectance", "intensity"):
        v = cloud.get(name)
        if v is not None:
            v = np.asarray(np.asarray(v)[gidx], np.float64)  # the ground's only, then as float
            return v if np.isfinite(v).all() and np.ptp(v) > 0 else None
    return None


def _per_asphalt(intensity: np.ndarray, r: np.ndarray, road: np.ndarray, bin_width: float = 2.0) -> np.ndarray:
    """Intensity as a multiple of the road surface's at the same range.

    Returned energy falls with range and incidence (grazing on flat ground far away), so raw
    intensity mixes material with distance: concrete seen at 7 m and grass at 3 m can return the
    same value. The road near the axis is seen at every range, so its median per range bin is the
    sensor's own fall-off curve; dividing by it leaves the material (asphalt about 1, concrete and
    grass several times brighter) whatever the sensor's gain model. Unchanged where the road is seen
    at too few ranges to draw the curve.
    """
    ok = road & np.isfinite(intensity) & (intensity > 0)
    if ok.sum() < 50:
        return intensity
    from .strips import binned_medians

    b = np.floor(r[ok] / bin_width).astype(np.int64)
    medians = binned_medians(b, np.ascontiguousarray(intensity[ok], np.float64), int(b.max()) + 1, 20)
    seen = np.flatnonzero(np.isfinite(medians))  # range bins of at least 20 road points
    if seen.size < 3 or medians[seen].min() <= 0:
        return intensity
    curve = np.interp(r, (seen + 0.5) * bin_width, medians[seen])
    return intensity / curve


def _intensity_noise(stats) -> float:
    """Typical relative intensity difference between neighbouring strips of the same level (inf if unknown).

    A calibrated sensor gives a few per cent on one surface; an uncalibrated or random channel gives
    tens of per cent, and then intensity cannot show where a material changes.
    """
    from .strips import neighbour_intensity_noise

    q = stats.intensity
    if not np.isfinite(q).any():
        return float("inf")
    K = q.shape[-1]
    pairs, noise = neighbour_intensity_noise(stats.valid.reshape(-1, K), stats.level.reshape(-1, K), q.reshape(-1, K))
    return float("inf") if pairs < 10 else float(noise)


def _road_intensity(stats, centers: np.ndarray, p: RoadParams) -> tuple[int, float]:
    """(cells, median lower-quartile intensity) of the level cells within ``seed_band`` of the axis."""
    from .strips import road_cell_intensity

    K = stats.intensity.shape[-1]
    return road_cell_intensity(stats.valid.reshape(-1, K), stats.level.reshape(-1, K), stats.intensity.reshape(-1, K),
                               centers < p.seed_band, p.min_step)


def _bright_cells(stats, centers: np.ndarray, p: RoadParams, noise: float = 0.0, road=None) -> np.ndarray:
    """Cells whose lower-quartile intensity is well above the road's (asphalt is dark; grass, gravel are not).

    The road's intensity is the median over the level cells within ``seed_band`` of the axis; with no
    intensity, or too few road cells to know it, no cell is bright.
    """
    q = stats.intensity
    out = np.zeros(q.shape, bool)
    if p.road_intensity_ratio <= 0 or not np.isfinite(q).any() or noise > 0.25 * (p.road_intensity_ratio - 1.0):
        return out
    cells, ref = _road_intensity(stats, centers, p) if road is None else road
    if cells < 5:
        return out
    ref = float(ref)
    if ref <= 0:
        return out
    with np.errstate(invalid="ignore"):
        out = stats.valid & (q > p.road_intensity_ratio * ref)
    return out


def _smooth_presence(present: np.ndarray) -> np.ndarray:
    """Flip a lone known segment that disagrees with both known neighbours; fill unknowns from the nearest known."""
    known = np.flatnonzero(np.isfinite(present))
    out = np.zeros(present.shape, bool)
    if known.size == 0:
        return out
    kv = present[known] > 0.5
    if kv.size >= 3:
        flip = (kv[1:-1] != kv[:-2]) & (kv[1:-1] != kv[2:])
        kv[1:-1] = np.where(flip, ~kv[1:-1], kv[1:-1])
    idx = np.arange(present.size)
    right = np.clip(np.searchsorted(known, idx), 0, known.size - 1)
    left = np.clip(right - 1, 0, known.size - 1)
    pick = np.where(np.abs(known[left] - idx) < np.abs(known[right] - idx), left, right)
    out[:] = kv[pick]
    return out


def _consistent_curb_runs(curb: np.ndarray, min_run: int = 3, tolerance: float = CURB_TOLERANCE) -> np.ndarray:
    """Segments whose own curb agrees (within ``tolerance``) with its neighbours' over a run of at least
    ``min_run`` consecutive segments.

    Such a run is a real change of the road's edge (a junction's side road, a widening, a parking
    bay), not a noisy segment: the fitted curb line must not move it. At a junction a straight axis
    runs down one road ahead and into another behind, and the fit follows whichever holds the segments
    nearest the sensor. A kerb that drifts steadily across the axis (a road skewed to it, a taper)
    is a run too: each curb continues the step of the two before it.
    """
    out = np.zeros(curb.size, bool)
    g = 0
    while g < curb.size:
        if not np.isfinite(curb[g]):
            g += 1
            continue
        end = g + 1
        while end < curb.size and np.isfinite(curb[end]):
            step = abs(curb[end] - curb[end - 1]) < tolerance
            # A drift's three curbs: the two before this one, or (its first step) this one's two neighbours.
            lo = end - 2 if end - g >= 2 else end - 1
            hi = lo + 2
            drift = hi < curb.size and np.isfinite(curb[hi]) and abs(curb[hi] - 2.0 * curb[lo + 1] + curb[lo]) < 0.5 * tolerance
            if not (step or drift):
                break
            end += 1
        if end - g >= min_run:
            out[g:end] = True
        g = end
    return out


def _side_road_curbs(curb: np.ndarray, fitted: np.ndarray, replace: np.ndarray,
                     tolerance: float = CURB_TOLERANCE) -> np.ndarray:
    """A side road's curbs: the ``replace`` segments take the fitted line, except that one whose own
    curb lies outside the line keeps it up to ``tolerance`` beyond the line (the line moves it in to
    the edge of its tolerance, not onto the line).

    A side road's mouth flares where it meets the main road, so the segment next to the junction
    finds its curb outside a line through the segments farther along; and the line itself, fitted
    through few segments, moves by a metre there with whether a segment near the sensor found its
    curb (a few points less, SemanticKITTI). Cutting the mouth to the line lost its road; keeping the
    own curb outright kept road too far out where a segment found its curb beyond the sidewalk."""
    out = curb.copy()
    with np.errstate(invalid="ignore"):
        outside = replace & np.isfinite(curb) & (curb > fitted)
    out[replace] = fitted[replace]
    out[outside] = np.minimum(curb[outside], fitted[outside] + tolerance)
    return out


def _curve_along(curve: np.ndarray, centers: np.ndarray, curb: np.ndarray, present: np.ndarray) -> np.ndarray:
    """The fitted curb line at each segment, held at its end value beyond the segments that support it
    (own curbs within the fit's last tolerance).

    Where no segment saw the kerb (behind a junction's mouth) the line says nothing: a slope or a
    bend extrapolated there swings by metres with which segments the fit kept (SemanticKITTI
    00/000000's left behind the sensor: 6.6 m raw, 1.6 m with its coordinates rounded to 1 mm)."""
    fitted = np.polyval(curve, centers)
    with np.errstate(invalid="ignore"):
        support = np.isfinite(curb) & present & (np.abs(curb - fitted) < 0.3 + 0.02 * np.abs(centers))
    if not support.any():
        return fitted
    return np.polyval(curve, np.clip(centers, centers[support].min(), centers[support].max()))


def _fit_curb_curve(centers: np.ndarray, curb: np.ndarray, present: np.ndarray, follows_road: bool = False,
                    confirmed_core: bool = True):
    """Robust polynomial d(s) through the segments' curb offsets.

    Grown from the segments nearest the sensor (densest data): a line through those, then every
    segment near that line, then a quadratic where the data span enough of the road to bend.

    The core's median is over those of the nearest segments whose curb a run of neighbours confirms
    (:func:`_consistent_curb_runs`), where there are any: at a junction the segments next to the
    sensor see the side road's mouth, each its own corner of it, and a median over them is a vote
    that one segment's scan (a millimetre of rounding, a few points less) decides. A kerb runs along
    the road, so it is seen by consecutive segments that agree; a mouth's corners are not.
    ``confirmed_core`` False (a side road's split) keeps the plain median: a side road's lines,
    fitted through few segments beside a flaring mouth (:func:`_side_road_curbs`), were not what
    moved here, and confirming their cores moved them (SemanticKITTI 00/000000 road IoU 0.906 to 0.900).
    """
    ok = np.isfinite(curb) & present
    if ok.sum() == 0:
        return None
    x, y = centers[ok], curb[ok]
    confirmed = _consistent_curb_runs(np.where(present, curb, np.nan))[ok] if confirmed_core else np.zeros(x.size, bool)
    order = np.argsort(np.abs(x))
    core = order[: max(3, min(5, x.size))]
    med = np.median(y[core[confirmed[core]]] if confirmed[core].any() else y[core])
    core = core[np.abs(y[core] - med) < 0.4]
    if core.size == 0:
        return None
    coef = np.polyfit(x[core], y[core], 1) if core.size >= 3 and np.ptp(x[core]) > 5 else np.array([med])
    keep = np.zeros(x.size, bool)
    for _ in range(3):
        r = np.abs(y - np.polyval(coef, x))
        # A bend lets the curb drift from a straight axis far from the sensor; along the trajectory
        # (curvilinear coordinates) it stays put, and a far outlier must not bend the fit.
        new = r < (0.15 + 0.005 * np.abs(x) if follows_road else 0.3 + 0.02 * np.abs(x))
        if new.sum() == 0 or (new == keep).all():
            break
        keep = new
        deg = 2 if keep.sum() >= 5 and np.ptp(x[keep]) > 20 and not follows_road else (1 if keep.sum() >= 3 and np.ptp(x[keep]) > 5 else 0)
        coef = np.polyfit(x[keep], y[keep], deg)
    return coef


def _outer_edges(strip_labels: np.ndarray, centers: np.ndarray, width: float) -> np.ndarray:
    """Lateral outer edge of the sidewalk per segment (NaN where none), over the last axis of the labels."""
    walk = strip_labels == _WALK
    last = walk.shape[-1] - 1 - np.argmax(walk[..., ::-1], axis=-1)
    return np.where(walk.any(axis=-1), centers[last] + 0.5 * width, np.nan)


def _material_refs(stats, strip_labels, curb_k, seen, centers, p: RoadParams, noise: float, road_median: float):
    """(asphalt, paving) intensity of this frame, or None where intensity cannot tell them apart.

    Asphalt: the level cells near the axis; paving: the sidewalk cells just behind a curb found by
    its height step (lower-quartile intensities; a "curb" found where the surface turned bright may
    be a grass verge rising from the road, so it cannot say what paving looks like). Both must be
    known and the paving clearly brighter than the road (``road_intensity_ratio``), else intensity
    is noise or uncalibrated and is not used. So is an intensity whose road cells' lower quartile is
    under half the road's median point intensity (``road_median``): one surface then spreads over
    more than the factor between materials (a 64-beam scanner's lasers differ in gain).
    """
    q = stats.intensity
    if p.road_intensity_ratio <= 0 or not np.isfinite(q).any() or noise > INTENSITY_NOISE_MAX:
        return None
    cells, road = _road_intensity(stats, centers, p)
    if cells < 5:
        return None
    road = float(road)
    if not road >= 0.5 * road_median:
        return None
    K = strip_labels.shape[-1]
    k = np.arange(K)[None, None, :]
    ck = curb_k[..., None]
    behind = seen[..., None] & (ck >= 0) & (k > ck) & (k <= ck + 4) & (strip_labels == _WALK) & stats.valid & np.isfinite(q)
    if behind.sum() < 3:
        return None
    walk = float(np.median(q[behind]))
    if road <= 0 or walk < p.road_intensity_ratio * road:
        return None
    return road, walk


def _asphalt_walks_are_road(strip_labels: np.ndarray, stats, curb_k: np.ndarray, dark: float):
    """Where this frame's paving is clearly brighter than its asphalt, a "sidewalk" run whose cells are
    as dark as the asphalt is the road itself, raised only against a surface fit that a crowned or
    banked road leaves behind. Returns (labels, curb_k)."""
    from .strips import dark_walks_to_road

    return dark_walks_to_road(strip_labels, stats.valid, stats.intensity, curb_k, dark, _WALK, _ROAD)


def _end_walk_at(strip_labels: np.ndarray, grass: np.ndarray, valid: np.ndarray, curb_k: np.ndarray):
    """Per (side, segment), a sidewalk run ends (other ground) at its first grass-bright strip that the
    next valid strip confirms; the curb strip itself is skipped (curbstone is bright).

    A run with grass right behind its curb and no paving between them was never a sidewalk: a grass
    verge rising from the road edge looks like a ramp up to one. Its curb strip goes too, and its
    curb is dropped.
    Returns (labels, curb_k).
    """
    from .strips import end_walks_at_grass

    return end_walks_at_grass(strip_labels, grass, valid, curb_k, _WALK, _OTHER)


def _label_points(s, d, h, side_of, seg, strip, inside, strip_labels, curb_line, present_line,
                  road_ref, walk_level, p: RoadParams, intensity=None, materials=None, behind=None,
                  frac=None, cells=None, curb_line_fit=None, walk_points=None) -> np.ndarray:
    """Per-point classes from the strip labels, with each segment's curb replaced by the regularised
    line (:func:`curbside.roads.strips.label_points` has the rules); ``cells``: the cells' statistics
    (valid, level, rough), for the paving under rough sidewalk cells; ``walk_points`` (bool per point):
    other ground that is sidewalk where not road (:func:`_half_segment_walk`)."""
    from .strips import label_points

    n_seg, K = strip_labels.shape[1:]
    # Each point inside reads its (side, segment)'s values through one flat index.
    at_seg = np.where(inside, side_of * n_seg + seg, -1)
    # Empty cells take the label of the nearest labelled strip outward-first in their segment.
    cell_of = np.where(inside, at_seg * K + strip, 0)  # each point's flat cell (0 outside: masked by at_seg)
    lab = _fill_empty(strip_labels).reshape(-1)[cell_of]
    # A rough cell a sidewalk run kept (a hedge's base, a cell shared with the road or a parking bay):
    # its points sidewalk only at the level of the run's smooth paving beside it.
    walk_surface = np.empty(0)
    smooth_cell = np.empty(0, np.bool_)
    if cells is not None:
        from .strips import rough_walk_surface

        surface = rough_walk_surface(strip_labels, cells.valid, cells.level, cells.rough, p.roughness_threshold, _WALK)
        walk_surface = np.where(inside, surface.reshape(-1)[cell_of], np.nan)
        smooth_cell = inside & (cells.rough.reshape(-1)[cell_of] <= p.roughness_threshold)
    # A segment that the regularised curb line says has a sidewalk but whose own scan found none
    # because it never saw its road reach the kerb (the sensor's blind circle hides the road there,
    # so the scan starts on the paving): ground behind the curb at its neighbours' sidewalk level,
    # out to their outer edge, is sidewalk. It must stand above the middle of their kerb, and a
    # segment whose road runs on past the curb line (a side road) keeps its own labels.
    nb_walk, nb_road, nb_outer = _neighbour_walk(strip_labels, walk_level, road_ref, curb_line, p.strip_width)
    use_int = intensity is not None and materials is not None
    # Per point, the material decides where geometry cannot: dark asphalt at road level is road
    # (a junction mouth, a side street beyond a rough corner cell), grass-bright paving is grass.
    asphalt, paving = materials if use_int else (np.nan, np.nan)

    def flat(grid, dtype=np.float64):
        return np.ascontiguousarray(grid, dtype).reshape(-1)

    out, n_behind, n_bright = label_points(
        np.abs(np.asarray(d, np.float64)), np.ascontiguousarray(h, np.float64), at_seg, lab, flat(curb_line),
        flat(present_line, bool), flat(nb_walk), flat(nb_road), flat(nb_outer), flat(road_ref), flat(walk_level),
        p.min_step, p.max_curb_height, p.curb_face_tolerance, p.obstacle_height,
        np.ascontiguousarray(intensity, np.float64) if use_int else np.empty(0),
        p.road_intensity_ratio * asphalt, paving * (1.0 + p.grass_contrast), p.grass_contrast > 0,
        np.full((strip_labels.shape[0] * n_seg, 4), np.nan) if behind is None
        else np.ascontiguousarray(behind, np.float64).reshape(-1, 4),
        np.empty(0) if frac is None else np.ascontiguousarray(frac, np.float64), n_seg, CURB_TOLERANCE,
        np.ascontiguousarray(walk_surface, np.float64),
        np.full((strip_labels.shape[0] * n_seg, 2), np.nan) if curb_line_fit is None
        else np.ascontiguousarray(curb_line_fit, np.float64).reshape(-1, 2), OBLIQUE_SLOPE, smooth_cell,
        np.empty(0, np.bool_) if walk_points is None else walk_points)
    if use_int:
        log.debug("per-point grass rule %s (%.2f of the paving grass-bright)",
                  "on" if n_behind < 20 or n_bright / n_behind < 0.1 else "off", n_bright / max(n_behind, 1))
    return out


def _neighbour_walk(strip_labels: np.ndarray, walk_level: np.ndarray, road_ref: np.ndarray, curb_line: np.ndarray,
                    width: float, reach: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per (side, segment) without a sidewalk strip of its own and whose first road run (from the
    axis, over unseen strips) stops short of its curb line: the median sidewalk and road levels and
    the largest outer edge of the segments within ``reach`` that found a sidewalk behind a curb (NaN
    where none did, and for every other segment)."""
    from .strips import neighbour_medians

    K = strip_labels.shape[-1]
    has_walk = (strip_labels == _WALK).any(axis=-1)
    labelled = strip_labels != _EMPTY
    first = np.take_along_axis(strip_labels, np.argmax(labelled, axis=-1)[..., None], axis=-1)[..., 0]
    other = labelled & (strip_labels != _ROAD)
    run_end = np.where(other.any(axis=-1), np.argmax(other, axis=-1), K) * width
    # A road seen running on past the curb line: the line is wrong here (a side road, a mouth).
    with np.errstate(invalid="ignore"):
        mouth = labelled.any(axis=-1) & (first == _ROAD) & (run_end > curb_line + width)
    skip = has_walk | (np.isfinite(curb_line) & mouth)
    has = has_walk & np.isfinite(walk_level) & np.isfinite(road_ref)
    outer = _outer_edges(strip_labels, centers_of(K, width), width)
    return neighbour_medians(has, skip, np.ascontiguousarray(walk_level, np.float64),
                             np.ascontiguousarray(road_ref, np.float64), outer, reach)


def _fill_empty(strip_labels: np.ndarray) -> np.ndarray:
    """Empty strips take the label of the nearest labelled strip inward (then outward) in their segment."""
    from .strips import fill_empty_inward

    K = strip_labels.shape[-1]
    return fill_empty_inward(np.ascontiguousarray(strip_labels).reshape(-1, K)).reshape(strip_labels.shape)
