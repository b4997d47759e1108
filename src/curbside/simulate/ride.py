"""A bicycle ride with a Velodyne VLP-16 through a simulated street (seed paper 000).

Seed paper 000 (Bhatia, Goel, Medury 2025, "Low-cost LiDAR mapping on bicycles") mounts a VLP-16
on a bicycle with an APX-15 GNSS/INS and rides 5 km in about 25 minutes (~3.3 m/s), 12,780 frames.
The sensor model follows the VLP-16 data sheet: 16 channels from -15 to +15 degrees, 2 degrees
apart; 0.2 degree azimuth steps at 10 Hz (1800 columns); 100 m range; about 3 cm range noise;
intensity from the material's reflectance and the incidence angle (paint bright, asphalt dark).

The bicycle rides near the right road edge (or in the right lane), swerves around obstacles on the
road, wobbles in roll and pitch, leans into curves, and pitches with the road grade. Frames are in
the sensor frame (x forward, y left, z up); each frame has its true pose and, optionally, a noisy
pose as a GNSS/INS would report it. Frames are computed on demand (``ride.frames`` is a lazy
sequence) and streamed to disk by :meth:`Ride.write`, so a 5 km ride never sits in memory.

The same ride drives a car with a Velodyne HDL-64E S2 on its roof, as KITTI records its scans
(``DriveParams``, ``curbside simulate ride --sensor hdl64``): 64 lasers from +2.0 to -24.9
degrees, 1.73 m above the road, in the right traffic lane, the body rolling outward in curves.
"""
from __future__ import annotations

import functools
import logging
import math
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from .. import classes
from ..cloud import Cloud
from ..errors import ParameterError
from ..io.poses import pose_table
from ..transforms import rotation_rpy
from . import geometry as rc
from .params import DriveParams, RideParams, sensor_params  # noqa: F401 (the ride's parameters, re-exported)
from .scene import REFLECTANCE, Scene

logger = logging.getLogger(__name__)

VLP16_ELEVATIONS_DEG = np.arange(-15.0, 16.0, 2.0)  # ring 0 (lowest) .. 15 (highest)
# HDL-64E S2 laser elevations, ring 0 (lowest) .. 63 (highest): the lower block of 32 lasers from
# -24.9 to -8.83 degrees (about 0.52 apart), the upper block of 32 from -8.33 to +2.0 degrees
# (1/3 apart), the nominal layout of the S2 manual and of KITTI's calibration (vertical field of
# view +2.0 .. -24.9 degrees). A real unit's per-laser calibration scatters around these by ~0.1.
HDL64_ELEVATIONS_DEG = np.concatenate([np.linspace(-24.9, -8.83, 32), np.linspace(-8.33, 2.0, 32)])
SENSOR_ELEVATIONS_DEG = {"vlp16": VLP16_ELEVATIONS_DEG, "hdl64": HDL64_ELEVATIONS_DEG}
SENSOR_NAMES = {"vlp16": ("velodyne_vlp16", "Velodyne VLP-16", "VLP-16"),  # meta, scene.json, summary
                "hdl64": ("velodyne_hdl64e_s2", "Velodyne HDL-64E S2", "HDL-64")}


