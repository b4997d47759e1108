"""A whole ride: ground + split per frame, georeferencing with poses, curbs followed frame to frame.

With poses, each frame's lateral coordinate is measured from the road's course drawn from the
trajectory (:func:`road_track`: curves and corners kept, the rider's swerves around parked cars
left out) laid through the frame's sensor, so a curved road stays straight in those coordinates;
every frame's per-segment curb observations land on one arclength axis along that course, across
the rider's lateral position on the road; a frame's sidewalk presence and curb offset are then fused from all
frames that saw the ground at its position (the segments 6-12 m ahead and behind hold the densest
ground returns, while the sensor's own position is never seen by a VLP-16's lowest beam).
A second pass then puts the fused curbs back onto each frame's points (:mod:`.ride_labels`).
Products: per-frame LAZ, the classified ride (ride.laz), curb lines and sidewalk polygons with
width (GeoJSON), frames.csv.
"""
from __future__ import annotations

import csv
import json
import logging
from collections import deque
from collections.abc import Callable, Iterable
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import classes
from ..cloud import Cloud
from ..errors import DataError, InputFileError
from ..transforms import rotation_rpy
from ..io import atomic_output
from .split import SIDES, FrameSplit, RoadParams, split_frame
from .strips import END_TERRAIN

log = logging.getLogger(__name__)

FRAME_COLUMNS = ["frame", "side", "status", "sidewalk", "curb_offset", "curb_height", "sidewalk_width",
                 "frame_sidewalk", "frame_curb_offset", "paper_sidewalk"]


# ---------------------------------------------------------------------------------------------
# poses


@dataclass
class Poses:
    """Sensor-to-world poses: ``matrices`` (F,4,4), ``frame`` ids (or None), ``time`` (F,)."""

    matrices: np.ndarray
    time: np.ndarray
    frame: np.ndarray | None = None

    def for_frames(self, n_frames: int, frame_ids=None, times=None) -> np.ndarray:
        """The (n_frames,4,4) poses of the frames, matched by frame id, else by time, else by count."""
        if self.frame is not None and frame_ids is not None:
            index = {int(f): i for i, f in enumerate(self.frame)}
            missing = [f for f in frame_ids if int(f) not in index]
            if missing:
                raise DataError(f"poses file has no pose for frame(s) {missing[:5]}{' ...' if len(missing) > 5 else ''}; "
                                f"it covers frames {int(self.frame.min())}-{int(self.frame.max())}: the poses do not belong to these frames")
            return self.matrices[[index[int(f)] for f in frame_ids]]
        if times is not None and np.all(np.isfinite(times)):
            t = np.asarray(times, dtype=np.float64)
            if t.min() < self.time.min() - 0.5 or t.max() > self.time.max() + 0.5:
                raise DataError(f"frame times {t.min():.2f}-{t.max():.2f} s fall outside the trajectory's "
                                f"{self.time.min():.2f}-{self.time.max():.2f} s: the poses do not belong to these frames")
            return interpolate_poses(self, t)
        if len(self.matrices) != n_frames:
            raise DataError(f"poses file has {len(self.matrices)} poses for {n_frames} frames and no frame ids "
                            "or times to match them: the poses do not belong to these frames")
        return self.matrices


