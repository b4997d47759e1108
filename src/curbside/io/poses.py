"""Sensor poses: the one reader and writer of poses.csv and trajectory CSVs.

A poses file holds one sensor-to-world pose per row, ``frame,time,x,y,z,roll,pitch,yaw`` (the
simulator's poses.csv) or, for a trajectory without frame ids, ``time,x,y,z,roll,pitch,yaw``.
Angles are radians, R = Rz(yaw) Ry(pitch) Rx(roll) (:func:`curbside.transforms.rotation_rpy`).
:func:`read_poses` gives :class:`Poses` (4x4 matrices sorted by frame id or time),
:func:`write_poses` writes a structured table of :data:`POSE_DTYPE`, and :class:`FramePoses`
matches a ride's frames to their poses (by frame id, else by count, else by time).

KITTI odometry / SemanticKITTI ``poses.txt`` (12 numbers a row, the 3x4 pose of the left camera
in the first camera's frame) is read too: with ``Tr`` (velodyne -> camera) from the sequence's
``calib.txt`` each row becomes the velodyne's pose ``inv(Tr) @ P @ Tr``, whose world frame is the
first scan's velodyne frame (z up), with ``times.txt`` beside it for the times
(:func:`read_kitti_poses`).
"""
from __future__ import annotations

import csv
import io
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..crs import parse_crs
from ..errors import CRSError, DataError, InputFileError
from ..transforms import rotation_rpy
from .registry import atomic_output

log = logging.getLogger(__name__)

POSE_HEADER = ["frame", "time", "x", "y", "z", "roll", "pitch", "yaw"]
#: One row of poses.csv as a structured array (the simulator's pose table).
POSE_DTYPE = np.dtype([("frame", "<i8"), ("time", "<f8"), ("x", "<f8"), ("y", "<f8"), ("z", "<f8"),
                       ("roll", "<f8"), ("pitch", "<f8"), ("yaw", "<f8")])
_NEEDED = ["time", "x", "y", "z", "roll", "pitch", "yaw"]


@dataclass
class Poses:
    """Sensor-to-world poses: ``matrices`` (F,4,4), ``time`` (F,) s, ``frame`` ids (F,) or None."""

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


def read_poses(path, calib=None) -> Poses:
    """poses.csv (frame,time,x,y,z,roll,pitch,yaw) or a trajectory CSV (time,x,y,z,roll,pitch,yaw), radians;
    or a KITTI ``poses.txt`` (:func:`read_kitti_poses`, with ``calib``, else the calib.txt beside it).

    Rows are sorted by frame id where the file has them, else by time; a repeated frame or a time
    that does not increase is refused (:class:`~curbside.errors.DataError`), as are a missing
    file or column and a value that is not a number (:class:`~curbside.errors.InputFileError`).
    """
    path = Path(path)
    if is_kitti_poses(path):
        return read_kitti_poses(path, calib)
    rows = _read_rows(path)
    header = [h.strip() for h in rows[0].keys()]
    lacking = [n for n in _NEEDED if n not in header]
    if lacking:
        raise InputFileError(f"{path}: poses file lacks column(s) {', '.join(lacking)}; expected frame,time,x,y,z,roll,pitch,yaw "
                             f"(radians); got {', '.join(header)}")
    try:
        vals = {n: np.array([float(r[n]) for r in rows]) for n in _NEEDED}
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


#: Numbers in a row of a KITTI poses.txt (a 3x4 matrix, row-major).
KITTI_ROW = 12


def is_kitti_poses(path) -> bool:
    """Whether ``path`` is a KITTI poses.txt: its first non-empty line holds 12 numbers apart by blanks, no header."""
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            first = next((line for line in fh if line.strip()), "")
    except OSError:
        return False
    fields = first.split()
    if len(fields) != KITTI_ROW or "," in first:
        return False
    try:
        [float(v) for v in fields]
    except ValueError:
        return False
    return True


