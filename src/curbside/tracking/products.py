"""Products of a tracking run: per-track summary (tracks.csv), trajectories as a GeoPackage or
RFC 7946 GeoJSON (:mod:`curbside.io.vector`), a top-view plot with map furniture, and the sensor poses that place frames in the world (the UAV simulator's
``poses.csv``: frame, time, x, y, z, roll, pitch, yaw of the sensor in a projected CRS).
"""
from __future__ import annotations

import csv
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError, InputFileError
from ..io.registry import atomic_output

log = logging.getLogger(__name__)


@dataclass
class Poses:
    """Sensor-to-world poses by frame: rotation (n, 3, 3), position (n, 3), and the CRS name if known."""

    frames: np.ndarray
    rotation: np.ndarray
    position: np.ndarray
    crs: str | None = None

    def index(self, frames) -> np.ndarray:
        """Row of each frame number; an error naming the first frame without a pose."""
        pos = np.searchsorted(self.frames, frames)
        bad = (pos >= len(self.frames)) | (self.frames[np.minimum(pos, len(self.frames) - 1)] != frames)
        if np.any(bad):
            raise FormatError(f"no pose for frame {int(np.asarray(frames)[bad][0])} in poses.csv; its frames run "
                              f"{int(self.frames[0])}-{int(self.frames[-1])}")
        return pos

    def to_world(self, frames, boxes, origin) -> np.ndarray:
        """Tracker-frame boxes (n, 7) seen in ``frames`` -> world boxes relative to ``origin`` (upright sensor)."""
        k = self.index(frames)
        out = boxes.copy()
        out[:, :3] = np.einsum("nij,nj->ni", self.rotation[k], boxes[:, :3]) + self.position[k] - origin
        yaw = np.arctan2(self.rotation[k, 1, 0], self.rotation[k, 0, 0])
        out[:, 3] = (boxes[:, 3] + yaw + np.pi) % (2 * np.pi) - np.pi
        return out

    def to_sensor(self, frames, boxes, origin) -> np.ndarray:
        """Inverse of :meth:`to_world`."""
        k = self.index(frames)
        out = boxes.copy()
        out[:, :3] = np.einsum("nji,nj->ni", self.rotation[k], boxes[:, :3] + origin - self.position[k])
        yaw = np.arctan2(self.rotation[k, 1, 0], self.rotation[k, 0, 0])
        out[:, 3] = (boxes[:, 3] - yaw + np.pi) % (2 * np.pi) - np.pi
        return out


def _rotation(roll, pitch, yaw) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    one, zero = np.ones_like(roll), np.zeros_like(roll)
    Rz = np.stack([np.stack([cy, -sy, zero], -1), np.stack([sy, cy, zero], -1), np.stack([zero, zero, one], -1)], -2)
    Ry = np.stack([np.stack([cp, zero, sp], -1), np.stack([zero, one, zero], -1), np.stack([-sp, zero, cp], -1)], -2)
    Rx = np.stack([np.stack([one, zero, zero], -1), np.stack([zero, cr, -sr], -1), np.stack([zero, sr, cr], -1)], -2)
    return Rz @ Ry @ Rx


def read_poses(path) -> Poses:
    """Read a ``poses.csv`` (frame, time, x, y, z, roll, pitch, yaw); the CRS from a ``meta.json`` beside it."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: no such file")
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    try:
        vals = np.array([[float(r[k]) for k in ("frame", "x", "y", "z", "roll", "pitch", "yaw")] for r in rows]).reshape(-1, 7)
    except (KeyError, ValueError, TypeError):
        raise FormatError(f"{path}: a poses file has columns frame, time, x, y, z, roll, pitch, yaw") from None
    if not len(vals) or not np.all(np.isfinite(vals)):
        raise FormatError(f"{path}: no poses, or NaN in them")
    order = np.argsort(vals[:, 0])
    vals = _fill_frame_gaps(vals[order])
    crs = None
    meta = path.with_name("meta.json")
    if meta.is_file():
        try:
            crs = json.loads(meta.read_text(encoding="utf-8")).get("crs")
        except (OSError, ValueError):
            crs = None
    return Poses(vals[:, 0].astype(np.int64), _rotation(vals[:, 4], vals[:, 5], vals[:, 6]), vals[:, 1:4], crs)


def _fill_frame_gaps(vals: np.ndarray) -> np.ndarray:
    """Poses for the frame numbers missing between the first and the last (a data set that dropped
    frames, as the detection set does): interpolated linearly, yaw unwrapped. Tracks coast and are
    interpolated through such frames, so their boxes need a pose there; none is made up outside the
    recorded range."""
    frames = vals[:, 0].astype(np.int64)
    every = np.arange(frames[0], frames[-1] + 1)
    if len(every) == len(frames):
        return vals
    angles = np.unwrap(vals[:, 4:7], axis=0)
    cols = [every.astype(float)] + [np.interp(every, frames, vals[:, k]) for k in (1, 2, 3)]
    cols += [np.interp(every, frames, angles[:, k]) for k in range(3)]
    return np.stack(cols, axis=1)


def find_poses(dets_path) -> Path | None:
    """``poses.csv`` beside the detections (in a detections folder, beside a file, or one folder up)."""
    p = Path(dets_path)
    base = p if p.is_dir() else p.parent
    for folder in (base, base.parent):
        if (folder / "poses.csv").is_file():
            return folder / "poses.csv"
    return None


def track_summaries(records, frame_period: float, world=None) -> list[dict]:
    """One row per track: class, frames, detections, speeds, path length, start and end.

    ``world``: per record, (x, y) in the world (when poses place the frames); else the tracker's frame."""
    by_id: dict[int, list[int]] = {}
    for k, r in enumerate(records):
        by_id.setdefault(r.track_id, []).append(k)
    rows = []
    for tid, idx in sorted(by_id.items()):
        recs = [records[k] for k in idx]
        xy = np.array([world[k] for k in idx]) if world is not None else np.array([r.box[:2] for r in recs])
        speed = np.array([np.hypot(*r.velocity[:2]) for r in recs])
        rows.append({
            "track_id": tid, "class": recs[0].cls, "first_frame": recs[0].frame, "last_frame": recs[-1].frame,
            "frames": len(recs), "detected_frames": int(sum(r.detected for r in recs)),
            "duration_s": round((recs[-1].frame - recs[0].frame) * frame_period, 3),
            "mean_speed_mps": round(float(speed.mean()), 3), "max_speed_mps": round(float(speed.max()), 3),
            "path_length_m": round(float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) if len(xy) > 1 else 0.0, 3),
            "start_x": round(float(xy[0, 0]), 3), "start_y": round(float(xy[0, 1]), 3),
            "end_x": round(float(xy[-1, 0]), 3), "end_y": round(float(xy[-1, 1]), 3),
            "mean_score": round(float(np.mean([r.score for r in recs])), 4),
        })
    return rows