def read_poses(path) -> Poses:
    """poses.csv (frame,time,x,y,z,roll,pitch,yaw) or a trajectory CSV (time,x,y,z,roll,pitch,yaw), radians."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: no such poses file")
    try:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputFileError(f"{path}: not a readable CSV ({exc})") from None
    need = ["time", "x", "y", "z", "roll", "pitch", "yaw"]
    if not rows:
        raise InputFileError(f"{path}: poses file has no rows")
    header = [h.strip() for h in rows[0].keys()]
    lacking = [n for n in need if n not in header]
    if lacking:
        raise InputFileError(f"{path}: poses file lacks column(s) {', '.join(lacking)}; expected frame,time,x,y,z,roll,pitch,yaw "
                             f"(radians); got {', '.join(header)}")
    try:
        vals = {n: np.array([float(r[n]) for r in rows]) for n in need}
        frame = np.array([int(float(r["frame"])) for r in rows]) if "frame" in header else None
    except (TypeError, ValueError) as exc:
        raise InputFileError(f"{path}: a poses value is not a number ({exc})") from None
    if not all(np.isfinite(v).all() for v in vals.values()):
        raise DataError(f"{path}: poses contain NaN or infinite values")
    order = _pose_order(path, vals["time"], frame)
    vals = {n: v[order] for n, v in vals.items()}
    frame = frame[order] if frame is not None else None
    M = np.tile(np.eye(4), (len(rows), 1, 1))
    M[:, :3, :3] = rotation_rpy(vals["roll"], vals["pitch"], vals["yaw"])
    M[:, :3, 3] = np.column_stack([vals["x"], vals["y"], vals["z"]])
    return Poses(M, vals["time"], frame)


def _pose_order(path, time: np.ndarray, frame: np.ndarray | None) -> np.ndarray:
    """Row order of a poses file: by frame id where it has them, else by time, so shuffled rows give
    the same ride as sorted ones. Frames whose times run backwards (or repeat) are refused: the
    trajectory would double back on itself."""
    if frame is not None:
        order = np.argsort(frame, kind="stable")
        f = frame[order]
        if len(f) > 1 and (np.diff(f) == 0).any():
            k = int(np.flatnonzero(np.diff(f) == 0)[0])
            raise DataError(f"{path}: frame {int(f[k])} has two poses; keep one row per frame")
    else:
        order = np.argsort(time, kind="stable")
    t = time[order]
    if len(t) > 1 and (np.diff(t) <= 0).any():
        k = int(np.flatnonzero(np.diff(t) <= 0)[0])
        where = f"frame {int(frame[order][k + 1])}" if frame is not None else f"row {int(order[k + 1]) + 2}"
        raise DataError(f"{path}: time does not increase at {where} ({t[k + 1]:.3f} s after {t[k]:.3f} s); "
                        "give each pose a later time than the one before")
    return order


def interpolate_poses(poses: Poses, times: np.ndarray) -> np.ndarray:
    """Poses at ``times``: linear in position, yaw unwrapped; roll/pitch linear (small on a street)."""
    order = np.argsort(poses.time)
    t = poses.time[order]
    M = poses.matrices[order]
    out = np.tile(np.eye(4), (len(times), 1, 1))
    for k in range(3):
        out[:, k, 3] = np.interp(times, t, M[:, k, 3])
    yaw = np.unwrap(np.arctan2(M[:, 1, 0], M[:, 0, 0]))
    pitch = -np.arcsin(np.clip(M[:, 2, 0], -1, 1))
    roll = np.arctan2(M[:, 2, 1], M[:, 2, 2])
    out[:, :3, :3] = rotation_rpy(np.interp(times, t, roll), np.interp(times, t, pitch), np.interp(times, t, yaw))
    return out


# Half-window (m of ride) of the running median of the trajectory's heading that shapes each
# frame's axis: a rider's swerve around a parked car (about 15 m, heading out and back) fills less
# than half of it and is gone, while a curve or a corner (heading changing one way) is kept.
TRACK_HALF_WINDOW = 15.0
# Shortest chord whose heading votes (m): a 2 cm position noise turns a 5 cm step by 20 degrees.
TRACK_CHORD = 1.0


def road_track(trajectory: np.ndarray, half_window: float = TRACK_HALF_WINDOW) -> tuple[np.ndarray, np.ndarray]:
    """(F,3) the trajectory re-drawn from its running-median heading: the road's course without the
    rider's swerves and wander. The heading is that of chords of at least ``TRACK_CHORD`` between
    knots on the trajectory (a stop's jitter makes no chord, and a chord's direction is not the noise
    of two positions a few centimetres apart); each chord takes the median of the chord headings
    within ``half_window`` metres (weighted by length). The median passes a monotone change of
    heading (a curve, a corner) unchanged and drops an excursion that goes out and comes back within
    less than half the window. A pose lies on the course at its knot's point plus its offset from
    that knot along the chord's heading. Only the local shape is used (:meth:`RoadAxes.axis`
    anchors it at each frame's own pose), so its slow drift from the trajectory over a long ride
    does not matter.

    Also returns (F,) each pose's lateral position across that course (+ left, from the first pose):
    the sideways parts of the chords, summed. Frames' axes through their own sensors are parallel,
    so a curb seen from one frame is ``lateral[j] - lateral[i]`` further left from another."""
    pos = np.asarray(trajectory, float)[:, :3, 3]
    n = len(pos)
    knots = _track_knots(pos[:, :2], TRACK_CHORD)
    if n < 2 or knots.size < 2 or half_window <= 0:
        return pos.copy(), np.zeros(n)
    chord = np.diff(pos[knots, :2], axis=0)
    length = np.hypot(chord[:, 0], chord[:, 1])
    heading = np.unwrap(np.arctan2(chord[:, 1], chord[:, 0]))
    mid = np.concatenate([[0.0], np.cumsum(length)])[:-1] + 0.5 * length  # arc at each chord's middle
    # Centred windows; near the ride's ends they narrow (a one-sided window would lag a curve) and
    # the heading there is continued from the full windows.
    reach = np.minimum(half_window, np.minimum(mid, mid[-1] - mid))
    lo = np.searchsorted(mid, mid - reach)
    hi = np.maximum(np.searchsorted(mid, mid + reach, side="right"), lo + 1)
    smooth = np.array([_weighted_median(heading[a:b], length[a:b]) for a, b in zip(lo, hi)])
    smooth = _extend_to_ends(smooth, mid, reach >= half_window, half_window)
    u = np.column_stack([np.cos(smooth), np.sin(smooth)])
    # Each chord's part along the road's course (a sideways chord, the swerve itself, adds no
    # length) and across it.
    along = np.maximum(np.sum(chord * u, axis=1), 0.0)
    across = chord[:, 1] * u[:, 0] - chord[:, 0] * u[:, 1]
    knot_xy = pos[knots[0], :2] + np.vstack([[0.0, 0.0], np.cumsum(along[:, None] * u, axis=0)])
    knot_lat = np.concatenate([[0.0], np.cumsum(across)])
    # Every pose from the knot at or before it, along that knot's chord heading.
    m = np.clip(np.searchsorted(knots, np.arange(n), side="right") - 1, 0, knots.size - 2)
    offset = pos[:, :2] - pos[knots[m], :2]
    um = u[m]
    track = pos.copy()
    track[:, :2] = knot_xy[m] + np.sum(offset * um, axis=1)[:, None] * um
    lateral = knot_lat[m] + offset[:, 1] * um[:, 0] - offset[:, 0] * um[:, 1]
    return track, lateral - lateral[0]


def _extend_to_ends(heading: np.ndarray, mid: np.ndarray, full: np.ndarray, span: float) -> np.ndarray:
    """Headings within a half-window of the ride's ends, where the centred window has narrowed to a
    few chords (and follows a swerve again), continued from the nearest ``span`` metres of full
    windows by a straight-line fit of heading on arc: a constant curve is continued exactly."""
    idx = np.flatnonzero(full)
    if idx.size < 2:
        return heading
    out = heading.copy()
    for near, far in ((idx[0], slice(0, idx[0])), (idx[-1], slice(idx[-1] + 1, heading.size))):
        if far.start == far.stop:
            continue
        fit = idx[np.abs(mid[idx] - mid[near]) <= span]
        if fit.size >= 2 and np.ptp(mid[fit]) > 0:
            slope, icept = np.polyfit(mid[fit], heading[fit], 1)
            out[far] = icept + slope * mid[far]
        else:
            out[far] = heading[near]
    return out


def _track_knots(xy: np.ndarray, chord: float) -> np.ndarray:
    """Indices of poses each at least ``chord`` from the one before (the first pose is one)."""
    knots = [0]
    kx, ky = float(xy[0, 0]), float(xy[0, 1])
    for k in range(1, len(xy)):
        x, y = float(xy[k, 0]), float(xy[k, 1])
        if (x - kx) ** 2 + (y - ky) ** 2 >= chord * chord:
            knots.append(k)
            kx, ky = x, y
    return np.asarray(knots, np.int64)


def track_arc(track: np.ndarray) -> np.ndarray:
    """Distance along a :func:`road_track` (or any (F,3) path) from its first point, m."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(track[:, :2], axis=0), axis=1))])


