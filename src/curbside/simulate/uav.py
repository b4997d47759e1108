"""UAV LiDAR over traffic: a drone hovering (or drifting slowly) 50 m above roads and junctions.

Seed paper 003 (aerial LiDAR detection and tracking): a LiDAR on a static UAV at 50 m above
ground, 180 degree field of view, at least 20,000 points per measurement, cars and pedestrians
moving below; boxes are annotated per frame as ``<class> <w> <l> <h> <R> <x> <y> <z>`` in LiDAR
coordinates. The sensor here is a downward-looking Risley-prism (rosette) scanner, as on survey
drones: two counter-rotating prisms sweep a non-repetitive pattern over the whole lower hemisphere,
so successive frames sample different spots. A frame is a snapshot: all its rays are cast at the
frame time (like a simulator's LiDAR), so boxes and points agree exactly.

Sensor frame: x forward (the drone's heading), y left, z up; the sensor is gimbal-levelled
(roll = pitch = 0), so boxes stay upright in it and their yaw is about its +z.
"""
from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .. import classes, params as _params
from ..cloud import Cloud
from ..errors import DataError, ParameterError
from . import platforms_common as pc
from .params import declare

logger = logging.getLogger(__name__)

_BOX_CLASSES = (classes.VEHICLE, classes.PEDESTRIAN)
_PATH_HORIZON_S = 60.0  # the flight path is drawn over at least this long, so shorter flights are its prefix


@dataclass(frozen=True)
class UAVParams:
    """UAV LiDAR at 50 m (seed paper 003: 180 degree FOV, >= 20,000 points per frame)."""

    altitude: float = declare(50.0, "height above the ground under the drone, m", (1.0, 500.0))
    frame_rate_hz: float = declare(10.0, "frames per second", (0, 100.0), positive=True)
    rays_per_frame: int = declare(60000, "laser shots per frame (misses included)", (1, 5_000_000))
    fov_deg: float = declare(180.0, "full cone angle of the scan pattern, degrees (180 = lower hemisphere)", (1.0, 180.0))
    prism_hz: tuple = declare((123.7, -86.3), "rotation rates of the two prisms, rev/s (opposite signs: rosette)")
    max_range: float = declare(200.0, "range limit, m", (0, 2000.0), positive=True)
    range_noise: float = declare(0.02, "range error (1 sigma), m", (0.0, 1.0))
    mode: str = declare("hover", "'hover' (station keeping) or 'drift' (slow flight along the road)")
    drift_speed: float = declare(0.5, "ground speed in 'drift' mode, m/s", (0.0, 20.0))
    hover_wander: float = declare(0.3, "station-keeping wander of the position (max), m", (0.0, 10.0))
    yaw_wander_deg: float = declare(3.0, "heading wander (max), degrees", (0.0, 180.0))
    start_time: float = declare(0.0, "scene time of the first frame, s", (0.0, None))
    min_box_points: int = declare(1, "a box is labelled in a frame when it holds at least this many points", (0, None))

    def __post_init__(self):
        _params.validate(self)
        if self.mode not in ("hover", "drift"):
            raise ParameterError(f"UAVParams.mode = {self.mode!r}; use 'hover' or 'drift'")
        if len(self.prism_hz) != 2 or self.prism_hz[0] * self.prism_hz[1] >= 0:
            raise ParameterError(f"UAVParams.prism_hz = {self.prism_hz!r}: give two rates of opposite sign (rev/s)")


@dataclass
class UAVFrame:
    """One UAV frame: points in the sensor frame, the sensor-to-world pose, and the boxes seen."""

    index: int
    time: float
    cloud: Cloud
    pose: np.ndarray
    boxes: list[dict]


