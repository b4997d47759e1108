"""Airborne laser scanning of a simulated street, like the Dutch national AHN campaigns.

Seed paper 002 (smartphone LiDAR + AHN), Table 1: AHN4 / AHN5 deliver 10 to 14 points per m2
with 13 cm planimetric and 10 cm altimetric accuracy. The model surveys the street's corridor
(``margin`` either side of its centerline) in straight legs that follow the street, each a block
of parallel flight lines with a fixed side overlap, as corridor surveys are planned; the cost is
linear in the street's length. An oscillating mirror sweeps each line in a zig-zag across track.
Pulse rate and mirror frequency follow from the target density so that the points are about
square-spaced on flat ground, and with the default 50 % overlap every spot lies in exactly two
strips. Classes are written the way AHN codes them (2 ground including roads and sidewalks,
6 building, 1 everything else; ``class_scheme="asprs"`` keeps bush 4 and tree 5), with the
curbside truth kept in ``truth_class`` and ``instance``.

Output (``ALSSurvey.write``): ``als.laz`` in EPSG:7415 (RD New + NAP) with ``gps_time`` in
adjusted standard GPS time, ``return_number``/``number_of_returns``, ``point_source_id`` = flight
line; ``flight_lines.csv``; ``meta.json``; ``README.md``.
"""
from __future__ import annotations

import datetime as _dt
import logging
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .. import classes, params as _params
from ..cloud import Cloud
from ..crs import parse_crs as _as_crs
from ..errors import DataError, ParameterError
from . import platforms_common as pc
from .params import declare

logger = logging.getLogger(__name__)

_VEGETATION = (classes.TREE, classes.BUSH)


@dataclass(frozen=True)
class ALSParams:
    """Airborne laser scanning (AHN4/AHN5 specification, seed paper 002, Table 1)."""

    points_per_m2: float = declare(12.0, "target first-return density on open ground, all strips together, points/m2 (AHN: 10-14)", (0.5, 200.0))
    altitude: float = declare(400.0, "flying height above the mean ground, m", (50.0, 5000.0))
    speed: float = declare(60.0, "ground speed of the aircraft, m/s", (0, 200.0), positive=True)
    scan_angle_deg: float = declare(20.0, "half field of view of the oscillating mirror, degrees", (1.0, 45.0))
    strip_overlap: float = declare(0.5, "side overlap of neighbouring strips, fraction of the swath", (0.0, 0.9))
    margin: float = declare(25.0, "half-width of the surveyed corridor around the street's centerline, m", (0.0, 500.0))
    leg_band: float = declare(60.0, "a curving street is flown as straight legs of parallel lines that follow it: the widest strip around a leg's axis its centerline may wander over, m (at least twice the margin)", (1.0, 10000.0))
    range_noise: float = declare(0.02, "random range error (1 sigma), m", (0.0, 1.0))
    strip_z_sigma: float = declare(0.03, "systematic height offset per strip (1 sigma), m", (0.0, 1.0))
    roll_wobble_deg: float = declare(0.3, "amplitude of the aircraft roll oscillation, degrees", (0.0, 5.0))
    canopy_pass: float = declare(0.5, "chance that a pulse hitting vegetation also gives a last return below it", (0.0, 1.0))
    line_gap_s: float = declare(90.0, "time between the starts of consecutive flight lines (turns), s", (0, 3600.0), positive=True)
    class_scheme: str = declare("ahn", "class codes: 'ahn' (vegetation 1) or 'asprs' (bush 4, tree 5)")
    acquisition_date: str = declare("2023-03-14", "survey date (ISO), written to the LAS header and meta")
    with_rgb: bool = declare(False, "add scene colour as RGB (AHN6 colours its points from imagery)")

    def __post_init__(self):
        _params.validate(self)
        if self.class_scheme not in pc.CLASS_SCHEMES:
            raise ParameterError(f"ALSParams.class_scheme = {self.class_scheme!r}; use one of {', '.join(pc.CLASS_SCHEMES)}")
        pc.parse_date(self.acquisition_date)

    # derived sensor settings -----------------------------------------------------------------
    @property
    def half_swath(self) -> float:
        """Half the swath width on flat ground, m: altitude x tan(scan angle)."""
        return self.altitude * np.tan(np.radians(self.scan_angle_deg))

    @property
    def line_spacing(self) -> float:
        """Distance between neighbouring flight lines, m, for the strip overlap asked."""
        return 2.0 * self.half_swath * (1.0 - self.strip_overlap)

    @property
    def strip_density(self) -> float:
        """Density one strip must give: on average a spot lies in 1 / (1 - overlap) strips."""
        return self.points_per_m2 * (1.0 - self.strip_overlap)

    @property
    def pulse_rate(self) -> float:
        """Pulses per second that give ``strip_density`` points/m2 in one strip at ``speed``."""
        return self.strip_density * self.speed * 2.0 * self.half_swath

    @property
    def scan_frequency(self) -> float:
        """Mirror frequency (full periods/s) giving square spacing: v / 2f = swath * 2f / PRF."""
        return float(np.sqrt(self.pulse_rate * self.speed / (4.0 * 2.0 * self.half_swath)))


