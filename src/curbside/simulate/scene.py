"""Procedural street scenes: a curved road with sidewalks, curbs, ramps, markings, objects and traffic.

One generator, :func:`generate_street`, draws every parameter it is not given from a sensible
range (declared once in :class:`StreetParams`), so ``generate_street(seed)`` alone gives a varied,
reproducible street. Geometry:

* the **ground** is a height field along the centerline: at station ``s`` and lateral offset ``d``
  (left positive) the height is the centerline height plus the cross-section profile: road with a
  2 % crown crossfall, then per side a sidewalk behind a vertical curb step, a smooth ramp
  (driveway / curb ramp, no step), a grass verge, or a junction mouth, then terrain; where
  ``StreetParams.parking_lane_width`` is given, that much of the road's asphalt along each kerb is
  a parking lane (labelled other ground, as SemanticKITTI labels parking) with most parked cars on it;
* **objects** are analytic primitives (oriented boxes, vertical cylinders, ellipsoids): buildings,
  walls and fences, trees (trunk + crown), bushes and hedges, poles (lamps, signs), parked cars and
  vans (body box + rounded cabin), standing pedestrians, traffic cones;
* **agents** (cars 5-15 m/s that speed up, slow down and U-turn at the street ends; pedestrians that
  walk and turn) keep their track id over time;
* **markings** (Dutch practice: 3 m dashes with 9 m gaps, 0.15 m wide; solid edge lines; zebra
  crossings) are painted rectangles in (s, d), some worn or missing, plus a few white patches that
  are not markings.

Coordinates are RD New (EPSG:28992) metres around Amsterdam, heights in metres (NAP-like), so
outputs load in QGIS as they are (``scene.origin`` is zero: no offset to add).
"""
from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass

import numpy as np

from .. import classes
from ..errors import ParameterError
from . import geometry as rc
from . import raycast
from .params import StreetParams

logger = logging.getLogger(__name__)

CRS = "EPSG:28992"
RD_ORIGIN = (121000.0, 487000.0)

# materials: name, near-infrared reflectance (0-1), RGB
MATERIALS = [
    ("none", 0.0, (0, 0, 0)),
    ("asphalt", 0.09, (62, 62, 66)),
    ("concrete", 0.28, (172, 166, 156)),
    ("curbstone", 0.33, (190, 188, 182)),
    # green vegetation is bright in the near infrared (~0.5 at 905 nm), well above concrete
    ("grass", 0.50, (82, 128, 58)),
    ("paint", 0.80, (242, 242, 238)),
    ("white_plastic", 0.60, (236, 236, 232)),
    ("brick", 0.30, (150, 72, 52)),
    ("bark", 0.22, (92, 70, 50)),
    ("foliage", 0.40, (54, 112, 44)),
    ("metal", 0.45, (125, 126, 132)),
    ("car_paint", 0.38, (90, 90, 100)),
    ("cloth", 0.25, (70, 60, 90)),
    ("cone_plastic", 0.65, (255, 110, 0)),
    ("wood", 0.30, (140, 100, 62)),
    ("plaster", 0.45, (215, 205, 185)),
]
MATERIAL_ID = {name: k for k, (name, _, _) in enumerate(MATERIALS)}
REFLECTANCE = np.array([m[1] for m in MATERIALS])
MATERIAL_RGB = np.array([m[2] for m in MATERIALS], dtype=np.uint8)

SECTION_NAMES = {rc.VERGE: "verge", rc.SIDEWALK: "sidewalk", rc.JUNCTION: "junction", rc.RAMP: "ramp"}


# ---------------------------------------------------------------------------------------------
@dataclass
class RayHits:
    """What each ray hit. ``distance`` is inf and ``hit`` False where nothing was hit in range."""

    distance: np.ndarray
    point: np.ndarray
    classification: np.ndarray
    instance: np.ndarray
    material: np.ndarray
    color: np.ndarray
    hit: np.ndarray
    normal: np.ndarray
    marking: np.ndarray  # index into scene.markings, -1 where none

    def __len__(self) -> int:
        return self.distance.shape[0]

    @property
    def reflectance(self) -> np.ndarray:
        """Reflectance of each hit, from its material."""
        return REFLECTANCE[self.material]


@dataclass
class Agent:
    """A moving road user; ``track_id`` is its instance id in every frame."""

    track_id: int
    cls: int
    kind: str
    length: float
    width: float
    height: float
    times: np.ndarray  # sample times, s
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray  # ground under the centre
    yaw: np.ndarray  # unwrapped

    def state_at(self, t: float) -> tuple[float, float, float, float]:
        """(x, y, ground z, yaw) at time t (held at the last sample beyond the simulated horizon).

        Parameters
        ----------
        t : float
            Time, s.

        Returns
        -------
        tuple of 4 floats
        """
        x = float(np.interp(t, self.times, self.x))
        y = float(np.interp(t, self.times, self.y))
        z = float(np.interp(t, self.times, self.z))
        yaw = float(np.interp(t, self.times, self.yaw))
        return x, y, z, yaw

    def box_at(self, t: float) -> tuple[float, float, float, float, float, float, float]:
        """(cx, cy, cz, length, width, height, yaw) of the agent's box at time t (cz = box centre).

        Parameters
        ----------
        t : float
            Time, s.

        Returns
        -------
        tuple of 7 floats
        """
        x, y, z, yaw = self.state_at(t)
        yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
        return (x, y, z + self.height / 2, self.length, self.width, self.height, yaw)

    def speed_at(self, t: float, dt: float = 0.1) -> float:
        """Plan speed (m/s) at time ``t``: distance moved over ``dt`` centred on ``t``.

        Parameters
        ----------
        t : float
            Time, s.
        dt : float, optional
            The interval, s.

        Returns
        -------
        float
        """
        a = self.state_at(t - dt / 2)
        b = self.state_at(t + dt / 2)
        return math.hypot(b[0] - a[0], b[1] - a[1]) / dt


