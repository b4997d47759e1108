"""What a ride with poses writes besides its frames: frames.csv, curb lines and sidewalk polygons
(GeoJSON, in the ride's CRS), and the OUT folder's manifest.

Curb points lie at each frame's fused curb offset (:func:`curbside.roads.fusion.fuse_curbs`) along
the road track's normal (:func:`left_normals`), at the level of the road below the sensor.
"""
from __future__ import annotations

import csv
import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .. import classes
from ..io import atomic_output
from .fusion import RideResult
from .split import SIDES
from .track import RoadAxes

if TYPE_CHECKING:
    from ..cloud import Cloud

log = logging.getLogger(__name__)

FRAME_COLUMNS = ["frame", "side", "status", "sidewalk", "curb_offset", "curb_height", "sidewalk_width",
                 "frame_sidewalk", "frame_curb_offset", "paper_sidewalk"]


def frame_rows(result: RideResult) -> list[dict]:
    """Rows of frames.csv: one per frame and side; with poses, sidewalk/curb are the fused values.

    Parameters
    ----------
    result : RideResult
        The ride.

    Returns
    -------
    list of dict
    """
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
    """frames.csv (:data:`FRAME_COLUMNS`) from :func:`frame_rows`, written atomically.

    Parameters
    ----------
    rows : list of dict
        From :func:`frame_rows`.
    path : path-like
        The file.

    Returns
    -------
    Path
    """
    with atomic_output(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=FRAME_COLUMNS)
            w.writeheader()
            w.writerows(rows)
    return Path(path)


def curb_lines(result: RideResult, left: np.ndarray | None = None, level: np.ndarray | None = None) -> dict[str, list[np.ndarray]]:
    """Per side, runs of world-frame curb points (M,3) where a sidewalk was found (fused values);
    ``left`` and ``level`` (:func:`left_normals`, :func:`road_levels`) where the caller has them.

    Parameters
    ----------
    result : RideResult
        The ride.
    left : (F, 3) array, optional
        :func:`left_normals`.
    level : (F,) array, optional
        :func:`road_levels`.

    Returns
    -------
    dict
        ``{side: [(M, 3) array, ...]}``.
    """
    lines: dict[str, list[np.ndarray]] = {}
    left = left_normals(result) if left is None else left
    level = road_levels(result) if level is None else level
    for side in SIDES:
        sign = 1.0 if side == "left" else -1.0
        fused = result.fused[side]
        runs, current = [], []
        for i, r in enumerate(result.frames):
            off = fused["curb_offset"][i]
            if fused["sidewalk"][i] and np.isfinite(off) and r.pose is not None:
                current.append(lateral_point(r.pose, sign * off, left[i], level[i]))
            elif current:
                runs.append(np.array(current))
                current = []
        if current:
            runs.append(np.array(current))
        lines[side] = [run for run in runs if len(run) >= 2]
    return lines


def left_normals(result: RideResult, reach: float = 1.0) -> np.ndarray:
    """(F, 3) horizontal unit vectors to the left of the road's course at each frame.

    Lateral offsets are measured across each frame's axis, which has the shape of the road track
    (:func:`~curbside.roads.track.road_track`), so they are laid out along the track's normal (from its points ``reach``
    metres either side), not along each frame's heading nor the raw trajectory's: a bicycle's yaw
    wobbles by degrees and a swerve turns it by tens, which at 10 m swings a curb point by metres
    and draws hooks in the line. Frames without a pose (or a ride too short) fall back to their
    heading.

    Parameters
    ----------
    result : RideResult
        The ride.
    reach : float, optional
        Distance either side along the track, m.

    Returns
    -------
    (F, 3) array
    """
    n = len(result.frames)
    out = np.zeros((n, 3))
    axes = RoadAxes(*result.course())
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


def road_level(cloud: Cloud, classification: np.ndarray) -> float:
    """The road's height below a frame's sensor: the median z of its road points within
    :data:`ROAD_LEVEL_REACH` of it (sensor frame), NaN where fewer than 10.

    Parameters
    ----------
    cloud : Cloud
        The frame, sensor frame.
    classification : (N,) array
        Its classes.

    Returns
    -------
    float
        m (negative: below the sensor).
    """
    road = classification == classes.ROAD
    road &= np.hypot(cloud.xyz[:, 0], cloud.xyz[:, 1]) < ROAD_LEVEL_REACH
    return float(np.median(cloud.xyz[road, 2])) if road.sum() >= 10 else float("nan")


def road_levels(result: RideResult) -> np.ndarray:
    """Each frame's road level below its sensor; frames that saw too little road take the ride's median.

    Parameters
    ----------
    result : RideResult
        The ride.

    Returns
    -------
    (F,) array
    """
    levels = np.array([r.road_level for r in result.frames], float)
    known = np.isfinite(levels)
    return np.where(known, levels, float(np.median(levels[known])) if known.any() else 0.0)


def lateral_point(pose: np.ndarray, lateral: float, left: np.ndarray, level: float = 0.0) -> np.ndarray:
    """World point ``lateral`` metres along ``left`` from the sensor, at ``level`` along the sensor's up axis.

    Parameters
    ----------
    pose : (4,4) array
        The frame's sensor-to-world pose.
    lateral : float
        Signed distance from the sensor, m (+ along ``left``).
    left : (3,) array
        A horizontal unit vector to the left of the road's course (:func:`left_normals`).
    level : float
        Height of the road below the sensor, along its up axis, m (:func:`road_levels`).

    Returns
    -------
    (3,) array
        The world point.
    """
    return pose[:3, 3] + lateral * left + level * pose[:3, 2]