class RoadAxes:
    """Each frame's axis from one trajectory (F,4,4) and, optionally, its :func:`road_track`: the
    distance along it and the nearest-pose lookup are made once per ride, not once per frame (with
    a 100 Hz trajectory that was some 5 ms a frame, half a split)."""

    def __init__(self, trajectory: np.ndarray, track: np.ndarray | None = None):
        from scipy.spatial import cKDTree

        self.pos = np.asarray(trajectory)[:, :3, 3]
        self.track = track
        self.arc = track_arc(self.pos if track is None else track)  # non-decreasing
        self.tree = cKDTree(self.pos[:, :2]) if len(self.pos) else None

    def nearest(self, pose: np.ndarray) -> int:
        """Index of the trajectory pose nearest ``pose`` (horizontally)."""
        return int(self.tree.query(pose[:2, 3])[1])

    def axis(self, pose: np.ndarray, reach: float) -> np.ndarray | None:
        """The trajectory within ``reach`` metres (along it) of ``pose``, in that pose's sensor frame (M,2).

        With a track the axis has the track's shape, laid through the trajectory point nearest the
        pose: parallel to the road through a swerve."""
        if self.tree is None:
            return None
        i = self.nearest(pose)
        lo = int(np.searchsorted(self.arc, self.arc[i] - reach, side="left"))
        hi = int(np.searchsorted(self.arc, self.arc[i] + reach, side="right"))
        if hi - lo < 2 or self.arc[hi - 1] - self.arc[lo] < 1.0:
            return None
        near = slice(lo, hi)
        points = self.pos[near] if self.track is None else self.pos[i] + self.track[near] - self.track[i]
        local = (points - pose[:3, 3]) @ pose[:3, :3]
        return local[:, :2]


def trajectory_axis(trajectory: np.ndarray, pose: np.ndarray, reach: float,
                    track: np.ndarray | None = None) -> np.ndarray | None:
    """:meth:`RoadAxes.axis` for one pose (a ride makes one :class:`RoadAxes` for all its frames)."""
    return RoadAxes(trajectory, track).axis(pose, reach)


# ---------------------------------------------------------------------------------------------
# ground


def ground_function(method: str = "csf", params=None) -> Callable[[Cloud], np.ndarray]:
    """A function cloud -> boolean ground mask: 'csf', 'smrf' (curbside.ground) or 'column' (an existing
    classification: codes 2, 11, 64, 65, 66 are ground). 'csf' without ``params``: CSF on the road
    corridor only (:func:`corridor_ground`), a coarse cloth outside."""
    if method == "column":
        def from_column(cloud: Cloud) -> np.ndarray:
            cls = cloud.get("classification")
            if cls is None:
                raise DataError("--ground column needs a classification column; the cloud has none")
            return np.isin(cls, (2, 11, 64, 65, 66))
        return from_column
    from ..ground import METHODS, classify_ground
    from ..errors import ParameterError

    if method not in METHODS:
        raise ParameterError(f"unknown ground method {method!r}; use {', '.join(METHODS)} or column")
    if method == "csf" and params is None:
        return corridor_ground()
    return lambda cloud: np.asarray(classify_ground(cloud, method=method, params=params).mask, bool)


#: The corridor of a frame the road split reads (sensor frame, m); beyond it a coarse cloth will do.
CORRIDOR = (25.0, 20.0)


def corridor_ground(params=None, coarse=None, corridor: tuple[float, float] = CORRIDOR) -> Callable[[Cloud], np.ndarray]:
    """CSF (``params``, the defaults when None) on the frame's road corridor |x| <= 25 m, |y| <= 20 m,
    and a coarse cloth (4 m, threshold 0.3 m) on the points outside it, so every point keeps a class.

    The cloth's cost grows with the area it covers: a VLP-16 frame spans some 200 m, the split reads
    the corridor only; this is 9x faster than CSF on the whole frame with the same ground inside
    (benchmarks/roads_bench.py).
    """
    from ..ground import CSFParams, classify_ground

    params = CSFParams() if params is None else params
    coarse = CSFParams(cloth_resolution=4.0, class_threshold=0.3) if coarse is None else coarse

    def run(cloud: Cloud) -> np.ndarray:
        xyz = cloud.xyz
        inside = (np.abs(xyz[:, 0]) <= corridor[0]) & (np.abs(xyz[:, 1]) <= corridor[1])
        if inside.sum() < 0.2 * len(xyz):
            inside[:] = True  # not a sensor-centred frame (a georeferenced tile): the full cloth
        mask = np.zeros(len(xyz), bool)
        for sel, prm in ((inside, params), (~inside, coarse)):
            if sel.sum() >= 10:
                mask[sel] = classify_ground(xyz[sel], "csf", prm, require_ground=False).mask
        if not mask.any():
            raise DataError("the ground filter found no ground in this frame: it is not a street scene with terrain")
        return mask

    return run


# ---------------------------------------------------------------------------------------------
# the ride


@dataclass
class FrameRecord:
    name: str
    frame_id: int
    split: FrameSplit
    pose: np.ndarray | None
    arc: float = float("nan")
    # Height of the road below the sensor, in the sensor frame (the median of the frame's road points
    # within ROAD_LEVEL_REACH of it; NaN where too few): curb lines and sidewalks lie at the road's
    # level, not at the sensor's.
    road_level: float = float("nan")


@dataclass
class RideResult:
    frames: list[FrameRecord]
    fused: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)  # side -> sidewalk, curb_offset, curb_height
    arc: np.ndarray = field(default_factory=lambda: np.empty(0))
    crs: object = None
    trajectory: np.ndarray | None = None  # (T,4,4) the poses the axes were drawn from
    track: np.ndarray | None = None  # (T,3) their road_track
    lateral: np.ndarray | None = None  # (F,) each frame's lateral position on the road (road_track)


def _frame_id(name: str, index: int) -> int:
    digits = "".join(ch for ch in Path(name).stem if ch.isdigit())
    return int(digits) if digits else index


_GROUND_CACHE: dict = {}

# What the ground filters and the split read of a frame; a worker gets only these (times, rings,
# azimuths and instances were a third of each job's pickle).
SPLIT_COLUMNS = ("classification", "intensity", "reflectance")


def _split_input(cloud: Cloud) -> Cloud:
    return Cloud(cloud.xyz, {k: cloud.columns[k] for k in SPLIT_COLUMNS if k in cloud.columns}, cloud.crs)


def _split_job(job) -> FrameSplit:
    """Ground + split of one frame (runs in a worker process when the ride uses a pool)."""
    cloud, ground, params, axis = job
    if isinstance(ground, str):
        if ground not in _GROUND_CACHE:
            _GROUND_CACHE[ground] = ground_function(ground)
        ground = _GROUND_CACHE[ground]
    fs = split_frame(cloud, ground(cloud), params, axis=axis)
    fs.s = fs.d = None  # type: ignore[assignment]  # per-point coordinates are not needed downstream
    return fs


