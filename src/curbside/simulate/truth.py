"""Writers of simulated data and its truth: KITTI frames and labels, poses, per-frame truth, scene.json.

Every file is written through :func:`curbside.io.atomic_output` (temporary file, then rename), so
an interrupted run never leaves half a file behind. Frames are streamed: one is computed, written
and dropped before the next.
"""
from __future__ import annotations

import csv
import dataclasses
import datetime as dt
import io
import json
import logging
from pathlib import Path

import numpy as np

from ..cloud import Cloud
from ..errors import DataError
from ..io import atomic_output
from ..io.poses import write_poses
from ..progress import progress

logger = logging.getLogger(__name__)

FRAME_TRUTH_HEADER = ["frame", "side", "sidewalk", "curb_offset", "curb_height", "transition", "rise", "section", "station"]
AGENT_HEADER = ["frame", "track_id", "cls", "cx", "cy", "cz", "length", "width", "height", "yaw"]


def write_text(path, text: str) -> Path:
    """``text`` to ``path`` (UTF-8), atomically.

    Parameters
    ----------
    path : path-like
        The file.
    text : str
        The content.

    Returns
    -------
    Path
    """
    with atomic_output(path) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    return Path(path)


def _fmt(v):
    if isinstance(v, (bool, np.bool_)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.6f}" if np.isfinite(v) else "nan"
    if isinstance(v, np.integer):
        return int(v)
    return v


def write_csv(path, header, rows, fmt=_fmt) -> Path:
    """CSV with a header, atomically.

    Parameters
    ----------
    path : path
        The file written.
    header : list of str
        The column names.
    rows : iterable of sequences
        The rows, in column order.
    fmt : callable
        Turns each value into what the file holds (bools as 0/1, floats with 6 decimals, NaN as nan).

    Returns
    -------
    Path
        ``path``.
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow([fmt(v) for v in row])
    return write_text(path, buf.getvalue())


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (dt.date, dt.datetime)):
        return obj.isoformat()
    raise TypeError(f"cannot write {type(obj).__name__} to JSON")


def write_json(path, obj, indent: int = 1) -> Path:
    """``obj`` as JSON (numpy values and dates as plain JSON), atomically.

    Parameters
    ----------
    path : path-like
        The file.
    obj : JSON-able
        The content (numpy values and dates allowed).
    indent : int, optional
        Indentation.

    Returns
    -------
    Path
    """
    return write_text(path, json.dumps(obj, indent=indent, default=_json_default) + "\n")


def write_frame_truth(path, rows) -> Path:
    """frame_truth.csv: per frame and side, the true sidewalk, curb offset and height (:data:`FRAME_TRUTH_HEADER`).

    Parameters
    ----------
    path : path-like
        The file.
    rows : iterable of sequences
        One per frame and side, in FRAME_TRUTH_HEADER order.

    Returns
    -------
    Path
    """
    return write_csv(path, FRAME_TRUTH_HEADER, ([r[h] for h in FRAME_TRUTH_HEADER] for r in rows))


def write_kitti_frame(cloud: Cloud, bin_path: Path, label_path: Path) -> None:
    """One scan as KITTI float32 x y z reflectance and a SemanticKITTI .label (class | instance << 16).

    Parameters
    ----------
    cloud : Cloud
        The scan (sensor frame, with truth columns).
    bin_path, label_path : Path
        The files written.
    """
    inst = np.asarray(cloud["instance"])
    if inst.size and (inst.min() < 0 or inst.max() > 0xFFFF):
        raise DataError(f"instance ids must fit 16 bits for a .label file; got {inst.min()}..{inst.max()}")
    try:
        from ..io import kitti
    except ImportError:  # the KITTI module has not landed: the same bytes by hand
        kitti = None
    if kitti is not None:
        from .. import write

        write(cloud, bin_path)
        kitti.write_label(label_path, cloud["classification"].astype(np.uint16), inst.astype(np.uint16))
        return
    rows = np.empty(len(cloud), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "<f4")])
    rows["x"], rows["y"], rows["z"] = cloud.xyz.T
    rows["r"] = cloud["reflectance"]
    with atomic_output(bin_path) as tmp:
        rows.tofile(tmp)
    raw = (inst.astype(np.uint32) << 16) | cloud["classification"].astype(np.uint32)
    with atomic_output(label_path) as tmp:
        raw.astype("<u4").tofile(tmp)


def write_ride(ride, out_dir: Path, frames=None) -> list[Path]:
    """The layout of ``curbside simulate ride`` (see the README it writes).

    Parameters
    ----------
    ride : Ride
        The simulated ride.
    out_dir : Path
        The folder.
    frames : sequence of int, optional
        Only these frames' scans; None: every frame.

    Returns
    -------
    list of Path
    """
    from .readme import ride_readme

    out_dir = Path(out_dir)
    (out_dir / "velodyne").mkdir(parents=True, exist_ok=True)
    (out_dir / "labels").mkdir(parents=True, exist_ok=True)
    indices = range(ride.n_frames) if frames is None else list(frames)
    written = []
    agent_rows = []
    counts = np.zeros(256, np.int64)
    n_points = 0
    for k in progress(indices, total=len(indices), description=f"simulating {ride.sensor_name.removeprefix('Velodyne ')} frames"):
        cloud = ride.frame(k)
        write_kitti_frame(cloud, out_dir / "velodyne" / f"{k:06d}.bin", out_dir / "labels" / f"{k:06d}.label")
        counts += np.bincount(cloud["classification"], minlength=256)
        n_points += len(cloud)
        agent_rows.extend(ride.agent_boxes(k))
    written += [out_dir / "velodyne", out_dir / "labels"]
    written.append(write_poses(out_dir / "poses.csv", ride.pose_table))
    if ride.pose_table_noisy is not None:
        written.append(write_poses(out_dir / "poses_noisy.csv", ride.pose_table_noisy))
    sel = set(indices)
    written.append(write_frame_truth(out_dir / "frame_truth.csv", [r for r in ride.frame_truth if r["frame"] in sel]))
    written.append(write_csv(out_dir / "agents.csv", AGENT_HEADER, ([r[h] for h in AGENT_HEADER] for r in agent_rows)))
    scene_doc = ride.scene.to_json()
    scene_doc["ride"] = {
        "seed": ride.seed, "frames": len(indices), "points": int(n_points), "mount_height": ride.mount_height,
        "position": ride.position, "params": {f.name: getattr(ride.params, f.name) for f in dataclasses.fields(ride.params)},
        "class_counts": {int(c): int(n) for c, n in enumerate(counts) if n},
        "sensor": ride.sensor_name, "crs": ride.scene.crs,
    }
    written.append(write_json(out_dir / "scene.json", scene_doc))
    written.append(write_text(out_dir / "README.md", ride_readme(ride, len(indices), n_points, counts)))
    logger.info("wrote %d frames (%d points) to %s", len(indices), n_points, out_dir)
    return written