def kitti_velo_to_cam(calib_path) -> np.ndarray:
    """The 4x4 ``Tr`` (velodyne -> left camera) of a KITTI calib.txt (``Tr:`` of the odometry
    benchmark, or ``Tr_velo_to_cam:``).

    Parsed here rather than by :func:`curbside.io.kitti.read_calib`, which needs ``Tr_velo_to_cam``
    and does not read the odometry benchmark's ``Tr`` key; a missing file or a calib.txt without
    it is refused in one line (:class:`~curbside.errors.DataError`)."""
    calib_path = Path(calib_path)
    if not calib_path.is_file():
        raise DataError(f"{calib_path}: no such calib.txt; KITTI poses are the left camera's, and placing the "
                        "velodyne scans needs the sequence's Tr (velodyne -> camera): give its calib.txt")
    found = {}
    for line in calib_path.read_text(encoding="utf-8", errors="replace").splitlines():
        key, _, rest = line.partition(":")
        if key.strip() in ("Tr", "Tr_velo_to_cam"):
            try:
                found[key.strip()] = np.array([float(v) for v in rest.split()])
            except ValueError:
                raise InputFileError(f"{calib_path}: a {key.strip()} value is not a number") from None
    values = found.get("Tr", found.get("Tr_velo_to_cam"))
    if values is None:
        raise DataError(f"{calib_path}: no Tr (velodyne -> camera) line; KITTI poses are the left camera's: add the "
                        "sequence's 'Tr: ...' line from the KITTI odometry calib.txt")
    if values.size != KITTI_ROW:
        raise InputFileError(f"{calib_path}: Tr has {values.size} values, expected 12 (a 3x4 matrix)")
    tr = np.eye(4)
    tr[:3, :] = values.reshape(3, 4)
    return tr


def read_kitti_poses(path, calib=None, times=None) -> Poses:
    """A KITTI odometry / SemanticKITTI poses.txt as the velodyne's poses, frames 0..F-1.

    Parameters
    ----------
    path : path
        poses.txt: per row the 3x4 pose of the left camera in the first camera's frame.
    calib : path, optional
        The sequence's calib.txt with ``Tr`` (default: calib.txt beside ``path``).
    times : path, optional
        times.txt, one time (s) per row (default: times.txt beside ``path`` where it has one row per
        pose; else 0.1 s a frame, the HDL-64's 10 Hz).

    Returns
    -------
    Poses
        ``inv(Tr) @ P @ Tr`` per row: velodyne-to-world with the first scan's velodyne frame as the
        world (x forward, z up), frame ids 0..F-1.
    """
    path = Path(path)
    tr = kitti_velo_to_cam(calib if calib is not None else path.parent / "calib.txt")
    try:
        rows = np.loadtxt(path, ndmin=2)
    except ValueError:  # numpy's own text would advise `usecols`: say what a row must hold instead
        raise InputFileError(f"{path}: not a KITTI poses.txt: every row must hold the same 12 numbers "
                             "(a 3 x 4 camera pose, row by row)") from None
    if rows.shape[1] != KITTI_ROW or not len(rows):
        raise InputFileError(f"{path}: KITTI poses need 12 numbers a row; got {rows.shape[1]}")
    if not np.isfinite(rows).all():
        raise DataError(f"{path}: poses contain NaN or infinite values")
    cam = np.tile(np.eye(4), (len(rows), 1, 1))
    cam[:, :3, :] = rows.reshape(-1, 3, 4)
    velo = np.linalg.inv(tr) @ cam @ tr
    time = _kitti_times(path, len(rows), times)
    frame = np.arange(len(rows))
    _pose_order(path, time, frame)  # times that do not increase are refused as for poses.csv
    return Poses(velo, time, frame)


def _kitti_times(path: Path, n: int, times=None) -> np.ndarray:
    """The poses' times from times.txt (given, or beside poses.txt with one row a pose), else 0.1 s a frame."""
    candidate = Path(times) if times is not None else path.parent / "times.txt"
    if candidate.is_file():
        try:
            t = np.loadtxt(candidate, ndmin=1)
        except ValueError as exc:
            raise InputFileError(f"{candidate}: not a KITTI times.txt ({exc})") from None
        if t.shape == (n,):
            return t.astype(np.float64)
        if times is not None:
            raise DataError(f"{candidate}: {t.size} times for {n} poses; give the times.txt of these poses")
        log.warning("%s: %d times for %d poses; frames taken 0.1 s apart", candidate, t.size, n)
    return 0.1 * np.arange(n, dtype=np.float64)


def _read_rows(path: Path) -> list[dict]:
    if not path.is_file():
        raise InputFileError(f"{path}: no such poses file")
    try:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputFileError(f"{path}: not a readable CSV ({exc})") from None
    if not rows:
        raise InputFileError(f"{path}: poses file has no rows")
    return rows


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