def process_frames(frames: Iterable[tuple[str, Cloud]], ground: Callable[[Cloud], np.ndarray] | str,
                   params: RoadParams = RoadParams(), poses: Poses | None = None, n_frames: int | None = None,
                   on_frame: Callable[[FrameRecord, Cloud], None] | None = None,
                   names: list[str] | None = None, workers: int = 1) -> RideResult:
    """Ground + split per frame; with ``poses`` the axis is the trajectory and curbs are fused over frames.

    ``frames`` may be a generator (a folder read lazily, a pcap): each frame is handed to
    ``on_frame(record, classified_cloud)`` and then dropped, so a ride never sits in memory.
    Poses are matched to frames by frame id (``names`` known up front), else by count, else by time.
    ``ground`` is a mask function, or a method name for :func:`ground_function`; with ``workers`` > 1
    (a method name needed) frames are split in a process pool, a few frames in flight, in order.
    """
    matched = None
    if poses is not None:
        if names is not None and poses.frame is not None:
            matched = poses.for_frames(len(names), [_frame_id(n, i) for i, n in enumerate(names)])
        elif n_frames is not None and len(poses.matrices) == n_frames and poses.frame is None:
            matched = poses.matrices
    records: list[FrameRecord] = []
    from ..progress import progress

    track = road_track(poses.matrices)[0] if poses is not None else None
    axes = RoadAxes(poses.matrices, track) if poses is not None else None

    if workers > 1 and not isinstance(ground, str):
        raise DataError("a process pool needs the ground method by name (csf, smrf, column), not a function")

    def jobs():
        for i, (name, cloud) in enumerate(progress(frames, total=n_frames, description="roads")):
            cloud.check_finite(f"frame {name}")  # counted over the whole frame, not the ground filter's corridor
            pose = None
            if poses is not None:
                if matched is not None:
                    if i >= len(matched):
                        raise DataError(f"more frames than matched poses ({len(matched)}): the poses do not belong to these frames")
                    pose = matched[i]
                elif poses.frame is not None:
                    pose = poses.for_frames(1, [_frame_id(name, i)])[0]
                else:
                    t = _frame_time(cloud)
                    if not np.isfinite(t):
                        raise DataError(f"frame {name} has no time and the trajectory has no frame ids: cannot match the poses")
                    pose = poses.for_frames(1, times=np.array([t]))[0]
            axis = axes.axis(pose, params.max_along + 10.0) if pose is not None else None
            yield (name, i, cloud, pose), (_split_input(cloud) if workers > 1 else cloud, ground, params, axis)

    with closing(_in_order(_split_job, jobs(), workers)) as done:
        for (name, i, cloud, pose), fs in done:
            rec = FrameRecord(name, _frame_id(name, i), fs, pose, road_level=_road_level(cloud, fs.classification))
            if on_frame is not None:
                on_frame(rec, fs.apply(cloud))
            # Keep the per-segment curb observations, drop the per-point arrays.
            fs.s = fs.d = fs.classification = None  # type: ignore[assignment]
            records.append(rec)
    result = RideResult(records)
    if poses is not None:
        result.trajectory, result.track = poses.matrices, track
    if poses is not None and records:
        # Stations along the road's course, not the rider's path: a swerve adds no length.
        course, lateral = road_track(np.array([r.pose for r in records]))
        arc = track_arc(course)
        for r, a in zip(records, arc):
            r.arc = float(a)
        result.arc, result.lateral = arc, lateral
        result.fused = fuse_curbs(records, arc, params, lateral=lateral)
    return result


def first_pass_path(out_dir: Path, name: str) -> Path:
    """Where a frame of a ride with poses waits between the two passes: a temporary name of this
    process (``.NAME.pPID_firstpass.tmp.laz``), which a later run removes if this one is killed."""
    from ..io.registry import temp_prefix

    return Path(out_dir) / f"{temp_prefix(name)}firstpass.tmp.laz"


def relabel_frames(result: RideResult, out_dir: Path, params: RoadParams,
                   on_frame: Callable[[FrameRecord, Cloud], None] | None = None, workers: int = 1) -> int:
    """Second pass over a ride's first-pass frames (:func:`first_pass_path`, world coordinates): each
    frame's other ground behind the fused curb becomes sidewalk (:mod:`curbside.roads.ride_labels`),
    the frame is renamed to ``out_dir/<frame>.laz`` and handed to ``on_frame``, in ride order. A few frames in memory at a
    time; with ``workers`` > 1 they are read, relabelled and written in a process pool (the LAZ
    decoding and encoding are most of the pass). Returns the number of points relabelled."""
    from ..progress import progress
    from .ride_labels import walk_bands

    bands = walk_bands(result)
    axes = RoadAxes(*_ride_track(result))
    from ..io.registry import publish

    jobs = ((rec, (first_pass_path(out_dir, rec.name), rec.pose, axes.axis(rec.pose, params.max_along + 10.0),
                   rec.arc, result.arc, bands, params, result.lateral, lateral))
            for rec, lateral in zip(progress(result.frames, total=len(result.frames), description="curbs onto frames"),
                                    result.lateral if result.lateral is not None else np.zeros(len(result.frames))))
    changed = 0
    with closing(_in_order(_relabel_frame, jobs, workers)) as done:
        for rec, (n, cloud) in done:
            changed += n
            publish(first_pass_path(out_dir, rec.name), out_dir / f"{rec.name}.laz")
            if on_frame is not None:
                on_frame(rec, cloud)
    log.info("%d points behind the ride's curbs relabelled sidewalk", changed)
    return changed


def _in_order(function: Callable, jobs: Iterable[tuple], workers: int = 1):
    """Yield ``(context, function(job))`` for each ``(context, job)`` of ``jobs``, in order; with
    ``workers`` > 1 from a process pool with a few jobs in flight, so a long ride never sits in
    memory (``jobs`` is read lazily either way)."""
    import os

    # more processes than cores run no faster, and each one (and each job in flight, 4 a worker)
    # holds a frame's arrays: --workers 1000000000 must not read the whole ride ahead
    workers = max(1, min(int(workers), os.cpu_count() or 1))
    if workers <= 1:
        for context, job in jobs:
            yield context, function(job)
        return
    pool = _worker_pool(workers)
    pending: deque = deque()
    try:
        for context, job in jobs:
            pending.append((context, pool.submit(function, job)))
            if len(pending) > 4 * workers:
                context0, future = pending.popleft()
                yield context0, future.result()
        while pending:
            context0, future = pending.popleft()
            yield context0, future.result()
    finally:
        pool.shutdown(cancel_futures=True)