class ALSSurvey:
    """Result of :func:`simulate_als`: the point cloud (EPSG:7415), flight lines and metadata.

    The survey is flown lazily: :meth:`write` streams it to ``als.laz`` segment by segment (memory
    bounded by :data:`SEGMENT_PULSES`, whatever the area), while :attr:`cloud` flies it into memory
    (refused past the memory limit, with the estimate).  Both give the same points for a seed.
    """

    def __init__(self, plan: "_SurveyPlan", params: ALSParams, seed: int, area: dict, scene_json: dict | None = None):
        self.plan, self.params, self.seed, self.area, self.scene_json = plan, params, seed, area, scene_json
        self._cloud: Cloud | None = None
        self._lines: list[dict] | None = None
        self._stats: dict | None = None
        self._segments: list[int] = []  # points of each flown segment, so a write of the cloud streams the same

    # -- the points ---------------------------------------------------------------------------
    @property
    def cloud(self) -> Cloud:
        """The whole survey in memory (flown on first use)."""
        if self._cloud is None:
            _check_survey_size(self.params, *self.plan.extent, self.plan.n_lines, whole=True)
            parts, lines = [], []
            for segment, line in _fly(self.plan, self.params, self.seed):
                if segment is not None and len(segment):
                    parts.append(segment)
                if line is not None:
                    lines.append(line)
            self._segments = [len(c) for c in parts]
            cloud = Cloud.concat(parts)
            cloud.crs = _as_crs(pc.NATIONAL_CRS)
            cloud.meta = _cloud_meta(self.params, self.plan, self.seed)
            self._cloud, self._lines = cloud, lines
        return self._cloud

    @property
    def flight_lines(self) -> list[dict]:
        """One dict per flight line (its ends, height, times, pulse rate, points); flies the survey if needed."""
        if self._lines is None:
            self.cloud  # noqa: B018 - flying the survey fills the lines
        return self._lines

    def _inner(self):
        a = self.area
        return (a["along"][0], a["across"][0], a["along"][1], a["across"][1])

    def _axis_frame(self, xy: np.ndarray) -> np.ndarray:
        a = self.area
        rel = xy - np.asarray(a["axis_centre"])
        return np.column_stack([rel @ np.asarray(a["axis_u"]), rel @ np.asarray(a["axis_v"])])

    def _cells_inside(self, ab: np.ndarray, inset: float) -> np.ndarray:
        """Which density-cell centres (street-axis frame) lie in the corridor, ``inset`` m inside."""
        c = self.plan.axis
        return self.plan.inside(c.centre + ab[:, :1] * c.u + ab[:, 1:2] * c.v, inset)

    def _density_figures(self, acc: pc.GroundDensity) -> tuple[float, float]:
        """(open-ground density, surveyed km2): the median over open-ground cells wholly inside the
        corridor, and the area of the cells holding points whose centre is inside it."""
        inset = acc.cell / np.sqrt(2.0)
        density = acc.density(inside=lambda ab: self._cells_inside(ab, inset))
        flat = acc.occupied()
        covered = int(np.count_nonzero(self._cells_inside(acc.centres(flat), 0.0))) if flat.size else 0
        return density, covered * acc.cell ** 2 / 1e6

    def open_ground_density(self, cell: float = 2.0) -> float:
        """Median points/m2 over survey cells of pure open ground (the AHN density figure).

        Cells are laid out along the street axis and kept only when they lie wholly inside the
        surveyed corridor, so partly covered border cells do not pull the figure down.

        Parameters
        ----------
        cell : float, optional
            Cell side, m.

        Returns
        -------
        float
            Points per m2.
        """
        if self._cloud is None and self._stats is not None and cell == self._stats["density_cell"]:
            return self._stats["density"]
        acc = pc.GroundDensity(self._inner(), cell)
        acc.add(self._axis_frame(self.cloud.xyz[:, :2]), self.cloud["truth_class"])
        return self._density_figures(acc)[0]

    def surveyed_km2(self) -> float:
        """Area of the 2 m cells that hold points and whose centre lies in the corridor, km2."""
        if self._stats is None:
            acc = pc.GroundDensity(self._inner(), 2.0)
            acc.add(self._axis_frame(self.cloud.xyz[:, :2]), self.cloud["truth_class"])
            return self._density_figures(acc)[1]
        return self._stats["surveyed_km2"]

    def _counts(self) -> tuple[int, int]:
        if self._cloud is None and self._stats is not None:
            return self._stats["points"], self._stats["later_returns"]
        return len(self.cloud), int((self.cloud["return_number"] > 1).sum())

    def summary(self) -> list[str]:
        """The survey's figures in a few lines for the README: points, lines, density, corridor, CRS."""
        n, n_last = self._counts()
        return [
            f"ALS: {n:,} points in {len(self.flight_lines)} flight lines at {self.params.altitude:.0f} m, "
            f"{self.params.scan_angle_deg:.0f} deg half-angle, {self.params.strip_overlap:.0%} overlap",
            f"density on open ground {self.open_ground_density():.1f} points/m2 (target {self.params.points_per_m2:g}); "
            f"{n_last:,} later returns below vegetation",
            f"corridor of {self.plan.extent[0]:.0f} m of street, {self.plan.margin:g} m each side of its centerline, "
            f"flown in {len(self.plan.legs)} straight leg{'s' if len(self.plan.legs) != 1 else ''}: "
            f"{self.surveyed_km2():.3f} km2 surveyed",
            f"acquired {self.params.acquisition_date}, CRS EPSG:7415 (RD New + NAP), classes '{self.params.class_scheme}'",
        ]

    # -- files --------------------------------------------------------------------------------
    def write(self, out_dir) -> list[Path]:
        """Write the survey into ``out_dir``; returns the paths written.

        ``als.laz`` (streamed, atomic), ``flight_lines.csv``, ``meta.json``, ``scene.json`` (where the
        scene was kept) and ``README.md``.

        Parameters
        ----------
        out_dir : path-like
            The folder (made where missing).

        Returns
        -------
        list of Path
        """
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        date = pc.parse_date(self.params.acquisition_date)
        if self._cloud is not None:
            self._cloud.meta.update(acquisition_date=date.isoformat(), gps_time_type="standard")
        paths = [self._stream(out / "als.laz")]
        header = ["line", "point_source_id", "direction", "start_x", "start_y", "end_x", "end_y", "z", "altitude_agl",
                  "speed", "gps_time_start", "gps_time_end", "pulse_rate", "scan_frequency", "points"]
        paths.append(pc.write_csv(out / "flight_lines.csv", header, ([fl[k] for k in header] for fl in self.flight_lines)))
        paths.append(pc.write_json(out / "meta.json", self.meta()))
        if self.scene_json is not None:
            paths.append(pc.write_json(out / "scene.json", self.scene_json))
        paths.append(pc.write_text(out / "README.md", pc.readme("Simulated airborne laser scan (AHN-like)", self.seed, self.summary(), README_TEXT)))
        return paths

    def _flown(self):
        """(segment, finished line) as :func:`_fly` yields them: from the cloud when it is in memory."""
        if self._cloud is None:
            yield from _fly(self.plan, self.params, self.seed)
            return
        start = 0
        for size in self._segments:
            yield self._cloud.subset(slice(start, start + size)), None
            start += size
        for line in self._lines:
            yield None, line

    def _stream(self, path: Path) -> Path:
        """Write the survey segment by segment into ``path`` (atomic), gathering the summary's figures;
        a survey not in memory is flown as it is written."""
        from ..io.las import LasStreamWriter
        from ..io.registry import atomic_output

        _check_survey_size(self.params, *self.plan.extent, self.plan.n_lines, whole=False)
        in_memory = self._cloud is not None
        density = pc.GroundDensity(self._inner(), 2.0)
        lines, n, n_last, writer = [], 0, 0, None
        meta = {**_cloud_meta(self.params, self.plan, self.seed), "gps_time_type": "standard",
                "acquisition_date": pc.parse_date(self.params.acquisition_date).isoformat()}
        with atomic_output(path) as tmp:
            try:
                for segment, line in self._flown():
                    if line is not None:
                        lines.append(line)
                    if segment is None or not len(segment):
                        continue
                    segment = Cloud(segment.xyz, segment.columns, _as_crs(pc.NATIONAL_CRS), meta)
                    if writer is None:
                        writer = LasStreamWriter(tmp, segment, offsets=self.plan.las_offsets)
                    writer.write(segment)
                    n += len(segment)
                    n_last += int((segment["return_number"] > 1).sum())
                    density.add(self._axis_frame(segment.xyz[:, :2]), segment["truth_class"])
            finally:
                if writer is not None:
                    writer.close()
            if writer is None:
                raise DataError("the ALS survey hit nothing: no point to write")
        self._lines = self._lines if in_memory else lines
        figure, km2 = self._density_figures(density)
        self._stats = {"points": n, "later_returns": n_last, "density": figure, "density_cell": 2.0, "surveyed_km2": km2}
        return path

    def meta(self) -> dict:
        """The ``meta.json`` contents: platform, seed, CRS, date, parameters, point and density figures, area."""
        n, _ = self._counts()
        return {
            "platform": "als", "seed": self.seed, "crs": pc.NATIONAL_CRS, "acquisition_date": self.params.acquisition_date,
            "gps_time": "adjusted standard GPS time (GPS seconds - 1e9)", "params": asdict(self.params),
            "pulse_rate_hz": self.params.pulse_rate, "scan_frequency_hz": self.params.scan_frequency,
            "points": n, "open_ground_density": self.open_ground_density(), "area": self.area,
            "surveyed_km2": self.surveyed_km2(),
            "origin": self.plan.origin.tolist(), "flight_lines": len(self.flight_lines),
            "class_scheme": self.params.class_scheme,
        }


