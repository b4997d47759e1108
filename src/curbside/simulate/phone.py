"""Handheld smartphone LiDAR scan of a simulated street (seed paper 002, iPhone 17 Pro).

The surveyor walks at 3 km/h, holding the phone 0.8-1.3 m above the ground and pitched down, in
a push-broom pattern: each lane (and each sidewalk) is walked once, turning round at the end and
crossing to the next, so neighbouring passes overlap. The phone's depth camera gives a small
grid of ranges (up to 5 m) per frame; points carry the scene colour (RGB) and no intensity, as the
scanning apps deliver.

Like the apps in the paper, the phone registers its frames with its IMU in a local frame that
starts at (0, 0, 0) at the first frame, z up and x along the first heading. That registration
drifts: the point of a frame taken at time t lands at ``Rz(dyaw(t)) p + (dx(t), dy(t), dz(t))``
instead of the true local position ``p``; dz reaches ``z_drift_max`` (paper: up to +-0.4 m over a
walk), dx/dy and dyaw stay small. The truth ships with the scan: the true local-to-national
transform (4x4, EPSG:7415 by default), the drift per frame, and GNSS control points on road-marking
corners and pole feet with their true and drifted local coordinates.
"""
from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .. import classes, params as _params
from ..cloud import Cloud
from ..crs import parse_crs as _as_crs
from ..errors import DataError, ParameterError
from ..io import write
from . import platforms_common as pc
from .params import declare

logger = logging.getLogger(__name__)

_ROAD_CODES = (classes.ROAD, classes.ROAD_MARKING)


@dataclass(frozen=True)
class PhoneParams:
    """Smartphone LiDAR walk (seed paper 002: iPhone 17 Pro, 3 km/h, 0.8-1.3 m above ground)."""

    length: float = declare(20.0, "street length walked per pass, m", (0, 1000.0), positive=True)
    speed_kmh: float = declare(3.0, "walking speed, km/h", (0, 20.0), positive=True)
    height_min: float = declare(0.8, "lowest device height above the ground, m", (0.1, 3.0))
    height_max: float = declare(1.3, "highest device height above the ground, m", (0.1, 3.0))
    pitch_deg: float = declare(50.0, "device tilt below the horizon, degrees", (0.0, 90.0))
    sway_deg: float = declare(12.0, "amplitude of the side-to-side sweep of the hand, degrees", (0.0, 60.0))
    sway_period_s: float = declare(3.0, "period of the side-to-side sweep, s", (0, 60.0), positive=True)
    fov_h_deg: float = declare(60.0, "horizontal field of view of the depth camera, degrees", (1.0, 120.0))
    fov_v_deg: float = declare(48.0, "vertical field of view of the depth camera, degrees", (1.0, 120.0))
    columns: int = declare(64, "depth samples per frame across", (1, 1024))
    rows: int = declare(48, "depth samples per frame up-down", (1, 1024))
    frame_rate_hz: float = declare(10.0, "depth frames kept per second", (0, 120.0), positive=True)
    max_range: float = declare(5.0, "LiDAR range limit, m", (0, 50.0), positive=True)
    range_noise: float = declare(0.004, "range error per metre of range (1 sigma), m/m", (0.0, 0.1))
    pass_spacing: float = declare(1.5, "lateral distance between neighbouring passes, m", (0.2, 10.0))
    max_passes: int = declare(0, "walk at most this many passes (0 = sidewalks and every lane)", (0, 100))
    z_drift_max: float = declare(0.4, "largest vertical IMU drift over the walk, m", (0.0, 10.0))
    xy_drift_max: float = declare(0.05, "largest horizontal IMU drift over the walk, m", (0.0, 10.0))
    yaw_drift_max_deg: float = declare(0.3, "largest heading drift over the walk, degrees", (0.0, 30.0))
    drift_correlation_s: float = declare(20.0, "time scale of the drift wander, s", (0, 3600.0), positive=True)
    gnss_sigma_xy: float = declare(0.015, "RTK GNSS horizontal error of the control points (1 sigma), m", (0.0, 1.0))
    gnss_sigma_z: float = declare(0.02, "RTK GNSS vertical error of the control points (1 sigma), m", (0.0, 1.0))
    crs: str = declare(pc.NATIONAL_CRS, "national CRS of the control points and the transform")
    acquisition_date: str = declare("2026-04-21", "date of the walk (ISO)")

    def __post_init__(self):
        _params.validate(self)
        if self.height_min > self.height_max:
            raise ParameterError(f"PhoneParams.height_min = {self.height_min} is above height_max = {self.height_max}")
        pc.parse_date(self.acquisition_date)
        crs = _as_crs(self.crs)
        horizontal = crs.sub_crs_list[0] if crs.is_compound else crs
        if horizontal.to_epsg() != 28992:
            # the scene is laid out in RD New: another CRS would need a non-rigid reprojection
            raise ParameterError(f"PhoneParams.crs = {self.crs!r}: the national frame must be RD New based "
                                 "(EPSG:7415 = RD New + NAP, or EPSG:28992)")

    @property
    def speed(self) -> float:
        """Walking speed, m/s."""
        return self.speed_kmh / 3.6