def beam_directions(elevations_deg, azimuth_step_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit beam directions in the sensor frame, (columns*lasers, 3), with ring and column per ray.

    Column-major like the sensor fires: all channels of one azimuth, then the next azimuth.
    The head spins clockwise seen from above, starting behind the sensor (azimuth pi).

    Parameters
    ----------
    elevations_deg : sequence of float
        Each laser's elevation, degrees.
    azimuth_step_deg : float
        Azimuth step between firings, degrees.

    Returns
    -------
    directions : (columns * lasers, 3) array
    ring : (columns * lasers,) array
    column : (columns * lasers,) array
    """
    lasers = len(elevations_deg)
    columns = int(round(360.0 / azimuth_step_deg))
    az = math.pi - np.arange(columns) * math.radians(azimuth_step_deg)
    az = (az + math.pi) % (2 * math.pi) - math.pi
    el = np.radians(elevations_deg)
    A, E = np.meshgrid(az, el, indexing="ij")
    dirs = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3)
    ring = np.tile(np.arange(lasers, dtype=np.uint16), columns)
    column = np.repeat(np.arange(columns), lasers)
    return dirs, ring, column


def vlp16_directions(azimuth_step_deg: float = 0.2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The VLP-16's beams (:func:`beam_directions` of its 16 channels, -15..+15 degrees).

    Parameters
    ----------
    azimuth_step_deg : float, optional
        Azimuth step, degrees.

    Returns
    -------
    directions, ring, column
        As :func:`beam_directions`.
    """
    return beam_directions(VLP16_ELEVATIONS_DEG, azimuth_step_deg)


def rotation_zyx(yaw, pitch, roll) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), sensor to world (the one convention in curbside.transforms).

    Parameters
    ----------
    yaw, pitch, roll : float or array
        Radians.

    Returns
    -------
    (3, 3) or (N, 3, 3) array
    """
    return rotation_rpy(roll, pitch, yaw)


def _poses(xyz, rpy) -> np.ndarray:
    m = np.zeros((len(xyz), 4, 4))
    m[:, :3, :3] = rotation_zyx(rpy[:, 2], rpy[:, 1], rpy[:, 0])
    m[:, :3, 3] = xyz
    m[:, 3, 3] = 1.0
    return m


class FrameSequence(Sequence):
    """The ride's frames, each computed when asked for (deterministic per frame index)."""

    def __init__(self, ride: "Ride"):
        self._ride = ride

    def __len__(self) -> int:
        return self._ride.n_frames

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self._ride.frame(j) for j in range(*k.indices(len(self)))]
        k = int(k)
        if k < 0:
            k += len(self)
        if not 0 <= k < len(self):
            raise IndexError(f"frame {k} out of range 0..{len(self) - 1}")
        return self._ride.frame(k)

    def __iter__(self) -> Iterator[Cloud]:
        for k in range(len(self)):
            yield self._ride.frame(k)