# Memory of one simulated point while the survey is built and written: its columns (about 55
# bytes), the strips and their concatenation, the LAS record buffer. A 5.8 km survey of the street's
# whole bounding box once held 15.8 GB at 90 M points (175 bytes a point); the corridor's estimate
# below is close, the margin covers the segments' concatenations.
BYTES_PER_POINT = 300
BYTES_PER_PULSE = 150  # one segment's pulse arrays (times, mirror phase, angles, rays) at once
RETURNS_PER_PULSE = 1.25  # last returns below vegetation (canopy_pass of the crowns' pulses)
# Pulses flown at once (generated; those outside the corridor are dropped before they are cast):
# a written survey holds one segment's pulses and points, whatever its area (about 0.5 GB).
SEGMENT_PULSES = 2_000_000


def estimated_points(p: ALSParams, along: float, across: float) -> float:
    """Points a survey of ``along`` x ``across`` m gives (a corridor: its length and width; first
    returns at the target density, all strips together, plus the later returns below vegetation).

    Parameters
    ----------
    p : ALSParams
        The survey's settings (density, strips, vegetation returns).
    along, across : float
        The corridor's length and width, m.

    Returns
    -------
    float
    """
    return (along + 4.0) * (across + 4.0) * p.points_per_m2 * RETURNS_PER_PULSE