@dataclass(frozen=True)
class Drift:
    """IMU drift of the local frame per frame time: observed = Rz(yaw(t)) true + (dx, dy, dz)(t)."""

    time: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    dz: np.ndarray
    dyaw: np.ndarray

    def at(self, t) -> tuple[np.ndarray, np.ndarray]:
        """(offsets (N,3), yaw (N,)) at times ``t`` (linear between frames).

        Parameters
        ----------
        t : array of float
            Times, s.

        Returns
        -------
        offsets : (N, 3) array
        yaw : (N,) array
            Radians.
        """
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        d = np.column_stack([np.interp(t, self.time, v) for v in (self.dx, self.dy, self.dz)])
        return d, np.interp(t, self.time, self.dyaw)

    def apply(self, points, t) -> np.ndarray:
        """True local coordinates -> drifted (as the phone registers them).

        Parameters
        ----------
        points : (N, 3) array
            True local coordinates.
        t : (N,) array
            Each point's time, s.

        Returns
        -------
        (N, 3) array
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        d, yaw = self.at(np.broadcast_to(np.asarray(t, dtype=np.float64), (len(p),)))
        c, s = np.cos(yaw), np.sin(yaw)
        return np.column_stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1], p[:, 2]]) + d

    def remove(self, points, t) -> np.ndarray:
        """Drifted local coordinates -> true local (inverse of :meth:`apply`).

        Parameters
        ----------
        points : (N, 3) array
            Drifted local coordinates.
        t : (N,) array
            Each point's time, s.

        Returns
        -------
        (N, 3) array
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        d, yaw = self.at(np.broadcast_to(np.asarray(t, dtype=np.float64), (len(p),)))
        q = p - d
        c, s = np.cos(yaw), np.sin(yaw)
        return np.column_stack([c * q[:, 0] + s * q[:, 1], -s * q[:, 0] + c * q[:, 1], q[:, 2]])

    def to_json(self) -> dict:
        """The drift as a JSON-ready dict: its model in words and the samples (time, dx, dy, dz, dyaw)."""
        return {
            "model": "observed_local = Rz(dyaw(t)) @ true_local + [dx(t), dy(t), dz(t)]; linear between samples; "
                     "t = gps_time column (s since the first frame)",
            "time": self.time, "dx": self.dx, "dy": self.dy, "dz": self.dz, "dyaw": self.dyaw,
        }

    @classmethod
    def from_json(cls, obj: dict) -> "Drift":
        """The drift a :meth:`to_json` dict describes.

        Parameters
        ----------
        obj : dict
            As :meth:`to_json` writes it.

        Returns
        -------
        Drift
        """
        return cls(*(np.asarray(obj[k], dtype=np.float64) for k in ("time", "dx", "dy", "dz", "dyaw")))