def _worker_pool(workers: int):
    """A process pool whose workers start from a fresh server process, not a fork of this one: a
    fork copies the LAZ codec's and numba's thread pools in whatever state their locks are, and a
    worker that then reads a LAZ file can hang for ever (seen under pytest)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("forkserver"))


def _relabel_frame(job) -> tuple[int, Cloud]:
    """One frame of :func:`relabel_frames` (runs in a worker process when the pass uses a pool)."""
    from .. import read, write
    from .ride_labels import relabel_behind_curbs
    from .strips import project_to_polyline

    path, pose, line, station_arc, arc, bands, params, frame_lateral, own_lateral = job
    cloud = read(path)
    if line is None or not len(cloud):
        return 0, cloud
    local = (cloud.xyz - pose[:3, 3]) @ pose[:3, :3]
    line = np.ascontiguousarray(line, np.float64)
    s, d, _ = project_to_polyline(np.ascontiguousarray(local[:, :2]), line)
    s0, _, _ = project_to_polyline(np.zeros((1, 2)), line)
    old = cloud["classification"]
    new = relabel_behind_curbs(cloud.xyz[:, 2], old, cloud.get("intensity"), station_arc + s - s0[0], d, arc, bands, params,
                               frame_lateral, own_lateral)
    n = int(np.count_nonzero(new != old))
    if n:
        cloud["classification"] = new
        write(cloud, path)
    return n, cloud


def _frame_time(cloud: Cloud) -> float:
    t = cloud.get("gps_time")
    if t is not None and len(t):
        return float(np.median(t))
    t = cloud.meta.get("time", cloud.meta.get("timestamp"))
    return float(t) if t is not None else float("nan")


def fuse_curbs(records: list[FrameRecord], arc: np.ndarray, params: RoadParams, margin: float = 0.25,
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
    """
    half = 0.5 * params.segment_length
    fused = {}
    lateral = np.zeros(len(records)) if lateral is None else np.asarray(lateral, float)
    for side, sign in zip(SIDES, (1.0, -1.0)):
        obs_s, obs_p, obs_e0, obs_e1, obs_c, obs_w, obs_h, obs_r = [], [], [], [], [], [], [], []
        for r, shift in zip(records, sign * lateral):
            fs = r.split
            if fs.status != "ok" or fs.sides[side].status != "ok" or side not in fs.segment_observed:
                continue
            seen = fs.segment_observed[side]
            present = fs.segment_present[side] > 0.5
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
            centers = all_centers[seen]
            obs_s.append(r.arc + centers)
            obs_p.append(present[seen])
            obs_e0.append(r.arc + e0)
            obs_e1.append(r.arc + e1)
            obs_c.append(fs.segment_curb[side][seen] + shift)
            obs_w.append(1.0 / (1.0 + (np.abs(centers) / 10.0) ** 2))
            obs_h.append(np.full(seen.sum(), fs.sides[side].curb_height))
            road_end = fs.segment_road_end.get(side, np.full(len(all_centers), np.nan))
            obs_r.append(road_end[seen] + shift)
            # A sidewalk found only after the road had ended at terrain (grass, rough ground) and come
            # back is beyond that terrain, not behind this road's curb: it does not vote.
            kind = fs.segment_end_kind.get(side, np.zeros(len(all_centers), np.int64))
            with np.errstate(invalid="ignore"):
                beyond = present & (kind == END_TERRAIN) & (fs.segment_curb[side] - road_end > short_by)
            obs_w[-1] = np.where(beyond[seen], 0.0, obs_w[-1])
        n = len(records)
        out = {"sidewalk": np.zeros(n, bool), "curb_offset": np.full(n, np.nan), "curb_height": np.full(n, np.nan)}
        if obs_s:
            S, P, E0, E1, C, W, H, R = (np.concatenate(v) for v in (obs_s, obs_p, obs_e0, obs_e1, obs_c, obs_w, obs_h, obs_r))
            order = np.argsort(S)
            S, P, E0, E1, C, W, H, R = S[order], P[order], E0[order], E1[order], C[order], W[order], H[order], R[order]
            lo = np.searchsorted(S, arc - half - margin)  # a sidewalk extent may reach its margin past the segment
            hi = np.searchsorted(S, arc + half + margin)
            for i in range(n):
                a, b = lo[i], hi[i]
                if b <= a:
                    own = records[i].split.sides[side]
                    out["sidewalk"][i] = own.sidewalk
                    out["curb_offset"][i] = own.curb_offset + sign * lateral[i]
                    out["curb_height"][i] = own.curb_height
                    continue
                covers = (E0[a:b] <= arc[i]) & (E1[a:b] >= arc[i])
                w = W[a:b] * covers
                here = P[a:b] & covers
                # A "none" whose road ended well short of the curb the others see (a car, the
                # rings' reach) did not see that far: it does not vote.
                c_here = C[a:b][here & np.isfinite(C[a:b])]
                if c_here.size:
                    reach = R[a:b]
                    with np.errstate(invalid="ignore"):
                        short = ~P[a:b] & np.isfinite(reach) & (reach < np.median(c_here) - short_by)
                    w = np.where(short, 0.0, w)
                present = np.sum(w * here) > 0.5 * np.sum(w)
                out["sidewalk"][i] = present
                if present:
                    c = C[a:b]
                    ok = np.isfinite(c) & here
                    if ok.any():
                        out["curb_offset"][i] = _weighted_median(c[ok], w[ok])
                    hh = H[a:b][ok & np.isfinite(H[a:b])] if ok.any() else np.empty(0)
                    out["curb_height"][i] = float(np.median(hh)) if hh.size else records[i].split.sides[side].curb_height
        # Smoothed across the road's course, then back to each frame's own sensor.
        out["curb_offset"] = _running_median(out["curb_offset"], out["sidewalk"], arc, params.curb_smoothing) - sign * lateral
        fused[side] = out
    return fused


def _running_median(offset: np.ndarray, present: np.ndarray, arc: np.ndarray, half_window: float) -> np.ndarray:
    """Median of each frame's curb offset over the frames within ``half_window`` metres of ride
    (where a sidewalk is present): one frame's outlier does not make a hook in the curb line, while a
    real change of the kerb's position over more than the window is kept."""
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


def _weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    order = np.argsort(values)
    cw = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cw, 0.5 * cw[-1])])


# ---------------------------------------------------------------------------------------------
# products