@dataclass
class UAVFlight:
    """Result of :func:`simulate_uav`: frames over time with per-frame boxes and poses."""

    frames: list[UAVFrame]
    params: UAVParams
    seed: int
    origin: np.ndarray
    scene_json: dict | None = None

    @property
    def poses(self) -> np.ndarray:
        """The frames' sensor poses stacked, one per frame."""
        return np.array([f.pose for f in self.frames])

    def summary(self) -> list[str]:
        """The flight's figures in a few lines for the README: frames, altitude, points per frame, tracks."""
        n = np.array([len(f.cloud) for f in self.frames])
        boxes = [b for f in self.frames for b in f.boxes]
        tracks = {b["track_id"] for b in boxes}
        return [
            f"UAV: {len(self.frames)} frames at {self.params.frame_rate_hz:g} Hz from {self.params.altitude:g} m, "
            f"{self.params.fov_deg:g} deg field of view ({self.params.mode})",
            f"points per frame {int(n.min()):,} to {int(n.max()):,} (mean {n.mean():,.0f})",
            f"{len(boxes)} boxes of {len(tracks)} tracks "
            f"({sum(b['class'] == 'Car' for b in boxes)} Car, {sum(b['class'] == 'Pedestrian' for b in boxes)} Pedestrian)",
        ]

    def write(self, out_dir) -> list[Path]:
        """Write the flight into ``out_dir`` (KITTI-like); returns the paths written.

        Per frame ``velodyne/*.bin``, ``labels/*.label``, ``boxes/*.txt`` and ``label_2/*.txt``; then
        ``calib.txt``, ``poses.csv``, ``tracks.csv``, ``meta.json``, ``scene.json`` (where kept) and ``README.md``.

        Parameters
        ----------
        out_dir : path-like
            The folder (made where missing).

        Returns
        -------
        list of Path
        """
        from ..io import write
        from ..io.kitti import write_kitti_boxes, write_label

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = []
        track_rows = []
        for f in self.frames:
            name = f"{f.index:06d}"
            paths.append(write(f.cloud, out / "velodyne" / f"{name}.bin"))
            inst = np.clip(f.cloud["instance"], 0, 0xFFFF)
            paths.append(write_label(out / "labels" / f"{name}.label", f.cloud["classification"], inst))
            paths.append(pc.write_text(out / "boxes" / f"{name}.txt",
                                       "".join(pc.seed_box_line(b["class"], b["sensor_box"]) + "\n" for b in f.boxes)))
            paths.append(write_kitti_boxes([pc.kitti_box(b["class"], b["sensor_box"]) for b in f.boxes], out / "label_2" / f"{name}.txt"))
            for b in f.boxes:
                wb, sb = b["world_box"], b["sensor_box"]
                track_rows.append([f.index, f.time, b["track_id"], b["class"], b["kind"], *(wb[:3] + self.origin), *wb[3:],
                                   *sb[:3], sb[6], b["points"], int(b["moving"])])
        paths.append(pc.write_text(out / "calib.txt", pc.kitti_calib_text()))
        pose_rows = []
        for f in self.frames:
            R, t = f.pose[:3, :3], f.pose[:3, 3] + self.origin
            pose_rows.append([f.index, f.time, *t, 0.0, 0.0, float(np.arctan2(R[1, 0], R[0, 0]))])
        paths.append(pc.write_csv(out / "poses.csv", ["frame", "time", "x", "y", "z", "roll", "pitch", "yaw"], pose_rows))
        paths.append(pc.write_csv(out / "tracks.csv",
                                  ["frame", "time", "track_id", "class", "kind", "x", "y", "z", "length", "width", "height", "yaw",
                                   "sensor_x", "sensor_y", "sensor_z", "sensor_yaw", "points", "moving"], track_rows))
        paths.append(pc.write_json(out / "meta.json", {
            "platform": "uav", "seed": self.seed, "crs": pc.NATIONAL_CRS, "origin": self.origin,
            "params": asdict(self.params), "frames": len(self.frames),
            "points_per_frame": [len(f.cloud) for f in self.frames],
            "sensor_frame": "x forward (drone heading), y left, z up; gimbal-levelled",
        }))
        if self.scene_json is not None:
            paths.append(pc.write_json(out / "scene.json", self.scene_json))
        paths.append(pc.write_text(out / "README.md", pc.readme("Simulated UAV LiDAR flight over traffic", self.seed, self.summary(), README_TEXT)))
        return paths


