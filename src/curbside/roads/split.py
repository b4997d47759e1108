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

The split is a pipeline of steps over one frame's grid (:class:`FrameGrid`): the road surface
(:mod:`curbside.roads.surface`) -> cell statistics -> the lateral scan (:func:`curbside.roads.strips.scan_all`)
-> materials -> curb regularisation -> point labels -> a :class:`FrameSplit`. :func:`split_main_axis`
and :func:`split_side_road` (a junction's candidate side road) are built from the same steps.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from functools import partial
from typing import NamedTuple

import numpy as np

from .. import classes
from ..cloud import Cloud
from ..crs import require_projected
from ..errors import DataError
from .branches import side_roads
from .curbs import (CURB_TOLERANCE, consistent_curb_runs, curve_along, fit_curb_curve, own_curbs, side_road_curbs,
                    smooth_presence)
from .materials import (INTENSITY_NOISE_MAX, bright_cells, intensity_noise, intensity_per_asphalt, material_refs,
                        point_intensity, road_intensity)
from .params import BranchParams, RoadParams, SplitParams
from .strips import (CellStats, LateralScan, PointRules, RoadEnd, ScanCells, ScanSettings, StripLabel,
                     adjacent_angles, cell_statistics, curb_lines, dark_walks_to_road, end_walks_at_grass,
                     fill_empty_inward, label_points, neighbour_medians, point_inputs, project_to_polyline,
                     refine_curbs, rough_after_walk, rough_walk_surface, scan_all, segment_levels, settle_normals,
                     walk_behind_obstacles, walk_extents)
from .surface import crown_fall, fit_road_surface, surface_design, surface_height  # noqa: F401 (surface_design: re-exported)

log = logging.getLogger(__name__)

SIDES = ("left", "right")
# The ground family this split writes (it resets those codes off the ground), by uint8 class code.
_IS_GROUND_FAMILY = np.isin(np.arange(256), classes.SPLIT_GROUND_FAMILY)
# Vegetation: twice as bright again as road_intensity_ratio (grass is some five times as bright as
# asphalt in the near infrared, paving two to three times).
VEGETATION_RATIO = 2.0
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


@dataclass(frozen=True)
class FrameSplit:
    """Result of :func:`split_frame` (immutable: derive a changed one with ``dataclasses.replace``)."""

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
    segment_end_kind: dict[str, np.ndarray] = field(default_factory=dict)  # why that road ended (strips.RoadEnd)
    strip_angles: dict[str, np.ndarray] = field(default_factory=dict)  # the paper's adjacent-normal angles, rad
    branches: tuple[float, ...] = ()  # side-road axis directions found (rad, sensor frame)

    def apply(self, cloud: Cloud) -> Cloud:
        """A copy of ``cloud`` with the new classification.

        Parameters
        ----------
        cloud : Cloud
            The frame split.

        Returns
        -------
        Cloud
        """
        out = cloud.copy()
        out["classification"] = self.classification
        out.meta["classes_by"] = "curbside"  # the written file names the classes as curbside does
        return out


@dataclass(frozen=True)
class SideRoadSplit:
    """What the junction search (:mod:`curbside.roads.branches`) reads of a candidate side road's split."""

    status: str
    classification: np.ndarray
    s: np.ndarray | None = None
    d: np.ndarray | None = None
    axis_direction: np.ndarray | None = None
    segment_curb: dict[str, np.ndarray] = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------
# road axis and coordinates


def pca_axis(xy: np.ndarray) -> np.ndarray:
    """Main direction (unit 2-vector) of the points, oriented along +x of the sensor.

    Parameters
    ----------
    xy : (N, 2) array
        Plan points, sensor frame.

    Returns
    -------
    (2,) array
    """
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

    Parameters
    ----------
    xy : (N, 2) array
        Plan points.
    axis : (2,) array or (M, 2 or 3) array
        A direction or a polyline.

    Returns
    -------
    s, d : (N,) arrays
    origin : (2,) array
    direction : (2,) array
    """
    axis = np.asarray(axis, dtype=np.float64)
    if axis.ndim == 1:
        t = axis[:2] / np.linalg.norm(axis[:2])
        s = xy @ t
        d = t[0] * xy[:, 1] - t[1] * xy[:, 0]
        return s, d, np.zeros(2), t
    line = _densify(axis[:, :2], 0.5)
    s, d, k0 = project_to_polyline(np.ascontiguousarray(xy, np.float64), line)
    s0, d0, n0 = project_to_polyline(np.zeros((1, 2)), line)
    seg = np.diff(line, axis=0)
    t0 = seg[min(int(n0[0]), len(seg) - 1)]
    return s - s0[0], d - d0[0], line[int(n0[0])], t0 / np.linalg.norm(t0)


def _densify(line: np.ndarray, step: float) -> np.ndarray:
    """The polyline resampled every ``step`` along it (duplicate vertices dropped)."""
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



# ---------------------------------------------------------------------------------------------
# the frame's input


def _check_inputs(cloud: Cloud, ground_mask) -> np.ndarray:
    """The ground mask as bool, after checking the cloud (finite, projected) and the mask's shape and values."""
    if not isinstance(cloud, Cloud):
        raise DataError(f"split_frame needs a curbside Cloud; got {type(cloud).__name__}")
    cloud.check_finite("road split input")
    require_projected(cloud, "the road split")  # strips, steps and offsets are in metres
    mask = np.asarray(ground_mask)
    if mask.shape != (len(cloud),):
        raise DataError(f"ground mask has shape {mask.shape} for a cloud of {len(cloud)} points; pass one boolean per point")
    if mask.dtype != bool:
        if not np.isin(mask, (0, 1)).all():
            raise DataError("ground mask must be boolean (or 0/1); got other values")
        mask = mask.astype(bool)
    return mask


@dataclass(frozen=True)
class FrameInput:
    """What every split of one frame shares (the main axis and each side road's): inputs checked, the
    ground picked and its intensity read once per frame, not once per axis."""

    ground: np.ndarray  # (N,) bool
    labels: np.ndarray  # (N,) uint8 classes before the split (copied by each split)
    gidx: np.ndarray
    xyz: np.ndarray  # ground points
    intensity: np.ndarray | None  # ground points' raw intensity (None if absent)
    range_xy: np.ndarray  # ground points' horizontal distance from the sensor
    ground_above_sensor: bool = False  # the ground near the origin is above it: no street to split


def frame_input(cloud: Cloud, ground_mask) -> FrameInput:
    """What every split of the frame shares, made once (checked inputs, the ground, its intensity).

    Parameters
    ----------
    cloud : Cloud
        The frame, sensor at the origin.
    ground_mask : (N,) bool array
        Its ground points.

    Returns
    -------
    FrameInput
    """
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
    return FrameInput(ground, _base_classes(cloud, ground), gidx, xyz, point_intensity(cloud, gidx) if gidx.size else None,
                       range_xy, above)


def _base_classes(cloud: Cloud, ground: np.ndarray) -> np.ndarray:
    """Non-ground points keep their class; this stage owns the ground family, so those reset."""
    cls = cloud.get("classification")
    out = np.full(len(cloud), classes.UNCLASSIFIED, np.uint8) if cls is None else np.asarray(cls, np.uint8).copy()
    out[_IS_GROUND_FAMILY[out] & ~ground] = classes.UNCLASSIFIED
    out[out == 0] = classes.UNCLASSIFIED  # LAS "never classified", as the ground stage writes it
    out[ground] = classes.GROUND
    return out


def split_frame(cloud: Cloud, ground_mask, params: SplitParams | RoadParams = SplitParams(), axis=None,
                branch: BranchParams | None = None) -> FrameSplit:
    """Split one frame's ground into road, sidewalk, curb and other ground; per side, the curb.

    Parameters
    ----------
    cloud : Cloud
        In the sensor frame (x forward, y left, z up) or any frame where the sensor sits at the origin.
    ground_mask : array of bool, (N,)
        Its ground points (e.g. ``classify_ground(cloud).mask``).
    params : SplitParams or RoadParams
        The split's parameters; of a :class:`~curbside.roads.params.RoadParams`, its ``split`` part
        (and its ``branch`` part where ``branch`` is None).
    axis : None, (2,) or (M, 2|3) array
        None (PCA of the ground, the paper), a direction 2-vector, or a polyline of the trajectory
        near this frame in the same coordinates.
    branch : BranchParams or None
        The junction search (default :class:`~curbside.roads.params.BranchParams`).

    Returns
    -------
    FrameSplit
        With ``axis`` None the frame may be a junction, where one axis leaves the side roads as other
        ground; then the side roads are searched (:func:`curbside.roads.branches.side_roads`) and
        relabel that ground. The sides, curbs and segments reported stay those of the main axis.
    """
    if isinstance(params, RoadParams):
        params, branch = params.split, params.branch if branch is None else branch
    branch = BranchParams() if branch is None else branch
    frame = frame_input(cloud, ground_mask)
    main = split_main_axis(frame, params, axis)
    if axis is None and branch.branch_step_deg > 0 and main.status == "ok":
        found = side_roads(cloud, frame.ground, params, branch, main, partial(split_side_road, frame))
        if found is not None:
            main = replace(main, classification=found.classification, branches=found.angles)
    return main


# ---------------------------------------------------------------------------------------------
# the frame's grid


@dataclass(frozen=True)
class FrameGrid:
    """One frame's ground in road coordinates, cut into cells: side (0 left, 1 right) x segment along
    the road (``n_seg`` of ``segment_length``) x strip across it (``n_strip`` of ``strip_width``).

    Per ground point: ``s`` along the road, ``d`` lateral (+ left), ``ad`` = |d|, ``z``, ``side``,
    ``seg``, ``strip``, ``inside`` (within the analysed extent) and ``frac``, its position along its
    segment (-0.5..0.5 from the segment's centre). ``max_gap``, ``window`` and ``ramp_strips`` are
    the scan's lengths in strips (1 m, 2 m, 1.5 m).
    """

    s: np.ndarray
    d: np.ndarray
    ad: np.ndarray
    z: np.ndarray
    side: np.ndarray
    seg: np.ndarray
    strip: np.ndarray
    inside: np.ndarray
    frac: np.ndarray
    origin: np.ndarray
    direction: np.ndarray
    n_seg: int
    n_strip: int
    centers: np.ndarray
    seg_centers: np.ndarray
    side_status: tuple[str, str]
    follows_road: bool  # the axis is the trajectory (curvilinear coordinates)
    max_gap: int
    window: int
    ramp_strips: int

    @property
    def points(self) -> GridPoints:
        """Where each ground point lies in the grid."""
        return GridPoints(self.ad, self.side, self.seg, self.strip, self.inside, self.frac)

    @property
    def side_ok(self) -> np.ndarray:
        """Per side, whether it holds enough ground to be split."""
        return np.array([st == "ok" for st in self.side_status])

    @property
    def shape(self) -> tuple[int, int, int]:
        """The cell grid's shape (sides, segments, strips)."""
        return (2, self.n_seg, self.n_strip)


class GridPoints(NamedTuple):
    """Where each ground point lies in a frame's grid (:class:`FrameGrid`): ``ad`` its lateral distance
    from the axis, ``side`` (0 left, 1 right), ``seg``, ``strip``, ``inside`` the analysed extent, and
    ``frac`` its position along its segment (-0.5..0.5; None: read each segment's curb at its centre)."""

    ad: np.ndarray
    side: np.ndarray
    seg: np.ndarray
    strip: np.ndarray
    inside: np.ndarray
    frac: np.ndarray | None = None


class SegmentLines(NamedTuple):
    """Per (side, segment) what the point labels read: the regularised curb line (NaN = none), whether
    the segment has a sidewalk, and its road reference and sidewalk level (NaN = unknown)."""

    curb: np.ndarray
    present: np.ndarray
    road_ref: np.ndarray
    walk_level: np.ndarray


class _Unsplit(NamedTuple):
    """Why a frame is not split: its status (and each side's, where they differ)."""
    status: str
    side_status: tuple[str, str] | None = None


def _frame_grid(frame: FrameInput, p: SplitParams, axis) -> FrameGrid | _Unsplit:
    """The frame's ground in road coordinates along ``axis`` (PCA of the ground within ``max_along``
    when None), or why the frame cannot be split."""
    if frame.gidx.size == 0:
        return _Unsplit("no_ground")
    if frame.gidx.size < p.min_points:
        return _Unsplit("too_few_points")
    xyz = frame.xyz
    if frame.ground_above_sensor:
        return _Unsplit("no_ground")
    if axis is None:
        near = np.sqrt(xyz[:, 0] * xyz[:, 0] + xyz[:, 1] * xyz[:, 1]) < p.max_along  # np.linalg.norm's sum, cheaper
        axis = pca_axis(np.compress(near, xyz[:, :2], axis=0) if near.sum() >= 2 else xyz[:, :2])  # = xyz[near, :2]
    s, d, origin, direction = road_coordinates(xyz[:, :2], axis)
    ad = np.abs(d)
    inside = (np.abs(s) < p.max_along) & (ad < p.max_lateral)
    side = np.where(d >= 0, 0, 1)
    n_side = np.array([np.sum(inside & (side == 0)), np.sum(inside & (side == 1))])
    # A side that holds a sliver of the frame's ground (the scan cut, occluded, or the axis tilted
    # toward a one-sided cloud) cannot show a road and what lies beyond it.
    few = n_side < max(p.min_points, ONE_SIDED_FRACTION * n_side.sum())
    side_status = tuple("ok" if not few[i] else ("no_points" if n_side[i] == 0 else "too_few_points") for i in range(2))
    if all(v != "ok" for v in side_status):
        return _Unsplit("too_few_points", side_status)
    n_strip = int(np.ceil(p.max_lateral / p.strip_width))
    n_seg = int(np.ceil(2 * p.max_along / p.segment_length))
    seg = np.clip(((s + p.max_along) / p.segment_length).astype(np.int64), 0, n_seg - 1)
    return FrameGrid(
        s=s, d=d, ad=ad, z=xyz[:, 2], side=side, seg=seg,
        strip=np.minimum((ad / p.strip_width).astype(np.int64), n_strip - 1), inside=inside,
        frac=(s + p.max_along) / p.segment_length - seg - 0.5, origin=origin, direction=direction,
        n_seg=n_seg, n_strip=n_strip, centers=centers_of(n_strip, p.strip_width),
        seg_centers=-p.max_along + (np.arange(n_seg) + 0.5) * p.segment_length, side_status=side_status,
        follows_road=np.ndim(axis) == 2, max_gap=max(int(round(1.0 / p.strip_width)), 1),
        window=max(int(round(2.0 / p.strip_width)), 3), ramp_strips=max(int(round(1.5 / p.strip_width)), 1))


def _unsplit(frame: FrameInput, n: int, why: _Unsplit) -> FrameSplit:
    """The split of a frame that cannot be split: the input's classes, NaN coordinates."""
    sides = {sd: SideResult(sd, (why.side_status and why.side_status[i]) or why.status) for i, sd in enumerate(SIDES)}
    nan_n = np.full(n, np.nan)
    return FrameSplit(frame.labels.copy(), why.status, sides, nan_n, nan_n.copy(), np.zeros(2), np.array([1.0, 0.0]))


def _point_coordinates(frame: FrameInput, grid: FrameGrid, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(s, d) of every input point (NaN off the ground)."""
    s_all = np.full(n, np.nan)
    d_all = np.full(n, np.nan)
    s_all[frame.gidx] = grid.s
    d_all[frame.gidx] = grid.d
    return s_all, d_all


# ---------------------------------------------------------------------------------------------
# the pipeline: surface -> cell statistics -> lateral scan -> materials -> curbs -> point labels


class _Labelled(NamedTuple):
    """What both splits make of a frame once its heights are known (:func:`_scan_and_label`)."""

    scan: LateralScan
    segs: SegmentCurbs
    lines: CurbLines
    labels: np.ndarray  # the ground points' classes
    classification: np.ndarray  # the frame's, its ground points relabelled


def _scan_and_label(frame: FrameInput, grid: FrameGrid, h: np.ndarray, inten, road_median: float, p: SplitParams, *,
                    off_crown: bool, confirmed_core: bool, onto_line) -> _Labelled:
    """The steps both splits take on the heights ``h``: cell statistics, the lateral scan with its
    materials, the segments' curbs, their curves along the road and the point labels.

    Parameters
    ----------
    frame : FrameInput
    grid : FrameGrid
    h, inten : arrays (grid points,)
        Heights above the road surface, and intensity (None: none).
    road_median : float
        The road's median intensity (:func:`_surface_heights`).
    p : SplitParams
    off_crown : bool
        The lateral scan's rules for an axis off the road's crown (a side road's).
    confirmed_core, onto_line
        How the curbs are regularised (:func:`_regularised_curbs`).

    Returns
    -------
    _Labelled
    """
    cells = _cell_statistics(grid, h, inten, p)
    settings = _scan_settings(grid, p, cells.material_change, off_crown=off_crown)
    scan, materials = _with_materials(cells, _lateral_scan(cells, grid, settings), grid, p, road_median)
    segs = _segment_curbs(cells, scan, grid, p)
    lines = _regularised_curbs(grid, segs, confirmed_core=confirmed_core, onto_line=onto_line)
    labels = _point_labels(grid, h, inten, cells, scan, segs, lines, materials, p, settings)
    classification = frame.labels.copy()
    classification[frame.gidx] = labels
    return _Labelled(scan, segs, lines, labels, classification)


def split_main_axis(frame: FrameInput, p: SplitParams, axis) -> FrameSplit:
    """The split along the frame's main axis (``axis`` as :func:`split_frame` takes it).

    Parameters
    ----------
    frame : FrameInput
        From :func:`frame_input`.
    p : SplitParams
        The split's parameters.
    axis : (2,) array, (M, 2 or 3) array or None
        As :func:`split_frame`'s.

    Returns
    -------
    FrameSplit
    """
    n = len(frame.labels)
    grid = _frame_grid(frame, p, axis)
    if isinstance(grid, _Unsplit):
        return _unsplit(frame, n, grid)
    h, inten, road_median = _surface_heights(frame, grid, p)
    pooled, pooled_cell = _pooled_profile(grid, h, inten, p, with_normals=True)
    h, hinged = _without_crown_fall(grid, h, pooled, p)
    angles = _paper_angles(grid, h, pooled, pooled_cell, hinged, p)
    scan, segs, lines, labels, classification = _scan_and_label(
        frame, grid, h, inten, road_median, p, off_crown=False, confirmed_core=True, onto_line=_onto_line)
    s_all, d_all = _point_coordinates(frame, grid, n)
    walk_extent = walk_extents(grid.s, grid.side * grid.n_seg + grid.seg, grid.inside & (labels == classes.SIDEWALK),
                               2 * grid.n_seg).reshape(2, grid.n_seg, 2)
    sides = {SIDES[i]: _side_result(i, grid, segs, lines, angles[i], labels, p) for i in range(2)}
    return FrameSplit(
        classification, "ok", sides, s_all, d_all, grid.origin, grid.direction, grid.seg_centers,
        segment_curb={SIDES[i]: own_curbs(segs.curb[i], lines.curb[i], lines.present[i]) for i in range(2)},
        segment_outer={SIDES[i]: outer_edges(scan.labels[i], grid.centers, p.strip_width) for i in range(2)},
        segment_present={SIDES[i]: np.maximum(np.nan_to_num(segs.present[i]), lines.present[i]) for i in range(2)},
        segment_observed={SIDES[i]: np.isfinite(segs.present[i]) for i in range(2)},
        segment_walk_extent={SIDES[i]: walk_extent[i] for i in range(2)},
        segment_road_end={SIDES[i]: np.where(scan.road_end[i] >= 0, scan.road_end[i], np.nan) for i in range(2)},
        segment_end_kind={SIDES[i]: scan.end_kind[i] for i in range(2)},
        strip_angles={SIDES[i]: angles[i] for i in range(2)})


def split_side_road(frame: FrameInput, p: SplitParams, direction: np.ndarray) -> SideRoadSplit:
    """A candidate side road's split for the junction search, along ``direction`` through the sensor.

    The same steps as :func:`split_main_axis`, but the axis crosses that road at an angle, so off its
    crown: the lateral scan's ``off_crown`` rules, the crown's fall is not taken out for the paper's
    angles (none are computed), and its curbs keep what lies outside a line fitted through few
    segments (:func:`side_road_curbs`). Only what the search reads is kept.

    Parameters
    ----------
    frame : FrameInput
        From :func:`frame_input`.
    p : SplitParams
        The split's parameters.
    direction : (2,) array
        Unit plan direction of the candidate road.

    Returns
    -------
    SideRoadSplit
    """
    grid = _frame_grid(frame, p, direction)
    if isinstance(grid, _Unsplit):
        return SideRoadSplit(grid.status, frame.labels.copy())
    h, inten, road_median = _surface_heights(frame, grid, p)
    pooled, _ = _pooled_profile(grid, h, inten, p, with_normals=False)
    h, _ = _without_crown_fall(grid, h, pooled, p)
    _, segs, lines, _, classification = _scan_and_label(
        frame, grid, h, inten, road_median, p, off_crown=True, confirmed_core=False, onto_line=side_road_curbs)
    s_all, d_all = _point_coordinates(frame, grid, len(classification))
    return SideRoadSplit("ok", classification, s_all, d_all, grid.direction,
                         {SIDES[i]: own_curbs(segs.curb[i], lines.curb[i], lines.present[i]) for i in range(2)})


# ---- surface


def _surface_heights(frame: FrameInput, grid: FrameGrid, p: SplitParams):
    """(heights above the road surface, intensity per asphalt or None, the road's median intensity)."""
    inside = grid.inside
    coef = fit_road_surface(grid.s[inside], grid.d[inside], grid.z[inside], p.seed_band)
    h = grid.z - surface_height(coef, grid.s, grid.d)
    inten = frame.intensity
    road_median = np.nan  # the road's median point intensity (1 once normalised per range)
    if inten is not None:
        near_road = inside & (grid.ad < p.seed_band) & (np.abs(h) < 0.5 * p.min_step)
        inten = intensity_per_asphalt(inten, frame.range_xy, near_road)
        road_median = float(np.median(inten[near_road])) if near_road.any() else np.nan
    return h, inten, road_median


def _pooled_profile(grid: FrameGrid, h: np.ndarray, inten, p: SplitParams, with_normals: bool):
    """The paper's strips: one lateral profile a side over the frame window (cells (2, 1, n_strip)),
    and each point's pooled cell (-1 outside). ``with_normals``: their PCA normals now (the paper's
    angles), else left lazy."""
    pooled_cell = np.where(grid.inside & (np.abs(grid.s) < p.frame_window), grid.side * grid.n_strip + grid.strip, -1)
    pooled = cell_statistics(pooled_cell, grid.s, grid.ad, h, (2, 1, grid.n_strip), p.outlier_k, p.min_band,
                             p.min_strip_points, p.max_outlier_fraction, min_plane_extent=1.0, intensity=inten,
                             lazy_normals=not with_normals, sort_cells=False)
    return pooled, pooled_cell


def _without_crown_fall(grid: FrameGrid, h: np.ndarray, pooled: CellStats, p: SplitParams):
    """(heights, per side whether changed): the road's own cross-fall beyond its crown taken out.

    The fit's lateral term is the road's slope near the axis; a crowned road falls the other way
    beyond its crown, so the far side's road drifts below the reference until the scan takes it for
    a drop. Per side, the cross-fall of the pooled profile up to its first rise (:func:`crown_fall`)
    comes off the heights; a rise onto grass as bright as vegetation is a verge's terrain, not a kerb.
    """
    grassy = bright_cells(pooled, grid.centers, p, VEGETATION_RATIO * p.road_intensity_ratio, intensity_noise(pooled))
    hinged = np.zeros(2, bool)
    for side in range(2):
        hinge = crown_fall(pooled.level[side, 0], pooled.valid[side, 0], grid.centers, p.seed_band, p.min_step,
                           p.max_cross_slope, grid.max_gap, p.persist_strips, grassy[side, 0])
        if hinge is not None:
            d0, d1, fall = hinge
            on = grid.side == side
            h[on] -= fall * np.clip(np.abs(grid.d[on]) - d0, 0.0, d1 - d0)
            hinged[side] = True
    return h, hinged


def _paper_angles(grid: FrameGrid, h: np.ndarray, pooled: CellStats, pooled_cell: np.ndarray, hinged: np.ndarray,
                  p: SplitParams) -> np.ndarray:
    """The paper's adjacent-normal angles of the pooled strips (2, n_strip), rad, on the heights with
    the crown's fall taken out. A cell's statistics depend on its own points only, so only a side whose
    heights the fall changed needs its cells again (normals do not depend on intensity)."""
    normal = pooled.normal
    if hinged.any():
        again = cell_statistics(np.where(hinged[grid.side], pooled_cell, -1), grid.s, grid.ad, h, (2, 1, grid.n_strip),
                                p.outlier_k, p.min_band, p.min_strip_points, p.max_outlier_fraction, min_plane_extent=1.0,
                                sort_cells=False)
        normal = np.where(hinged[:, None, None, None], again.normal, pooled.normal)
    return adjacent_angles(normal)[:, 0, :]


# ---- cell statistics


class Cells(NamedTuple):
    """The cells' statistics and what intensity says of them."""

    stats: CellStats
    noise: float  # relative intensity scatter between neighbouring strips of one surface (inf: unknown)
    bright: np.ndarray  # brighter than road_intensity_ratio times the road's asphalt
    vegetation: np.ndarray  # brighter still (VEGETATION_RATIO): never turns back into road
    material_change: float  # the scan's material rule, 0 where intensity is too noisy to show one


def _cell_statistics(grid: FrameGrid, h: np.ndarray, inten, p: SplitParams) -> Cells:
    """The cells' statistics on the heights ``h``, with what intensity says of them (:class:`Cells`)."""
    cell = np.where(grid.inside, (grid.side * grid.n_seg + grid.seg) * grid.n_strip + grid.strip, -1)
    stats = cell_statistics(cell, grid.s, grid.ad, h, grid.shape, p.outlier_k, p.min_band,
                            p.min_strip_points, p.max_outlier_fraction, min_plane_extent=1.0, intensity=inten,
                            lazy_normals=True)
    noise = intensity_noise(stats)
    # Intensity whose neighbouring strips of one surface scatter by more than 10 % (uncalibrated,
    # random) cannot show where a material changes.
    return Cells(stats, noise, bright_cells(stats, grid.centers, p, p.road_intensity_ratio, noise),
                 bright_cells(stats, grid.centers, p, VEGETATION_RATIO * p.road_intensity_ratio, noise),
                 p.material_change if noise < INTENSITY_NOISE_MAX else 0.0)


# ---- lateral scan


def _scan_settings(grid: FrameGrid, p: SplitParams, material_change: float, off_crown: bool) -> ScanSettings:
    """The lateral scan's rules from the parameters and the grid (``off_crown``: a side road's axis)."""
    return ScanSettings(min_step=p.min_step, max_curb=p.max_curb_height, rough_thr=p.roughness_threshold,
                        theta=np.deg2rad(p.angle_threshold_deg), persist=p.persist_strips, window=grid.window,
                        max_slope=p.max_cross_slope, max_gap=grid.max_gap, ramp_strips=grid.ramp_strips,
                        material_change=material_change, off_crown=off_crown)


def _lateral_scan(cells: Cells, grid: FrameGrid, settings: ScanSettings) -> LateralScan:
    """The lateral scan of every (side, segment) of the cells."""
    return scan_with_normals(cells.stats, grid.side_ok, cells.bright, cells.vegetation, grid.centers, settings)


def scan_with_normals(stats: CellStats, side_ok, bright, vegetation, centers, settings: ScanSettings) -> LateralScan:
    """:func:`curbside.roads.strips.scan_all` on the cells of ``stats`` (made with lazy normals).

    The walk reads a strip's normal angle only for a rise between half a step and a step, so the
    normals (an eigen-decomposition per cell) are computed only for the cells some walk asks about,
    and the walks that asked are redone until none asks for one not computed: the angles read are
    those of all normals computed at once (adjacent_angles on the same array), so are the labels.

    Parameters
    ----------
    stats : CellStats
        The cells, made with ``lazy_normals`` (normals computed here as asked, in place).
    side_ok : array (sides,) of bool
        The sides to scan.
    bright, vegetation : arrays of bool, the cells' shape
        Cells brighter than the road's asphalt, and as bright as vegetation.
    centers : array (K,)
        The strips' lateral centres.
    settings : ScanSettings

    Returns
    -------
    LateralScan
    """
    settled = ~stats.plane  # no plane: the normal stays NaN (the angle 0)
    out = rows = None
    while True:
        known = settled.copy()
        known[..., 1:] &= settled[..., :-1]  # a strip's angle is to the strip inward of it
        known[..., 0] = True
        angle = np.where(known, np.nan_to_num(adjacent_angles(stats.normal), nan=0.0), np.nan)
        grid = ScanCells(stats.valid, stats.level, stats.rough, angle, bright, stats.intensity, vegetation)
        need = np.zeros(known.shape, bool)
        if rows is None:
            out = LateralScan(*scan_all(side_ok, grid, centers, settings, need))
        else:
            # A walk depends on its own (side, segment) only: redo just those that asked, as one side
            # of as many segments.
            sel = np.nonzero(rows)
            part_need = np.zeros((1, sel[0].size, known.shape[-1]), bool)
            part = scan_all(np.ones(1, bool), ScanCells(*[g[sel][None] for g in grid]), centers, settings, part_need)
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


# ---- materials


def _with_materials(cells: Cells, scan: LateralScan, grid: FrameGrid, p: SplitParams, road_median: float):
    """(scan, (asphalt, paving) intensity or None): with intensity that tells asphalt from paving, a
    "sidewalk" as bright as grass is grass (the first surface a segment sees may be the terrain beyond
    a sidewalk), and one as dark as the asphalt is road; the per-point labels use the same references."""
    stats = cells.stats
    materials = material_refs(stats, scan.labels, np.where(scan.by_step, scan.curb_k, -1), scan.seen, grid.centers, p,
                               cells.noise, road_median)
    if materials is None or p.grass_contrast <= 0:
        return scan, materials
    grass = stats.valid & np.isfinite(stats.intensity) & (stats.intensity > materials[1] * (1.0 + p.grass_contrast))
    had_walk = (scan.labels == StripLabel.WALK).any(axis=-1)
    labels, curb_k = end_walks_at_grass(scan.labels, grass, stats.valid, scan.curb_k)
    # A run that was a grass verge: the road ended at terrain there, not at an unseen edge, so the
    # segment says "no sidewalk" rather than "unknown".
    verge = had_walk & ~(labels == StripLabel.WALK).any(axis=-1) & (scan.end_kind == RoadEnd.NONE)
    end_kind = np.where(verge, RoadEnd.TERRAIN, scan.end_kind)
    labels, curb_k = dark_walks_to_road(labels, stats.valid, stats.intensity, curb_k,
                                        materials[0] * p.road_intensity_ratio)
    return scan._replace(labels=labels, curb_k=curb_k, end_kind=end_kind), materials


# ---- curbs


class SegmentCurbs(NamedTuple):
    """Per (side, segment): what its scan found (NaN where nothing)."""

    present: np.ndarray  # 1 sidewalk, 0 none, NaN unknown
    walk_level: np.ndarray
    road_ref: np.ndarray  # where a curb was found
    curb_height: np.ndarray
    curb: np.ndarray  # the curb's offset, refined on the points
    found: np.ndarray  # a curb found, not just after a gap
    face_middle: np.ndarray  # the height that parts a kerb's foot from its top


def _segment_curbs(cells: Cells, scan: LateralScan, grid: FrameGrid, p: SplitParams) -> SegmentCurbs:
    """Per (side, segment) the sidewalk's presence, levels and the curb refined on the points."""
    stats, seen = cells.stats, scan.seen
    shape = (2, grid.n_seg)
    present, walk_level, road_ref, curb_height, curb = (np.full(shape, np.nan) for _ in range(5))
    present[seen] = np.where((scan.labels == StripLabel.WALK).any(axis=-1), 1.0, 0.0)[seen]
    present[_ended_in_gap(scan.labels, stats.valid, seen, grid.max_gap)] = np.nan
    present[_hidden_edge(scan.labels, seen, scan.end_kind, scan.road_end, p)] = np.nan
    walk_level[seen] = scan.walk_level[seen]
    found = seen & (scan.curb_k >= 0) & ~scan.after_gap
    road_ref[found] = scan.road_ref[found]
    curb_height[found] = scan.walk_level[found] - scan.road_ref[found]
    face_middle = scan.road_ref + 0.5 * (scan.walk_level - scan.road_ref)
    curb[found] = refine_curbs(stats.starts, stats.order, stats.sorted_h, grid.ad, np.flatnonzero(found) * grid.n_strip,
                               np.maximum(scan.face_k[found], 0), face_middle[found], p.strip_width)
    return SegmentCurbs(present, walk_level, road_ref, curb_height, curb, found, face_middle)


class CurbLines(NamedTuple):
    """Per (side, segment): the regularised curb line (NaN where no sidewalk) and sidewalk presence
    (smoothed); per side the fitted curve (polynomial coefficients of d(s), or None)."""

    curb: np.ndarray
    present: np.ndarray
    curves: tuple


def _onto_line(curb: np.ndarray, fitted: np.ndarray, bad: np.ndarray) -> np.ndarray:
    """The main axis's curbs: a segment off the fitted line (and not part of a consistent run) takes the line."""
    curb[bad] = fitted[bad]
    return curb


def _regularised_curbs(grid: FrameGrid, segs: SegmentCurbs, confirmed_core: bool, onto_line) -> CurbLines:
    """Each side's segment curbs regularised by a robust curve along the road (:func:`fit_curb_curve`);
    ``onto_line(curb, fitted, bad)`` moves the present segments off the line (:func:`_onto_line`,
    :func:`side_road_curbs`)."""
    curb_line = np.full((2, grid.n_seg), np.nan)
    present_line = np.zeros((2, grid.n_seg), bool)
    curves = [None, None]
    for side in range(2):
        if grid.side_status[side] != "ok":
            continue
        present = smooth_presence(segs.present[side])
        curve = fit_curb_curve(grid.seg_centers, segs.curb[side], present, follows_road=grid.follows_road,
                                confirmed_core=confirmed_core)
        curb = segs.curb[side].copy()
        if curve is not None:
            fitted = curve_along(curve, grid.seg_centers, segs.curb[side], present)
            bad = (~np.isfinite(curb) | (np.abs(curb - fitted) > CURB_TOLERANCE)) & ~consistent_curb_runs(curb)
            curb = onto_line(curb, fitted, bad & present)
        curb[~present] = np.nan
        curb_line[side] = curb
        present_line[side] = present
        curves[side] = curve
    return CurbLines(curb_line, present_line, tuple(curves))


def _side_result(side: int, grid: FrameGrid, segs: SegmentCurbs, lines: CurbLines, angles: np.ndarray,
                 labels: np.ndarray, p: SplitParams) -> SideResult:
    """One side of the main split: the paper's rule on the pooled strips (kept for comparison), the
    sidewalk's presence over the frame window, the curb at the sensor and the widths."""
    out = {}
    hit = np.flatnonzero(angles > np.deg2rad(p.angle_threshold_deg))
    if len(hit):
        out.update(paper_sidewalk=True, paper_offset=float(grid.centers[hit[0]] - 0.5 * p.strip_width))
    if grid.side_status[side] == "ok":
        out.update(_sidewalk_at_sensor(side, grid, segs, lines, p))
    return SideResult(SIDES[side], grid.side_status[side], **out, **_widths(side, grid, labels, out, p))


def _sidewalk_at_sensor(side: int, grid: FrameGrid, segs: SegmentCurbs, lines: CurbLines, p: SplitParams) -> dict:
    """Whether the side has a sidewalk near the sensor (segments weighted by distance), the curb's
    offset at the sensor (the fitted curve's, else the median segment's) and its median height."""
    out = {}
    centers, present, curve = grid.seg_centers, lines.present[side], lines.curves[side]
    near = (np.abs(centers) < p.frame_window) & np.isfinite(segs.present[side])
    if near.any():
        w = 1.0 / (1.0 + np.abs(centers[near]) / 5.0)
        out["sidewalk"] = bool(np.sum(w * present[near]) > 0.5 * np.sum(w))
    if out.get("sidewalk"):
        if curve is not None:
            out["curb_offset"] = float(np.polyval(curve, 0.0))
        else:
            vals = lines.curb[side][near & np.isfinite(lines.curb[side])]
            out["curb_offset"] = float(np.median(vals)) if vals.size else float("nan")
        heights = segs.curb_height[side][near & np.isfinite(segs.curb_height[side])]
        out["curb_height"] = float(np.median(heights)) if heights.size else float("nan")
    return out


def _widths(side: int, grid: FrameGrid, labels: np.ndarray, found: dict, p: SplitParams) -> dict:
    """Road and sidewalk widths of a side over the frame window (from the point labels)."""
    out = {}
    m = (grid.side == side) & grid.inside & (np.abs(grid.s) < p.frame_window)
    curb_offset = found.get("curb_offset", float("nan"))
    if found.get("sidewalk") and np.isfinite(curb_offset):
        walk = m & (labels == classes.SIDEWALK)
        if walk.any():
            out["sidewalk_width"] = float(np.quantile(np.abs(grid.d[walk]), 0.95) - curb_offset)
        out["road_width"] = curb_offset
    else:
        other = m & (labels == classes.GROUND) & (grid.ad > 1.0)
        road = m & (labels == classes.ROAD)
        if other.any() and road.any():
            out["road_width"] = float(np.quantile(np.abs(grid.d[road]), 0.98))
    return out


# ---- point labels


def _point_labels(grid: FrameGrid, h: np.ndarray, inten, cells: Cells, scan: LateralScan, segs: SegmentCurbs,
                  lines: CurbLines, materials, p: SplitParams, settings: ScanSettings) -> np.ndarray:
    """Per-point classes of the ground from the strip labels, with each segment's curb replaced by the
    regularised line; the paving a sidewalk run was interrupted by (a parked car, a hedge) runs on
    under and behind it (:func:`curbside.roads.strips.walk_behind_obstacles`)."""
    stats = cells.stats
    behind = walk_behind_obstacles(scan.labels, stats.valid, stats.level, stats.rough, stats.intensity, stats.starts,
                                   stats.sorted_h, grid.centers, settings)
    # Rough cells right behind a sidewalk run whose roughness is two surfaces one after the other along
    # the road (the paving, then a lower parking bay or a parked car's edge in the same 4 m): the run's
    # row again in half-segments, where the paving's half is smooth.
    halves = half_segment_walk(grid, h, inten, cells, scan.labels, p, settings)
    return label_ground_points(grid.points, h, scan.labels, SegmentLines(lines.curb, lines.present, segs.road_ref,
                                                                          segs.walk_level), p,
                               intensity=inten if materials is not None else None, materials=materials, behind=behind,
                               cells=stats, kerb_lines=_oblique_kerbs(grid, stats, segs, lines, p), walk_points=halves)


def _oblique_kerbs(grid: FrameGrid, stats: CellStats, segs: SegmentCurbs, lines: CurbLines, p: SplitParams) -> np.ndarray:
    """Per (side, segment), its own kerb as a line along it (intercept, slope; NaN where not fitted).

    A kerb running obliquely across its segment (where the road widens or narrows, at a corner) steps
    between segment centres by more than the tolerance: where the line steps, the segment's own kerb
    is fitted as a line along it, to tell that from a change of the edge.
    """
    with np.errstate(invalid="ignore"):
        step = np.abs(np.diff(lines.curb, axis=1)) >= CURB_TOLERANCE
    stepped = np.zeros((2, grid.n_seg), bool)
    stepped[:, 1:] |= step
    stepped[:, :-1] |= step
    fit = np.flatnonzero(segs.found & stepped & np.isfinite(segs.curb))
    seg_line = np.full((2, grid.n_seg, 2), np.nan)
    if fit.size:
        seg_line.reshape(-1, 2)[fit] = curb_lines(
            stats.starts, stats.order, stats.sorted_h, grid.ad, grid.frac, fit * grid.n_strip, grid.n_strip,
            segs.face_middle.reshape(-1)[fit], segs.curb.reshape(-1)[fit], p.strip_width,
            LINE_REACH, LINE_BINS, LINE_RESIDUAL)
    return seg_line


def half_segment_walk(grid: FrameGrid, h: np.ndarray, inten, cells: Cells, strip_labels: np.ndarray, p: SplitParams,
                       settings: ScanSettings) -> np.ndarray | None:
    """Points (bool per ground point, or None) of the rough other-ground cells right behind a sidewalk
    run (:func:`curbside.roads.strips.rough_after_walk`) whose half-cell the run's row, scanned again
    in half-segments, calls sidewalk, where that half is paving and the cell two surfaces.

    A 4 m cell that holds the paving in one half and a parking bay or a parked car's edge in the other
    is rough as a whole, so the scan ends the sidewalk at it; cut in two along the road, the paving's
    half is a smooth level of its own (:func:`_paving_halves`). Only the rows where a sidewalk run
    meets a rough cell are scanned again (the cells' own statistics, angles and bright flags at half
    length; the asphalt's intensity is the frame's) with the split's own scan ``settings``.

    Parameters
    ----------
    grid : FrameGrid
    h : array (N,)
        Heights above the road surface.
    inten : array (N,) or None
        Intensity per asphalt.
    cells : Cells
    strip_labels : array (2, S, K)
    p : SplitParams
    settings : ScanSettings

    Returns
    -------
    array (N,) of bool, or None
    """
    stats = cells.stats
    target = rough_after_walk(strip_labels, stats.valid, stats.rough, p.roughness_threshold)
    target &= grid.side_ok[:, None, None]
    if not target.any():
        return None
    # First the rough cells' own halves: only rows where one holds a candidate paving half are scanned.
    t_cells = np.flatnonzero(target.reshape(-1))
    own = _points_of(stats, t_cells, t_cells + 1)
    t_id = np.repeat(np.arange(t_cells.size), stats.starts[t_cells + 1] - stats.starts[t_cells])
    halves = cell_statistics(t_id * 2 + (grid.frac[own] >= 0.0), grid.s[own], grid.ad[own], h[own], (1, t_cells.size, 2),
                             p.outlier_k, p.min_band, p.min_strip_points, p.max_outlier_fraction,
                             min_plane_extent=1.0, lazy_normals=True)
    paving = _paving_halves(halves.level[0], halves.rough[0], halves.valid[0], halves.inliers[0], p)  # (cells, 2)
    target.reshape(-1)[t_cells[~paving.any(axis=1)]] = False
    rows = target.any(axis=-1)
    if not rows.any():
        return None
    sub, pts, sub_cell = _half_rows(grid, h, inten, stats, target, rows, p, settings)
    road = road_intensity(stats, grid.centers, p) if np.isfinite(stats.intensity).any() else None
    bright = bright_cells(sub, grid.centers, p, p.road_intensity_ratio, cells.noise, road=road)
    vegetation = bright_cells(sub, grid.centers, p, VEGETATION_RATIO * p.road_intensity_ratio, cells.noise, road=road)
    n_rows, K = int(rows.sum()), strip_labels.shape[-1]
    labels = scan_with_normals(sub, np.ones(1, bool), bright, vegetation, grid.centers, settings).labels
    labels = labels.reshape(n_rows, 2, K)
    # The half-cells: sidewalk where the rescan says so and the half is paving of a two-surface cell.
    ok = np.zeros(target.shape + (2,), bool)
    ok.reshape(-1, 2)[t_cells] = paving
    ok = ok.reshape(-1, K, 2)[np.flatnonzero(rows)].transpose(0, 2, 1)  # (rows, half, strip)
    walk = ((labels == StripLabel.WALK) & sub.valid.reshape(n_rows, 2, K) & ok).reshape(-1)
    hit = np.zeros(grid.s.shape, bool)
    hit[pts] = walk[sub_cell]
    return hit if hit.any() else None


def _points_of(stats: CellStats, first: np.ndarray, stop: np.ndarray) -> np.ndarray:
    """The points of runs of flat cells ``first[i]:stop[i]`` (``stats.order`` sorted by cell)."""
    return np.concatenate([stats.order[stats.starts[a]:stats.starts[b]] for a, b in zip(first, stop)])


def _half_rows(grid: FrameGrid, h: np.ndarray, inten, stats: CellStats, target: np.ndarray, rows: np.ndarray,
               p: SplitParams, settings: ScanSettings):
    """(statistics, points, their half-cell) of the ``rows`` scanned again, compacted: half-cell
    (row, half, strip) of a grid (1, 2 * rows, K), out to the row's last ``target`` cell and the
    walk's look-ahead (its persist and window strips) beyond."""
    K = grid.n_strip
    n_rows = int(rows.sum())
    row_cells = np.flatnonzero(rows.reshape(-1)) * K
    last = (K - 1 - np.argmax(target[..., ::-1], axis=-1)).reshape(-1)[np.flatnonzero(rows.reshape(-1))]
    reach = np.minimum(last + settings.persist + settings.window, K - 1)
    pts = _points_of(stats, row_cells, row_cells + reach + 1)
    rid = np.repeat(np.arange(n_rows), stats.starts[row_cells + reach + 1] - stats.starts[row_cells])
    sub_cell = (rid * 2 + (grid.frac[pts] >= 0.0)) * K + grid.strip[pts]
    sub = cell_statistics(sub_cell, grid.s[pts], grid.ad[pts], h[pts], (1, 2 * n_rows, K), p.outlier_k, p.min_band,
                          p.min_strip_points, p.max_outlier_fraction, min_plane_extent=1.0,
                          intensity=None if inten is None else inten[pts], lazy_normals=True)
    return sub, pts, sub_cell


def label_ground_points(points: GridPoints, h: np.ndarray, strip_labels: np.ndarray, lines: SegmentLines,
                        p: SplitParams, intensity=None, materials=None, behind=None, cells: CellStats | None = None,
                        kerb_lines=None, walk_points=None) -> np.ndarray:
    """Per-point classes of the ground from the strip labels, with each segment's curb replaced by the
    regularised line (:func:`curbside.roads.strips.label_points` has the rules).

    Parameters
    ----------
    points : GridPoints
        Where each ground point lies in the grid.
    h : array (N,)
        Heights above the road surface.
    strip_labels : array (2, S, K) of StripLabel
        The lateral scan's labels.
    lines : SegmentLines
        Per (side, segment) curb line, presence, road and sidewalk levels.
    p : SplitParams
    intensity : array (N,) or None
        Point intensity per asphalt; with ``materials`` (asphalt, paving intensity) the material
        decides where geometry cannot.
    behind : array (2, S, 4) or None
        :func:`curbside.roads.strips.walk_behind_obstacles`' bands.
    cells : CellStats or None
        The cells' statistics, for the paving under rough sidewalk cells.
    kerb_lines : array (2, S, 2) or None
        The segments' own kerb lines (:func:`curbside.roads.strips.curb_lines`).
    walk_points : array (N,) of bool or None
        Other ground that is sidewalk where not road (:func:`half_segment_walk`).

    Returns
    -------
    array (N,) of uint8
        Class codes (:mod:`curbside.classes`). Each None turns its rule off.
    """
    n_seg, K = strip_labels.shape[1:]
    inside = points.inside
    # Each point inside reads its (side, segment)'s values through one flat index.
    at_seg = np.where(inside, points.side * n_seg + points.seg, -1)
    # Empty cells take the label of the nearest labelled strip outward-first in their segment.
    cell_of = np.where(inside, at_seg * K + points.strip, 0)  # each point's flat cell (0 outside: masked by at_seg)
    lab = fill_empty_inward(np.ascontiguousarray(strip_labels).reshape(-1, K)).reshape(-1)[cell_of]
    # A rough cell a sidewalk run kept (a hedge's base, a cell shared with the road or a parking bay):
    # its points sidewalk only at the level of the run's smooth paving beside it.
    walk_surface = smooth_cell = None
    if cells is not None:
        surface = rough_walk_surface(strip_labels, cells.valid, cells.level, cells.rough, p.roughness_threshold)
        walk_surface = np.where(inside, surface.reshape(-1)[cell_of], np.nan)
        smooth_cell = inside & (cells.rough.reshape(-1)[cell_of] <= p.roughness_threshold)
    # A segment that the regularised curb line says has a sidewalk but whose own scan found none
    # because it never saw its road reach the kerb (the sensor's blind circle hides the road there,
    # so the scan starts on the paving): ground behind the curb at its neighbours' sidewalk level,
    # out to their outer edge, is sidewalk. It must stand above the middle of their kerb, and a
    # segment whose road runs on past the curb line (a side road) keeps its own labels.
    nb_walk, nb_road, nb_outer = neighbour_walk(strip_labels, lines.walk_level, lines.road_ref, lines.curb, p.strip_width)
    use_int = intensity is not None and materials is not None
    # Per point, the material decides where geometry cannot: dark asphalt at road level is road
    # (a junction mouth, a side street beyond a rough corner cell), grass-bright paving is grass.
    asphalt, paving = materials if use_int else (np.nan, np.nan)
    rules = PointRules(min_step=p.min_step, max_curb=p.max_curb_height, face_tol=p.curb_face_tolerance,
                       obstacle=p.obstacle_height, dark_below=p.road_intensity_ratio * asphalt,
                       bright_above=paving * (1.0 + p.grass_contrast), grass_rule=p.grass_contrast > 0, n_seg=n_seg,
                       curb_tol=CURB_TOLERANCE, min_slope=OBLIQUE_SLOPE)
    levels = segment_levels(lines.curb, lines.present, nb_walk, nb_road, nb_outer, lines.road_ref, lines.walk_level,
                            behind=behind, kerb_line=kerb_lines)
    inputs = point_inputs(points.ad, h, at_seg, lab, intensity=intensity if use_int else None, frac=points.frac,
                          paving=walk_surface, smooth=smooth_cell, half_walk=walk_points)
    out, n_behind, n_bright = label_points(inputs, levels, rules)
    if use_int:
        log.debug("per-point grass rule %s (%.2f of the paving grass-bright)",
                  "on" if n_behind < 20 or n_bright / n_behind < 0.1 else "off", n_bright / max(n_behind, 1))
    return out


# ---------------------------------------------------------------------------------------------
# helpers of the steps


def _paving_halves(level, rough, valid, inliers, p: SplitParams) -> np.ndarray:
    """Per cell (rows) and half (columns), whether the half is paving of a cell that holds two surfaces
    one after the other: the half's spread under ``PAVING_SPREAD`` of the roughness threshold over at
    least twice ``min_strip_points`` inliers (a spread from a handful of points says little), and the
    other half's level more than ``SURFACES_APART`` steps off or that half rough beyond twice the
    threshold (terrain rough all over, a lawn, gives halves both rougher than paving at one level)."""
    with np.errstate(invalid="ignore"):
        apart = valid.all(axis=1)[:, None] & ((np.abs(level - level[:, ::-1]) > SURFACES_APART * p.min_step)
                                              | (rough[:, ::-1] > 2.0 * p.roughness_threshold))
    return (rough <= PAVING_SPREAD * p.roughness_threshold) & apart & (inliers >= 2 * p.min_strip_points)




def _ended_in_gap(strip_labels: np.ndarray, valid: np.ndarray, seen: np.ndarray, max_gap: int) -> np.ndarray:
    """(side, segment) whose road ended at other ground seen only after more than ``max_gap`` unseen
    strips: the ring gaps of a far side hide whatever lies there (often the curb and the sidewalk),
    so the segment cannot tell "no sidewalk" and its presence is unknown."""
    out = np.zeros(seen.shape, bool)
    K = strip_labels.shape[-1]
    idx = np.arange(K)
    for side, g in zip(*np.nonzero(seen & ~(strip_labels == StripLabel.WALK).any(axis=-1))):
        row, ok = strip_labels[side, g], valid[side, g]
        other = np.flatnonzero(ok & (row == StripLabel.OTHER))
        if other.size == 0:
            continue
        before = idx[ok & (idx < other[0])]
        out[side, g] = before.size > 0 and other[0] - before[-1] - 1 > max_gap
    return out


def _hidden_edge(strip_labels: np.ndarray, seen: np.ndarray, end_kind: np.ndarray, road_end: np.ndarray,
                 p: SplitParams) -> np.ndarray:
    """(side, segment) seen without a sidewalk whose road edge was never seen: the road ended at
    something taller than a curb (a parked or passing car, a wall: a sidewalk may lie behind it), or
    the data ran out while still on the road short of ``open_road`` metres. Their presence is unknown,
    not "none"; neighbouring segments and frames decide."""
    none = seen & ~(strip_labels == StripLabel.WALK).any(axis=-1)
    return none & ((end_kind == RoadEnd.OBSTACLE) | ((end_kind == RoadEnd.NONE) & (road_end < p.open_road)))


def centers_of(n_strip: int, width: float) -> np.ndarray:
    """Lateral centres of ``n_strip`` strips of ``width`` from the axis.

    Parameters
    ----------
    n_strip : int
        Strips a side.
    width : float
        Strip width, m.

    Returns
    -------
    (n_strip,) array
    """
    return (np.arange(n_strip) + 0.5) * width


def outer_edges(strip_labels: np.ndarray, centers: np.ndarray, width: float) -> np.ndarray:
    """Lateral outer edge of the sidewalk per segment (NaN where none), over the last axis of the labels.

    Parameters
    ----------
    strip_labels : array of int
        Strip labels, strips along the last axis.
    centers : (K,) array
        Lateral strip centres, m.
    width : float
        Strip width, m.

    Returns
    -------
    array of float
        The labels' shape without the last axis.
    """
    walk = strip_labels == StripLabel.WALK
    last = walk.shape[-1] - 1 - np.argmax(walk[..., ::-1], axis=-1)
    return np.where(walk.any(axis=-1), centers[last] + 0.5 * width, np.nan)


def neighbour_walk(strip_labels: np.ndarray, walk_level: np.ndarray, road_ref: np.ndarray, curb_line: np.ndarray,
                    width: float, reach: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per (side, segment) without a sidewalk strip of its own and whose first road run (from the
    axis, over unseen strips) stops short of its curb line: the median sidewalk and road levels and
    the largest outer edge of the segments within ``reach`` that found a sidewalk behind a curb (NaN
    where none did, and for every other segment).

    Parameters
    ----------
    strip_labels : array (2, S, K)
        The lateral scan's labels.
    walk_level, road_ref, curb_line : arrays (2, S)
        Per segment its sidewalk level, road reference and curb line (NaN = none).
    width : float
        Strip width, m.
    reach : int
        Segments either side that lend their sidewalk.

    Returns
    -------
    (array (2, S), array (2, S), array (2, S))
        Sidewalk level, road level and outer edge.
    """
    K = strip_labels.shape[-1]
    has_walk = (strip_labels == StripLabel.WALK).any(axis=-1)
    labelled = strip_labels != StripLabel.EMPTY
    first = np.take_along_axis(strip_labels, np.argmax(labelled, axis=-1)[..., None], axis=-1)[..., 0]
    other = labelled & (strip_labels != StripLabel.ROAD)
    run_end = np.where(other.any(axis=-1), np.argmax(other, axis=-1), K) * width
    # A road seen running on past the curb line: the line is wrong here (a side road, a mouth).
    with np.errstate(invalid="ignore"):
        mouth = labelled.any(axis=-1) & (first == StripLabel.ROAD) & (run_end > curb_line + width)
    skip = has_walk | (np.isfinite(curb_line) & mouth)
    has = has_walk & np.isfinite(walk_level) & np.isfinite(road_ref)
    outer = outer_edges(strip_labels, centers_of(K, width), width)
    return neighbour_medians(has, skip, np.ascontiguousarray(walk_level, np.float64),
                             np.ascontiguousarray(road_ref, np.float64), outer, reach)