def _local_geojson(features: list[dict]) -> dict:
    """A FeatureCollection in the poses' own frame (no CRS): RFC 7946 has no member for a local
    frame, so the collection and each feature say ``frame: "sensor"`` (what the report and
    :mod:`curbside.io.vector` read as sensor-frame metres) instead of a 2008 ``crs`` member."""
    from ..io.vector import SENSOR_FRAME

    marked = [{**f, "properties": {**f["properties"], "frame": SENSOR_FRAME}} for f in features]
    return {"type": "FeatureCollection", "frame": SENSOR_FRAME, "features": marked}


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
    edge = [lateral_point(pose, sign * (off + w), left, level) for (pose, sign, off, left, level), w in zip(outer, drawn)]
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


def ride_features(result: RideResult) -> tuple[list[dict], list[dict]]:
    """GeoJSON-like features of a ride in the poses' CRS: curb LineStrings (per side and run) and
    sidewalk Polygons with their width along them.

    Parameters
    ----------
    result : RideResult
        The ride.

    Returns
    -------
    curbs, sidewalks : list of dict
    """
    left = left_normals(result)
    level = road_levels(result)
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
                inner.append(lateral_point(r.pose, sign * off, left[i], level[i]))
                outer.append((r.pose, sign, off, left[i], level[i]))
                widths.append(float(w) if np.isfinite(w) and w > 0 else np.nan)
            if (not ok or i == len(result.frames) - 1) and len(inner) >= 2:
                walk_features.append(_sidewalk_feature(side, run_id, inner, outer, np.array(widths)))
                run_id += 1
            if not ok:
                inner, outer, widths = [], [], []
    return curb_features, walk_features


#: The ride's vector products, by name: curb lines and sidewalk polygons.
VECTOR_PRODUCTS = ("curbs", "sidewalks")


def write_geojson(result: RideResult, out_dir: Path, crs=None, features=None) -> tuple[Path, Path]:
    """curbs.geojson (LineString per side and run) and sidewalks.geojson (Polygon with width along it).

    With a CRS they are RFC 7946 GeoJSON through :func:`curbside.io.vector.write_vector` (WGS 84
    longitude/latitude, no ``crs`` member);
    the poses' own coordinates, with Z, are in the GeoPackages (:func:`write_geopackages`).
    Without a CRS they stay in the poses' frame, said by ``frame: "sensor"``
    (:func:`_local_geojson`).

    Parameters
    ----------
    result : RideResult
        The fused ride.
    out_dir : Path
        Where the two files go.
    crs : pyproj.CRS, optional
        The poses' CRS; None writes the local kind.
    features : (curb features, sidewalk features), optional
        From :func:`ride_features`, where the caller has them already.

    Returns
    -------
    (Path, Path)
        curbs.geojson and sidewalks.geojson.
    """
    features = ride_features(result) if features is None else features
    paths = []
    for name, feats in zip(VECTOR_PRODUCTS, features):
        p = Path(out_dir) / f"{name}.geojson"
        if crs is not None:
            from ..io.vector import write_vector  # pyogrio and shapely, only for a ride with poses

            write_vector(feats, p, crs, layer=name)
        else:
            with atomic_output(p) as tmp:
                Path(tmp).write_text(json.dumps(_local_geojson(feats)))
        paths.append(p)
    return paths[0], paths[1]


def write_geopackages(features, out_dir: Path, crs) -> list[Path]:
    """curbs.gpkg and sidewalks.gpkg (GeoPackage with the CRS and the run's provenance,
    :func:`curbside.io.vector.write_vector`) from :func:`ride_features`. Without a CRS (a KITTI
    sequence's poses: metres from its first scan) they hold the poses' own coordinates, with no
    spatial reference and ``frame: "sensor"`` on each feature: a GIS opens them in a local frame
    (RFC 7946 GeoJSON cannot carry one; the ride has warned that the poses name no CRS).

    Parameters
    ----------
    features : tuple of 2 lists
        From :func:`ride_features`.
    out_dir : Path
        The folder.
    crs : pyproj.CRS or None
        The poses' CRS.

    Returns
    -------
    list of Path
    """
    from ..io.vector import write_vector  # pyogrio and shapely, only for a ride with poses

    return [write_vector(feats, Path(out_dir) / f"{name}.gpkg", crs, layer=name)
            for name, feats in zip(VECTOR_PRODUCTS, features)]



MANIFEST = "curbside_roads.json"  # what the last `curbside roads` run wrote into its OUT folder


def replace_manifest(out_dir: Path, written: set[str]) -> list[str]:
    """Record this run's files; remove the files an earlier run into the same folder wrote and this
    one did not (a shorter ride, a run without poses): they would pass for this run's results. Only
    files an earlier manifest lists are removed, never anything else in the folder.

    Parameters
    ----------
    out_dir : Path
        The folder.
    written : set of str
        The names this run wrote.

    Returns
    -------
    list of str
        The names removed.
    """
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