def write_csv(rows, path, columns=None) -> Path:
    """Write dict rows as CSV (atomic)."""
    columns = columns or (list(rows[0]) if rows else ["track_id"])
    with atomic_output(path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            writer = csv.DictWriter(fh, fieldnames=columns)
            writer.writeheader()
            writer.writerows(rows)
    return Path(path)


def trajectory_features(records, world_xy, summaries) -> list[dict]:
    """GeoJSON-like features: one LineString per track (a Point for a one-box track) in the world
    frame, with the track's row of :func:`track_summaries` as its properties."""
    by_id: dict[int, list] = {}
    for r, xy in zip(records, world_xy):
        by_id.setdefault(r.track_id, []).append([round(float(xy[0]), 3), round(float(xy[1]), 3)])
    props = {row["track_id"]: row for row in summaries}
    features = []
    for tid, coords in sorted(by_id.items()):
        geom = {"type": "LineString", "coordinates": coords} if len(coords) > 1 else {"type": "Point", "coordinates": coords[0]}
        features.append({"type": "Feature", "geometry": geom, "properties": props.get(tid, {"track_id": tid})})
    return features


def write_trajectories(records, world_xy, summaries, path, crs=None) -> Path:
    """Trajectories through :func:`curbside.io.vector.write_vector`: a GeoPackage (``.gpkg``, the
    poses' CRS stored) or RFC 7946 GeoJSON (``.geojson``, reprojected to WGS 84).

    Parameters
    ----------
    records, world_xy : the tracker's records and their world (x, y) (from :func:`track_table`)
    summaries : rows of :func:`track_summaries` (the features' properties)
    path : ``.gpkg`` or ``.geojson``
    crs : the poses' CRS (``Poses.crs``); None: world metres with no CRS (``frame: "sensor"``)

    Returns
    -------
    Path
        The file written. RFC 7946 cannot hold coordinates without a CRS, so a ``.geojson`` asked
        for with no CRS is written as the ``.gpkg`` beside it, with a warning naming ``--crs``.
    """
    from ..io.vector import DRIVERS, write_vector

    path = Path(path)
    if crs is None and DRIVERS.get(path.suffix.lower()) == "GeoJSON":
        gpkg = path.with_suffix(".gpkg")
        log.warning("%s: the poses name no CRS (no meta.json with a crs beside poses.csv), and RFC 7946 GeoJSON is "
                    "WGS 84: writing %s instead (world metres, frame=sensor)", path.name, gpkg.name)
        path = gpkg
    return write_vector(trajectory_features(records, world_xy, summaries), path, crs=crs, layer="trajectories")


def write_geojson(records, world_xy, summaries, path, crs_name=None) -> Path:
    """The former name of :func:`write_trajectories` (kept for callers).

    The format follows ``path``'s extension, so ``trajectories.geojson`` is RFC 7946 GeoJSON (WGS 84,
    no ``crs`` member).

    Parameters
    ----------
    records, world_xy : the tracker's records and their world (x, y) (from :func:`track_table`)
    summaries : rows of :func:`track_summaries` (the features' properties)
    path : ``.gpkg`` or ``.geojson``
    crs_name : the poses' CRS, passed on as ``write_trajectories``' ``crs``; None: no CRS

    Returns
    -------
    Path
        The file written (see :func:`write_trajectories`).
    """
    return write_trajectories(records, world_xy, summaries, path, crs_name)


def write_summary(doc: dict, path) -> Path:
    """A JSON sidecar (``summary.json``) with the run's provenance stamped in (atomic)."""
    from .. import provenance

    return provenance.write_sidecar(doc, path)


def plot_trajectories(records, world_xy, path, title: str = "", crs=None, frame: str | None = None) -> Path:
    """Top view of the trajectories, one colour per class, the track id at each track's end.

    Map furniture: scale bar, north arrow where ``crs`` (the poses' CRS) gives one, the CRS or
    ``frame`` ("sensor" when there were no poses), and a legend entry for every class drawn.

    Parameters
    ----------
    records : list of TrackRecord
        The tracker's records.
    world_xy : array_like
        World (x, y) of each record.
    path : str or Path
        The PNG to write.
    title : str, optional
        Plot title; empty: the number of tracks.
    crs : optional
        The poses' CRS; None: world metres with no CRS.
    frame : str, optional
        The frame named on the map where there is no CRS.

    Returns
    -------
    Path
        The file written.
    """
    from ..report.furniture import add_map_furniture, save_figure

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {"Car": "tab:blue", "Pedestrian": "tab:red"}
    # other classes get their own colour each, so every colour drawn has its legend entry
    others = sorted({r.cls for r in records} - set(colours), key=str)
    spare = ["tab:green", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:grey"]
    colours.update({name: spare[k % len(spare)] for k, name in enumerate(others)})
    fig, ax = plt.subplots(figsize=(8, 8))
    by_id: dict[int, list] = {}
    cls = {}
    for r, xy in zip(records, world_xy):
        by_id.setdefault(r.track_id, []).append(xy)
        cls[r.track_id] = r.cls
    x0 = np.array([xy[0] for v in by_id.values() for xy in v[:1]]).min() if by_id else 0.0
    y0 = np.array([xy[1] for v in by_id.values() for xy in v[:1]]).min() if by_id else 0.0
    for tid, pts in by_id.items():
        pts = np.array(pts)
        ax.plot(pts[:, 0] - x0, pts[:, 1] - y0, "-", lw=1.2, color=colours[cls[tid]])
        ax.annotate(str(tid), (pts[-1, 0] - x0, pts[-1, 1] - y0), fontsize=7)
    drawn = sorted(set(cls.values()), key=str)
    for name in drawn:
        ax.plot([], [], color=colours[name], label=str(name))
    if drawn:
        ax.legend(loc="upper right")
    ax.set_aspect("equal")
    ax.set_xlabel(f"x - {x0:.0f} (m)")
    ax.set_ylabel(f"y - {y0:.0f} (m)")
    ax.set_title(title or f"{len(by_id)} tracks")
    add_map_furniture(ax, crs, frame, origin=(x0, y0))
    return save_figure(fig, path, dpi=110, bbox_inches="tight")


def prepare_frames(table, poses=None):
    """(frames iterator, origin) for the tracker: boxes in the world frame (relative to the first
    pose) where poses are given, in the sensor frame otherwise."""
    import numpy as np

    if poses is None:
        return table.frames(), None
    origin = poses.position[0].copy()
    boxes = table.boxes()
    world = poses.to_world(table.frame, boxes, origin) if len(table) else boxes
    scores = table.score if table.score is not None else np.ones(len(table))
    last = max(int(table.frame.max()) + 1 if len(table) else 0, table.n_frames or 0)
    starts = np.searchsorted(table.frame, np.arange(last + 1))

    def gen():
        for f in range(last):
            sl = slice(starts[f], starts[f + 1])
            yield f, world[sl], list(table.type[sl]), scores[sl]

    return gen(), origin


def track_table(table, tracker_params=None, filter_params=None, poses=None):
    """Track a :class:`~curbside.io.kitti_tracking.TrackingTable`, in the world frame where ``poses`` are given.

    Parameters
    ----------
    table : TrackingTable
        The detections, frame by frame.
    tracker_params : TrackerParams, optional
        Association and track management settings; None: the defaults.
    filter_params : FilterParams, optional
        The filter's settings; None: the defaults.
    poses : Poses, optional
        Sensor poses per frame; None: track in the sensor frame.

    Returns
    -------
    tuple
        (records, with boxes and velocities in each frame's sensor frame; world (x, y) per record,
        or None without poses).
    """
    import numpy as np

    from .tracker import track_frames

    frames, origin = prepare_frames(table, poses)
    records = track_frames(frames, tracker_params, filter_params)
    if poses is None or not records:
        return records, None
    world = np.array([r.box for r in records])
    sensor = poses.to_sensor(np.array([r.frame for r in records]), world, origin)
    k = poses.index(np.array([r.frame for r in records]))
    for r, box, rot in zip(records, sensor, poses.rotation[k]):
        r.box = box
        r.velocity = rot.T @ r.velocity  # reported in the sensor frame, like the box
    return records, world[:, :2] + origin[:2]