def frame_rows(result: RideResult) -> list[dict]:
    """Rows of frames.csv: one per frame and side; with poses, sidewalk/curb are the fused values."""
    rows = []
    for i, r in enumerate(result.frames):
        for side in SIDES:
            sres = r.split.sides[side]
            fused = result.fused.get(side)
            if fused is not None and sres.status == "ok":
                sidewalk, offset, height = bool(fused["sidewalk"][i]), fused["curb_offset"][i], fused["curb_height"][i]
            else:
                sidewalk, offset, height = sres.sidewalk, sres.curb_offset, sres.curb_height
            status = sres.status if r.split.status == "ok" else r.split.status
            if status != "ok" and fused is None:
                sidewalk, offset, height = False, float("nan"), float("nan")
            rows.append({
                "frame": r.frame_id, "side": side, "status": status, "sidewalk": int(sidewalk),
                "curb_offset": _fmt(offset if sidewalk else float("nan")), "curb_height": _fmt(height if sidewalk else float("nan")),
                "sidewalk_width": _fmt(sres.sidewalk_width if sidewalk else float("nan")),
                "frame_sidewalk": int(sres.sidewalk), "frame_curb_offset": _fmt(sres.curb_offset),
                "paper_sidewalk": int(sres.paper_sidewalk),
            })
    return rows


def _fmt(v) -> str:
    return "" if v is None or not np.isfinite(v) else f"{float(v):.4f}"


def write_frames_csv(rows: list[dict], path) -> Path:
    with atomic_output(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=FRAME_COLUMNS)
            w.writeheader()
            w.writerows(rows)
    return Path(path)


def curb_lines(result: RideResult, left: np.ndarray | None = None, level: np.ndarray | None = None) -> dict[str, list[np.ndarray]]:
    """Per side, runs of world-frame curb points (M,3) where a sidewalk was found (fused values);
    ``left`` and ``level`` (:func:`_left_normals`, :func:`_road_levels`) where the caller has them."""
    lines: dict[str, list[np.ndarray]] = {}
    left = _left_normals(result) if left is None else left
    level = _road_levels(result) if level is None else level
    for side in SIDES:
        sign = 1.0 if side == "left" else -1.0
        fused = result.fused[side]
        runs, current = [], []
        for i, r in enumerate(result.frames):
            off = fused["curb_offset"][i]
            if fused["sidewalk"][i] and np.isfinite(off) and r.pose is not None:
                current.append(_lateral_point(r.pose, sign * off, left[i], level[i]))
            elif current:
                runs.append(np.array(current))
                current = []
        if current:
            runs.append(np.array(current))
        lines[side] = [run for run in runs if len(run) >= 2]
    return lines


def _ride_track(result: RideResult) -> tuple[np.ndarray, np.ndarray]:
    """The poses the ride's axes were drawn from and their :func:`road_track` (the frames' own poses
    where the result does not carry them)."""
    if result.trajectory is not None and result.track is not None:
        return result.trajectory, result.track
    trajectory = np.array([r.pose for r in result.frames if r.pose is not None]).reshape(-1, 4, 4)
    return trajectory, road_track(trajectory)[0]


def _left_normals(result: RideResult, reach: float = 1.0) -> np.ndarray:
    """(F, 3) horizontal unit vectors to the left of the road's course at each frame.

    Lateral offsets are measured across each frame's axis, which has the shape of the road track
    (:func:`road_track`), so they are laid out along the track's normal (from its points ``reach``
    metres either side), not along each frame's heading nor the raw trajectory's: a bicycle's yaw
    wobbles by degrees and a swerve turns it by tens, which at 10 m swings a curb point by metres
    and draws hooks in the line. Frames without a pose (or a ride too short) fall back to their
    heading.
    """
    n = len(result.frames)
    out = np.zeros((n, 3))
    axes = RoadAxes(*_ride_track(result))
    arc, track = axes.arc, axes.track
    for i, r in enumerate(result.frames):
        if r.pose is None:
            continue
        t = np.full(2, np.nan)
        if len(arc) >= 2:
            k = axes.nearest(r.pose)
            lo = int(np.searchsorted(arc, arc[k] - reach))
            hi = min(int(np.searchsorted(arc, arc[k] + reach, side="right")) - 1, len(arc) - 1)
            if hi > lo:
                t = track[hi, :2] - track[lo, :2]
        if not np.all(np.isfinite(t)) or np.linalg.norm(t) < 1e-6:
            t = r.pose[:2, 0].copy()
        t = t / max(np.linalg.norm(t), 1e-12)
        out[i] = (-t[1], t[0], 0.0)
    return out


ROAD_LEVEL_REACH = 6.0  # m around the sensor


def _road_level(cloud: Cloud, classification: np.ndarray) -> float:
    road = classification == classes.ROAD
    road &= np.hypot(cloud.xyz[:, 0], cloud.xyz[:, 1]) < ROAD_LEVEL_REACH
    return float(np.median(cloud.xyz[road, 2])) if road.sum() >= 10 else float("nan")


def _road_levels(result: RideResult) -> np.ndarray:
    """Each frame's road level below its sensor; frames that saw too little road take the ride's median."""
    levels = np.array([r.road_level for r in result.frames], float)
    known = np.isfinite(levels)
    return np.where(known, levels, float(np.median(levels[known])) if known.any() else 0.0)


def _lateral_point(pose: np.ndarray, lateral: float, left: np.ndarray, level: float = 0.0) -> np.ndarray:
    """World point ``lateral`` metres along ``left`` (a horizontal unit vector) from the sensor, at
    ``level`` along the sensor's up axis (the road below it)."""
    return pose[:3, 3] + lateral * left + level * pose[:3, 2]


def _geojson(features: list[dict], crs) -> dict:
    out = {"type": "FeatureCollection", "features": features}
    if crs is not None:
        try:
            epsg = crs.to_epsg()
        except Exception:  # noqa: BLE001 - a CRS without an EPSG code is named by its WKT name
            epsg = None
        name = f"urn:ogc:def:crs:EPSG::{epsg}" if epsg else crs.name
        out["crs"] = {"type": "name", "properties": {"name": name}}
    return out