@dataclass
class PhoneScan:
    """Result of :func:`simulate_phone`: drifted local cloud, truth transform, drift and control points."""

    cloud: Cloud
    local_to_national: np.ndarray
    drift: Drift
    control_points: list[dict]
    trajectory: dict
    passes: list[dict]
    params: PhoneParams
    seed: int
    origin: np.ndarray
    scene_json: dict | None = None

    def true_local_xyz(self) -> np.ndarray:
        """The cloud's coordinates with the drift removed (true local frame)."""
        return self.drift.remove(self.cloud.xyz, self.cloud["gps_time"])

    def national_xyz(self) -> np.ndarray:
        """The cloud's coordinates in the national CRS, drift removed (the truth a registration aims at)."""
        m = self.local_to_national
        return self.true_local_xyz() @ m[:3, :3].T + m[:3, 3]

    def density_near_walker(self, radius: float = 0.75, cell: float = 0.25) -> float:
        """Median points/m2 on the road in cells within ``radius`` (plan) of the walked road passes
        (of the sidewalk passes where no road pass was walked).

        Parameters
        ----------
        radius : float, optional
            Plan distance from the walked passes, m.
        cell : float, optional
            Cell side, m.

        Returns
        -------
        float
            Points per m2.
        """
        xyz = self.true_local_xyz()
        on_road = self.trajectory["on_road"]
        codes = _ROAD_CODES if on_road.any() else (classes.SIDEWALK,)
        road = np.isin(self.cloud["classification"], codes)
        track = self.trajectory["true_local"][:, :2][on_road if on_road.any() else slice(None)]
        if not road.any() or len(track) == 0:
            return 0.0
        from scipy.spatial import cKDTree

        cells, dens = pc.grid_density(xyz[road], cell)
        centres = (cells + 0.5) * cell
        near = cKDTree(track).query(centres, distance_upper_bound=radius)[0] < radius
        return float(np.median(dens[near])) if near.any() else 0.0

    def summary(self) -> list[str]:
        """The walk's figures in a few lines for the README: points, passes, density, IMU drift, control points."""
        d, _ = self.drift.at(self.trajectory["time"])  # over the frames walked
        dz, dxy = np.abs(d[:, 2]).max(), np.hypot(d[:, 0], d[:, 1]).max()
        walked = len(np.unique(self.trajectory["pass"]))
        return [
            f"phone: {len(self.cloud):,} points, {walked} of {len(self.passes)} passes over {self.params.length:g} m of street "
            f"at {self.params.speed_kmh:g} km/h, {self.trajectory['time'][-1]:.0f} s of walking",
            f"density {'on the road' if self.trajectory['on_road'].any() else 'on the sidewalk'} near the walker "
            f"{self.density_near_walker():,.0f} points/m2; RGB, no intensity",
            f"IMU drift up to {dz:.2f} m vertical, {dxy:.3f} m horizontal; "
            f"{len(self.control_points)} GNSS control points in {self.params.crs}",
        ]

    def write(self, out_dir) -> list[Path]:
        """Write the scan into ``out_dir``; returns the paths written.

        ``phone.laz``, ``control_points.csv``, ``trajectory.csv``, ``transform.json`` (truth transform and
        drift), ``meta.json``, ``scene.json`` (where the scene was kept) and ``README.md``.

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
        self.cloud.meta["acquisition_date"] = date.isoformat()
        paths = [write(self.cloud, out / "phone.laz")]
        cp_header = ["id", "kind", "feature", "corner", "x", "y", "z", "gnss_x", "gnss_y", "gnss_z",
                     "local_x", "local_y", "local_z", "observed_x", "observed_y", "observed_z", "time", "points_seen"]
        paths.append(pc.write_csv(out / "control_points.csv", cp_header, ([cp[k] for k in cp_header] for cp in self.control_points)))
        tr = self.trajectory
        rows = zip(range(len(tr["time"])), tr["time"], *tr["true_local"].T, tr["yaw"], tr["pitch"], tr["height"],
                   *tr["observed_local"].T, *tr["national"].T, tr["pass"])
        paths.append(pc.write_csv(out / "trajectory.csv",
                                  ["frame", "time", "x", "y", "z", "yaw", "pitch", "height_above_ground",
                                   "observed_x", "observed_y", "observed_z", "national_x", "national_y", "national_z", "pass"], rows))
        paths.append(pc.write_json(out / "transform.json", {
            "description": "national = local_to_national @ [true_local, 1]; true_local = drift removed from the "
                           "points' local coordinates (see drift.model)",
            "crs": self.params.crs, "local_to_national": self.local_to_national, "drift": self.drift.to_json(),
        }))
        paths.append(pc.write_json(out / "meta.json", {
            "platform": "phone", "seed": self.seed, "acquisition_date": self.params.acquisition_date,
            "crs": self.params.crs, "local_frame": "origin at the first frame's device position, z up, x along the first heading",
            "params": asdict(self.params), "points": len(self.cloud), "passes": self.passes,
            "density_near_walker": self.density_near_walker(), "origin": self.origin,
        }))
        if self.scene_json is not None:
            paths.append(pc.write_json(out / "scene.json", self.scene_json))
        paths.append(pc.write_text(out / "README.md", pc.readme("Simulated smartphone LiDAR walk", self.seed, self.summary(), README_TEXT)))
        return paths


def load_transform(path) -> tuple[np.ndarray, Drift, str]:
    """Read ``transform.json`` back: (local_to_national 4x4, drift, crs).

    Parameters
    ----------
    path : path-like
        A ``transform.json`` written by :meth:`PhoneScan.write`.

    Returns
    -------
    local_to_national : (4, 4) array
    drift : Drift
    crs : str
    """
    import json

    obj = json.loads(Path(path).read_text(encoding="utf-8"))
    return np.asarray(obj["local_to_national"], dtype=np.float64), Drift.from_json(obj["drift"]), obj["crs"]


# ---------------------------------------------------------------------------------------------
def simulate_phone(scene, seed: int, params: PhoneParams | None = None, frames: int | None = None,
                   length: float | None = None) -> PhoneScan:
    """Walk a push-broom smartphone scan over ``scene``.

    Parameters
    ----------
    scene : Scene
        The street.
    seed : int
        Seed of the walk, the drift and the sensor noise.
    params : PhoneParams, optional
        Sensor and walk settings; None: the defaults.
    frames : int, optional
        Stop after that many depth frames; None: walk every pass.
    length : float, optional
        Overrides ``params.length``, the street length walked, m.

    Returns
    -------
    PhoneScan
    """
    p = params or PhoneParams()
    if length is not None:
        p = PhoneParams(**{**asdict(p), "length": float(length)})
    rng = np.random.default_rng(seed)
    origin = pc.scene_origin(scene)
    axis_line = pc.Polyline.of(scene.centerline)
    s0, s1 = _pick_segment(scene, axis_line, p.length)
    layout = _cross_section(scene, axis_line, s0, s1)
    passes = _plan_passes(layout, p)
    waypoints, pass_of_leg, on_road_leg = _route(passes, s0, s1)
    t, position, yaw, pitch, roll, height, leg = _walk_poses(scene, axis_line, waypoints, p, rng)
    local_dirs = _device_rays(p)

    drift = _make_drift(rng, t, p)
    n_frames = len(t)
    if frames is not None:
        n_frames = max(1, min(n_frames, int(frames)))
        t, position, yaw, pitch, roll, height, leg = (a[:n_frames] for a in (t, position, yaw, pitch, roll, height, leg))
    R0 = pc.rot_z(yaw[0])
    pos0 = position[0]
    to_national = pc.homogeneous(R0, pos0 + origin)
    times = t

    cloud = _scan_walk(scene, p, local_dirs, times, position, (yaw, pitch, roll), drift, rng)
    cloud.meta = {"sensor": "smartphone lidar", "acquisition_date": p.acquisition_date, "frame": "local",
                  "national_crs": p.crs, "seed": seed}

    true_local_traj = (position - pos0) @ R0
    observed_traj = drift.apply(true_local_traj, times)
    on_road = np.asarray(on_road_leg, dtype=bool)[leg]
    trajectory = {
        "time": times, "true_local": true_local_traj, "observed_local": observed_traj,
        "national": position + origin, "yaw": yaw - yaw[0], "pitch": pitch, "height": height,
        "pass": np.asarray(pass_of_leg)[leg], "on_road": on_road,
    }
    scan = PhoneScan(cloud, to_national, drift, [], trajectory, passes, p, seed, origin, pc.scene_json(scene))
    scan.control_points = _control_points(scene, scan, rng)
    return scan


def _walk_poses(scene, axis_line: pc.Polyline, waypoints, p: PhoneParams, rng):
    """One device pose per depth frame along the route: times, positions, attitude, height, leg.

    Parameters
    ----------
    scene : Scene
        The street (its ground height carries the walker).
    axis_line : Polyline
        The street axis that ``waypoints`` are measured along.
    waypoints : list of (arclength, offset)
        The route (:func:`_route`).
    p : PhoneParams
    rng : numpy.random.Generator
        Draws the arm height, sway phase, pitch and roll (in that order).

    Returns
    -------
    t, position, yaw, pitch, roll, height, leg : arrays, one row per frame of the whole walk
    """
    route_sl = np.asarray(waypoints, dtype=np.float64)  # (K, 2) in (arclength, offset)
    route_xy = axis_line.to_world(route_sl[:, 0], route_sl[:, 1])
    leg_len = np.linalg.norm(np.diff(route_xy, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(leg_len)])
    # the whole walk is planned (and its drift drawn) even when ``frames`` keeps only its start,
    # so a short run is the beginning of the full one
    n_frames = int(cum[-1] / p.speed * p.frame_rate_hz) + 1
    t = np.arange(n_frames) / p.frame_rate_hz
    walked = np.minimum(p.speed * t, cum[-1])
    leg = np.clip(np.searchsorted(cum, walked, side="right") - 1, 0, len(leg_len) - 1)
    frac = (walked - cum[leg]) / np.maximum(leg_len[leg], 1e-12)
    xy = route_xy[leg] + frac[:, None] * (route_xy[leg + 1] - route_xy[leg])
    heading_leg = np.arctan2(*(route_xy[1:] - route_xy[:-1]).T[::-1])
    heading = _smooth_angle(heading_leg[leg], sigma=0.8 * p.frame_rate_hz)
    ground = np.asarray(scene.ground_height(xy[:, 0], xy[:, 1]), dtype=np.float64)
    if not np.all(np.isfinite(ground)):
        raise DataError("scene has no ground under part of the phone route; walk a shorter length")
    mid, amp = 0.5 * (p.height_min + p.height_max), 0.5 * (p.height_max - p.height_min)
    height = mid + amp * (0.8 * pc.smooth_random_curve(rng, t, 6.0) + 0.2 * np.sin(2 * np.pi * 1.8 * t))  # arm + steps
    height = np.clip(height, p.height_min, p.height_max)
    yaw = heading + np.radians(p.sway_deg) * np.sin(2 * np.pi * t / p.sway_period_s + rng.uniform(0, 2 * np.pi))
    pitch = np.radians(p.pitch_deg) + np.radians(1.0) * pc.smooth_random_curve(rng, t, 1.0)
    roll = np.radians(1.0) * pc.smooth_random_curve(rng, t, 1.0)
    position = np.column_stack([xy, ground + height])
    return t, position, yaw, pitch, roll, height, leg


def _device_rays(p: PhoneParams) -> np.ndarray:
    """Unit depth-camera rays in the device frame (x forward, y left, z up), row by row."""
    ax = np.radians(p.fov_h_deg) * (np.arange(p.columns) + 0.5) / p.columns - np.radians(p.fov_h_deg) / 2
    ay = np.radians(p.fov_v_deg) * (np.arange(p.rows) + 0.5) / p.rows - np.radians(p.fov_v_deg) / 2
    gx, gy = np.meshgrid(ax, ay)
    local_dirs = np.column_stack([np.ones(gx.size), -np.tan(gx.ravel()), np.tan(gy.ravel())])
    local_dirs /= np.linalg.norm(local_dirs, axis=1, keepdims=True)
    return local_dirs


def _scan_walk(scene, p: PhoneParams, local_dirs, times, position, attitude, drift, rng) -> Cloud:
    """Cast every frame's rays and return the drifted cloud in the first pose's local frame.

    Parameters
    ----------
    scene : Scene
    p : PhoneParams
    local_dirs : (R, 3) array
        Rays in the device frame (:func:`_device_rays`).
    times, position : (F,), (F, 3) arrays
        Time and world position of each frame kept.
    attitude : tuple of three (F,) arrays
        Yaw, pitch and roll of each frame, rad.
    drift : the drift drawn for the walk (``apply(local, time)``)
    rng : numpy.random.Generator
        Draws the range noise.

    Returns
    -------
    Cloud
        Points with rgb, classification, instance, gps_time and frame.
    """
    yaw, pitch, roll = attitude
    n_frames = len(times)
    R0 = pc.rot_z(yaw[0])
    pos0 = position[0]
    clouds = []
    batch = max(1, int(round(0.5 * p.frame_rate_hz)))  # agents move between ray batches of 0.5 s
    for start in range(0, n_frames, batch):
        idx = np.arange(start, min(start + batch, n_frames))
        dirs = np.concatenate([local_dirs @ pc.rot_zyx(yaw[k], pitch[k], roll[k]).T for k in idx])
        orgs = np.repeat(position[idx], len(local_dirs), axis=0)
        frame_of_ray = np.repeat(idx, len(local_dirs))
        hits = pc.cast(scene, orgs, dirs, max_range=p.max_range, time=float(times[idx].mean()))
        if len(hits) == 0:
            continue
        ray_dir = dirs[hits.ray]
        noise = rng.normal(0.0, 1.0, len(hits)) * (0.002 + p.range_noise * hits.distance)
        world = hits.point + noise[:, None] * ray_dir
        frame = frame_of_ray[hits.ray]
        true_local = (world - pos0) @ R0  # R0.T applied to rows
        observed = drift.apply(true_local, times[frame])
        clouds.append(Cloud(observed, {
            "rgb": pc.rgb16(hits.color),
            "classification": hits.classification,
            "instance": hits.instance,
            "gps_time": times[frame],
            "frame": frame.astype(np.uint32),
        }))
    if not clouds:
        raise DataError("the phone saw nothing: no ray hit the scene within max_range")
    return Cloud.concat(clouds)


def _pick_segment(scene, line: pc.Polyline, length: float) -> tuple[float, float]:
    """The stretch of street to walk: the one holding most road-marking corners, nearest the middle."""
    length = min(length, line.length)
    half = length / 2
    centres = np.arange(half, line.length - half + 1e-9, 0.5) if line.length > length else np.array([line.length / 2])
    corners = [xy for _, _, xy in _distinct_corners(scene)]
    if corners:
        s, off = line.project(np.array(corners))
        counts = np.array([np.sum((s >= c - half + 0.3) & (s <= c + half - 0.3)) for c in centres])
    else:
        counts = np.zeros(len(centres))
    score = counts - 1e-3 * np.abs(centres - line.length / 2)
    c = float(centres[np.argmax(score)])
    return c - half, c + half


def _painted_markings(scene) -> list[dict]:
    """Markings that are painted on the road (not missing, not a white patch that is no marking)."""
    return [m for m in getattr(scene, "markings", []) or [] if m.get("is_marking", True) and m.get("present", True)]


def _distinct_corners(scene) -> list[tuple[int, int, np.ndarray]]:
    """(marking id, corner index, plan xy) of painted corners a surveyor can point at.

    A corner shared with the next piece of a continuous line (edge lines come in pieces) is no
    visible corner and is left out.
    """
    from scipy.spatial import cKDTree

    painted = _painted_markings(scene)
    if not painted:
        return []
    corners = [np.asarray(mk["corners"], dtype=np.float64)[:, :2] for mk in painted]
    all_corners = np.concatenate(corners)
    owner = np.concatenate([np.full(len(c), k) for k, c in enumerate(corners)])
    tree = cKDTree(all_corners)
    out = []
    for k, (mk, cs) in enumerate(zip(painted, corners)):
        for c in range(len(cs)):
            if all(owner[j] == k for j in tree.query_ball_point(cs[c], r=0.05)):
                out.append((int(mk["id"]), c, cs[c]))
    return out


def _cross_section(scene, line: pc.Polyline, s0: float, s1: float) -> dict:
    """Lateral layout from vertical probe rays: road edges and sidewalk centres (offsets, m, left +)."""
    offsets = np.arange(-20.0, 20.0001, 0.1)
    probes = np.linspace(s0, s1, 5)
    labels = []
    for s in probes:
        xy = line.to_world(np.full(offsets.size, s), offsets)
        z = np.asarray(scene.ground_height(xy[:, 0], xy[:, 1]), dtype=np.float64)
        orgs = np.column_stack([xy, np.where(np.isfinite(z), z, 0.0) + 0.3])
        hits = pc.cast(scene, orgs, np.tile([0.0, 0.0, -1.0], (offsets.size, 1)), max_range=2.0)
        lab = np.zeros(offsets.size, np.uint8)
        lab[hits.ray] = hits.classification
        labels.append(lab)
    labels = np.array(labels)

    def fraction(codes):
        return np.isin(labels, codes).mean(axis=0)

    road = fraction(_ROAD_CODES) >= 0.5
    if not road.any():
        raise DataError("no road found across the street where the phone walk should go")
    # the road strip is the contiguous run of road offsets nearest the axis
    centre = int(np.argmin(np.where(road, np.abs(offsets), np.inf)))
    lo = hi = centre
    while lo > 0 and road[lo - 1]:
        lo -= 1
    while hi < road.size - 1 and road[hi + 1]:
        hi += 1
    right_edge, left_edge = float(offsets[lo]), float(offsets[hi])
    sidewalk = fraction([classes.SIDEWALK]) >= 0.5
    # where the markings run across the street: from the scene's marking list, else from the probes
    marking_offsets = offsets[(fraction([classes.ROAD_MARKING]) > 0) & road]
    corners = [xy for _, _, xy in _distinct_corners(scene)]
    if corners:
        ms, md = line.project(np.array(corners))
        inside = (ms >= s0) & (ms <= s1) & (md >= right_edge) & (md <= left_edge)
        if inside.any():
            marking_offsets = md[inside]
    out = {"road": (right_edge, left_edge), "sidewalk_right": None, "sidewalk_left": None,
           "marking_offsets": marking_offsets}
    for side, sel in (("sidewalk_right", offsets < right_edge), ("sidewalk_left", offsets > left_edge)):
        near = sidewalk & sel & (np.abs(offsets - (right_edge if side.endswith("right") else left_edge)) < 8.0)
        if near.any():
            # the contiguous run next to the road
            idx = np.flatnonzero(near)
            runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
            run = runs[-1] if side.endswith("right") else runs[0]
            out[side] = (float(offsets[run[0]]), float(offsets[run[-1]]))
    return out


def _plan_passes(layout: dict, p: PhoneParams) -> list[dict]:
    """Lateral offsets of the passes, right to left: right sidewalk, the lanes, left sidewalk."""
    passes = []
    if layout["sidewalk_right"]:
        a, b = layout["sidewalk_right"]
        passes.append({"offset": 0.5 * (a + b), "surface": "sidewalk_right"})
    lo, hi = layout["road"]
    inner_lo, inner_hi = lo + min(0.6, (hi - lo) / 2), hi - min(0.6, (hi - lo) / 2)
    n = max(1, int(np.ceil((inner_hi - inner_lo) / p.pass_spacing)) + 1)
    for off in np.linspace(inner_lo, inner_hi, n) if n > 1 else [0.5 * (lo + hi)]:
        passes.append({"offset": float(off), "surface": "road"})
    if layout["sidewalk_left"]:
        a, b = layout["sidewalk_left"]
        passes.append({"offset": 0.5 * (a + b), "surface": "sidewalk_left"})
    if p.max_passes:
        # keep the road passes that see most marking corners first: the control points need them
        marks = np.asarray(layout.get("marking_offsets", []), dtype=np.float64)

        def rank(k):
            near = int(np.sum(np.abs(marks - passes[k]["offset"]) < 1.5))
            return (passes[k]["surface"] != "road", -near, abs(passes[k]["offset"] - 0.5 * (lo + hi)), k)

        passes = [passes[k] for k in sorted(sorted(range(len(passes)), key=rank)[: p.max_passes])]
    for k, ps in enumerate(passes):
        ps["pass"] = k
        ps["direction"] = "+s" if k % 2 == 0 else "-s"
    return passes


def _route(passes, s0, s1):
    """Waypoints (arclength, offset): up one pass, across the street, down the next ..."""
    pts, pass_of_leg, road_leg = [], [], []
    for k, ps in enumerate(passes):
        a, b = (s0, s1) if k % 2 == 0 else (s1, s0)
        if not pts:
            pts.append((a, ps["offset"]))
        else:
            # crossing to the next pass at the end of the street stretch
            pts.append((a, ps["offset"]))
            pass_of_leg.append(k)
            road_leg.append(False)
        pts.append((b, ps["offset"]))
        pass_of_leg.append(k)
        road_leg.append(ps["surface"] == "road")
    return pts, pass_of_leg, road_leg


def _smooth_angle(angle: np.ndarray, sigma: float) -> np.ndarray:
    from scipy.ndimage import gaussian_filter1d

    un = np.unwrap(angle)
    return gaussian_filter1d(un, sigma=max(sigma, 1e-3), mode="nearest") if un.size > 1 else un


def _make_drift(rng, times, p: PhoneParams) -> Drift:
    dz = p.z_drift_max * pc.smooth_random_curve(rng, times, p.drift_correlation_s)
    cx = pc.smooth_random_curve(rng, times, p.drift_correlation_s)
    cy = pc.smooth_random_curve(rng, times, p.drift_correlation_s)
    norm = np.hypot(cx, cy).max() if times.size else 0.0
    scale = p.xy_drift_max / norm if norm > 0 else 0.0
    dyaw = np.radians(p.yaw_drift_max_deg) * pc.smooth_random_curve(rng, times, p.drift_correlation_s)
    return Drift(times.copy(), cx * scale, cy * scale, dz, dyaw)


def _pole_axes(scene) -> list[tuple[int, float, float]]:
    """(instance, x, y) of each pole's post axis in scene coordinates.

    The post is the pole's first primitive (its cylinder); a lamp's bounding box also holds its arm,
    so the box centre lies up to 1 m off the post, where no foot is.

    Parameters
    ----------
    scene : Scene
        The simulated street.

    Returns
    -------
    list of (int, float, float)
    """
    out = []
    for o in getattr(scene, "objects", []):
        if int(o["cls"]) == classes.POLE and o.get("prims"):
            post = o["prims"][0]
            out.append((int(o["instance"]), float(post[1]), float(post[2])))
    return out


def _control_points(scene, scan: PhoneScan, rng) -> list[dict]:
    """GNSS control points on features the phone saw: road-marking corners and pole feet.

    A marking corner counts as seen when >= 3 marking points lie within 5 cm of it; its observed
    (drifted) local position uses the drift at the median time of those points.
    """
    from scipy.spatial import cKDTree

    cloud = scan.cloud
    m = scan.local_to_national
    true_local = scan.true_local_xyz()
    features = []  # (kind, feature id, corner, world xyz)
    for fid, c, xy in _distinct_corners(scene):
        z = float(np.asarray(scene.ground_height(np.array([xy[0]]), np.array([xy[1]])))[0])
        features.append(("marking_corner", fid, c, np.array([xy[0], xy[1], z])))
    for inst, px, py in _pole_axes(scene):
        z = float(np.asarray(scene.ground_height(np.array([px]), np.array([py])))[0])
        features.append(("pole_foot", inst, 0, np.array([px, py, z])))
    if not features:
        return []
    origin = scan.origin
    world_to_local = np.linalg.inv(m)
    marking_pts = cloud["classification"] == classes.ROAD_MARKING
    tree = cKDTree(true_local[marking_pts, :2]) if marking_pts.any() else None
    times_marking = cloud["gps_time"][marking_pts]
    out = []
    for kind, fid, corner, world in features:
        national = world + origin
        local = world_to_local[:3, :3] @ national + world_to_local[:3, 3]
        if kind == "marking_corner":
            if tree is None:
                continue
            near = tree.query_ball_point(local[:2], r=0.05)
            if len(near) < 3:
                continue
            seen_times = times_marking[near]
        else:
            sel = cloud["instance"] == fid
            if sel.sum() < 3:
                continue
            seen_times = cloud["gps_time"][sel]
        t_seen = float(np.median(seen_times))
        observed = scan.drift.apply(local, t_seen)[0]
        gnss = national + rng.normal(0.0, 1.0, 3) * [scan.params.gnss_sigma_xy, scan.params.gnss_sigma_xy, scan.params.gnss_sigma_z]
        out.append({
            "id": len(out), "kind": kind, "feature": fid, "corner": corner,
            "x": national[0], "y": national[1], "z": national[2],
            "gnss_x": gnss[0], "gnss_y": gnss[1], "gnss_z": gnss[2],
            "local_x": local[0], "local_y": local[1], "local_z": local[2],
            "observed_x": observed[0], "observed_y": observed[1], "observed_z": observed[2],
            "time": t_seen, "points_seen": len(seen_times),
        })
    return out


README_TEXT = """\
## Phone (handheld smartphone LiDAR) - `curbside simulate phone`