def _check_survey_size(p: ALSParams, along: float, across: float, n_lines: int, whole: bool = True) -> None:
    """Refuse a survey that would not fit in memory before a pulse is cast, with its size: the
    whole survey for :attr:`ALSSurvey.cloud`, one segment when it is streamed to disk."""
    points = estimated_points(p, along, across)
    line_pulses = (along + 60.0) / p.speed * p.pulse_rate  # each line runs in and out 30 m
    segment = min(line_pulses, SEGMENT_PULSES)
    held = points if whole else min(points, segment * RETURNS_PER_PULSE)
    _params.check_memory(held * BYTES_PER_POINT + segment * BYTES_PER_PULSE,
                         f"an ALS survey of {along:.0f} x {across:.0f} m at {p.points_per_m2:g} points/m2 "
                         f"({points:.2e} points in {n_lines} flight lines{'' if whole else ', streamed'})",
                         "survey a shorter street (--length) or simulate it as several seeds")


@dataclass(frozen=True)
class _Leg:
    """One straight leg of the survey: parallel lines along ``frame.u`` that fly the corridor's
    stations [``keep[0]``, ``keep[1]``).

    ``frame.along`` / ``frame.across`` bound the leg's part of the corridor in its own frame (its
    centerline vertices, ``margin`` around them); ``vertex_along`` is those vertices' along
    position (made non-decreasing), which maps a pulse to a nearby vertex: vertex ``first + k``.
    """

    frame: pc.RoadAxis
    keep: tuple[float, float]
    offsets: tuple[float, ...]
    first: int
    vertex_along: np.ndarray


@dataclass(frozen=True)
class _SurveyPlan:
    """Where the survey flies: the street's corridor (stations, half-width ``margin``), cut into
    straight legs of parallel lines, and the flying heights."""

    scene: object
    axis: object  # the whole street's principal axis: the area's frame and the density cells'
    origin: np.ndarray
    stations: tuple[float, float]
    margin: float
    legs: tuple[_Leg, ...]
    outline: np.ndarray  # plan samples of the corridor's edges and ends (scene coordinates)
    vertex_s: np.ndarray  # station of each centerline vertex
    z_ground: float
    z_top: float

    @property
    def n_lines(self) -> int:
        """Flight lines over all legs."""
        return sum(len(leg.offsets) for leg in self.legs)

    @property
    def extent(self) -> tuple[float, float]:
        """Length and width of the corridor, m."""
        return self.stations[1] - self.stations[0], 2.0 * self.margin

    def _axis_extent(self, k: int) -> tuple[float, float]:
        c = self.axis
        w = (self.outline - c.centre) @ (c.u if k == 0 else c.v)
        return float(w.min()), float(w.max())

    @property
    def along(self) -> tuple[float, float]:
        """The corridor's extent along the street's principal axis."""
        return self._axis_extent(0)

    @property
    def across(self) -> tuple[float, float]:
        """The survey's extent across the street axis (low, high), m."""
        return self._axis_extent(1)

    @property
    def las_offsets(self) -> list[float]:
        """LAS offsets fixed by the area (not by the first segment written), so a streamed and an
        in-memory write store the same integers."""
        corners = self.outline + self.origin[:2]
        return [float(np.floor(corners[:, 0].min())), float(np.floor(corners[:, 1].min())),
                float(np.floor(self.z_ground + self.origin[2]) - 100.0)]

    def inside(self, xy: np.ndarray, inset: float = 0.0) -> np.ndarray:
        """Which plan points (scene coordinates) lie in the corridor, at least ``inset`` m inside."""
        s, d = self.scene.station(xy[:, 0], xy[:, 1])
        s_lo, s_hi = self.stations
        return (s >= s_lo + inset) & (s <= s_hi - inset) & (np.abs(d) <= self.margin - inset)


def _plan_survey(scene, rng, p: ALSParams, length: float | None) -> _SurveyPlan:
    axis = pc.road_axis(scene)
    origin = pc.scene_origin(scene)
    xy = np.asarray(scene.centerline, dtype=np.float64)[:, :2]
    vertex_s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    s_lo, s_hi = float(vertex_s[0]), float(vertex_s[-1])
    if length is not None:
        if length <= 0:
            raise ParameterError(f"length must be positive; got {length}")
        mid = 0.5 * (s_lo + s_hi)
        s_lo, s_hi = max(s_lo, mid - length / 2), min(s_hi, mid + length / 2)
    margin = p.margin
    z_ground, z_top = _survey_heights(scene, s_lo, s_hi, margin)
    S = p.line_spacing
    phase = rng.uniform(0.0, S) if S > 0 else 0.0
    ranges = _leg_ranges(xy, vertex_s, s_lo, s_hi, max(p.leg_band, 2.0 * margin))
    legs = []
    for k, (i0, i1) in enumerate(ranges):
        keep_lo = s_lo - 2.0 if k == 0 else float(vertex_s[i0])
        keep_hi = s_hi + 2.0 if k == len(ranges) - 1 else float(vertex_s[i1])
        legs.append(_leg(xy, i0, i1, (keep_lo, keep_hi), margin, phase, p))
    return _SurveyPlan(scene, axis, origin, (s_lo, s_hi), margin, tuple(legs), _outline(scene, s_lo, s_hi, margin),
                       vertex_s, z_ground, z_top)


