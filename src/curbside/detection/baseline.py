"""Training-free car / pedestrian detector for UAV frames: ground, clusters, oriented boxes, rules.

1. **Ground**: the lowest point per ``ground_cell`` cell, then a grey opening (minimum then
   maximum filter) over ``ground_window`` cells: bumps narrower than the window (cars, people)
   go, planar slopes and curb steps stay; points more than ``min_height`` above it are objects.
2. **Clusters**: object points below ``max_height`` rasterised on a ``cluster_cell`` grid,
   8-connected components (scipy.ndimage.label), as the object stage of seed 001 does.
3. **Boxes**: a rectangle fit by search over headings (Zhang et al. 2017, "Efficient L-Shape
   Fitting for Vehicle Detection Using Laser Scanners", with its area criterion, which suits
   roofs seen from above), grown by ``extent_margin`` because sparse points fall inside the
   outline; a side shorter than the car prior (``car_prior_length`` / ``car_prior_width``) was seen
   in part and grows to it on the side away from the sensor. The box bottom is the local ground
   (the opened grid under the cluster: from above the lowest hit is rarely the wheels), its top the
   highest point plus ``car_top_margin``. With ``cut_tall`` a car under a tree crown is clustered
   from its points below ``max_height`` only.
4. **Class from size and shape**: the footprint as seen (before the prior), height and point count
   against car and pedestrian ranges; a pedestrian's box takes the class's prior footprint (its
   points are a head and shoulders) centred on its points, its bottom on a ground opened over the
   narrower ``ped_ground_window`` (a person on a pavement stands on the curb's top, which the wide
   window flattens to the road). A pedestrian with other clusters within ``ped_isolation`` (a car
   door, a group) is kept at a lower score when none is within ``ped_crowded_isolation``. Scores fall with the distance of size and height
   from the class's typical values and rise with the point count.

Everything is numpy / scipy on one core; about 10 ms for a 38k-point frame.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import params as _params
from ..errors import ParameterError
from .base import Detections, Detector
from .boxes import wrap_angle


def _p(default, help, lo=None, hi=None, strict=True):
    return field(default=default, metadata={"help": help, "range": (lo, hi), "strict_lower": strict})


@dataclass(frozen=True)
class BaselineParams:
    """Training-free baseline: ground opening, grid clusters, rectangle fit, size rules."""

    max_range: float = _p(60.0, "detect within this horizontal distance of the sensor, m", 0.0)
    ground_cell: float = _p(1.0, "cell of the lowest-point ground grid, m", 0.0, 10.0)
    ground_window: int = _p(9, "opening window of the ground grid, cells (wider than a van)", 1, 101)
    min_height: float = _p(0.3, "points this far above the ground are object points, m", 0.0, 5.0)
    max_height: float = _p(3.5, "a cluster reaching higher (buildings, trees, poles) is neither, m", 0.0, 50.0)
    cluster_cell: float = _p(0.5, "cell of the clustering grid, m", 0.0, 5.0)
    far_range: float = _p(15.0, "beyond this (and twice it) clusters bridge one more cell (sparser points), m; 0: never",
                          0.0, 500.0, False)
    extent_margin: float = _p(0.0, "a fitted rectangle grows by this in length and width, m", 0.0, 2.0, False)
    extent_margin_per_m: float = _p(0.006, "... and by this per metre of horizontal range (points thin out), m/m",
                                    0.0, 0.1, False)
    car_length: tuple = field(default=(2.5, 7.0), metadata={"help": "car / van length range, m"})
    car_width: tuple = field(default=(1.2, 2.8), metadata={"help": "car / van width range, m"})
    car_height: tuple = field(default=(1.0, 2.7), metadata={"help": "car / van height range, m"})
    car_prior_width: float = _p(1.8, "least width of a car: a narrower fit grows to it on the side away from the sensor, m",
                                0.0, 5.0, False)
    car_prior_length: float = _p(4.0, "least length of a car: a shorter fit grows to it on the side away from the sensor, m",
                                 0.0, 10.0, False)
    car_top_margin: float = _p(0.04, "a car's box reaches this far above its highest point (the roof between scan "
                               "lines is higher than the highest hit), m", 0.0, 1.0, False)
    cut_tall: bool = field(default=True, metadata={"help": "cluster only points up to max_height (a car under a tree "
                                                           "stays a car); people near taller points are dropped"})
    car_min_points: int = _p(8, "fewest points of a car", 1, None, False)
    ped_max_extent: float = _p(0.8, "largest footprint side of a pedestrian, m", 0.0, 5.0)
    ped_height: tuple = field(default=(0.9, 2.2), metadata={"help": "height range of a pedestrian's highest point, m"})
    ped_size: tuple = field(default=(0.45, 0.45, 1.75), metadata={"help": "pedestrian box length, width and least height, m"})
    ped_ground_window: int = _p(3, "opening window of the ground under a pedestrian, cells (narrower than a "
                                "pavement, so a person on it stands on the curb's top)", 1, 101)
    ped_radius: float = _p(0.2, "a body point below the shoulders lies this far in front of the body's axis, m", 0.0, 1.0, False)
    ped_min_points: int = _p(1, "fewest points of a pedestrian", 1, None, False)
    ped_isolation: float = _p(1.2, "a pedestrian (at full score) has no other object points within this distance, m", 0.0, 10.0, False)
    ped_crowded_isolation: float = _p(0.5, "... or, at a lower score, none within this (people beside a car or in "
                                      "a group); 0: dropped", 0.0, 10.0, False)
    ped_crowded_score: float = _p(0.2, "score factor of a pedestrian isolated only at ped_crowded_isolation", 0.0, 1.0,
                                  False)
    car_score_points: float = _p(30.0, "a car's score rises as 1 - exp(-points / this)", 0.0, 1e4)
    car_score_range: float = _p(0.0, "a car's score falls as exp(-range / this): far fits are coarser; 0: off", 0.0, 1e4,
                                False)
    ped_score_range: float = _p(0.0, "a pedestrian's score falls as exp(-range / this); 0: off", 0.0, 1e4, False)
    ped_score_points: float = _p(10.0, "a pedestrian's score rises as 1 - exp(-points / this)", 0.0, 1e4)
    headings: int = _p(90, "headings searched by the rectangle fit over 90 degrees", 4, 3600)

    def __post_init__(self):
        _params.validate(self)
        for name in ("car_length", "car_width", "car_height", "ped_height"):
            v = getattr(self, name)
            if len(v) != 2 or not (0 < v[0] <= v[1]):
                raise ParameterError(f"BaselineParams.{name} = {v!r}: give (low, high) with 0 < low <= high")
        if len(self.ped_size) != 3 or min(self.ped_size) <= 0:
            raise ParameterError(f"BaselineParams.ped_size = {self.ped_size!r}: give length, width, height > 0")


def ground_height(points: np.ndarray, cell: float, window: int) -> np.ndarray:
    """Ground height under each point: lowest point per cell, then a grey opening over ``window`` cells.

    Parameters
    ----------
    points : numpy.ndarray
        (N, >= 3) points.
    cell : float
        Grid cell, m.
    window : int
        Width of the opening, cells.

    Returns
    -------
    numpy.ndarray
        (N,) ground height under each point.
    """
    return ground_heights(points, cell, (window,))[0]


def ground_heights(points: np.ndarray, cell: float, windows) -> list[np.ndarray]:
    """:func:`ground_height` for each of ``windows`` from one lowest-point grid (a wide window removes cars; a
    narrow one removes people but keeps a pavement's curb step, which the wide one flattens to the road).

    Parameters
    ----------
    points : numpy.ndarray
        (N, >= 3) points.
    cell : float
        Grid cell, m.
    windows : sequence of int
        Widths of the openings, cells.

    Returns
    -------
    list of numpy.ndarray
        Per window, (N,) ground height under each point.
    """
    from scipy import ndimage

    ij = np.floor(points[:, :2] / cell).astype(np.int64)
    lo = ij.min(axis=0)
    ij -= lo
    shape = tuple(ij.max(axis=0) + 1)
    flat = ij[:, 0] * shape[1] + ij[:, 1]
    grid = np.full(shape[0] * shape[1], np.inf)
    order = np.argsort(flat, kind="stable")  # a sort and reduceat: np.minimum.at is several times slower
    sorted_cells = flat[order]
    starts = np.flatnonzero(np.r_[True, sorted_cells[1:] != sorted_cells[:-1]])
    grid[sorted_cells[starts]] = np.minimum.reduceat(points[order, 2], starts)
    out = []
    for window in windows:
        # the opening by hand: empty cells are +inf to the minimum filter and -inf to the maximum
        # filter, so they take part in neither (no fill is needed; a point's own cell is never empty)
        eroded = ndimage.minimum_filter(grid.reshape(shape), size=(window, window))
        eroded[~np.isfinite(eroded)] = -np.inf
        opened = ndimage.maximum_filter(eroded, size=(window, window))
        out.append(opened.ravel()[flat])
    return out


def cluster_labels(xy: np.ndarray, cell: float, far_range: float, marks=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """8-connected clusters of ``xy`` on a ``cell`` grid.

    Points thin out away from the nadir, so cells beyond ``far_range`` (and again beyond twice it)
    are grown by one cell before labelling: gaps of up to two (three) cells still connect there.

    Parameters
    ----------
    xy : numpy.ndarray
        (N, 2) point positions in the sensor frame.
    cell : float
        Grid cell size (m).
    far_range : float
        Range (m) beyond which cells are grown before labelling; 0 grows none.
    marks : numpy.ndarray, optional
        (M, 2) points whose cells are set to -1 in the returned grid after labelling.

    Returns
    -------
    tuple of numpy.ndarray
        (cluster id 0..K-1 per point, label grid, cell per point).
    """
    from scipy import ndimage

    marks = np.zeros((0, 2)) if marks is None else marks
    ij_all = np.floor(np.vstack([xy, marks]) / cell).astype(np.int64)
    offset = ij_all.min(axis=0) - 3
    ij_all -= offset
    ij, ij_marks = ij_all[:len(xy)], ij_all[len(xy):]
    shape = tuple(ij_all.max(axis=0) + 4)
    occ = np.zeros(shape, dtype=bool)
    occ[ij[:, 0], ij[:, 1]] = True
    if far_range > 0:
        gx = (np.arange(shape[0]) + offset[0] + 0.5) * cell
        gy = (np.arange(shape[1]) + offset[1] + 0.5) * cell
        r = np.hypot(gx[:, None], gy[None, :])
        grown = occ.copy()
        for k in (1, 2):
            grown |= ndimage.binary_dilation(occ & (r > k * far_range))
        occ = grown
    grid, _ = ndimage.label(occ, structure=np.ones((3, 3), dtype=bool))
    labels = grid[ij[:, 0], ij[:, 1]] - 1
    grid[ij_marks[:, 0], ij_marks[:, 1]] = -1
    return labels, grid, ij


def fit_rectangle(xy: np.ndarray, headings: int) -> tuple[float, float, float, float, float]:
    """(cx, cy, length, width, yaw) of the smallest-area rectangle over ``headings`` trial angles in [0, pi/2).

    Zhang et al.'s search-based fit with the area criterion; length is the longer side.

    Parameters
    ----------
    xy : numpy.ndarray
        (n, 2) the cluster's horizontal coordinates.
    headings : int
        Trial angles in [0, pi/2).

    Returns
    -------
    tuple of float
        (cx, cy, length, width, yaw) of the rectangle, length >= width.
    """
    theta = np.arange(headings) * (np.pi / 2 / headings)
    c, s = np.cos(theta), np.sin(theta)
    u = xy[:, 0:1] * c + xy[:, 1:2] * s      # (n, headings) along the heading
    v = -xy[:, 0:1] * s + xy[:, 1:2] * c     # across it
    du, dv = u.max(0) - u.min(0), v.max(0) - v.min(0)
    k = int(np.argmin(du * dv))
    cu, cv = (u[:, k].max() + u[:, k].min()) / 2, (v[:, k].max() + v[:, k].min()) / 2
    cx, cy = cu * c[k] - cv * s[k], cu * s[k] + cv * c[k]
    if du[k] >= dv[k]:
        return cx, cy, du[k], dv[k], theta[k]
    return cx, cy, dv[k], du[k], theta[k] + np.pi / 2


def grow_to_prior(xy: np.ndarray, yaw: float, grow: float, least: tuple[float, float]) -> tuple[float, float, float, float]:
    """(cx, cy, length, width) of the rectangle around ``xy`` at heading ``yaw``, each side grown by ``grow``, then
    to at least ``least`` (length, width).

    A side shorter than the class's prior was seen in part: its edge nearer the sensor (at the origin) is kept,
    since the near side wall and roof edge are hit densely, and the box grows on the far side, where the points
    thin out (train seeds: 70 % of car fits reach IoU 0.7 this way, 66 % when grown about the centre).

    Parameters
    ----------
    xy : numpy.ndarray
        (N, 2) points of one cluster, sensor at the origin.
    yaw : float
        Heading of the rectangle (rad).
    grow : float
        Added to each side's extent (m), half on either end.
    least : tuple of float
        The class's prior (length, width) in metres: the smallest sides kept.

    Returns
    -------
    tuple of float
        (cx, cy, length, width).
    """
    c, s = np.cos(yaw), np.sin(yaw)
    u = xy[:, 0] * c + xy[:, 1] * s
    v = -xy[:, 0] * s + xy[:, 1] * c
    sides = []
    for axis, prior in ((u, least[0]), (v, least[1])):
        lo, hi = float(axis.min()) - grow / 2, float(axis.max()) + grow / 2
        if hi - lo < prior:
            if lo + hi > 0:        # the sensor (coordinate 0) lies on the low side: grow towards high
                hi = lo + prior
            else:
                lo = hi - prior
        sides.append(((lo + hi) / 2, hi - lo))
    (cu, length), (cv, width) = sides
    return cu * c - cv * s, cu * s + cv * c, length, width


def _range_factor(distance: float, scale: float) -> float:
    """exp(-distance / scale), or 1 when ``scale`` is 0."""
    return float(np.exp(-distance / scale)) if scale > 0 else 1.0


def _closeness(value: float, lo: float, hi: float) -> float:
    """1 in the middle of [lo, hi], falling linearly to 0.5 at its ends."""
    mid, half = (lo + hi) / 2, max((hi - lo) / 2, 1e-9)
    return float(max(0.0, 1.0 - 0.5 * abs(value - mid) / half))


class BaselineDetector(Detector):
    """Training-free detector (see the module docstring); ``predict(points) -> Detections``."""

    name = "baseline"

    def __init__(self, params: BaselineParams | None = None):
        self.params = params or BaselineParams()

    def _predict(self, points: np.ndarray) -> Detections:
        return self.analyse(points)[0]

    def analyse(self, points: np.ndarray) -> tuple[Detections, np.ndarray, np.ndarray]:
        """(detections, the points within reach (N, 4), their ground height (N,)): the detections and the ground
        map a second, learned stage reuses (:mod:`curbside.detection.learned.pointrcnn`).

        Parameters
        ----------
        points : numpy.ndarray
            (N, 4) checked points of one frame, sensor frame.

        Returns
        -------
        detections : Detections
            The frame's boxes, scores and labels.
        pts : numpy.ndarray
            (N', 4) the points within ``max_range`` + 10 m.
        ground : numpy.ndarray
            (N',) their ground height under the wide opening.
        """
        p = self.params
        pts = points[np.hypot(points[:, 0], points[:, 1]) <= p.max_range + 10.0]
        if len(pts) == 0:
            return Detections(), pts, np.zeros(0)
        ground, local = ground_heights(pts, p.ground_cell, (p.ground_window, p.ped_ground_window))
        return self.detect_clusters(pts, ground, local), pts, ground

    def detect_clusters(self, pts: np.ndarray, ground: np.ndarray, local: np.ndarray) -> Detections:
        """Clusters, boxes and classes of the points ``pts`` over their ground heights under the wide
        (``ground_window``) and the narrow (``ped_ground_window``) opening (:func:`ground_heights`).

        Parameters
        ----------
        pts : numpy.ndarray
            (N, 4) points.
        ground : numpy.ndarray
            (N,) ground height under the wide opening.
        local : numpy.ndarray
            (N,) ground height under the narrow opening.

        Returns
        -------
        Detections
            The boxes, scores and labels of the clusters kept as cars or pedestrians.
        """
        p = self.params
        h = pts[:, 2] - ground
        tall_xy = pts[h > p.max_height, :2] if p.cut_tall else np.zeros((0, 2))
        obj = (h > p.min_height) & ((h <= p.max_height) | (not p.cut_tall))
        pts, h, ground, local = pts[obj], h[obj], ground[obj], local[obj]
        if len(pts) == 0:
            return Detections()
        # tall points are not clustered, but their cells are not free space for the isolation test
        lab, grid, cells = cluster_labels(pts[:, :2], p.cluster_cell, p.far_range, marks=tall_xy)
        order = np.argsort(lab, kind="stable")
        starts = np.flatnonzero(np.r_[True, np.diff(lab[order]) != 0])
        ends = np.r_[starts[1:], len(order)]
        found = []
        for a, b in self._candidates(pts[order], h[order], starts, ends):
            members = order[a:b]
            one = self._classify(pts[members], h[members], ground[members], local[members])
            if one is not None and one[2] == "Pedestrian":
                one = self._crowding(one, grid, cells[members[0]], lab[members[0]] + 1)
            if one is not None:
                found.append(one)
        if not found:
            return Detections()
        boxes = np.array([f[0] for f in found])
        keep = np.hypot(boxes[:, 0], boxes[:, 1]) <= p.max_range
        return Detections(boxes[keep], np.array([f[1] for f in found])[keep], np.array([f[2] for f in found])[keep])

    def _candidates(self, pts: np.ndarray, h: np.ndarray, starts: np.ndarray, ends: np.ndarray):
        """(start, end) of the clusters whose height and footprint fit a car or a pedestrian (all at once:
        a frame holds hundreds of clusters of trees, buildings and bushes)."""
        p = self.params
        top = np.maximum.reduceat(h, starts)
        ext = np.maximum(np.maximum.reduceat(pts[:, 0], starts) - np.minimum.reduceat(pts[:, 0], starts),
                         np.maximum.reduceat(pts[:, 1], starts) - np.minimum.reduceat(pts[:, 1], starts))
        n = ends - starts
        ped = (ext <= p.ped_max_extent) & (top >= p.ped_height[0]) & (top <= p.ped_height[1]) & (n >= p.ped_min_points)
        car = ((n >= p.car_min_points) & (top >= p.car_height[0]) & (top <= min(p.car_height[1], p.max_height))
               & (ext <= 1.5 * p.car_length[1]))
        keep = np.flatnonzero(ped | car)
        return zip(starts[keep], ends[keep])

    def _crowding(self, one: tuple, grid: np.ndarray, cell: np.ndarray, own: int):
        """A pedestrian kept when isolated at ``ped_isolation``; with other clusters nearer but none within
        ``ped_crowded_isolation`` it is kept at ``ped_crowded_score`` times its score; else dropped."""
        p = self.params
        if self._isolated(grid, cell, own, p.ped_isolation):
            return one
        if p.ped_crowded_isolation > 0 and self._isolated(grid, cell, own, p.ped_crowded_isolation):
            return one[0], one[1] * p.ped_crowded_score, one[2]
        return None

    def _isolated(self, grid: np.ndarray, cell: np.ndarray, own: int, distance: float) -> bool:
        """No other cluster within ``distance`` of a cell (a person stands apart; fence and car fragments do not)."""
        k = int(np.ceil(distance / self.params.cluster_cell))
        i, j = int(cell[0]), int(cell[1])
        window = grid[max(i - k, 0):i + k + 1, max(j - k, 0):j + k + 1]
        return bool(np.all((window == 0) | (window == own)))

    def _classify(self, pts: np.ndarray, h: np.ndarray, ground: np.ndarray, local: np.ndarray):
        """(box, score, label) of one cluster, or None when it is neither a car nor a pedestrian."""
        p = self.params
        n = len(pts)
        top = float(h.max())
        if top > p.max_height:
            return None
        base = float(np.median(ground))
        ext = pts[:, :2].max(axis=0) - pts[:, :2].min(axis=0)
        if ext.max() <= p.ped_max_extent and p.ped_height[0] <= top <= p.ped_height[1] and n >= p.ped_min_points:
            ped_base = float(np.median(local))
            return self._pedestrian(pts, pts[:, 2] - ped_base, ped_base, float(pts[:, 2].max()) - ped_base)
        if n < p.car_min_points or not (p.car_height[0] <= top <= p.car_height[1]) or ext.max() > 1.5 * p.car_length[1]:
            return None
        cx, cy, length, width, yaw = fit_rectangle(pts[:, :2], p.headings)
        grow = p.extent_margin + p.extent_margin_per_m * float(np.hypot(cx, cy))
        seen_length, seen_width = length + grow, width + grow
        narrow = seen_width < p.car_width[0]  # one or two scan lines across it
        # the size rules judge what was seen: grown to the prior, any small blob (a bush) would pass
        if not (p.car_length[0] <= seen_length <= p.car_length[1] and seen_width <= p.car_width[1]):
            return None
        cx, cy, length, width = grow_to_prior(pts[:, :2], yaw, grow, (p.car_prior_length, p.car_prior_width))
        width = max(width, p.car_width[0])
        score = (_closeness(seen_length, *p.car_length) * _closeness(width, *p.car_width) * _closeness(top, *p.car_height)
                 * (1 - np.exp(-n / p.car_score_points)) * (0.6 if narrow else 1.0)
                 * _range_factor(np.hypot(cx, cy), p.car_score_range))
        height = top + p.car_top_margin
        box = [cx, cy, base + height / 2, length, width, height, float(wrap_angle(yaw))]
        return box, float(score), "Car"

    def _pedestrian(self, pts: np.ndarray, h: np.ndarray, base: float, top: float):
        """A person's box: prior footprint, centre from its points (body-side hits moved back onto the axis)."""
        p = self.params
        height = max(top, p.ped_size[2])
        xy = pts[:, :2].copy()
        r = np.hypot(xy[:, 0], xy[:, 1])
        # below the shoulders a point lies on the side of the body that faces the sensor
        side = (h < 0.8 * height) & (r > 0.5)
        xy[side] += p.ped_radius * xy[side] / r[side, None]
        cx, cy = xy.mean(axis=0)
        score = (_closeness(top, *p.ped_height) * (1 - np.exp(-len(pts) / p.ped_score_points))
                 * _range_factor(np.hypot(cx, cy), p.ped_score_range))
        return [cx, cy, base + height / 2, p.ped_size[0], p.ped_size[1], height, 0.0], float(score), "Pedestrian"