class Ride:
    """A simulated ride (VLP-16 on a bicycle, or HDL-64E on a car): poses and truth up front, frames on demand."""

    def __init__(self, scene: Scene, seed: int, params: RideParams, times, stations, offsets, xyz, rpy, xyz_noisy,
                 rpy_noisy, mount_height, position):
        self.scene = scene
        self.seed = int(seed)
        self.params = params
        self.times = times
        self.stations = stations
        self.offsets = offsets
        self.mount_height = float(mount_height)
        self.position = position
        self.poses = _poses(xyz, rpy)
        self.pose_table = pose_table(times, xyz, rpy)
        self.poses_noisy = _poses(xyz_noisy, rpy_noisy) if xyz_noisy is not None else None
        self.pose_table_noisy = pose_table(times, xyz_noisy, rpy_noisy) if xyz_noisy is not None else None
        self._dirs, self._ring, self._column = beam_directions(SENSOR_ELEVATIONS_DEG[params.sensor],
                                                               params.azimuth_step_deg)
        self._azimuth = np.arctan2(self._dirs[:, 1], self._dirs[:, 0]).astype(np.float32)
        self.frame_truth = self._frame_truth()

    @property
    def n_frames(self) -> int:
        """Frames of the ride."""
        return len(self.times)

    @property
    def frames(self) -> FrameSequence:
        """The frames, computed on demand (a lazy sequence)."""
        return FrameSequence(self)

    @property
    def sensor(self) -> str:
        """The laser head: ``vlp16`` or ``hdl64``."""
        return self.params.sensor

    @property
    def sensor_name(self) -> str:
        """The sensor's full name (Velodyne VLP-16, Velodyne HDL-64E S2)."""
        return SENSOR_NAMES[self.params.sensor][1]

    @property
    def crs(self) -> str:
        """The scene's CRS (the world frame of the poses)."""
        return self.scene.crs

    # -- truth -----------------------------------------------------------------------------------
    def _frame_truth(self) -> list[dict]:
        scene = self.scene
        half = scene.half_width
        out = []
        for k, (s, d) in enumerate(zip(self.stations, self.offsets)):
            for side in ("left", "right"):
                sec = scene.section_at(side, s)
                kind = sec["kind"]
                hc = sec["curb_height"]
                if kind == rc.RAMP:
                    f = min(s - sec["s0"], sec["s1"] - s) / float(scene._sc[rc.SC_TAPER])
                    step = hc * (1.0 - min(max(f, 0.0), 1.0))
                    transition = "ramp"
                elif kind == rc.SIDEWALK:
                    step = hc
                    transition = "step" if hc > 0 else "ramp"
                else:
                    step = 0.0
                    transition = "none"
                offset = half - d if side == "left" else half + d
                out.append({"frame": k, "side": side, "sidewalk": kind in (rc.SIDEWALK, rc.RAMP),
                            "curb_offset": float(offset), "curb_height": float(step), "transition": transition,
                            "rise": float(hc) if kind in (rc.SIDEWALK, rc.RAMP) else 0.0,
                            "section": sec["section"], "station": float(s)})
        return out

    def agent_boxes(self, k: int, radius: float | None = None) -> list[dict]:
        """World boxes of the agents within ``radius`` (default max range) of the sensor in frame k.

        Parameters
        ----------
        k : int
            Frame index.
        radius : float, optional
            Plan distance from the sensor, m (default: the sensor's max range).

        Returns
        -------
        list of dict
        """
        radius = self.params.max_range if radius is None else radius
        t = float(self.times[k])
        pos = self.poses[k, :3, 3]
        agents = self.scene.agents
        if not agents:
            return []
        states = self.scene._agent_states(t)
        near = np.flatnonzero(np.hypot(states[:, 0] - pos[0], states[:, 1] - pos[1]) <= radius)
        out = []
        for j in near:
            a = agents[j]
            x, y, z, yaw = (float(v) for v in states[j])
            out.append({"frame": k, "track_id": a.track_id, "cls": a.cls, "cx": x, "cy": y, "cz": z + a.height / 2,
                        "length": a.length, "width": a.width, "height": a.height,
                        "yaw": (yaw + math.pi) % (2 * math.pi) - math.pi})
        return out

    # -- frames -----------------------------------------------------------------------------------
    def frame(self, k: int) -> Cloud:
        """Frame k in the sensor frame, with truth labels (computed now, same result every time).

        Parameters
        ----------
        k : int
            Frame index.

        Returns
        -------
        Cloud
        """
        p = self.params
        rng = np.random.default_rng([self.seed, 7919, int(k)])
        t0 = float(self.times[k])
        pose = self.poses[k]
        R, origin = pose[:3, :3], pose[:3, 3]
        n_col = p.columns
        col_time = t0 + (np.arange(n_col) / n_col) / p.frame_rate
        if p.motion_distortion and self.n_frames > 1:
            # the head turns while the bicycle moves: each column fires from its own pose
            xyz = np.column_stack([self.pose_table[c] for c in ("x", "y", "z")])
            rpy = np.column_stack([self.pose_table[c] for c in ("roll", "pitch", "yaw")])
            col_xyz = np.column_stack([np.interp(col_time, self.times, xyz[:, j]) for j in range(3)])
            col_rpy = np.column_stack([np.interp(col_time, self.times, np.unwrap(rpy[:, j])) for j in range(3)])
            col_R = rotation_zyx(col_rpy[:, 2], col_rpy[:, 1], col_rpy[:, 0])
            R_ray = col_R[self._column]
            dirs_w = np.einsum("nij,nj->ni", R_ray, self._dirs)
            origins = col_xyz[self._column]
        else:
            dirs_w = self._dirs @ R.T
            origins = np.broadcast_to(origin, dirs_w.shape)
        hits = self.scene.raycast(origins, dirs_w, max_range=p.max_range, time=t0)
        idx = np.flatnonzero(hits.distance >= p.min_range)  # inf (no hit) passes; dropped below
        idx = idx[np.isfinite(hits.distance[idx])]
        r = hits.distance[idx]
        refl = REFLECTANCE[hits.material[idx]]
        if not p.ideal:
            # weak returns fade out at long range (a 10 % target is seen to about 100 m)
            ok = (refl * (p.max_range / np.maximum(r, 1e-3)) ** 2 >= 0.1) & (rng.uniform(size=idx.size) >= p.dropout)
            idx, r, refl = idx[ok], r[ok], refl[ok]
        if not p.ideal and p.range_noise > 0:
            r = r + rng.normal(0.0, p.range_noise, idx.size)
        if p.motion_distortion and self.n_frames > 1:
            world = origins[idx] + r[:, None] * dirs_w[idx]
            xyz = (world - origin) @ R
        else:
            xyz = self._dirs[idx] * r[:, None]
        cos_inc = np.abs(np.einsum("ij,ij->i", hits.normal[idx], dirs_w[idx]))
        gain = 0.35 + 0.65 * cos_inc
        if not p.ideal:
            gain = gain * rng.lognormal(0.0, 0.08, idx.size)
        intensity = np.clip(np.round(255.0 * refl * gain), 0, 255).astype(np.uint16)
        cloud = Cloud(xyz, {
            "intensity": intensity,
            "reflectance": (intensity / 255.0).astype(np.float32),
            "ring": self._ring[idx],
            "azimuth": self._azimuth[idx],
            "gps_time": col_time[self._column[idx]],
            "classification": hits.classification[idx],
            "instance": hits.instance[idx],
        }, meta={"sensor": SENSOR_NAMES[p.sensor][0], "frame": int(k), "time": t0, "pose": pose.tolist(),
                 "frame_of_reference": "sensor (x forward, y left, z up)", "world_crs": self.scene.crs})
        return cloud

    def world_frame(self, k: int, noisy: bool = False) -> Cloud:
        """Frame k transformed into world coordinates with its true (or noisy) pose.

        Parameters
        ----------
        k : int
            Frame index.
        noisy : bool, optional
            Use the GNSS/INS pose with its errors.

        Returns
        -------
        Cloud
        """
        cloud = self.frame(k)
        pose = (self.poses_noisy if noisy and self.poses_noisy is not None else self.poses)[k]
        out = cloud.transformed(pose[:3, :3], pose[:3, 3])
        return Cloud(out.xyz, out.columns, crs=_crs(self.scene.crs), meta=out.meta)

    # -- output -----------------------------------------------------------------------------------
    def write(self, out_dir, frames: Sequence[int] | None = None) -> list[Path]:
        """Write the on-disk layout (velodyne/, labels/, poses, truth, scene.json, README.md).

        Parameters
        ----------
        out_dir : path-like
            The folder.
        frames : sequence of int, optional
            Only these frames' scans; None: every frame.

        Returns
        -------
        list of Path
        """
        from . import truth

        return truth.write_ride(self, Path(out_dir), frames)

    def summary(self) -> list[str]:
        """One line: frames, distance, rate, sensor height and where the bicycle rides."""
        dist = float(self.stations[-1] - self.stations[0]) if self.n_frames else 0.0
        verb = "riding" if self.params.platform == "bicycle" else "driving"
        where = self.position if self.params.platform == "bicycle" else (
            "right traffic lane" if self.position == "road" else "road edge")
        return [f"{self.n_frames} {SENSOR_NAMES[self.sensor][2]} frames over {dist:.0f} m at {self.params.frame_rate:g} Hz, "
                f"sensor {self.mount_height:.2f} m high, {verb} the {where}"]