def _survey_heights(scene, s_lo: float, s_hi: float, margin: float) -> tuple[float, float]:
    """Flight height reference (median ground under the corridor) and the height rays start at
    (just above the tallest object)."""
    st = np.linspace(s_lo, s_hi, max(21, int((s_hi - s_lo) / 20.0) + 1))
    grid_s, grid_d = np.meshgrid(st, np.linspace(-margin, margin, 11))
    gxy = scene.to_world(grid_s.ravel(), grid_d.ravel())
    ground = np.asarray(scene.ground_height(gxy[:, 0], gxy[:, 1]), dtype=np.float64)
    ground = ground[np.isfinite(ground)]
    if ground.size == 0:
        raise DataError("scene has no ground under the survey area; cannot fly an ALS survey over it")
    return float(np.median(ground)), float(ground.max()) + 100.0


def _outline(scene, s_lo: float, s_hi: float, margin: float) -> np.ndarray:
    """Plan samples of the corridor's two edges (1 m apart) and its ends: their bounding box is the
    corridor's, in any frame."""
    st = np.linspace(s_lo, s_hi, max(2, int(s_hi - s_lo) + 2))
    ends = np.linspace(-margin, margin, 11)
    s = np.concatenate([st, st, np.full(11, s_lo), np.full(11, s_hi)])
    d = np.concatenate([np.full(st.size, -margin), np.full(st.size, margin), ends, ends])
    return scene.to_world(s, d)