def simulate_uav(scene, seed: int, params: UAVParams | None = None, frames: int | None = None,
                 length: float | None = None) -> UAVFlight:
    """Fly the UAV over the busiest stretch of ``scene``; ``frames`` (default 20) at the frame rate.

    Parameters
    ----------
    scene : Scene
        The street with its agents.
    seed : int
        Seed of the flight path and the scanner.
    params : UAVParams, optional
        Flight and sensor settings; None: the defaults.
    frames : int, optional
        Frames flown (at least 1); None: 20.
    length : float, optional
        Not used by the UAV (the ``simulate_*`` functions share one signature).

    Returns
    -------
    UAVFlight
    """
    p = params or UAVParams()
    n_frames = 20 if frames is None else int(frames)
    if n_frames < 1:
        raise ParameterError(f"frames must be at least 1; got {frames}")
    # separate streams for the flight path, the scanner and each frame's noise, and the path drawn
    # over a fixed horizon: the first frames of a longer flight are the frames of a shorter one
    path_rng, scan_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    origin = pc.scene_origin(scene)
    line = pc.Polyline.of(scene.centerline)
    horizon = max(n_frames, int(np.ceil(_PATH_HORIZON_S * p.frame_rate_hz)))
    times = p.start_time + np.arange(horizon) / p.frame_rate_hz

    # station over the stretch with most traffic at the start; drift follows the road from there
    s_station = _busiest_station(scene, line, times[0])
    _, tangent, _ = line.at([s_station])
    travel = p.drift_speed * (times - times[0]) if p.mode == "drift" else np.zeros(horizon)
    xy = line.to_world(s_station + travel, np.zeros(horizon))
    wander = np.column_stack([pc.smooth_random_curve(path_rng, times, 2.0), pc.smooth_random_curve(path_rng, times, 2.0)])
    norm = np.linalg.norm(wander, axis=1).max()
    xy = xy + (p.hover_wander / norm if norm > 0 else 0.0) * wander
    ground = np.asarray(scene.ground_height(xy[:, 0], xy[:, 1]), dtype=np.float64)
    if not np.all(np.isfinite(ground)):
        raise DataError("scene has no ground under the UAV station")
    z = ground + p.altitude
    heading = np.arctan2(tangent[0, 1], tangent[0, 0])
    yaw = heading + np.radians(p.yaw_wander_deg) * pc.smooth_random_curve(path_rng, times, 3.0)
    times, xy, z, yaw = times[:n_frames], xy[:n_frames], z[:n_frames], yaw[:n_frames]

    # rosette: the beam's deviation from nadir is the sum of two counter-rotating prism deflections
    half = np.radians(p.fov_deg) / 2
    f1, f2 = p.prism_hz
    phase1, phase2 = scan_rng.uniform(0, 2 * np.pi, 2)
    shot_dt = 1.0 / (p.rays_per_frame * p.frame_rate_hz)
    jitter = scan_rng.uniform(0, 1, 2)

    rosette = (half, f1, f2, phase1, phase2, shot_dt, jitter[0])
    frames_out = [_scan_frame(scene, p, seed, k, float(t), (xy[k, 0], xy[k, 1], z[k], yaw[k]), rosette)
                  for k, t in enumerate(times)]
    return UAVFlight(frames_out, p, seed, origin, pc.scene_json(scene))


def _scan_frame(scene, p: UAVParams, seed: int, k: int, t: float, station, rosette) -> UAVFrame:
    """Frame ``k`` at time ``t`` from the UAV at ``station`` (x, y, z, yaw): the rosette's rays cast
    into the scene, with this frame's range noise and reflectance (its own seeded stream)."""
    half, f1, f2, phase1, phase2, shot_dt, jitter = rosette
    x, y, z, yaw = station
    # the scan clock runs on through the frames: the pattern does not repeat
    tau = (k * p.rays_per_frame + np.arange(p.rays_per_frame) + jitter) * shot_dt
    dev = 0.5 * half * (np.exp(1j * (2 * np.pi * f1 * tau + phase1)) + np.exp(1j * (2 * np.pi * f2 * tau + phase2)))
    theta, phi = np.abs(dev), np.angle(dev)
    d_sensor = np.column_stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), -np.cos(theta)])
    R = pc.rot_z(yaw)
    pose = pc.homogeneous(R, [x, y, z])
    d_world = d_sensor @ R.T
    hits = pc.cast(scene, np.broadcast_to(pose[:3, 3], d_world.shape), d_world, max_range=p.max_range, time=t)
    rng = np.random.default_rng([seed, 1, k])  # this frame's noise
    noise = rng.normal(0.0, p.range_noise, len(hits))
    dist = hits.distance + noise
    sensor_xyz = d_sensor[hits.ray] * dist[:, None]
    # reflectance x cos(incidence), falling off with range beyond the flying height
    energy = hits.reflectance * hits.incidence_cos(d_world[hits.ray])
    reflect = np.clip(energy * np.minimum(1.0, (p.altitude / np.maximum(dist, 1.0)) ** 2) * rng.lognormal(0, 0.1, len(hits)), 0, 1)
    cloud = Cloud(sensor_xyz, {
        "intensity": np.round(reflect * 65535).astype(np.uint16),
        "reflectance": reflect.astype(np.float32),
        "classification": hits.classification,
        "instance": hits.instance,
        "gps_time": np.full(len(hits), t),
    }, meta={"sensor": "uav lidar", "frame": k, "time": t})
    boxes = _frame_boxes(scene, cloud, pose, t, p)
    return UAVFrame(k, t, cloud, pose, boxes)


def _agent_instance(agent) -> int:
    return int(getattr(agent, "instance", agent.track_id))


def _busiest_station(scene, line: pc.Polyline, t0: float) -> float:
    """Arclength on the road axis with the most agents within 30 m at ``t0``; a junction nearby adds half an
    agent, the middle of the street breaks ties."""
    agents = list(getattr(scene, "agents", []) or [])
    candidates = np.arange(0.0, line.length + 1e-9, 2.0)
    score = -1e-3 * np.abs(candidates - line.length / 2)
    for js in _junction_stations(scene):
        score = score + 0.5 * (np.abs(candidates - js) < 10.0)
    if agents:
        centres = np.array([np.asarray(a.box_at(t0), dtype=np.float64)[:2] for a in agents])
        station_xy = line.to_world(candidates, np.zeros(candidates.size))
        d = np.linalg.norm(station_xy[:, None, :] - centres[None], axis=2)
        score = score + (d < 30.0).sum(axis=1)
    return float(candidates[np.argmax(score)])