@functools.lru_cache(maxsize=4)
def _crs(name: str):
    from pyproj import CRS

    return CRS.from_user_input(name)


def simulate_ride(scene: Scene, seed: int, params: RideParams | None = None, n_frames: int | None = None) -> Ride:
    """Ride (or drive) the street from ``params.start_station`` to 5 m before its end (or for ``n_frames``).

    Parameters
    ----------
    scene : Scene
        The street (:func:`curbside.simulate.scene.generate_street`).
    seed : int
        Seed of the ride's speed, wobble, wander, pose errors and range noise.
    params : RideParams, optional
        The sensor and its platform (defaults when None: the VLP-16 on a bicycle); a
        :class:`DriveParams` drives a car with an HDL-64E.
    n_frames : int, optional
        Stop after this many frames.

    Returns
    -------
    Ride
        Poses and truth now, frames on demand.
    """
    p = params or RideParams()
    rng = np.random.default_rng([int(seed), 1009])
    mount = p.mount_height if p.mount_height is not None else float(rng.uniform(1.2, 1.5))
    position = p.position or ("edge" if rng.uniform() < 0.7 else "road")
    dt = 1.0 / p.frame_rate
    s_end = scene.length - 5.0
    if n_frames is not None and n_frames < 1:
        raise ParameterError(f"n_frames must be at least 1; got {n_frames}")
    if n_frames is None and s_end <= p.start_station:
        raise ParameterError(f"the street ({scene.length:.0f} m) is too short to ride from station {p.start_station} m")
    # speed: smooth random variation between the limits
    mid, amp = (p.speed_min + p.speed_max) / 2, (p.speed_max - p.speed_min) / 2
    t1, t2 = rng.uniform(20.0, 60.0), rng.uniform(6.0, 15.0)
    ph = rng.uniform(0, 2 * math.pi, 8)
    horizon = n_frames if n_frames is not None else int((s_end - p.start_station) / max(p.speed_min, 0.1) / dt) + 2
    times = np.arange(horizon) * dt
    speed = mid + amp * (0.6 * np.sin(2 * math.pi * times / t1 + ph[0]) + 0.4 * np.sin(2 * math.pi * times / t2 + ph[1]))
    stations = p.start_station + np.concatenate([[0.0], np.cumsum(speed[:-1] * dt)])
    if n_frames is None:
        count = int(np.searchsorted(stations, s_end))
        times, speed, stations = times[:count], speed[:count], stations[:count]
    if len(times) == 0:
        raise ParameterError("the ride has no frames; give a longer street or n_frames")
    half = scene.half_width
    carriage = half - scene.parking_width  # a parking lane is not driven (it is 0 m on most streets)
    if position == "edge":
        lane = -(carriage - p.edge_distance)
    else:
        lane = -carriage / 2
    wobble = 0.0 if p.ideal else 1.0
    wander = p.lateral_wander * wobble * (0.7 * np.sin(2 * math.pi * times / rng.uniform(8, 20) + ph[2])
                                          + 0.3 * np.sin(2 * math.pi * times / rng.uniform(3, 6) + ph[3]))
    offsets = _avoid_obstacles(scene, stations, np.full(len(times), lane) + wander, half,
                               p.swerve_approach, p.swerve_ease, p.swerve_envelope, p.swerve_edge_margin)
    xy = scene.to_world(stations, offsets)
    z = scene.surface_height(stations, offsets) + mount
    heading = scene.heading(stations)
    dd = np.gradient(offsets, stations) if len(times) > 2 else np.zeros(len(times))
    yaw = np.unwrap(heading + np.arctan(dd))
    # lean into curves (a car's body rolls outward) and pitch with the road, plus wobble
    kappa = np.gradient(np.unwrap(heading), stations) if len(times) > 2 else np.zeros(len(times))
    grade = np.gradient(scene.surface_height(stations, np.zeros(len(times))), stations) if len(times) > 2 else np.zeros(len(times))
    f = p.wobble_hz
    roll = p.curve_roll(speed, kappa) + wobble * math.radians(p.roll_wobble_deg) * (
        0.8 * np.sin(2 * math.pi * f * times + ph[4]) + 0.2 * np.sin(2 * math.pi * 2.3 * f * times + ph[5]))
    pitch = -np.arctan(grade) + wobble * math.radians(p.pitch_wobble_deg) * np.sin(2 * math.pi * 1.7 * f * times + ph[6])
    if p.ideal:
        roll = np.zeros(len(times))
        pitch = np.zeros(len(times))
    xyz = np.column_stack([xy, z])
    rpy = np.column_stack([roll, pitch, yaw])
    xyz_n = rpy_n = None
    if p.noisy_poses:
        nrng = np.random.default_rng([int(seed), 2003])
        sig = np.array([p.gnss_sigma_xy, p.gnss_sigma_xy, p.gnss_sigma_z])
        xyz_n = xyz + _smooth_noise(nrng, times, 3) * sig + nrng.normal(0, 1, (len(times), 3)) * sig * 0.3
        asig = np.radians([p.attitude_sigma_deg, p.attitude_sigma_deg, p.heading_sigma_deg])
        rpy_n = rpy + _smooth_noise(nrng, times, 3) * asig
    return Ride(scene, seed, p, times, stations, offsets, xyz, rpy, xyz_n, rpy_n, mount, position)