def write_poses(path, table) -> Path:
    """poses.csv from a :data:`POSE_DTYPE` table (or rows with its fields): frame,time,x,y,z,roll,pitch,yaw
    (world frame, radians, R = Rz(yaw) Ry(pitch) Rx(roll)); written atomically, read back by :func:`read_poses`."""
    buf = io.StringIO()
    out = csv.writer(buf, lineterminator="\n")
    out.writerow(POSE_HEADER)
    for r in table:
        out.writerow([int(r["frame"]), f"{r['time']:.4f}", f"{r['x']:.4f}", f"{r['y']:.4f}", f"{r['z']:.4f}",
                      f"{r['roll']:.7f}", f"{r['pitch']:.7f}", f"{r['yaw']:.7f}"])
    with atomic_output(path) as tmp:
        Path(tmp).write_text(buf.getvalue(), encoding="utf-8")
    return Path(path)


def pose_table(times, xyz, rpy) -> np.ndarray:
    """A :data:`POSE_DTYPE` table of frames 0..F-1 from times (F,), positions (F,3) and roll/pitch/yaw (F,3)."""
    table = np.zeros(len(times), dtype=POSE_DTYPE)
    table["frame"] = np.arange(len(times))
    table["time"] = times
    table["x"], table["y"], table["z"] = np.asarray(xyz).T
    table["roll"], table["pitch"], table["yaw"] = np.asarray(rpy).T
    return table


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


def frame_id(name: str, index: int) -> int:
    """A frame's id from the digits of its file name (``000042.bin`` -> 42), else its index in the ride."""
    digits = "".join(ch for ch in Path(name).stem if ch.isdigit())
    return int(digits) if digits else index


def frame_time(cloud) -> float:
    """A frame's time: the median of its points' ``gps_time``, else its ``time``/``timestamp`` metadata, else NaN."""
    t = cloud.get("gps_time")
    if t is not None and len(t):
        return float(np.median(t))
    t = cloud.meta.get("time", cloud.meta.get("timestamp"))
    return float(t) if t is not None else float("nan")


class FramePoses:
    """Each frame's pose from a ride's :class:`Poses`.

    With the frames' names known up front and a poses file with frame ids, all frames are matched
    by id at once (a missing one fails before any frame is split); a trajectory without ids and
    with one pose a frame is matched by count; otherwise each frame is matched as it comes, by its
    id, else by its time (interpolated).
    """

    def __init__(self, poses: Poses, names: list[str] | None = None, n_frames: int | None = None):
        self.poses = poses
        self.matched = None
        if names is not None and poses.frame is not None:
            self.matched = poses.for_frames(len(names), [frame_id(n, i) for i, n in enumerate(names)])
        elif n_frames is not None and len(poses.matrices) == n_frames and poses.frame is None:
            self.matched = poses.matrices

    def pose(self, index: int, name: str, cloud) -> np.ndarray:
        """The (4,4) pose of frame number ``index`` (file ``name``, points ``cloud``)."""
        if self.matched is not None:
            if index >= len(self.matched):
                raise DataError(f"more frames than matched poses ({len(self.matched)}): the poses do not belong to these frames")
            return self.matched[index]
        if self.poses.frame is not None:
            return self.poses.for_frames(1, [frame_id(name, index)])[0]
        t = frame_time(cloud)
        if not np.isfinite(t):
            raise DataError(f"frame {name} has no time and the trajectory has no frame ids: cannot match the poses")
        return self.poses.for_frames(1, times=np.array([t]))[0]


def poses_crs(poses_path, crs=None):
    """The CRS of a ride's poses: ``crs`` when given (a projected one: poses are in metres), else the
    ``crs`` of the simulator's scene.json beside the poses file, else None (with a warning)."""
    if crs is not None:
        given = parse_crs(crs)
        if given.is_geographic:
            raise CRSError(f"--crs {crs} is geographic (degrees); poses and frames are in metres: give the projected "
                           "CRS the poses are in (e.g. EPSG:25832 or EPSG:28992)")
        return given
    if poses_path is None:
        return None
    if is_kitti_poses(poses_path):
        # KITTI's poses are relative to the first scan (a local frame by definition): the products say
        # `frame: sensor`; --crs would be wrong advice
        log.info("%s: KITTI poses are in the first scan's frame; products are in local metres", poses_path)
        return None
    scene = Path(poses_path).parent / "scene.json"
    text = None
    if scene.is_file():
        try:
            text = json.loads(scene.read_text()).get("crs")
        except (OSError, ValueError, AttributeError):
            text = None
    if text:
        return parse_crs(text)
    log.warning("%s: the poses name no CRS, so ride.laz and the GeoJSON carry none (a GIS may read them as "
                "WGS 84); pass --crs with the CRS the poses are in", poses_path)
    return None