def _junction_stations(scene) -> list[float]:
    """Stations of side-street junction mouths, where the scene lists its cross-section stretches."""
    out = []
    for side in getattr(scene, "sections", None) or []:
        for sec in side if isinstance(side, (list, tuple)) else []:
            if isinstance(sec, dict) and sec.get("section") == "junction":
                out.append(0.5 * (float(sec["s0"]) + float(sec["s1"])))
    return out


def _frame_boxes(scene, cloud: Cloud, pose: np.ndarray, t: float, p: UAVParams) -> list[dict]:
    """Boxes of agents (moving) and static cars / pedestrians that hold >= min_box_points points."""
    inst = cloud["instance"]
    present, counts = np.unique(inst[inst > 0], return_counts=True)
    count_of = dict(zip(present.tolist(), counts.tolist()))
    items = []
    for a in getattr(scene, "agents", []) or []:
        items.append((int(a.track_id), _agent_instance(a), int(a.cls), np.asarray(a.box_at(t), dtype=np.float64), True,
                      str(getattr(a, "kind", ""))))
    agent_instances = {i for _, i, _, _, _, _ in items}
    if hasattr(scene, "objects_truth"):
        for o in scene.objects_truth():
            if int(o["cls"]) in _BOX_CLASSES and int(o["instance"]) not in agent_instances:
                box = np.array([o[k] for k in ("cx", "cy", "cz", "length", "width", "height", "yaw")], dtype=np.float64)
                items.append((int(o["instance"]), int(o["instance"]), int(o["cls"]), box, False, str(o.get("kind", ""))))
    boxes = []
    for track_id, instance, cls, world_box, moving, kind in items:
        if cls not in _BOX_CLASSES:
            continue
        n = count_of.get(instance, 0)
        if n < max(p.min_box_points, 1 if p.min_box_points else 0):
            continue
        boxes.append({"track_id": track_id, "instance": instance, "class": pc.BOX_CLASS_NAMES[cls], "cls": cls,
                      "world_box": world_box, "sensor_box": pc.box_to_sensor(world_box, pose), "points": n, "moving": moving,
                      "kind": kind})
    boxes.sort(key=lambda b: b["track_id"])
    return boxes


README_TEXT = """\
## UAV (drone LiDAR at 50 m over traffic) - `curbside simulate uav`

| file | contents |
|---|---|
| `velodyne/NNNNNN.bin` | KITTI float32 `x y z reflectance(0-1)` per point, SENSOR frame: x forward (drone heading), y left, z up, origin at the sensor; gimbal-levelled (roll = pitch = 0). `curbside.read` attaches the labels below. |
| `labels/NNNNNN.label` | SemanticKITTI uint32 per point: low 16 bits curbside class code, high 16 bits instance id (agents: their track id) |
| `boxes/NNNNNN.txt` | seed paper 003 format, one box per line: `<class> <w> <l> <h> <R> <x> <y> <z>`: class `Car` / `Pedestrian`, width, length, height (m), yaw R about sensor +z (rad, 0 = along sensor x), box CENTRE in the sensor frame |
| `label_2/NNNNNN.txt` | the same boxes as KITTI object labels `type 0 0 -10 0 0 0 0 h w l x y z rotation_y`, in KITTI camera axes of the sensor frame (x_cam = -y, y_cam = -z, z_cam = x; location = bottom centre; rotation_y = -yaw - pi/2); `calib.txt` holds that axis swap as `Tr_velo_to_cam`, so `curbside.io.kitti.boxes_to_velo(read_kitti_boxes(f), read_calib("calib.txt"))` gives the sensor-frame boxes back |
| `poses.csv` | frame, time (scene s), sensor position in EPSG:7415 (RD New + NAP), roll, pitch, yaw (rad) |
| `tracks.csv` | per frame and box: track id, class, kind (car / van / pedestrian as the scene names it), world box (EPSG:7415 centre, length, width, height, yaw), sensor-frame centre and yaw, points inside, moving (agent) or parked |
| `meta.json` | seed, parameters, points per frame |
| `scene.json` | the simulated street: parameters, static objects, markings, agents |

A frame is a snapshot: all rays of a frame are cast at its time. The scanner is a Risley-prism
rosette over the lower hemisphere (180 degree field of view); the pattern does not repeat between
frames. A box is labelled in a frame when at least `min_box_points` of its points are in it.
"""