def _smooth_noise(rng, times, dims) -> np.ndarray:
    """Slowly drifting errors with unit standard deviation (sum of random sinusoids, periods 5-120 s)."""
    out = np.zeros((len(times), dims))
    for j in range(dims):
        periods = rng.uniform(5.0, 120.0, 4)
        phases = rng.uniform(0, 2 * math.pi, 4)
        weights = rng.uniform(0.5, 1.0, 4)
        w = weights / np.sqrt(np.sum(weights ** 2) / 2)
        out[:, j] = sum(w[i] * np.sin(2 * math.pi * times / periods[i] + phases[i]) for i in range(4))
    return out


def _avoid_obstacles(scene: Scene, stations, offsets, half, approach: float = 3.0, ease: float = 6.0,
                     envelope: bool = False, edge_margin: float = 0.3) -> np.ndarray:
    """Swerve left around parked cars, cones and people on the road (1 m clear), smoothly: from
    ``approach`` m before an obstacle, eased in and out over ``ease`` m of travel (``envelope``:
    the ease starts before the clearance is needed), and never less than the full clearance within
    3 m of it, keeping ``edge_margin`` m from the left road edge."""
    offsets = offsets.copy()
    obstacles = [o for o in scene.objects if o["cls"] in (classes.VEHICLE, classes.CONE, classes.PEDESTRIAN)]
    if not obstacles or len(stations) == 0:
        return offsets
    centres = np.array([o["box"][:2] for o in obstacles])
    s_o, d_o = scene.station(centres[:, 0], centres[:, 1])
    reach = np.array([max(o["box"][3], o["box"][4]) / 2 for o in obstacles])
    on_road = np.abs(d_o) - reach < half
    if scene.parking_width > 0:  # what stands in a parking lane is passed, not swerved round
        on_road &= np.abs(d_o) < scene.carriage_half_width
    target = offsets.copy()
    hard = offsets.copy()  # the clearance kept in full within 3 m of an obstacle
    for s, d, r in zip(s_o[on_road], d_o[on_road], reach[on_road]):
        near = np.abs(stations - s) < r + approach
        blocked = near & (np.abs(target - d) < r + 0.9)
        target[blocked] = np.minimum(d + r + 1.0, half - edge_margin)
        close = blocked & (np.abs(stations - s) < r + 3.0)
        hard[close] = target[close]
    if np.any(target != offsets) and len(stations) > 3:
        # ease in and out over about `ease` m of travel
        k = max(3, int(ease / max(float(np.median(np.diff(stations))), 1e-3)) | 1)
        kernel = np.hanning(k + 2)[1:-1]
        kernel /= kernel.sum()
        shift = target - offsets
        if envelope:
            # widen the swerve by the easing window first: its smoothed mean then keeps the full
            # clearance wherever it is needed, with no corner for the clamp below to cut
            from scipy.ndimage import maximum_filter1d

            shift = maximum_filter1d(shift, size=k, mode="nearest")
        smooth = np.convolve(np.pad(shift, k, mode="edge"), kernel, mode="same")[k:-k]
        # never less clearance than the hard target where blocked
        offsets = offsets + np.maximum(smooth, (hard - offsets) * 0.999)
    return offsets