| file | contents |
|---|---|
| `phone.laz` | the scan in the phone's LOCAL frame (no CRS): origin at the first frame's device position, z up, x along the first heading, coordinates as the IMU registered them (with drift). Columns: `rgb` (scene colour, 16-bit), `classification` (curbside truth codes), `instance` (object id, 0 = none), `gps_time` (s since the first frame), extra dim `frame` (depth-frame number). No intensity, as smartphone apps deliver. |
| `transform.json` | `local_to_national` (4x4, national = M @ [true_local, 1]), `crs` (EPSG:7415 by default), and `drift`: per-frame samples `time, dx, dy, dz, dyaw` of the model `observed_local = Rz(dyaw(t)) @ true_local + [dx, dy, dz](t)` (linear between samples; t = `gps_time`). |
| `control_points.csv` | GNSS control points on road-marking corners and pole feet the phone saw: `x y z` true national coordinates, `gnss_x y z` with RTK noise, `local_x y z` true local frame (M @ local = national exactly), `observed_x y z` where the feature appears in `phone.laz` (drift at `time`, the median time it was seen), `points_seen`. |
| `trajectory.csv` | per depth frame: time, true local device position, yaw (relative to the first heading), pitch (down), height above ground, observed (drifted) position, national position, pass number |
| `meta.json` | seed, parameters, acquisition date, passes walked (offset from the street axis, surface), measured density |
| `scene.json` | the simulated street in scene coordinates (RD New; add `origin` from `meta.json` where it is not zero): parameters, objects, markings (with corners), agents |

Pattern: push-broom passes at 3 km/h, one per sidewalk and per lane, turning at the end of the
stretch and crossing the street to the next; the phone 0.8-1.3 m above the ground, tilted down and
swept side to side; a 64 x 48 depth grid at 10 Hz, range 5 m.
"""