def _sidewalk_feature(side: str, run: int, inner: list, outer: list, widths: np.ndarray) -> dict:
    """One sidewalk polygon: the curb points, then the outer edge at each frame's width (unmeasured
    widths take the nearest measured one, or 1.5 m in a run with none), counter-clockwise (RFC 7946)."""
    measured = np.isfinite(widths)
    if measured.any():
        # The nearest measured frame: of the measured ones just before and after (a frame-by-frame
        # distance table would hold run length squared entries).
        k = np.flatnonzero(measured)
        at = np.arange(widths.size)
        after = np.minimum(np.searchsorted(k, at), k.size - 1)
        before = np.maximum(after - 1, 0)
        nearest = np.where(np.abs(k[before] - at) <= np.abs(k[after] - at), k[before], k[after])
        drawn = widths[nearest]
    else:
        drawn = np.full(widths.size, 1.5)
    edge = [_lateral_point(pose, sign * (off + w), left, level) for (pose, sign, off, left, level), w in zip(outer, drawn)]
    ring = np.vstack([inner, edge[::-1], inner[:1]])[:, :2]
    if _signed_area(ring) < 0:
        ring = ring[::-1]
    props = {"side": side, "run": run, "frames": int(widths.size), "frames_measured": int(measured.sum()),
             "widths": [round(float(v), 3) if np.isfinite(v) else None for v in widths]}
    for name, fn in (("width_mean", np.mean), ("width_min", np.min), ("width_max", np.max)):
        props[name] = round(float(fn(widths[measured])), 3) if measured.any() else None
    return {"type": "Feature", "properties": props,
            "geometry": {"type": "Polygon", "coordinates": [np.round(ring, 3).tolist()]}}


def _signed_area(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]))


def write_geojson(result: RideResult, out_dir: Path, crs=None) -> tuple[Path, Path]:
    """curbs.geojson (LineString per side and run) and sidewalks.geojson (Polygon with width along it)."""
    left = _left_normals(result)
    level = _road_levels(result)
    lines = curb_lines(result, left, level)
    curb_features, walk_features = [], []
    for side, runs in lines.items():
        sign = 1.0 if side == "left" else -1.0
        fused = result.fused[side]
        for k, run in enumerate(runs):
            curb_features.append({"type": "Feature", "properties": {"side": side, "run": k, "points": len(run)},
                                  "geometry": {"type": "LineString", "coordinates": np.round(run, 3).tolist()}})
        # Sidewalk polygons: curb line plus the outer edge at the frame's measured width.
        # A frame whose own split did not measure the width (its outer edge unseen) is drawn at the
        # nearest measured width of the run; the width figures count measured frames only and
        # ``widths`` says null for the others.
        inner, outer, widths, run_id = [], [], [], 0
        for i, r in enumerate(result.frames):
            w = r.split.sides[side].sidewalk_width
            off = fused["curb_offset"][i]
            ok = fused["sidewalk"][i] and np.isfinite(off) and r.pose is not None
            if ok:
                inner.append(_lateral_point(r.pose, sign * off, left[i], level[i]))
                outer.append((r.pose, sign, off, left[i], level[i]))
                widths.append(float(w) if np.isfinite(w) and w > 0 else np.nan)
            if (not ok or i == len(result.frames) - 1) and len(inner) >= 2:
                walk_features.append(_sidewalk_feature(side, run_id, inner, outer, np.array(widths)))
                run_id += 1
            if not ok:
                inner, outer, widths = [], [], []
    paths = []
    for name, feats in (("curbs.geojson", curb_features), ("sidewalks.geojson", walk_features)):
        p = Path(out_dir) / name
        with atomic_output(p) as tmp:
            Path(tmp).write_text(json.dumps(_geojson(feats, crs)))
        paths.append(p)
    return paths[0], paths[1]


# ---------------------------------------------------------------------------------------------
# files in, files out

FRAME_EXTENSIONS = (".bin", ".las", ".laz", ".pcd", ".ply")


def read_frame(path) -> Cloud:
    """One frame; KITTI scans are read without their label files (those are the truth, not input)."""
    path = Path(path)
    if path.suffix.lower() == ".bin":
        from ..io.kitti import read_bin

        return read_bin(path, labels=False)
    from .. import read

    return read(path)


def list_frames(folder) -> list[Path]:
    """Frame files of a folder (or of its velodyne/ sub-folder, the simulator's and KITTI's layout), by name."""
    folder = Path(folder)
    if (folder / "velodyne").is_dir():
        folder = folder / "velodyne"
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in FRAME_EXTENSIONS
                   and not p.name.startswith("."))
    if not files:
        raise InputFileError(f"{folder}: no frames ({', '.join(FRAME_EXTENSIONS)} files) in this folder")
    return files


def iter_input_frames(path):
    """(frames, count, names) of a folder of frames or a Velodyne .pcap (one frame per rotation)."""
    path = Path(path)
    if path.is_dir():
        files = list_frames(path)
        return ((f.stem, read_frame(f)) for f in files), len(files), [f.stem for f in files]
    if path.suffix.lower() == ".pcap":
        from ..io.pcap import read_frames

        return ((f"{i:06d}", c) for i, c in enumerate(read_frames(path))), None, None
    raise InputFileError(f"{path}: expected a folder of frames or a .pcap for a ride")


def ride_crs(poses_path, crs=None):
    """The CRS of a ride: the one given, else the simulator's scene.json beside the poses, else EPSG:28992
    for simulator rides (poses.csv beside scene.json), else none."""
    if crs is not None:
        from ..cloud import _as_crs
        from ..errors import CRSError

        given = _as_crs(crs)
        if given.is_geographic:
            raise CRSError(f"--crs {crs} is geographic (degrees); poses and frames are in metres: give the projected "
                           "CRS the poses are in (e.g. EPSG:25832 or EPSG:28992)")
        return given
    if poses_path is None:
        return None
    scene = Path(poses_path).parent / "scene.json"
    if scene.is_file():
        from ..cloud import _as_crs

        try:
            text = json.loads(scene.read_text()).get("crs")
        except (OSError, ValueError):
            text = None
        return _as_crs(text or "EPSG:28992")
    log.warning("%s: the poses name no CRS, so ride.laz and the GeoJSON carry none (a GIS may read them as "
                "WGS 84); pass --crs with the CRS the poses are in", poses_path)
    return None


def run_ride(input_path, out_dir, poses_path=None, params: RoadParams = RoadParams(), ground: str = "csf",
             crs=None, sample_per_frame: int = 1500, seed: int = 0, workers: int = 2) -> dict:
    """``curbside roads`` on a folder or a pcap: per-frame LAZ, frames.csv; with poses the ride products too.
    A run that fails leaves no empty OUT folder behind."""
    out_dir = Path(out_dir)
    made = not out_dir.exists()
    try:
        return _run_ride(input_path, out_dir, poses_path, params, ground, crs, sample_per_frame, seed, workers)
    except BaseException:
        if made and out_dir.is_dir() and not any(out_dir.iterdir()):
            out_dir.rmdir()
        raise