# ---------------------------------------------------------------------------------------------
class Scene:
    """A generated street: ground height field, primitives, markings, agents and their truth."""

    def __init__(self, seed, length, params, centerline, sections, markings, objects, agents, scalars):
        from scipy.spatial import cKDTree

        self.seed = int(seed)
        self.length = float(length)
        self.params = params
        # StreetParams.parking_lane_width: the outer metres of the road's asphalt on each side, up to the kerb
        self.parking_width = float(getattr(params, "parking_lane_width", None) or 0.0)
        self.crs = CRS
        self.origin = np.zeros(3)  # coordinates are already RD New
        self._cl = centerline  # (M, 8) x y z s tx ty len grade
        self.centerline = np.ascontiguousarray(centerline[:, :3])
        self.sections = sections  # per side: list of dict
        self.markings = markings
        self.objects = objects  # list of dict: instance, cls, kind, box, prims
        self.agents = agents
        self._sc = scalars
        self._kd = cKDTree(centerline[:, :2])
        self._pack_sections()
        self._pack_markings()
        self._pack_primitives()

    # -- packing for the kernels ---------------------------------------------------------------
    def _pack_sections(self):
        k = max(len(self.sections[0]), len(self.sections[1]))
        sec_s = np.full((2, k + 1), 1e18)
        sec_v = np.zeros((2, k + 1, 4))
        nsec = np.zeros(2, np.int64)
        for side in range(2):
            for j, sec in enumerate(self.sections[side]):
                sec_s[side, j] = sec["s0"]
                sec_v[side, j] = (sec["kind"], sec["curb_height"], sec["sidewalk_width"], sec["ramp_width"])
            nsec[side] = len(self.sections[side])
            sec_s[side, nsec[side]] = self.sections[side][-1]["s1"] if self.sections[side] else 1e18
        self._sec_s, self._sec_v, self._nsec = sec_s, sec_v, nsec

    def _pack_markings(self, bin_size: float = 5.0):
        present = [m for m in self.markings if m["present"]]
        rows = []
        for m in present:
            rows.append((m["s0"], m["s1"], m["d0"], m["d1"], 1.0 if m["is_marking"] else 0.0, m["wear"]))
        mk = np.array(rows, dtype=np.float64).reshape(-1, 6)
        self._mk_ids = np.array([m["id"] for m in present], dtype=np.int64)
        s_lo = float(mk[:, 0].min()) if len(mk) else 0.0
        nbins = int(math.ceil(((float(mk[:, 1].max()) if len(mk) else 0.0) - s_lo) / bin_size)) + 1
        lists = [[] for _ in range(nbins)]
        for j, (s0, s1, *_rest) in enumerate(mk):
            for b in range(int((s0 - s_lo) // bin_size), int((s1 - s_lo) // bin_size) + 1):
                lists[b].append(j)
        start = np.zeros(nbins + 1, np.int64)
        start[1:] = np.cumsum([len(x) for x in lists])
        items = np.array([j for x in lists for j in x], dtype=np.int64)
        self._mk, self._mk_start, self._mk_items = mk, start, items
        self._mk_meta = np.array([s_lo, bin_size])

    def _pack_primitives(self):
        pf, pi, col = [], [], []
        for obj in self.objects:
            for prim in obj["prims"]:
                typ, cx, cy, cz, ex, ey, ez, yaw, mat, rgb = prim
                pf.append((typ, cx, cy, cz, ex, ey, ez, math.cos(yaw), math.sin(yaw)))
                pi.append((obj["cls"], obj["instance"], mat))
                col.append(rgb)
        self._pf = np.array(pf, dtype=np.float64).reshape(-1, 9)
        self._pi = np.array(pi, dtype=np.int64).reshape(-1, 3)
        self._pcol = np.array(col, dtype=np.uint8).reshape(-1, 3)
        self._prad = _plan_radius(self._pf)

    # -- geometry queries ----------------------------------------------------------------------
    def road_frame(self, s):
        """Centerline position (N,3), unit tangent (N,2) and left normal (N,2) at stations s.

        Beyond the ends the street continues straight.

        Parameters
        ----------
        s : array of float
            Stations, m.

        Returns
        -------
        position : (N, 3) array
        tangent, normal : (N, 2) arrays
        """
        s = np.atleast_1d(np.asarray(s, dtype=np.float64))
        cl = self._cl
        i = np.clip(np.searchsorted(cl[:, 3], s, side="right") - 1, 0, len(cl) - 2)
        u = s - cl[i, 3]
        pos = np.column_stack([cl[i, 0] + u * cl[i, 4], cl[i, 1] + u * cl[i, 5], cl[i, 2] + u * cl[i, 7]])
        tangent = cl[i, 4:6].copy()
        normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
        return pos, tangent, normal

    def heading(self, s) -> np.ndarray:
        """Heading (rad, from +x) of the centerline at stations ``s``.

        Parameters
        ----------
        s : array of float
            Stations, m.

        Returns
        -------
        (N,) array
        """
        _, t, _ = self.road_frame(s)
        return np.arctan2(t[:, 1], t[:, 0])

    def to_world(self, s, d) -> np.ndarray:
        """Plan positions (N,2) of stations s at lateral offsets d (left positive).

        Parameters
        ----------
        s, d : arrays of float
            Stations and lateral offsets, m.

        Returns
        -------
        (N, 2) array
        """
        pos, _, n = self.road_frame(s)
        d = np.broadcast_to(np.asarray(d, dtype=np.float64), (pos.shape[0],))
        return pos[:, :2] + d[:, None] * n

    def station(self, x, y, hints=None, segments: bool = False):
        """(s, d) of plan points: station along the centerline and signed lateral offset (left +).

        ``hints`` (one centerline vertex index per point, near its projection) replace the
        nearest-vertex search, for callers that know roughly where their points lie;
        ``segments=True`` also returns each point's centerline segment (s, d, segment).

        Parameters
        ----------
        x, y : array_like
            Plan points.
        hints : array_like of int, optional
            Start vertex per point.
        segments : bool, optional
            Also return the segment index.

        Returns
        -------
        tuple of arrays
            (s, d) or (s, d, segment).
        """
        x = np.ascontiguousarray(np.atleast_1d(np.asarray(x, dtype=np.float64)).ravel())
        y = np.ascontiguousarray(np.atleast_1d(np.asarray(y, dtype=np.float64)).ravel())
        hints = self._hints(np.column_stack([x, y])) if hints is None else self._given_hints(hints, x.shape[0])
        s, d, seg = np.empty(x.shape[0]), np.empty(x.shape[0]), np.empty(x.shape[0], np.int64)
        raycast.station_kernel(self._cl, x, y, hints, s, d, seg)
        return (s, d, seg) if segments else (s, d)

    def _profile(self, s, d):
        """(stations, height above the centerline, surface class) of the cross-section at (s, d)."""
        s = np.atleast_1d(np.asarray(s, dtype=np.float64))
        d = np.broadcast_to(np.asarray(d, dtype=np.float64), s.shape).copy()
        h = np.empty(s.shape[0])
        c = np.empty(s.shape[0], np.int64)
        raycast.profile_kernel(self._sec_s, self._sec_v, self._nsec, self._sc, s, d, h, c)
        return s, h, c

    def surface_height(self, s, d) -> np.ndarray:
        """Ground height at station s and lateral offset d.

        Parameters
        ----------
        s, d : arrays of float
            Stations and lateral offsets, m.

        Returns
        -------
        (N,) array
        """
        s, h, _ = self._profile(s, d)
        pos, _, _ = self.road_frame(s)
        return pos[:, 2] + h

    def surface_class(self, s, d) -> np.ndarray:
        """Surface class (uint8) of the cross-section at stations ``s`` and lateral offsets ``d``.

        Parameters
        ----------
        s, d : arrays of float
            Stations and lateral offsets, m.

        Returns
        -------
        (N,) uint8 array
        """
        s, _, c = self._profile(s, d)
        return self._label_parking(s, np.broadcast_to(np.asarray(d, dtype=np.float64), s.shape), c).astype(np.uint8)

    def _ground(self, x, y):
        x = np.ascontiguousarray(np.atleast_1d(np.asarray(x, dtype=np.float64)).ravel())
        y = np.ascontiguousarray(np.atleast_1d(np.asarray(y, dtype=np.float64)).ravel())
        hints = self._hints(np.column_stack([x, y]))
        z = np.empty(x.shape[0])
        cls = np.empty(x.shape[0], np.int64)
        s = np.empty(x.shape[0])
        d = np.empty(x.shape[0])
        raycast.ground_height_kernel(self._cl, self._sec_s, self._sec_v, self._nsec, self._sc, x, y, hints, z, cls, s, d)
        return z, cls, s, d

    def ground_height(self, x, y) -> np.ndarray:
        """Height (N,) of the road / sidewalk / terrain surface under plan points x, y.

        Parameters
        ----------
        x, y : arrays of float
            Plan coordinates.

        Returns
        -------
        (N,) array
        """
        return self._ground(x, y)[0]

    def ground_class(self, x, y) -> np.ndarray:
        """Surface class (ROAD, SIDEWALK, GROUND) under plan points; curb faces have no plan extent.

        Parameters
        ----------
        x, y : arrays of float
            Plan coordinates.

        Returns
        -------
        (N,) uint8 array
        """
        _, cls, s, d = self._ground(x, y)
        return self._label_parking(s, d, cls).astype(np.uint8)

    def _label_parking(self, s, d, cls):
        """``cls`` with the road of the parking lanes (StreetParams.parking_lane_width) as other ground:
        between the carriageway's edge and the kerb, outside junction mouths; unchanged without them."""
        if self.parking_width <= 0:
            return cls
        s, a = np.asarray(s, dtype=np.float64), np.abs(np.asarray(d, dtype=np.float64))
        lane = (np.asarray(cls) == classes.ROAD) & (a > self.carriage_half_width) & (a <= self.half_width)
        if not lane.any():
            return cls
        idx = np.flatnonzero(lane)
        side = np.where(np.asarray(d, dtype=np.float64)[idx] > 0.0, 0, 1)
        kind = np.empty(len(idx))
        for k in (0, 1):
            on = side == k
            n = int(self._nsec[k])
            j = np.clip(np.searchsorted(self._sec_s[k, :n], s[idx[on]], side="right") - 1, 0, n - 1)
            kind[on] = self._sec_v[k, j, 0]
        out = np.array(cls, copy=True)
        out[idx[kind != rc.JUNCTION]] = classes.GROUND
        return out

    def _hints(self, xy):
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if len(xy) > 1 and np.all(xy == xy[0]):
            _, i = self._kd.query(xy[0])
            return np.full(len(xy), int(i), np.int64)
        if len(xy) == 0:
            return np.zeros(0, np.int64)
        _, i = self._kd.query(xy)
        return np.asarray(i, dtype=np.int64)

    def _given_hints(self, hints, n: int) -> np.ndarray:
        hints = np.ascontiguousarray(np.asarray(hints, dtype=np.int64).ravel())
        if hints.shape[0] != n:
            raise ParameterError(f"{hints.shape[0]} hints for {n} points: give one centerline vertex index per point")
        return hints

    def section_at(self, side: str, s: float) -> dict:
        """The cross-section layout of ``side`` ('left' or 'right') at station s.

        Parameters
        ----------
        side : str
            ``"left"`` or ``"right"``.
        s : float
            Station, m.

        Returns
        -------
        dict
        """
        secs = self.sections[0 if side == "left" else 1]
        j = int(np.clip(np.searchsorted([x["s0"] for x in secs], s, side="right") - 1, 0, len(secs) - 1))
        return secs[j]

    @property
    def half_width(self) -> float:
        """Half the road's width up to the kerb (the carriageway and a parking lane, where there is one), m."""
        return float(self._sc[rc.SC_HALF_WIDTH])

    @property
    def carriage_half_width(self) -> float:
        """Half the carriageway's width (the road without its parking lanes), m."""
        return self.half_width - self.parking_width

    # -- primitives at a time ------------------------------------------------------------------
    def _agent_states(self, time: float) -> np.ndarray:
        """(A, 4) x, y, ground z, yaw of every agent at ``time`` (one vectorised interpolation)."""
        if getattr(self, "_agent_stack", None) is None or self._agent_stack[0] is not self.agents:
            same = all(a.times is self.agents[0].times or np.array_equal(a.times, self.agents[0].times) for a in self.agents)
            stack = np.stack([np.stack([a.x, a.y, a.z, a.yaw], axis=1) for a in self.agents]) if same else None
            self._agent_stack = (self.agents, self.agents[0].times, stack)
        _, times, stack = self._agent_stack
        if stack is None:
            return np.array([a.state_at(time) for a in self.agents])
        k = int(np.clip(np.searchsorted(times, time, side="right") - 1, 0, len(times) - 2))
        w = float(np.clip((time - times[k]) / (times[k + 1] - times[k]), 0.0, 1.0))
        return stack[:, k] * (1.0 - w) + stack[:, k + 1] * w

    def primitives_at(self, time: float, bounds=None):
        """All primitives (static + agents at ``time``): (pf (P,9), pi (P,3), colour (P,3)).

        ``bounds`` = (lo (2,), hi (2,)) leaves out agents whose centre is farther than 10 m outside.

        Parameters
        ----------
        time : float
            Time, s.
        bounds : tuple of 2 arrays, optional
            (lo (2,), hi (2,)) plan bounds.

        Returns
        -------
        pf : (P, 9) float array
        pi : (P, 3) int array
        colour : (P, 3) array
        """
        if not self.agents:
            return self._pf, self._pi, self._pcol
        pf, pi, col = [self._pf], [self._pi], [self._pcol]
        states = self._agent_states(time)
        for a, (x, y, z, yaw) in zip(self.agents, states):
            if bounds is not None and not (bounds[0][0] - 10 <= x <= bounds[1][0] + 10 and bounds[0][1] - 10 <= y <= bounds[1][1] + 10):
                continue
            for typ, cx, cy, cz, ex, ey, ez, yaw_p, mat, rgb in _agent_prims(a, x, y, z, yaw):
                pf.append(np.array([[typ, cx, cy, cz, ex, ey, ez, math.cos(yaw_p), math.sin(yaw_p)]]))
                pi.append(np.array([[a.cls, a.track_id, mat]], dtype=np.int64))
                col.append(np.array([rgb], dtype=np.uint8))
        return np.concatenate(pf), np.concatenate(pi), np.concatenate(col)

    def raycast(self, origins, directions, max_range: float = 100.0, time: float = 0.0, cell: float = 4.0,
                hints=None) -> RayHits:
        """Cast rays (unit directions) into the scene at ``time``: the first surface each ray meets.

        ``hints`` (optional, one centerline vertex index per ray, near where the ray meets the
        ground) start each ray's station search there instead of at the vertex nearest its
        origin; a search from another start may settle on another local projection, so a given
        hint can change a hit where the station is ambiguous (farther from a curve than its radius).

        Parameters
        ----------
        origins, directions : (N, 3) arrays
            Ray origins and unit directions.
        max_range : float, optional
            Longest ray, m (positive).
        time : float, optional
            Scene time, s: where the agents are.
        cell : float, optional
            Cell of the primitives' plan grid, m (doubled while the grid would exceed 2 million cells).
        hints : (N,) array of int, optional
            Start vertex per ray.

        Returns
        -------
        RayHits
        """
        origins = np.ascontiguousarray(np.asarray(origins, dtype=np.float64).reshape(-1, 3))
        dirs = np.ascontiguousarray(np.asarray(directions, dtype=np.float64).reshape(-1, 3))
        if origins.shape != dirs.shape:
            raise ParameterError(f"origins {origins.shape} and directions {dirs.shape} must have the same shape")
        if max_range <= 0:
            raise ParameterError(f"max_range must be positive; got {max_range}")
        n = origins.shape[0]
        # cull to the primitives that rays can reach, then grid them
        lo = origins[:, :2].min(axis=0) - max_range if n else np.zeros(2)
        hi = origins[:, :2].max(axis=0) + max_range if n else np.zeros(2)
        pf, pi, col = self.primitives_at(time, (lo, hi))
        rad = _plan_radius(pf)
        keep = np.flatnonzero((pf[:, 1] + rad >= lo[0]) & (pf[:, 1] - rad <= hi[0]) &
                              (pf[:, 2] + rad >= lo[1]) & (pf[:, 2] - rad <= hi[1]))
        pf_k = np.ascontiguousarray(pf[keep])
        pi_k = np.ascontiguousarray(pi[keep])
        gx0, gy0, cell, nx, ny = _grid_extent(pf_k, rad[keep], lo, hi, cell)
        z_top = float((pf_k[:, 3] + pf_k[:, 6]).max()) if len(keep) else -np.inf
        grid_meta = np.array([gx0, gy0, cell, nx, ny, z_top], dtype=np.float64)
        cell_start, cell_items, cell_zlo, cell_zhi = raycast.build_grid(pf_k, gx0, gy0, cell, nx, ny)
        hints = self._hints(origins[:, :2]) if hints is None else self._given_hints(hints, n)
        sc = self._local_scalars(lo, hi, max_range)
        out_t = np.empty(n)
        out_cls = np.empty(n, np.uint8)
        out_inst = np.empty(n, np.int32)
        out_mat = np.empty(n, np.uint8)
        out_prim = np.empty(n, np.int64)
        out_mark = np.empty(n, np.int64)
        out_normal = np.empty((n, 3))
        out_point = np.empty((n, 3))
        out_color = np.empty((n, 3), np.uint8)
        pcol_k = np.ascontiguousarray(col[keep]) if len(keep) else np.zeros((1, 3), np.uint8)
        raycast.raycast_kernel(origins, dirs, float(max_range), hints,
                          self._cl, self._sec_s, self._sec_v, self._nsec, sc,
                          self._mk, self._mk_start, self._mk_items, self._mk_meta,
                          pf_k, pi_k, grid_meta, cell_start, cell_items, cell_zlo, cell_zhi, pcol_k, MATERIAL_RGB,
                          out_t, out_cls, out_inst, out_mat, out_prim, out_mark, out_normal, out_point, out_color)
        hit = out_t < np.inf
        self._parking_hits(out_cls, out_point, hit)
        marking = out_mark
        if len(self._mk_ids):
            has = np.flatnonzero(out_mark >= 0)
            marking[has] = self._mk_ids[out_mark[has]]
        return RayHits(out_t, out_point, out_cls, out_inst, out_mat, out_color, hit, out_normal, marking)

    def _parking_hits(self, cls, point, hit):
        """Relabel in place the road hits on a parking lane as other ground (none without a lane)."""
        if self.parking_width > 0:
            road = np.flatnonzero(hit & (cls == classes.ROAD))
            s, d = self.station(point[road, 0], point[road, 1])
            cls[road] = self._label_parking(s, d, cls[road])

    def _local_scalars(self, lo, hi, reach):
        """Street scalars with the ground height band narrowed to what rays from [lo, hi] can reach.

        Rays skip the part of their path above the highest ground and stop below the lowest, so a
        tight band saves most of the marching of near-horizontal and upward rays.
        """
        sc = self._sc.copy()
        cl = self._cl
        near = (cl[:, 0] >= lo[0]) & (cl[:, 0] <= hi[0]) & (cl[:, 1] >= lo[1]) & (cl[:, 1] <= hi[1])
        if not near.any():
            return sc
        z = cl[near, 2]
        z_hi, z_lo = float(z.max()), float(z.min())
        # the street continues straight beyond its ends: include the extrapolated heights
        if near[0]:
            z_hi = max(z_hi, cl[0, 2] + abs(cl[0, 7]) * reach)
            z_lo = min(z_lo, cl[0, 2] - abs(cl[0, 7]) * reach)
        if near[-1]:
            z_hi = max(z_hi, cl[-1, 2] + abs(cl[-1, 7]) * reach)
            z_lo = min(z_lo, cl[-1, 2] - abs(cl[-1, 7]) * reach)
        sc[rc.SC_ZMAX] = z_hi + self._rise_above
        sc[rc.SC_ZMIN] = z_lo - self._drop_below
        return sc

    # -- truth ---------------------------------------------------------------------------------
    def objects_truth(self) -> list[dict]:
        """Static objects: dict(instance, cls, kind, cx, cy, cz, length, width, height, yaw); cz = box centre."""
        out = []
        for o in self.objects:
            cx, cy, cz, length, width, height, yaw = o["box"]
            out.append({"instance": o["instance"], "cls": o["cls"], "kind": o["kind"], "cx": cx, "cy": cy, "cz": cz,
                        "length": length, "width": width, "height": height, "yaw": yaw})
        return out

    def object_by_instance(self, instance: int) -> dict | None:
        """The static object with instance id ``instance``, or None.

        Parameters
        ----------
        instance : int
            Instance id.

        Returns
        -------
        dict or None
        """
        for o in self.objects:
            if o["instance"] == instance:
                return o
        return None

    def summary(self) -> dict:
        """Counts of the scene: length, road width, objects (per kind), primitives, agents, markings present."""
        kinds: dict[str, int] = {}
        for o in self.objects:
            kinds[o["kind"]] = kinds.get(o["kind"], 0) + 1
        parking = {"parking_lane_width_m": self.parking_width} if self.parking_width else {}
        return {"length_m": self.length, "road_width_m": 2 * self.carriage_half_width, **parking, "objects": len(self.objects),
                "primitives": int(self._pf.shape[0]), "agents": len(self.agents),
                "markings": sum(1 for m in self.markings if m["present"] and m["is_marking"]), "object_kinds": kinds}

    def to_json(self) -> dict:
        """The scene as a JSON-ready dict (``scene.json``): seed, CRS, parameters, centerline, objects, markings."""
        return {
            "seed": self.seed, "length": self.length, "crs": self.crs, "origin": self.origin.tolist(),
            "params": _params_json(self.params),
            "centerline": np.round(self._cl[:: max(1, len(self._cl) // 2000), [0, 1, 2, 3]], 4).tolist(),
            "sections": {side: self.sections[k] for k, side in enumerate(("left", "right"))},
            "objects": self.objects_truth(),
            "markings": [{**m, "corners": np.round(np.asarray(m["corners"]), 4).tolist()} for m in self.markings],
            "agents": [{"track_id": a.track_id, "cls": a.cls, "kind": a.kind, "length": a.length, "width": a.width,
                        "height": a.height} for a in self.agents],
            "materials": [{"id": k, "name": m[0], "reflectance": m[1], "rgb": list(m[2])} for k, m in enumerate(MATERIALS)],
        }


def _params_json(params) -> dict:
    """The street parameters of scene.json; an unset parking lane is left out (so scene.json of a
    street without one is what it was before the field existed)."""
    out = dataclasses.asdict(params)
    if out.get("parking_lane_width") is None:
        out.pop("parking_lane_width", None)
    return out


def _grid_extent(pf, rad, lo, hi, cell):
    """(x0, y0, cell, nx, ny) of the plan grid over primitives ``pf`` (plan radii ``rad``) within
    the rays' reach [lo, hi]; the cell is doubled while the grid would exceed 2 million cells."""
    if not len(pf):
        return 0.0, 0.0, cell, 1, 1
    gx0 = max(lo[0], float((pf[:, 1] - rad).min())) - 1e-3
    gy0 = max(lo[1], float((pf[:, 2] - rad).min())) - 1e-3
    gx1 = min(hi[0], float((pf[:, 1] + rad).max())) + 1e-3
    gy1 = min(hi[1], float((pf[:, 2] + rad).max())) + 1e-3
    while ((gx1 - gx0) / cell) * ((gy1 - gy0) / cell) > 2e6:
        cell *= 2
    return gx0, gy0, cell, max(1, int(math.ceil((gx1 - gx0) / cell))), max(1, int(math.ceil((gy1 - gy0) / cell)))


def _plan_radius(pf: np.ndarray) -> np.ndarray:
    box = pf[:, 0] == rc.BOX
    return np.where(box, np.hypot(pf[:, 4], pf[:, 5]), np.maximum(pf[:, 4], np.where(pf[:, 0] == rc.ELLIPSOID, pf[:, 5], 0.0)))


# ---------------------------------------------------------------------------------------------
# generation
# ---------------------------------------------------------------------------------------------
_STEP = 0.5  # centerline vertex spacing, m


def generate_street(seed: int, length: float = 200.0, params: StreetParams | None = None,
                    duration: float | None = None) -> Scene:
    """A random street of ``length`` metres; the same seed and parameters give the same scene.

    Parameters
    ----------
    seed : int
        Seed of the street and its agents.
    length : float, optional
        Street length, m (10 m to 50 km).
    params : StreetParams, optional
        Street settings; None: the defaults.
    duration : float, optional
        How long the agents are simulated, s; None: long enough for a bicycle ride of the whole
        street at 2.5 m/s, plus a minute.

    Returns
    -------
    Scene
    """
    if not (length >= 10.0):
        raise ParameterError(f"street length must be at least 10 m; got {length}")
    if length > 50_000:
        raise ParameterError(f"street length {length} m is more than 50 km; generate it in parts")
    rng = np.random.default_rng(seed)
    p = (params or StreetParams()).resolved(rng)
    gen = _Generator(rng, float(length), p)
    scene = gen.build()
    scene.seed = int(seed)
    if duration is None:
        duration = length / 2.5 + 60.0
    scene.agents = gen.agents(scene, float(duration))
    logger.debug("street seed %d: %s", seed, scene.summary())
    return scene


class _Generator:
    def __init__(self, rng, length, p: StreetParams):
        self.rng = rng
        self.length = length
        self.p = p
        self.carriage = p.road_width / 2  # the carriageway's half width: the markings and the traffic keep to it
        self.half = self.carriage + (p.parking_lane_width or 0.0)  # out to the kerb
        self.next_instance = 1
        self.objects: list[dict] = []
        self.occupied: dict[tuple[int, int], list[tuple[float, float, float]]] = {}

    # -- centerline ------------------------------------------------------------------------------
    def centerline(self):
        """Random centerline: one row per vertex (x, y, z, station, unit tangent, segment length, grade)."""
        rng, p = self.rng, self.p
        total = self.length + 2 * _STEP
        n = int(math.ceil(total / _STEP)) + 1
        s = np.arange(n) * _STEP
        kappa = np.zeros(n)
        pos = 0.0
        while pos < total:
            if rng.uniform() < p.curve_fraction:
                arc = rng.uniform(20.0, 100.0)
                radius = rng.uniform(p.min_curve_radius, max(p.min_curve_radius * 4, 300.0))
                k = rng.choice([-1.0, 1.0]) / radius
                seg = (s >= pos) & (s < pos + arc)
                # ramp the curvature in and out over 5 m (clothoid-like), no kinks
                ramp = np.clip(np.minimum(s[seg] - pos, pos + arc - s[seg]) / 5.0, 0.0, 1.0)
                kappa[seg] = k * ramp
                pos += arc
            else:
                pos += rng.uniform(30.0, 150.0)
        heading0 = rng.uniform(-math.pi, math.pi)
        heading = heading0 + np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * _STEP)])
        dx = np.cos(heading) * _STEP
        dy = np.sin(heading) * _STEP
        x0 = RD_ORIGIN[0] + rng.uniform(-1500.0, 1500.0)
        y0 = RD_ORIGIN[1] + rng.uniform(-1500.0, 1500.0)
        x = x0 + np.concatenate([[0.0], np.cumsum(0.5 * (dx[1:] + dx[:-1]))])
        y = y0 + np.concatenate([[0.0], np.cumsum(0.5 * (dy[1:] + dy[:-1]))])
        wavelength = rng.uniform(150.0, 500.0)
        phase = rng.uniform(0, 2 * math.pi)
        grade = p.max_grade * np.sin(2 * math.pi * s / wavelength + phase)
        z = rng.uniform(-1.0, 2.0) + np.concatenate([[0.0], np.cumsum(0.5 * (grade[1:] + grade[:-1]) * _STEP)])
        seg_dx = np.diff(x)
        seg_dy = np.diff(y)
        seg_len = np.hypot(seg_dx, seg_dy)
        cl = np.zeros((n, 8))
        cl[:, 0], cl[:, 1], cl[:, 2] = x, y, z
        cl[:, 3] = np.concatenate([[0.0], np.cumsum(seg_len)])
        cl[:-1, 4] = seg_dx / seg_len
        cl[:-1, 5] = seg_dy / seg_len
        cl[:-1, 6] = seg_len
        cl[:-1, 7] = np.diff(z) / seg_len
        cl[-1, 4:8] = cl[-2, 4:8]
        self.kappa = kappa
        return cl

    # -- cross sections --------------------------------------------------------------------------
    def sections(self):
        """Cross-section pieces per side (left, right) along the street, junction mouths kept open."""
        rng, p, L = self.rng, self.p, self.length
        # junctions first: both sides' layouts must leave their mouths open
        n_j = rng.poisson(p.junctions_per_km * L / 1000.0)
        junctions = []
        for _ in range(n_j * 4):
            if len(junctions) >= n_j:
                break
            sj = rng.uniform(25.0, L - 25.0) if L > 60 else None
            if sj is None or any(abs(sj - j["s"]) < 40.0 for j in junctions):
                continue
            width = rng.uniform(6.0, 10.0)
            sides = rng.choice(["left", "right", "both"], p=[0.4, 0.4, 0.2])
            junctions.append({"s": float(sj), "width": float(width), "sides": str(sides),
                              "zebra": bool(rng.uniform() < 0.5)})
        self.junctions = sorted(junctions, key=lambda j: j["s"])
        out = []
        for side in ("left", "right"):
            secs = []
            pos = -50.0
            while pos < L + 50.0:
                span = rng.uniform(0.5, 1.5) * p.stretch_length
                layout = p.sidewalk_sides
                if layout is None:
                    layout = rng.choice(["both", "left", "right", "none"], p=[0.5, 0.175, 0.175, 0.15])
                has = layout == "both" or layout == side
                cw = p.curb_height if p.curb_height is not None else rng.uniform(0.06, 0.20)
                sw = p.sidewalk_width if p.sidewalk_width is not None else rng.uniform(1.5, 4.0)
                secs.append({"s0": pos, "s1": pos + span, "kind": rc.SIDEWALK if has else rc.VERGE,
                             "curb_height": float(cw) if has else 0.0, "sidewalk_width": float(sw) if has else 0.0,
                             "ramp_width": 1.0})
                pos += span
            # ramps and driveways cut into sidewalk stretches
            n_r = rng.poisson(p.ramps_per_100m * L / 100.0)
            for _ in range(n_r):
                s0 = rng.uniform(5.0, L - 5.0)
                w = rng.uniform(2.0, 3.0) if rng.uniform() < 0.4 else rng.uniform(3.5, 7.0)
                host = _section_of(secs, s0 + w / 2)
                if host["kind"] != rc.SIDEWALK or host["s0"] > s0 - 1 or host["s1"] < s0 + w + 1:
                    continue
                secs = _overlay(secs, s0, s0 + w, {"kind": rc.RAMP, "ramp_width": float(min(p.ramp_width, host["sidewalk_width"]))})
            for j in self.junctions:
                if j["sides"] in (side, "both"):
                    secs = _overlay(secs, j["s"] - j["width"] / 2 - 2.0, j["s"] + j["width"] / 2 + 2.0,
                                    {"kind": rc.JUNCTION, "curb_height": 0.0, "sidewalk_width": 0.0})
            secs = [s for s in secs if s["s1"] - s["s0"] > 1e-6]
            for s in secs:
                s["section"] = SECTION_NAMES[s["kind"]]
            out.append(secs)
        self.secs = out
        return out

    # -- markings -------------------------------------------------------------------------------
    def markings(self, scene: Scene):
        """The painted markings (and white non-marking patches) of ``scene``: dicts with their world corners."""
        rng, p, L, half = self.rng, self.p, self.length, self.carriage
        marks = []

        def add(kind, s0, s1, d0, d1, is_marking=True, present=True):
            worn = is_marking and rng.uniform() < p.marking_worn
            wear = float(rng.uniform(0.2, 0.7)) if worn else 0.0
            marks.append({"id": len(marks), "kind": kind, "s0": float(s0), "s1": float(s1), "d0": float(d0),
                          "d1": float(d1), "is_marking": bool(is_marking), "present": bool(present),
                          "worn": bool(worn), "wear": wear})

        def junction_clear(s0, s1, side):
            for j in self.junctions:
                if j["sides"] in (side, "both") and s1 > j["s"] - j["width"] / 2 - 2 and s0 < j["s"] + j["width"] / 2 + 2:
                    return False
            return True

        if p.road_width >= 5.5:
            offset = 0.30  # edge line 0.30 m inside the road edge
            for side, sign in (("left", 1.0), ("right", -1.0)):
                s = 0.0
                while s < L:
                    s1 = min(s + 10.0, L)
                    if junction_clear(s, s1, side):
                        d_in, d_out = half - offset - 0.15, half - offset
                        d0, d1 = (d_in, d_out) if sign > 0 else (-d_out, -d_in)
                        add("edge", s, s1, d0, d1, present=rng.uniform() >= p.marking_missing)
                    s = s1
        if p.road_width >= 6.0:
            s = rng.uniform(0.0, 12.0)
            while s + 3.0 < L:
                add("dash", s, s + 3.0, -0.075, 0.075, present=rng.uniform() >= p.marking_missing)
                s += 12.0  # 3 m dash + 9 m gap
        for j in self.junctions:
            if j["zebra"] and p.road_width >= 5.0:
                s0 = j["s"] - j["width"] / 2 - 4.5
                d = -half + 0.5
                while d + 0.5 <= half - 0.4:
                    add("zebra", s0, s0 + 3.0, d, d + 0.5)
                    d += 1.0
        n_w = rng.poisson(p.white_patches_per_100m * L / 100.0)
        for _ in range(n_w):
            s0 = rng.uniform(2.0, L - 2.0)
            d0 = rng.uniform(-half + 0.6, half - 1.2)
            add("white_patch", s0, s0 + rng.uniform(0.3, 1.2), d0, d0 + rng.uniform(0.2, 0.7), is_marking=False)
        for m in marks:
            corners = scene.to_world(np.array([m["s0"], m["s1"], m["s1"], m["s0"]]),
                                     np.array([m["d0"], m["d0"], m["d1"], m["d1"]]))
            m["corners"] = corners
        return marks

    # -- placement helpers ----------------------------------------------------------------------
    def _free(self, x, y, r):
        ci, cj = int(x // 6.0), int(y // 6.0)
        for a in range(ci - 1, ci + 2):
            for b in range(cj - 1, cj + 2):
                for ox, oy, orad in self.occupied.get((a, b), ()):
                    if (x - ox) ** 2 + (y - oy) ** 2 < (r + orad) ** 2:
                        return False
        return True

    def _occupy(self, x, y, r):
        self.occupied.setdefault((int(x // 6.0), int(y // 6.0)), []).append((x, y, r))

    def _in_junction(self, s, side_sign, margin=2.0):
        for j in self.junctions:
            if j["sides"] == "both" or (j["sides"] == "left") == (side_sign > 0):
                if abs(s - j["s"]) < j["width"] / 2 + 2.0 + margin:
                    return True
        return False

    def _add(self, kind, cls, prims, box):
        inst = self.next_instance
        self.next_instance += 1
        self.objects.append({"instance": inst, "cls": int(cls), "kind": kind, "box": tuple(float(v) for v in box), "prims": prims})
        return inst

    def _frame(self, scene, s, d):
        xy = scene.to_world([s], [d])[0]
        z = float(scene.surface_height([s], [d])[0])
        yaw = float(scene.heading([s])[0])
        return float(xy[0]), float(xy[1]), z, yaw

    def _ground_min(self, scene, cx, cy, length, width, yaw):
        c, s = math.cos(yaw), math.sin(yaw)
        pts = [(cx + a * c * length / 2 - b * s * width / 2, cy + a * s * length / 2 + b * c * width / 2)
               for a in (-1, 0, 1) for b in (-1, 0, 1)]
        pts = np.array(pts)
        return float(scene.ground_height(pts[:, 0], pts[:, 1]).min())

    def _side_layout(self, s, sign):
        sec = _section_of(self.secs[0 if sign > 0 else 1], s)
        return sec

    # -- objects --------------------------------------------------------------------------------
    def objects_static(self, scene: Scene):
        """The street's fixed objects, kind by kind; the draws keep this order (one seed, one street)."""
        self.frontage = {1.0: [], -1.0: []}
        self._place_buildings(scene)
        self._place_walls(scene)
        self._place_trees(scene)
        self._place_bushes(scene)
        self._place_poles(scene)
        self._place_parked(scene)
        self._place_pedestrians(scene)
        self._place_cones(scene)

    def _place_buildings(self, scene: Scene) -> None:
        """Buildings along each side's frontage (recorded in ``self.frontage``), clear of junctions."""
        rng, p, L, half = self.rng, self.p, self.length, self.half
        for sign in (1.0, -1.0):
            s = rng.uniform(-5.0, 10.0)
            while s < L + 5.0:
                if rng.uniform() < p.building_frontage:
                    blen = rng.uniform(8.0, 25.0)
                    kmax = float(np.abs(self.kappa[int(max(0, s) / _STEP):int(min(L, s + blen) / _STEP) + 1]).max(initial=0.0))
                    if kmax > 0:
                        blen = min(blen, max(6.0, math.sqrt(2.4 / kmax)))
                    if any(self._in_junction(x, sign, 1.0) for x in np.linspace(s, s + blen, 6)):
                        s += 4.0
                        continue
                    sec = self._side_layout(s + blen / 2, sign)
                    setback = rng.uniform(0.5, 6.0)
                    front = half + sec["sidewalk_width"] + setback + (2.0 if sec["kind"] == rc.VERGE else 0.0)
                    depth = rng.uniform(8.0, 14.0)
                    height = rng.uniform(5.0, 18.0)
                    self._building(scene, s + blen / 2, sign, front, blen, depth, height)
                    self.frontage[sign].append((s, s + blen, front))
                    s += blen + rng.uniform(0.0, 6.0)
                else:
                    s += rng.uniform(6.0, 20.0)

    def _place_walls(self, scene: Scene) -> None:
        """Walls and fences behind the sidewalk."""
        rng, p, L, half = self.rng, self.p, self.length, self.half
        for _ in range(rng.poisson(p.walls_per_100m * L / 100.0)):
            sign = rng.choice([-1.0, 1.0])
            s0 = rng.uniform(0.0, L)
            wlen = rng.uniform(4.0, 18.0)
            if any(self._in_junction(x, sign, 0.5) for x in np.linspace(s0, s0 + wlen, 5)):
                continue
            sec = self._side_layout(s0 + wlen / 2, sign)
            a = half + sec["sidewalk_width"] + rng.uniform(0.3, 1.0) + (1.0 if sec["kind"] == rc.VERGE else 0.0)
            fence = rng.uniform() < 0.5
            self._wall(scene, s0 + wlen / 2, sign, a, wlen, fence)

    def _roadside_spots(self, per_100m: float, junction_margin: float = 2.0):
        """Yield (side sign, station, side layout) for a Poisson count of objects at ``per_100m``
        along the street, skipping those that fall in a junction; the caller draws the rest."""
        rng, L = self.rng, self.length
        for _ in range(rng.poisson(per_100m * L / 100.0)):
            sign = rng.choice([-1.0, 1.0])
            s = rng.uniform(0.0, L)
            if self._in_junction(s, sign, junction_margin):
                continue
            yield sign, s, self._side_layout(s, sign)

    def _place_trees(self, scene: Scene) -> None:
        """Street trees: in a wide sidewalk or behind it."""
        rng, half = self.rng, self.half
        for sign, s, sec in self._roadside_spots(self.p.trees_per_100m):
            if sec["kind"] == rc.SIDEWALK and sec["sidewalk_width"] >= 2.2 and rng.uniform() < 0.6:
                a = half + rng.uniform(0.6, 0.9)
            else:
                a = half + sec["sidewalk_width"] + rng.uniform(0.8, 3.5)
            self._tree(scene, s, sign * a)

    def _place_bushes(self, scene: Scene) -> None:
        """Bushes and hedges behind the sidewalk."""
        rng, half = self.rng, self.half
        for sign, s, sec in self._roadside_spots(self.p.bushes_per_100m):
            a = half + sec["sidewalk_width"] + rng.uniform(0.8, 4.0)
            self._bush(scene, s, sign * a, hedge=rng.uniform() < 0.25)

    def _place_poles(self, scene: Scene) -> None:
        """Poles (lamps, signs) at the road edge."""
        rng, half = self.rng, self.half
        for sign, s, sec in self._roadside_spots(self.p.poles_per_100m, junction_margin=0.0):
            a = half + (rng.uniform(0.35, 0.6) if sec["kind"] in (rc.SIDEWALK, rc.RAMP) else rng.uniform(0.6, 1.2))
            self._pole(scene, s, sign, a, lamp=rng.uniform() < 0.55)

    def _place_parked(self, scene: Scene) -> None:
        """Parked vehicles: in the parking lanes where the street has them (StreetParams.parking_lane_width),
        else on the road where it is wide, on the verge or a parking strip."""
        rng, p, L, half = self.rng, self.p, self.length, self.half
        for _ in range(rng.poisson(p.parked_per_100m * L / 100.0)):
            sign = rng.choice([-1.0, 1.0])
            s = rng.uniform(3.0, L - 3.0)
            if self._in_junction(s, sign, 3.0):
                continue
            van = rng.uniform() < 0.25
            length, width, height = ((rng.uniform(4.8, 6.0), rng.uniform(1.9, 2.1), rng.uniform(1.9, 2.5)) if van else
                                     (rng.uniform(3.8, 4.8), rng.uniform(1.7, 1.9), rng.uniform(1.4, 1.6)))
            sec = self._side_layout(s, sign)
            if p.parking_lane_width is not None and rng.uniform() < 0.9:
                a = half - width / 2 - rng.uniform(0.1, 0.3)  # in the parking lane, along the kerb
            elif p.road_width >= 7.0 and rng.uniform() < 0.7:
                a = half - width / 2 - rng.uniform(0.15, 0.35)  # on the road, along the edge
            elif sec["kind"] == rc.VERGE:
                a = half + width / 2 + rng.uniform(0.3, 1.0)  # on the verge
            elif sec["kind"] == rc.SIDEWALK:
                a = half + sec["sidewalk_width"] + width / 2 + rng.uniform(0.5, 1.0)  # parking strip behind the sidewalk
            else:
                continue
            self._vehicle(scene, s, sign * a, length, width, height, van, flip=rng.uniform() < 0.3)

    def _place_pedestrians(self, scene: Scene) -> None:
        """Standing pedestrians on the road, the sidewalk or behind it."""
        rng, p, L, half = self.rng, self.p, self.length, self.half
        for _ in range(rng.poisson(p.pedestrians_per_100m * L / 100.0)):
            sign = rng.choice([-1.0, 1.0])
            s = rng.uniform(0.0, L)
            sec = self._side_layout(s, sign)
            u = rng.uniform()
            if u < 0.3:
                a = rng.uniform(0.0, half - 0.5)
            elif sec["kind"] in (rc.SIDEWALK, rc.RAMP) and sec["sidewalk_width"] > 1.2:
                a = half + rng.uniform(0.5, sec["sidewalk_width"] - 0.4)
            else:
                a = half + sec["sidewalk_width"] + rng.uniform(0.6, 3.0)
            self._pedestrian(scene, s, sign * a)

    def _place_cones(self, scene: Scene) -> None:
        """Cones: small groups near the road edge."""
        rng, p, L, half = self.rng, self.p, self.length, self.half
        n_c = rng.poisson(p.cones_per_100m * L / 100.0)
        placed = 0
        while placed < n_c:
            sign = rng.choice([-1.0, 1.0])
            s = rng.uniform(3.0, L - 3.0)
            group = int(rng.integers(1, 5))
            a = half - rng.uniform(0.3, 1.5)
            spacing = rng.uniform(1.5, 3.5)
            for k in range(group):
                self._cone(scene, s + k * spacing, sign * a)
            placed += group

    def _building(self, scene, s_mid, sign, front, length, depth, height):
        rng = self.rng
        x, y, _, yaw = self._frame(scene, s_mid, sign * (front + depth / 2))
        # push outward until no corner of the front lies nearer the road than ``front``
        for _ in range(3):
            c, sn = math.cos(yaw), math.sin(yaw)
            corners = np.array([(x + a * c * length / 2 - b * sn * depth / 2, y + a * sn * length / 2 + b * c * depth / 2)
                                for a in (-1, 0, 1) for b in (-1, 1)])
            _, dd = scene.station(corners[:, 0], corners[:, 1])
            deficit = front - float(np.min(sign * dd))
            if deficit <= 0.01:
                break
            _, n = scene.road_frame([s_mid])[1:]
            x += sign * n[0, 0] * (deficit + 0.05)
            y += sign * n[0, 1] * (deficit + 0.05)
        z0 = self._ground_min(scene, x, y, length, depth, yaw) - 0.3
        h = height + 0.3
        material = MATERIAL_ID["brick"] if rng.uniform() < 0.6 else MATERIAL_ID["plaster"]
        rgb = _vary(rng, MATERIAL_RGB[material], 25)
        prims = [(rc.BOX, x, y, z0 + h / 2, length / 2, depth / 2, h / 2, yaw, material, rgb)]
        self._add("building", classes.BUILDING, prims, (x, y, z0 + h / 2, length, depth, h, yaw))

    def _wall(self, scene, s_mid, sign, a, length, fence):
        rng = self.rng
        thick = rng.uniform(0.03, 0.08) if fence else rng.uniform(0.18, 0.35)
        height = rng.uniform(1.0, 2.0) if fence else rng.uniform(0.8, 2.4)
        x, y, _, yaw = self._frame(scene, s_mid, sign * (a + thick / 2))
        r = length / 2
        if not self._free(x, y, 0.3) or not self._free(*scene.to_world([s_mid - r * 0.8], [sign * a])[0], 0.3) \
                or not self._free(*scene.to_world([s_mid + r * 0.8], [sign * a])[0], 0.3):
            return
        z0 = self._ground_min(scene, x, y, length, thick, yaw) - 0.2
        h = height + 0.2
        material = MATERIAL_ID["wood"] if fence and rng.uniform() < 0.5 else (MATERIAL_ID["metal"] if fence else MATERIAL_ID["brick"])
        rgb = _vary(rng, MATERIAL_RGB[material], 20)
        prims = [(rc.BOX, x, y, z0 + h / 2, length / 2, thick / 2, h / 2, yaw, material, rgb)]
        for k in np.linspace(-0.8, 0.8, 5):
            self._occupy(*scene.to_world([s_mid + k * r], [sign * a])[0], 0.4)
        self._add("fence" if fence else "wall", classes.WALL, prims, (x, y, z0 + h / 2, length, thick, h, yaw))

    def _tree(self, scene, s, d):
        rng = self.rng
        x, y, zg, _ = self._frame(scene, s, d)
        r_trunk = rng.uniform(0.1, 0.3)
        if not self._free(x, y, r_trunk + 0.5):
            return
        rc_ = rng.uniform(1.2, 3.5)
        rz = rng.uniform(1.5, 4.0)
        cz = max(rng.uniform(2.0, 4.0) + 0.5 * rz, 2.8 + rz)  # crown clear of vans and pedestrians
        z0 = zg - 0.2
        prims = [(rc.CYLINDER, x, y, (z0 + zg + cz) / 2, r_trunk, r_trunk, (zg + cz - z0) / 2, 0.0, MATERIAL_ID["bark"],
                  _vary(rng, MATERIAL_RGB[MATERIAL_ID["bark"]], 15)),
                 (rc.ELLIPSOID, x, y, zg + cz, rc_, rc_ * rng.uniform(0.85, 1.0), rz, rng.uniform(0, math.pi),
                  MATERIAL_ID["foliage"], _vary(rng, MATERIAL_RGB[MATERIAL_ID["foliage"]], 25))]
        self._occupy(x, y, r_trunk + 0.5)
        top = zg + cz + rz
        self._add("tree", classes.TREE, prims, (x, y, (zg + top) / 2, 2 * rc_, 2 * rc_, top - zg, 0.0))

    def _bush(self, scene, s, d, hedge):
        rng = self.rng
        x, y, zg, yaw = self._frame(scene, s, d)
        mat = MATERIAL_ID["foliage"]
        rgb = _vary(rng, MATERIAL_RGB[mat], 25)
        if hedge:
            length, width, height = rng.uniform(3.0, 10.0), rng.uniform(0.6, 1.2), rng.uniform(0.8, 1.8)
            if not self._free(x, y, length / 2):
                return
            z0 = self._ground_min(scene, x, y, length, width, yaw) - 0.1
            h = height + (zg - z0)
            prims = [(rc.BOX, x, y, z0 + h / 2, length / 2, width / 2, h / 2, yaw, mat, rgb)]
            self._occupy(x, y, length / 2)
            self._add("hedge", classes.BUSH, prims, (x, y, z0 + h / 2, length, width, h, yaw))
            return
        ra, rb, rz = rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.2), rng.uniform(0.4, 1.0)
        r = max(ra, rb)
        if not self._free(x, y, r):
            return
        cz = zg + 0.7 * rz
        prims = [(rc.ELLIPSOID, x, y, cz, ra, rb, rz, yaw, mat, rgb)]
        self._occupy(x, y, r)
        top = cz + rz
        self._add("bush", classes.BUSH, prims, (x, y, (zg + top) / 2, 2 * ra, 2 * rb, top - zg, yaw))

    def _pole(self, scene, s, sign, a, lamp):
        rng = self.rng
        x, y, zg, yaw = self._frame(scene, s, sign * a)
        if not self._free(x, y, 0.5):
            return
        metal = MATERIAL_ID["metal"]
        rgb = _vary(rng, MATERIAL_RGB[metal], 20)
        z0 = zg - 0.2
        inward = np.array(scene.road_frame([s])[2][0]) * -sign  # towards the road
        face_yaw = math.atan2(inward[1], inward[0])
        if lamp:
            r, h = rng.uniform(0.06, 0.12), rng.uniform(5.0, 9.0)
            arm = rng.uniform(0.8, 1.8)
            prims = [(rc.CYLINDER, x, y, (z0 + zg + h) / 2, r, r, (zg + h - z0) / 2, 0.0, metal, rgb),
                     (rc.BOX, x + inward[0] * arm / 2, y + inward[1] * arm / 2, zg + h - 0.1, arm / 2, 0.05, 0.05, face_yaw, metal, rgb),
                     (rc.BOX, x + inward[0] * arm, y + inward[1] * arm, zg + h - 0.2, 0.3, 0.15, 0.08, face_yaw, metal, rgb)]
            cx, cy = x + inward[0] * (arm + 0.3 - r) / 2, y + inward[1] * (arm + 0.3 - r) / 2
            box = (cx, cy, zg + h / 2, arm + 0.3 + r, 0.3, h, face_yaw)
            kind = "lamp"
        else:
            r, h = rng.uniform(0.03, 0.05), rng.uniform(2.4, 3.2)
            plate = rng.uniform(0.4, 0.7)
            prims = [(rc.CYLINDER, x, y, (z0 + zg + h) / 2, r, r, (zg + h - z0) / 2, 0.0, metal, rgb),
                     (rc.BOX, x + inward[0] * 0.05, y + inward[1] * 0.05, zg + h - plate / 2, 0.01, plate / 2, plate / 2, face_yaw,
                      MATERIAL_ID["paint"], (230, 230, 235))]
            box = (x, y, zg + h / 2, 0.2, plate, h, face_yaw)
            kind = "sign"
        self._occupy(x, y, 0.5)
        self._add(kind, classes.POLE, prims, box)

    def _vehicle(self, scene, s, d, length, width, height, van, flip):
        rng = self.rng
        x, y, zg, yaw = self._frame(scene, s, d)
        if flip:
            yaw += math.pi
        r = math.hypot(length, width) / 2
        if not self._free(x, y, r):
            return
        z0 = self._ground_min(scene, x, y, length, width, yaw)
        color = tuple(int(c) for c in rng.choice([(200, 200, 205), (30, 30, 35), (150, 20, 25), (30, 60, 140), (120, 120, 125), (235, 235, 235)]))
        prims = _vehicle_prims(x, y, z0, yaw, length, width, height, van, color)
        self._occupy(x, y, r)
        yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
        self._add("van" if van else "car", classes.VEHICLE, prims, (x, y, z0 + height / 2, length, width, height, yaw))

    def _pedestrian(self, scene, s, d):
        rng = self.rng
        x, y, zg, yaw = self._frame(scene, s, d)
        if not self._free(x, y, 0.5):
            return
        radius, height = rng.uniform(0.17, 0.24), rng.uniform(1.55, 1.95)
        color = tuple(int(c) for c in rng.integers(20, 220, 3))
        prims = _pedestrian_prims(x, y, zg, radius, height, color)
        self._occupy(x, y, 0.5)
        self._add("pedestrian", classes.PEDESTRIAN, prims, (x, y, zg + height / 2, 2 * radius, 2 * radius, height, 0.0))

    def _cone(self, scene, s, d):
        x, y, zg, yaw = self._frame(scene, s, d)
        if not self._free(x, y, 0.3):
            return
        height = self.rng.uniform(0.5, 0.75)
        prims = _cone_prims(x, y, zg, height, yaw)
        self._occupy(x, y, 0.3)
        self._add("cone", classes.CONE, prims, (x, y, zg + height / 2, 0.38, 0.38, height, yaw))

    # -- agents ---------------------------------------------------------------------------------
    def agents(self, scene: Scene, duration: float) -> list[Agent]:
        """The moving road users over ``duration`` s: cars (speed changes, U-turns at the street's ends),
        then pedestrians (turning, kept in their band); the draws keep this order."""
        dt = 0.2  # agents are sampled at 5 Hz and interpolated (a car moves at most 3 m per sample)
        times = np.arange(0.0, duration + dt, dt)
        cars = self._moving_cars(scene, times, dt)
        return cars + self._walkers(scene, times, dt)

    def _moving_cars(self, scene: Scene, times: np.ndarray, dt: float) -> list[Agent]:
        """Cars along their lane with changing speed, turning round at the street's ends."""
        rng, p, L, half = self.rng, self.p, self.length, self.half
        agents = []
        n_cars = rng.poisson(p.moving_cars_per_100m * L / 100.0)
        if n_cars:
            lane = np.full(n_cars, max(self.carriage / 2, 1.2))
            s = rng.uniform(0.0, L, n_cars)
            direction = rng.choice([-1.0, 1.0], n_cars)
            v = rng.uniform(5.0, 15.0, n_cars)
            v_target = rng.uniform(5.0, 15.0, n_cars)
            t_next = rng.uniform(2.0, 8.0, n_cars)
            turning = np.zeros(n_cars, bool)
            phi = np.zeros(n_cars)
            s_turn = np.zeros(n_cars)
            s_lo, s_hi = min(5.0, L / 4), max(L - 5.0, 3 * L / 4)
            S = np.empty((len(times), n_cars))
            D = np.empty_like(S)
            Y = np.empty_like(S)
            for k, t in enumerate(times):
                redraw = t >= t_next
                if redraw.any():
                    v_target[redraw] = rng.uniform(5.0, 15.0, redraw.sum())
                    t_next[redraw] = t + rng.uniform(3.0, 8.0, redraw.sum())
                target = np.where(turning, 5.0, v_target)
                v = np.minimum(np.maximum(v + np.minimum(np.maximum(0.8 * (target - v), -3.0), 2.0) * dt, 5.0), 15.0)
                # straight along the lane, or on along the U-turn's half circle (arc speed v)
                s = np.where(turning, s, s + direction * v * dt)
                phi = np.where(turning, phi + v * dt / lane, 0.0)
                start = ~turning & (((direction > 0) & (s > s_hi)) | ((direction < 0) & (s < s_lo)))
                s_turn = np.where(start, s, s_turn)
                turning |= start
                done = turning & (phi >= math.pi)
                direction = np.where(done, -direction, direction)
                s = np.where(done, s_turn + direction * (phi - math.pi) * lane, s)  # carry the overshoot on
                turning &= ~done
                phi = np.where(done, 0.0, phi)
                base = np.where(direction > 0, 0.0, math.pi)
                S[k] = np.where(turning, s_turn + direction * lane * np.sin(phi), s)
                D[k] = np.where(turning, -direction * lane * np.cos(phi), -direction * lane)
                Y[k] = base + np.where(turning, phi, 0.0)
            for c in range(n_cars):
                van = rng.uniform() < 0.2
                dims = ((rng.uniform(4.8, 6.0), rng.uniform(1.9, 2.1), rng.uniform(1.9, 2.5)) if van else
                        (rng.uniform(3.8, 4.8), rng.uniform(1.7, 1.9), rng.uniform(1.4, 1.6)))
                agents.append(self._agent(scene, "van" if van else "car", classes.VEHICLE, dims, times, S[:, c], D[:, c], Y[:, c]))
        return agents

    def _walkers(self, scene: Scene, times: np.ndarray, dt: float) -> list[Agent]:
        """Pedestrians crossing, on the sidewalk or behind it, turning now and then, kept in their band."""
        rng, p, L, half = self.rng, self.p, self.length, self.half
        agents = []
        n_walk = rng.poisson(p.walkers_per_100m * L / 100.0)
        if n_walk:
            s = rng.uniform(0.0, L, n_walk)
            sign = rng.choice([-1.0, 1.0], n_walk)
            d_lo = np.empty(n_walk)
            d_hi = np.empty(n_walk)
            psi = np.empty(n_walk)
            for w in range(n_walk):
                sec = _section_of(self.secs[0 if sign[w] > 0 else 1], s[w])
                if rng.uniform() < 0.2:  # crossing and walking on the road
                    d_lo[w], d_hi[w] = -half - 0.5, half + 0.5
                    psi[w] = rng.choice([-1.0, 1.0]) * math.pi / 2
                elif sec["kind"] in (rc.SIDEWALK, rc.RAMP) and sec["sidewalk_width"] > 1.2:
                    lo, hi = half + 0.5, half + sec["sidewalk_width"] - 0.3
                    d_lo[w], d_hi[w] = (lo, hi) if sign[w] > 0 else (-hi, -lo)
                    psi[w] = rng.choice([0.0, math.pi])
                else:
                    lo, hi = half + sec["sidewalk_width"] + 0.6, half + sec["sidewalk_width"] + 4.0
                    d_lo[w], d_hi[w] = (lo, hi) if sign[w] > 0 else (-hi, -lo)
                    psi[w] = rng.uniform(-math.pi, math.pi)
            d = rng.uniform(d_lo, d_hi)
            s_min = np.maximum(s - 40.0, 1.0)
            s_max = np.minimum(s + 40.0, L - 1.0)
            speed = rng.uniform(1.0, 1.6, n_walk)
            t_turn = rng.uniform(2.0, 10.0, n_walk)
            S = np.empty((len(times), n_walk))
            D = np.empty_like(S)
            Y = np.empty_like(S)
            for k, t in enumerate(times):
                turn = t >= t_turn
                if turn.any():
                    psi[turn] += rng.normal(0.0, 1.0, turn.sum())
                    t_turn[turn] = t + rng.uniform(3.0, 10.0, turn.sum())
                s = s + speed * np.cos(psi) * dt
                d = d + speed * np.sin(psi) * dt
                out_d = (d < d_lo) | (d > d_hi)
                psi = np.where(out_d, -psi, psi)
                d = np.minimum(np.maximum(d, d_lo), d_hi)
                out_s = (s < s_min) | (s > s_max)
                psi = np.where(out_s, math.pi - psi, psi)
                s = np.minimum(np.maximum(s, s_min), s_max)
                S[k], D[k], Y[k] = s, d, psi
            for w in range(n_walk):
                dims = (0.45, 0.45, float(rng.uniform(1.55, 1.95)))
                agents.append(self._agent(scene, "pedestrian", classes.PEDESTRIAN, dims, times, S[:, w], D[:, w], Y[:, w]))
        return agents

    def _agent(self, scene, kind, cls, dims, times, s, d, yaw_rel):
        xy = scene.to_world(s, d)
        z = scene.surface_height(s, d)
        heading = np.unwrap(scene.heading(s) + yaw_rel)
        inst = self.next_instance
        self.next_instance += 1
        length, width, height = (float(v) for v in dims)
        agent = Agent(inst, int(cls), kind, length, width, height, times, xy[:, 0].copy(), xy[:, 1].copy(), z, heading)
        agent.color = tuple(int(c) for c in self.rng.integers(20, 235, 3))
        return agent

    # -- all together ---------------------------------------------------------------------------
    def build(self) -> Scene:
        """The scene without agents: centerline, sections, markings and static objects, packed for ray casting."""
        cl = self.centerline()
        secs = self.sections()
        p = self.p
        max_curb = max([s["curb_height"] for side in secs for s in side] + [0.0])
        max_sw = max([s["sidewalk_width"] for side in secs for s in side] + [0.0])
        sc = np.zeros(rc.N_SC)
        sc[rc.SC_HALF_WIDTH] = self.half
        sc[rc.SC_CROSSFALL] = p.crossfall
        sc[rc.SC_SW_SLOPE] = p.sidewalk_slope
        sc[rc.SC_TAPER] = 1.0
        sc[rc.SC_TERRAIN_SLOPE] = p.terrain_slope
        sc[rc.SC_UND_AMP] = 0.05
        sc[rc.SC_UND_PHASE] = self.rng.uniform(0, 2 * math.pi)
        # the steepest the continuous surface gets (grade + crossfall + sidewalk/terrain slopes)
        sc[rc.SC_SLOPE_BOUND] = 0.08 + p.max_grade
        rise = max_curb + p.sidewalk_slope * max_sw + max(p.terrain_slope, 0.0) * 12.0 + 0.06
        drop = self.half * p.crossfall + 0.03 + abs(min(p.terrain_slope, 0.0)) * 12.0 + 0.06 + 0.05
        sc[rc.SC_ZMAX] = float(cl[:, 2].max()) + rise + 0.05 + p.max_grade * 100.0
        sc[rc.SC_ZMIN] = float(cl[:, 2].min()) - drop - p.max_grade * 100.0
        scene = Scene(0, self.length, p, cl, secs, [], [], [], sc)
        scene._rise_above = rise + 0.05
        scene._drop_below = drop
        scene.junctions = self.junctions
        scene.markings = self.markings(scene)
        scene._pack_markings()
        self.objects_static(scene)
        scene.objects = self.objects
        scene._pack_primitives()
        return scene


def _section_of(secs, s):
    for sec in secs:
        if sec["s0"] <= s < sec["s1"]:
            return sec
    return secs[0] if s < secs[0]["s0"] else secs[-1]


def _overlay(secs, s0, s1, changes):
    """Sections with [s0, s1) replaced by copies of the covered sections updated with ``changes``."""
    out = []
    for sec in secs:
        a, b = sec["s0"], sec["s1"]
        if b <= s0 or a >= s1:
            out.append(sec)
            continue
        if a < s0:
            out.append({**sec, "s1": s0})
        out.append({**sec, **changes, "s0": max(a, s0), "s1": min(b, s1)})
        if b > s1:
            out.append({**sec, "s0": s1})
    # merge neighbours created from one overlay so a ramp is one section
    merged = []
    for sec in out:
        if merged and merged[-1]["kind"] == sec["kind"] and sec["kind"] in (rc.RAMP, rc.JUNCTION) \
                and abs(merged[-1]["s1"] - sec["s0"]) < 1e-9 and s0 <= sec["s0"] < s1:
            merged[-1] = {**merged[-1], "s1": sec["s1"]}
        else:
            merged.append(sec)
    return merged


def _vary(rng, rgb, spread):
    return tuple(int(np.clip(c + rng.integers(-spread, spread + 1), 0, 255)) for c in rgb)


def _vehicle_prims(x, y, z0, yaw, length, width, height, van, color):
    """Body box on a ground clearance, with a rounded cabin (ellipsoid) half sunk into it."""
    clearance = 0.2 if van else 0.17
    body = (0.75 if van else 0.55) * (height - clearance)
    cabin = height - clearance - body
    c, s = math.cos(yaw), math.sin(yaw)
    shift = (0.05 if van else -0.08) * length  # cabin towards the rear on a car, forward on a van
    car = MATERIAL_ID["car_paint"]
    return [(rc.BOX, x, y, z0 + clearance + body / 2, length / 2, width / 2, body / 2, yaw, car, color),
            (rc.ELLIPSOID, x + shift * c, y + shift * s, z0 + clearance + body, (0.45 if van else 0.33) * length,
             0.47 * width, cabin, yaw, car, color)]


def _pedestrian_prims(x, y, zg, radius, height, color):
    cloth = MATERIAL_ID["cloth"]
    body = 0.86 * height
    head = 0.11
    return [(rc.CYLINDER, x, y, zg + body / 2, radius, radius, body / 2, 0.0, cloth, color),
            (rc.ELLIPSOID, x, y, zg + height - head * 1.1, 0.10, 0.09, head * 1.1, 0.0, cloth, (200, 160, 130))]


def _cone_prims(x, y, zg, height, yaw):
    mat = MATERIAL_ID["cone_plastic"]
    orange = MATERIAL_RGB[mat]
    white = (240, 240, 240)
    h = height - 0.03
    return [(rc.BOX, x, y, zg + 0.015, 0.19, 0.19, 0.025, yaw, mat, tuple(int(c) for c in orange)),
            (rc.CYLINDER, x, y, zg + 0.03 + h / 6, 0.13, 0.13, h / 6, 0.0, mat, tuple(int(c) for c in orange)),
            (rc.CYLINDER, x, y, zg + 0.03 + h / 2, 0.095, 0.095, h / 6, 0.0, MATERIAL_ID["paint"], white),
            (rc.CYLINDER, x, y, zg + 0.03 + 5 * h / 6, 0.055, 0.055, h / 6, 0.0, mat, tuple(int(c) for c in orange))]


def _agent_prims(agent: Agent, x, y, zg, yaw):
    if agent.cls == classes.VEHICLE:
        return _vehicle_prims(x, y, zg, yaw, agent.length, agent.width, agent.height, agent.kind == "van",
                              getattr(agent, "color", (120, 120, 125)))
    return _pedestrian_prims(x, y, zg, 0.2, agent.height, getattr(agent, "color", (80, 80, 120)))