def _leg_ranges(xy: np.ndarray, vertex_s: np.ndarray, s_lo: float, s_hi: float, band: float) -> list[tuple[int, int]]:
    """Centerline vertex ranges (first, last; neighbours share a vertex) of straight legs: each
    leg's vertices fit in a strip ``band`` wide around their principal axis.

    A leg grows by doubling and then bisects to its last fitting vertex (the fit only worsens as a
    leg grows, give or take a bend's own shape), so planning costs O(n log n) per leg.
    """
    last = len(xy) - 1
    i_lo = int(np.clip(np.searchsorted(vertex_s, s_lo, side="right") - 1, 0, last - 1))
    i_hi = int(np.clip(np.searchsorted(vertex_s, s_hi, side="left"), i_lo + 1, last))

    def fits(i0: int, i1: int) -> bool:
        stride = max(1, (i1 - i0) // 400)  # the strip's width from at most ~400 vertices
        pts = np.vstack([xy[i0:i1:stride], xy[i1]])
        b = pc.principal_axis(pts).across
        return b[1] - b[0] <= band

    ranges, i0 = [], i_lo
    while i0 < i_hi:
        if fits(i0, i_hi):
            ranges.append((i0, i_hi))
            break
        good, n = 1, 2
        while i0 + n < i_hi and fits(i0, i0 + n):
            good, n = n, 2 * n
        bad = min(n, i_hi - i0)
        while bad - good > 1:
            mid = (good + bad) // 2
            good, bad = (mid, bad) if fits(i0, i0 + mid) else (good, mid)
        ranges.append((i0, i0 + good))
        i0 += good
    return ranges


def _leg(xy: np.ndarray, i0: int, i1: int, keep: tuple[float, float], margin: float, phase: float, p: ALSParams) -> _Leg:
    """One leg over vertices i0..i1: its frame (the principal axis of those vertices), its part of
    the corridor's bounding box in that frame, and the lines that cover it."""
    axis = pc.principal_axis(xy[i0:i1 + 1])
    rel = xy[i0:i1 + 1] - axis.centre
    a, b = rel @ axis.u, rel @ axis.v
    frame = pc.RoadAxis(axis.centre, axis.u, axis.v, (float(a.min()) - margin, float(a.max()) + margin),
                        (float(b.min()) - margin, float(b.max()) + margin))
    return _Leg(frame, keep, _line_offsets(*frame.across, phase, p), i0, np.maximum.accumulate(a))


def _line_offsets(b_lo: float, b_hi: float, phase: float, p: ALSParams) -> tuple[float, ...]:
    """Across-track offsets of the lines whose swath reaches [b_lo, b_hi], on the survey's grid of
    lines (spacing from the overlap, one random phase for the whole survey)."""
    W, S = p.half_swath, p.line_spacing
    if S == 0:
        return (0.5 * (b_lo + b_hi),) * max(1, int(round(1.0 / max(1e-9, 1 - p.strip_overlap))))
    ks = np.arange(int(np.floor((b_lo - W - phase) / S)) - 1, int(np.ceil((b_hi + W - phase) / S)) + 2)
    return tuple(float(phase + k * S) for k in ks if (phase + k * S) - W < b_hi and (phase + k * S) + W > b_lo)


def _cloud_meta(p: ALSParams, plan: _SurveyPlan, seed: int) -> dict:
    return {"sensor": "als", "acquisition_date": p.acquisition_date, "origin": plan.origin.tolist(),
            "platform": "airborne laser scanner", "seed": seed}


def simulate_als(scene, seed: int, params: ALSParams | None = None, frames: int | None = None,
                 length: float | None = None) -> ALSSurvey:
    """Plan an ALS survey of ``scene``'s corridor.

    The corridor is every spot within ``params.margin`` of the street's centerline. It is flown
    in straight legs that follow the street (see :attr:`ALSParams.leg_band`), each a block of
    parallel lines that flies only its own stretch of the corridor, so the cost grows with the
    street's length, not with its bounding box. Nothing is flown yet: :meth:`ALSSurvey.write`
    streams the survey to disk in bounded memory and :attr:`ALSSurvey.cloud` flies it into memory;
    a seed gives the same points either way.

    Parameters
    ----------
    scene : Scene
        The street (:func:`curbside.simulate.scene.generate_street`).
    seed : int
        Seed of the flight plan and the scanner.
    params : ALSParams, optional
        Sensor and flight settings; None: the defaults.
    frames : int, optional
        Not used by ALS (the ``simulate_*`` functions share one signature).
    length : float, optional
        Limits the surveyed street length (m of stations, centred); None: the whole street.

    Returns
    -------
    ALSSurvey
    """
    p = params or ALSParams()
    plan = _plan_survey(scene, np.random.default_rng(seed), p, length)
    _check_survey_size(p, *plan.extent, plan.n_lines, whole=False)
    axis, origin = plan.axis, plan.origin
    corners = plan.outline + origin[:2]
    area = {"xmin": float(corners[:, 0].min()), "ymin": float(corners[:, 1].min()), "xmax": float(corners[:, 0].max()),
            "ymax": float(corners[:, 1].max()), "axis_centre": (axis.centre + origin[:2]).tolist(),
            "axis_u": axis.u.tolist(), "axis_v": axis.v.tolist(), "along": list(plan.along), "across": list(plan.across),
            "stations": list(plan.stations), "corridor_half_width": plan.margin, "legs": len(plan.legs),
            "corridor_km2": plan.extent[0] * plan.extent[1] / 1e6}
    return ALSSurvey(plan, p, seed, area, pc.scene_json(scene))


def _fly(plan: _SurveyPlan, p: ALSParams, seed: int):
    """Yield (segment Cloud or None, finished line's record or None), leg by leg, line by line,
    segment by segment."""
    rng = np.random.default_rng(seed)
    if p.line_spacing > 0:
        rng.uniform(0.0, p.line_spacing)  # the phase, drawn again as the plan drew it
    start = _dt.datetime.combine(pc.parse_date(p.acquisition_date), _dt.time(10, 0), tzinfo=_dt.timezone.utc)
    t_survey0 = pc.adjusted_standard_gps_time(start)
    line = 0
    for leg in plan.legs:
        for offset in leg.offsets:
            yield from _fly_line(plan, leg, p, rng, line, offset, t_survey0)
            line += 1


def _fly_line(plan: _SurveyPlan, leg: _Leg, p: ALSParams, rng, line: int, offset: float, t_survey0: float):
    axis, origin = leg.frame, plan.origin
    a_lo, a_hi = axis.along
    forward = line % 2 == 0
    run_in = 30.0
    a0, a1 = (a_lo - run_in, a_hi + run_in) if forward else (a_hi + run_in, a_lo - run_in)
    duration = abs(a1 - a0) / p.speed
    n = int(duration * p.pulse_rate)
    mirror_phase = rng.uniform()
    roll_phase = rng.uniform(0, 2 * np.pi)
    strip_dz, points = None, 0
    for s0 in range(0, max(n, 1), SEGMENT_PULSES):
        pulses = _pulses(plan, leg, p, offset, np.arange(s0, min(s0 + SEGMENT_PULSES, n)), mirror_phase, roll_phase,
                         a0, forward)
        if pulses is None:
            continue
        hits, returns = _cast_pulses(plan, p, rng, line, pulses)
        if strip_dz is None:
            strip_dz = rng.normal(0.0, p.strip_z_sigma)  # one systematic offset per strip
        segment = _returns_cloud(p, rng, line, pulses, returns, strip_dz, forward, t_survey0, origin)
        points += len(segment)
        yield segment, None
    if strip_dz is None:
        rng.normal(0.0, p.strip_z_sigma)  # a line that saw nothing still draws its offset
    logger.debug("ALS line %d: %d pulses, %d points", line, n, points)
    s_xy = axis.centre + a0 * axis.u + offset * axis.v + origin[:2]
    e_xy = axis.centre + a1 * axis.u + offset * axis.v + origin[:2]
    z_air = plan.z_ground + p.altitude
    yield None, {
        "line": line, "point_source_id": line + 1, "direction": "+u" if forward else "-u",
        "start_x": s_xy[0], "start_y": s_xy[1], "end_x": e_xy[0], "end_y": e_xy[1], "z": z_air + origin[2],
        "altitude_agl": p.altitude, "speed": p.speed, "gps_time_start": t_survey0 + line * p.line_gap_s,
        "gps_time_end": t_survey0 + line * p.line_gap_s + duration, "pulse_rate": p.pulse_rate,
        "scan_frequency": p.scan_frequency, "points": points,
    }


def _pulses(plan: _SurveyPlan, leg: _Leg, p: ALSParams, offset: float, k: np.ndarray, mirror_phase: float,
            roll_phase: float, a0: float, forward: bool) -> dict | None:
    """The pulses ``k`` of one line that land in the leg's part of the corridor: time, angle,
    sensor, direction, and the centerline vertex near where each lands (the ray's station hint).

    Parameters
    ----------
    plan, leg : the survey and the leg the line belongs to.
    p : ALSParams
    offset : float
        The line's across-track offset in the leg's frame, m.
    k : ndarray
        Pulse numbers along the line.
    mirror_phase, roll_phase : float
        The line's random mirror and roll phases.
    a0 : float
        Along-track start of the line in the leg's frame, m.
    forward : bool
        Whether the line flies along +u.

    Returns
    -------
    dict or None
        Arrays of the kept pulses, or None when none lands in the corridor.
    """
    frame = leg.frame
    t = k / p.pulse_rate
    mirror = (p.scan_frequency * t + mirror_phase) % 1.0
    scan = np.radians(p.scan_angle_deg) * (4.0 * np.abs(mirror - 0.5) - 1.0)
    along = a0 + (1 if forward else -1) * p.speed * t
    # a leg sees a narrow part of the swath: keep the mirror angles that can reach the leg's box
    # (give or take the roll) before the trigonometry of the exact test
    wobble = np.radians(p.roll_wobble_deg) + 1e-9
    reach = np.arctan((np.array(frame.across) + [-2.0, 2.0] - offset) / p.altitude)
    idx = np.flatnonzero((along >= frame.along[0] - 2) & (along <= frame.along[1] + 2) &
                         (scan >= reach[0] - wobble) & (scan <= reach[1] + wobble))
    t, scan, along, mirror = t[idx], scan[idx], along[idx], mirror[idx]
    theta = scan + np.radians(p.roll_wobble_deg) * np.sin(2 * np.pi * t / 7.0 + roll_phase)  # positive towards +v
    across_nominal = offset + p.altitude * np.tan(theta)
    # the leg's bounding box, then the corridor itself: each spot is flown by one leg
    idx = np.flatnonzero((across_nominal >= frame.across[0] - 2) & (across_nominal <= frame.across[1] + 2))
    if idx.size:
        inside, hint = _in_leg(plan, leg, along[idx], across_nominal[idx])
        idx, hint = idx[inside], hint[inside]
    if idx.size == 0:
        return None
    t, theta, along, mirror = t[idx], theta[idx], along[idx], mirror[idx]
    step = p.scan_frequency / p.pulse_rate  # mirror phase advance per pulse
    edge = (np.abs(mirror - 0.5) < step) | (mirror < step) | (mirror > 1.0 - step)
    sensor = np.column_stack([frame.centre + along[:, None] * frame.u + offset * frame.v,
                              np.full(idx.size, plan.z_ground + p.altitude)])
    direction = np.column_stack([np.sin(theta)[:, None] * frame.v, -np.cos(theta)])
    return {"t": t, "theta": theta, "rising": mirror > 0.5, "edge": edge, "sensor": sensor, "direction": direction,
            "hint": hint}


def _in_leg(plan: _SurveyPlan, leg: _Leg, along: np.ndarray, across: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which nominal landing spots (leg frame) lie in the leg's part of the corridor, and the
    centerline vertex of each spot's station (the hint its ray starts its own station search from).

    The station is the centerline walk's local projection from the vertex at the spot's along
    position. Within a curve's radius it is the nearest point, so neighbouring legs split the
    corridor exactly; farther out on a curve's inner side (a margin wider than the curve's radius)
    a spot has two projections and a sliver there may be flown by two legs or by none.
    """
    f = leg.frame
    xy = f.centre + along[:, None] * f.u + across[:, None] * f.v
    guess = leg.first + np.clip(np.searchsorted(leg.vertex_along, along), 0, leg.vertex_along.size - 1)
    s, d, segment = plan.scene.station(xy[:, 0], xy[:, 1], hints=guess, segments=True)
    return (s >= leg.keep[0]) & (s < leg.keep[1]) & (np.abs(d) <= plan.margin + 2.0), segment


def _cast_pulses(plan, p: ALSParams, rng, line: int, pulses: dict):
    """First returns of the pulses, plus last returns below the crowns they passed through."""
    theta, direction = pulses["theta"], pulses["direction"]
    z_air = plan.z_ground + p.altitude
    skip = (z_air - plan.z_top) / np.cos(theta)  # nothing is above z_top: start the rays there
    theta_max = np.radians(p.scan_angle_deg)
    hits = pc.cast(plan.scene, pulses["sensor"] + skip[:, None] * direction, direction,
                   max_range=(plan.z_top - plan.z_ground + 200.0) / np.cos(theta_max + 0.1), time=line * p.line_gap_s,
                   hints=pulses["hint"])
    ray = hits.ray
    rng_dist = hits.distance + skip[ray]
    returns = [(hits, rng_dist, np.ones(len(hits), np.uint8))]
    # a pulse through a crown also returns from below it (beam footprint > leaf gaps)
    veg = np.isin(hits.classification, _VEGETATION) & (rng.uniform(size=len(hits)) < p.canopy_pass)
    number = np.ones(len(hits), np.uint8)
    if veg.any():
        below, below_range = _below_canopy(plan.scene, hits.subset(veg), direction[ray[veg]], rng_dist[veg],
                                           pulses["hint"][ray[veg]], line * p.line_gap_s)
        if len(below):
            # ``below.ray`` indexes the vegetation subset: map back to pulses and first returns
            first_idx = np.flatnonzero(veg)[below.ray]
            number[first_idx] = 2
            below.ray = ray[first_idx]
            returns.append((below, below_range, np.full(len(below), 2, np.uint8)))
    pulses["number"] = number
    return hits, returns


def _returns_cloud(p: ALSParams, rng, line: int, pulses: dict, returns, strip_dz: float, forward: bool,
                   t_survey0: float, origin: np.ndarray) -> Cloud:
    """One segment's returns as LAS-ready columns, a pulse's returns together, in pulse order."""
    t, theta, direction, number = pulses["t"], pulses["theta"], pulses["direction"], pulses["number"]
    parts = []
    for k, (h, dist, rn) in enumerate(returns):
        r, first_return = h.ray, k == 0
        noise = rng.normal(0.0, p.range_noise, len(h))
        xyz = h.point + noise[:, None] * direction[r] + [0.0, 0.0, strip_dz]
        # radar equation for an extended target: reflectance x cos(incidence) / range^2, normalised
        # at the flying height; a last return shares the pulse energy with the crown in front of it
        energy = h.reflectance * h.incidence_cos(direction[r]) * (1.0 if first_return else 0.5)
        intensity = np.clip(energy * (p.altitude / dist) ** 2 * 65535 * rng.lognormal(0, 0.1, len(h)), 0, 65535)
        cols = {
            "intensity": intensity.astype(np.uint16),
            "return_number": rn,
            "number_of_returns": number if first_return else np.full(len(h), 2, np.uint8),
            "classification": pc.national_class(h.classification, p.class_scheme),
            "gps_time": t_survey0 + line * p.line_gap_s + t[r],
            "point_source_id": np.full(len(h), line + 1, np.uint16),
            # LAS scan angle: negative on the left of the flight direction
            "scan_angle_rank": np.degrees(-theta[r] if forward else theta[r]),
            "scan_direction_flag": pulses["rising"][r].astype(np.uint8),
            "edge_of_flight_line": pulses["edge"][r].astype(np.uint8),
            "truth_class": h.classification.astype(np.uint8),
            "instance": h.instance.astype(np.int32),
        }
        if p.with_rgb:
            cols["rgb"] = pc.rgb16(h.color)
        parts.append((r, rn, Cloud(xyz + origin, cols)))
    rays = np.concatenate([r for r, _, _ in parts])
    rn_all = np.concatenate([rn for _, rn, _ in parts])
    merged = Cloud.concat([c for _, _, c in parts])
    return merged.subset(np.lexsort((rn_all, rays)))


def _below_canopy(scene, first: pc.Hits, direction: np.ndarray, first_range: np.ndarray, hints: np.ndarray,
                  time: float):
    """Continue pulses that hit vegetation: the last return from whatever lies below the crown.

    The continuation starts 0.5 m past the first hit and skips further vegetation hits (the beam
    passes through gaps), so the last return is the ground, a car or a wall under the tree.
    ``hints`` are the pulses' centerline vertices (see :func:`_in_leg`).
    """
    origin = first.point + 0.5 * direction
    remaining = first_range + 0.5
    ray_ids = np.arange(len(first))
    done = []
    for _ in range(4):
        if ray_ids.size == 0:
            break
        h = pc.cast(scene, origin, direction, max_range=300.0, time=time, hints=hints)
        hit_ids = ray_ids[h.ray]
        veg = np.isin(h.classification, _VEGETATION)
        solid = h.subset(~veg)
        solid.ray = hit_ids[~veg]
        done.append((solid, remaining[h.ray[~veg]] + solid.distance))
        # rays still in vegetation step on past that hit
        keep = h.ray[veg]
        origin = h.point[veg] + 0.5 * direction[keep]
        remaining = remaining[keep] + h.distance[veg] + 0.5
        direction = direction[keep]
        hints = hints[keep]
        ray_ids = ray_ids[keep]
    hits = pc.Hits.concat([d for d, _ in done])
    ranges = np.concatenate([r for _, r in done]) if done else np.zeros(0)
    order = np.argsort(hits.ray, kind="stable")
    return hits.subset(order), ranges[order]


README_TEXT = """\
## ALS (airborne laser scanning, AHN-like) - `curbside simulate als`

| file | contents |
|---|---|
| `als.laz` | LAS 1.4 point format 6 (7 with `--with-rgb`), EPSG:7415 (RD New + NAP heights). Columns: `intensity`, `return_number`, `number_of_returns`, `classification` (AHN codes: 1 other incl. vegetation, 2 ground incl. road/sidewalk/curb/markings, 6 building; `asprs` scheme keeps 4 bush, 5 tree), `gps_time` (adjusted standard GPS time = GPS seconds - 1e9, global-encoding bit set), `point_source_id` (flight line, 1-based), `scan_angle` (0.006 deg units, negative left of the flight direction), `scan_direction_flag`, `edge_of_flight_line`, extra dims `truth_class` (curbside class code) and `instance` (object id, 0 = none). The header creation date is the acquisition date. |
| `flight_lines.csv` | one row per flight line: id, direction, start/end (RD New), flying height (NAP), height above ground, speed, GPS time span, pulse rate, mirror frequency, points |
| `meta.json` | seed, parameters, `acquisition_date`, CRS, measured open-ground density, survey area |
| `scene.json` | the simulated street: parameters, objects, markings (with corners), agents (as the ride writes it) |

Pattern: the survey covers the street's corridor (every spot within `margin`, default 25 m, of its
centerline). A curving street is flown in straight legs that follow it; each leg is a block of
parallel flight lines with the given side overlap (default 50 %: every spot lies in two strips)
and flies only its own stretch of the corridor. An oscillating mirror sweeps a zig-zag across
track; pulse rate and mirror frequency follow from the target density (default 12 points/m2, the
AHN range is 10-14).
Pulses through tree crowns also give a last return from what lies below (return 2 of 2).
"""