def _run_ride(input_path, out_dir, poses_path, params, ground, crs, sample_per_frame, seed, workers) -> dict:
    from ..io.las import LasStreamWriter
    from . import plots

    from ..io.registry import check_writable

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if Path(input_path).is_dir():
        # Each frame is written (and, with poses, rewritten) as OUT/<frame>.laz: never over an input frame.
        for f in list_frames(input_path):
            check_writable(out_dir / f"{f.stem}.laz", inputs=[f])
    frames, count, names = iter_input_frames(input_path)
    poses = read_poses(poses_path) if poses_path is not None else None
    crs = ride_crs(poses_path, crs)
    ground_function(ground)  # an unknown method fails here, before any frame is read
    rng = np.random.default_rng(seed)
    samples_xyz, samples_cls = [], []
    written: set[str] = set()  # names in out_dir this run wrote (the manifest)
    first_pass: list[Path] = []  # frames waiting for the second pass, under temporary names
    ride_tmp = None
    writer_ctx = None
    writer = None

    def on_frame(rec: FrameRecord, cloud: Cloud) -> None:
        if rec.pose is not None:
            cloud = cloud.transformed(rec.pose[:3, :3], rec.pose[:3, 3])
            cloud.crs = crs
        for drop in ("semantic_label",):
            cloud.columns.pop(drop, None)
        # Which frame a point of ride.laz came from: LAS's point source field (the frame id, mod 2**16).
        cloud["point_source_id"] = np.full(len(cloud), rec.frame_id % 65536, np.uint16)
        from .. import write

        if rec.pose is None:
            write(cloud, out_dir / f"{rec.name}.laz")
            keep(rec, cloud)
        else:
            # With poses the frame is labelled again once the ride's curbs are fused (second pass);
            # until then it lies under a temporary name, so a run killed between the passes leaves
            # no first-pass frame under a final name (the next run removes the temporary one).
            first_pass.append(write(cloud, first_pass_path(out_dir, rec.name)))
        written.add(f"{rec.name}.laz")

    def keep(rec: FrameRecord, cloud: Cloud) -> None:
        """The ride's products from a finished frame: the streamed ride.laz and the top view's sample."""
        nonlocal writer, writer_ctx, ride_tmp
        if rec.pose is not None:
            if writer is None:
                writer_ctx = atomic_output(out_dir / "ride.laz")
                ride_tmp = writer_ctx.__enter__()
                writer = LasStreamWriter(ride_tmp, cloud, crs=crs, offsets=np.floor(cloud.xyz.min(axis=0)),
                                         scales=np.array([0.001, 0.001, 0.001]))
            writer.write(cloud)
        k = min(sample_per_frame, len(cloud))
        if k:
            pick = rng.choice(len(cloud), k, replace=False)
            samples_xyz.append(cloud.xyz[pick])
            samples_cls.append(cloud["classification"][pick])

    try:
        result = process_frames(frames, ground, params, poses, count, on_frame, names,
                                workers=workers if count is None or count > 4 else 1)
        if poses is not None and result.frames:
            relabel_frames(result, out_dir, params, keep, workers=workers if len(result.frames) > 4 else 1)
        if writer is not None:
            writer.close()
            writer_ctx.__exit__(None, None, None)
            writer = None
    except BaseException as exc:
        if writer is not None:
            writer.close()
            writer_ctx.__exit__(type(exc), exc, exc.__traceback__)
        for path in first_pass:  # an output transaction would also remove them; a library call has none
            path.unlink(missing_ok=True)
        raise
    result.crs = crs
    rows = frame_rows(result)
    write_frames_csv(rows, out_dir / "frames.csv")
    written.add("frames.csv")
    products = {"frames": len(result.frames), "frames_csv": str(out_dir / "frames.csv")}
    statuses = [r["status"] for r in rows]
    products["status_counts"] = {s: statuses.count(s) for s in sorted(set(statuses))}
    if poses is not None and result.frames:
        curbs, walks = write_geojson(result, out_dir, crs)
        xyz = np.concatenate(samples_xyz) if samples_xyz else np.empty((0, 3))
        cls = np.concatenate(samples_cls) if samples_cls else np.empty(0, np.uint8)
        plots.top_view(xyz, cls, out_dir / "top_view.png", curb_lines(result), title="ride, top view")
        widths = {}
        for side in SIDES:
            w = np.array([r.split.sides[side].sidewalk_width for r in result.frames])
            widths[side] = np.where(result.fused[side]["sidewalk"], w, np.nan)
        offsets = {side: np.where(result.fused[side]["sidewalk"], result.fused[side]["curb_offset"], np.nan) for side in SIDES}
        plots.sidewalk_width_plot(result.arc, widths, offsets, out_dir / "sidewalk_width.png")
        products.update({"ride_laz": str(out_dir / "ride.laz"), "curbs": str(curbs), "sidewalks": str(walks),
                         "top_view": str(out_dir / "top_view.png"), "sidewalk_width": str(out_dir / "sidewalk_width.png")})
        written.update({"ride.laz", "curbs.geojson", "sidewalks.geojson", "top_view.png", "sidewalk_width.png"})
    stale = _replace_manifest(out_dir, written)
    if stale:
        products["removed_from_earlier_run"] = stale
    return products


MANIFEST = "curbside_roads.json"  # what the last `curbside roads` run wrote into its OUT folder


def _replace_manifest(out_dir: Path, written: set[str]) -> list[str]:
    """Record this run's files; remove the files an earlier run into the same folder wrote and this
    one did not (a shorter ride, a run without poses): they would pass for this run's results. Only
    files an earlier manifest lists are removed, never anything else in the folder."""
    path = out_dir / MANIFEST
    stale = []
    if path.is_file():
        try:
            earlier = json.loads(path.read_text()).get("files", [])
        except (OSError, ValueError, AttributeError):
            earlier = []
        for name in earlier:
            target = out_dir / str(name)
            if str(name) not in written and Path(str(name)).name == str(name) and target.is_file():
                target.unlink()
                stale.append(str(name))
    if stale:
        log.warning("%s: removed %d file(s) an earlier run wrote and this one did not (%s)", out_dir, len(stale),
                    ", ".join(stale[:5]) + (" ..." if len(stale) > 5 else ""))
    with atomic_output(path) as tmp:
        Path(tmp).write_text(json.dumps({"files": sorted(written)}, indent=1))
    return stale
