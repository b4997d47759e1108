"""What a report draws: decimated clouds and vector layers, each with the frame it is in.

A frame is the coordinate system a product's numbers are in: a CRS the file states, or none.
Products are only drawn together when they share a frame and actually overlap: two files
without a CRS may be in different frames (a sensor frame and a ride's world frame), and drawing
them on one map would misplace one of them silently.
"""
from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

NO_CRS = "no CRS stated (coordinates as written in the file)"
SENSOR = "sensor frame, no CRS"


@dataclass
class Frame:
    """A product's coordinate system: ``label`` says it for people, ``key`` groups products."""

    key: str
    label: str
    crs: object = None  # pyproj.CRS when the product states one

    @property
    def has_crs(self) -> bool:
        """Whether the frame is a real CRS (not a sensor's or a scan's local frame)."""
        return self.crs is not None


def frame_of_crs(crs, sensor: bool = False) -> Frame:
    """The frame of a product with CRS ``crs`` (a pyproj CRS or None); ``sensor``: the product says it
    is in its sensor's frame."""
    if crs is None:
        return Frame("sensor", SENSOR) if sensor else Frame("none", NO_CRS)
    horizontal = crs.sub_crs_list[0] if crs.is_compound else crs
    epsg = horizontal.to_epsg()
    label = f"{crs.name} (EPSG:{epsg})" if epsg else crs.name
    return Frame(f"EPSG:{epsg}" if epsg else horizontal.to_wkt(), label, crs)


@dataclass
class CloudLayer:
    """A random sample of a cloud's points (``xyz`` in the file's coordinates)."""

    path: Path
    frame: Frame
    n_points: int
    xyz: np.ndarray
    classification: np.ndarray | None = None
    intensity: np.ndarray | None = None
    rgb: np.ndarray | None = None  # uint8 (N, 3)
    class_names: dict[int, str] = field(default_factory=dict)

    @property
    def bounds(self) -> np.ndarray:
        """(xmin, ymin, xmax, ymax) of the layer in its frame (zeros when empty)."""
        return np.r_[self.xyz[:, :2].min(axis=0), self.xyz[:, :2].max(axis=0)] if len(self.xyz) else np.zeros(4)


@dataclass
class VectorLayer:
    """A vector file's geometries as parts: (K, 2) arrays of lines/rings and (M, 2) points."""

    path: Path
    frame: Frame
    lines: list[np.ndarray]
    points: np.ndarray
    labels: list[str]  # one per point: what the feature is (its class or kind, when said)
    n_features: int
    name: str = ""  # the layer's name inside a GeoPackage
    note: str = ""  # what was done to draw it (a reprojection), said on its map

    @property
    def bounds(self) -> np.ndarray:
        """(xmin, ymin, xmax, ymax) of the layer in its frame (zeros when empty)."""
        xy = np.vstack([*self.lines, self.points.reshape(-1, 2)]) if (self.lines or len(self.points)) else np.zeros((0, 2))
        return np.r_[xy.min(axis=0), xy.max(axis=0)] if len(xy) else np.zeros(4)


def _point_count(path: Path) -> int:
    import laspy

    with laspy.open(str(path)) as reader:
        return int(reader.header.point_count)


def read_cloud_sample(path, max_points: int = 1_000_000, seed: int = 0) -> CloudLayer:
    """At most ``max_points`` points of a LAS/LAZ/COPC file, drawn uniformly at random, read in chunks.

    Parameters
    ----------
    path : str or Path
        The cloud.
    max_points : int
        The largest sample kept.
    seed : int
        Seed of the random draw.

    Returns
    -------
    CloudLayer
    """
    from .. import classes
    from ..io import iter_chunks

    path = Path(path)
    total = _point_count(path)
    keep = min(1.0, max_points / max(total, 1))
    rng = np.random.default_rng(seed)
    parts: dict[str, list] = {"xyz": [], "classification": [], "intensity": [], "rgb": []}
    crs = None
    meta: dict = {}
    for chunk in iter_chunks(path, 1_000_000):
        crs, meta = chunk.crs, chunk.meta
        pick = rng.random(len(chunk)) < keep
        parts["xyz"].append(chunk.xyz[pick])
        for name in ("classification", "intensity", "rgb"):
            if name in chunk:
                parts[name].append(np.asarray(chunk[name])[pick])
    xyz = np.vstack(parts["xyz"]) if parts["xyz"] else np.zeros((0, 3))
    if len(xyz) > max_points:  # the Bernoulli draw may overshoot by a few
        xyz_pick = np.sort(rng.choice(len(xyz), max_points, replace=False))
    else:
        xyz_pick = slice(None)
    cols = {k: (np.concatenate(v)[xyz_pick] if v and sum(map(len, v)) == len(xyz) else None)
            for k, v in parts.items() if k != "xyz"}
    layer = CloudLayer(path, frame_of_crs(crs), total, xyz[xyz_pick], cols["classification"], cols["intensity"],
                       _rgb8(cols["rgb"]))
    if layer.classification is not None:
        codes = np.unique(layer.classification)
        if hasattr(classes, "file_class_names"):
            layer.class_names = classes.file_class_names(codes, meta)
        else:
            layer.class_names = {int(c): classes.name_of(int(c)) for c in codes}
    return layer


def _rgb8(rgb) -> np.ndarray | None:
    if rgb is None or not len(rgb):
        return None
    rgb = np.asarray(rgb)
    if not rgb.any():
        return None  # a point format with colour fields that nobody filled
    if rgb.max() > 255:
        rgb = rgb / 257.0  # LAS stores 16-bit colour
    return np.clip(rgb, 0, 255).astype(np.uint8)


# -- vectors ----------------------------------------------------------------------------------------------

_LABEL_KEYS = ("class", "object_class", "kind", "type", "side", "track_id", "id")


def _feature_label(props: dict) -> str:
    for key in _LABEL_KEYS:
        if props.get(key) not in (None, ""):
            return f"{key} {props[key]}"
    return ""


def _geojson_frame(doc: dict) -> Frame:
    from ..crs import parse_crs

    name = ((doc.get("crs") or {}).get("properties") or {}).get("name")
    props = [f.get("properties") or {} for f in doc.get("features", [])[:5]]
    sensor = any(str(p.get("frame", "")).lower().startswith("sensor") for p in props) or \
        str(doc.get("frame", "")).lower().startswith("sensor")
    if name:
        try:
            return frame_of_crs(parse_crs(name.replace("urn:ogc:def:crs:", "").replace("::", ":")))
        except Exception:  # an unreadable crs member: say so rather than guess
            log.warning("unreadable crs member %r", name)
            return frame_of_crs(None)
    if sensor:
        return frame_of_crs(None, sensor=True)
    # RFC 7946: a GeoJSON that names no CRS is WGS 84 longitude/latitude (curbside's own GeoJSON
    # export; a sensor-frame product says frame=sensor instead)
    from pyproj import CRS

    frame = frame_of_crs(CRS.from_epsg(4326))
    frame.label += " (RFC 7946 GeoJSON: no crs member)"
    return frame


def _add_geometry(geom: dict, lines: list, points: list) -> None:
    kind, coords = (geom or {}).get("type"), (geom or {}).get("coordinates")
    if kind == "Point":
        points.append(coords[:2])
    elif kind == "MultiPoint":
        points.extend(c[:2] for c in coords)
    elif kind == "LineString":
        lines.append(np.asarray(coords, dtype=float)[:, :2])
    elif kind in ("MultiLineString", "Polygon"):
        lines.extend(np.asarray(c, dtype=float)[:, :2] for c in coords)
    elif kind == "MultiPolygon":
        lines.extend(np.asarray(ring, dtype=float)[:, :2] for poly in coords for ring in poly)
    elif kind == "GeometryCollection":
        for g in geom.get("geometries", []):
            _add_geometry(g, lines, points)


def _centroid(geom: dict) -> list | None:
    lines: list = []
    pts: list = []
    _add_geometry(geom, lines, pts)
    xy = np.vstack([*lines, np.asarray(pts, dtype=float).reshape(-1, 2)]) if (lines or pts) else None
    return None if xy is None or not len(xy) else xy.mean(axis=0).tolist()


def _layer_from_features(path: Path, frame: Frame, features: list[dict]) -> VectorLayer:
    lines: list = []
    points: list = []
    labels: list[str] = []
    for feat in features:
        geom = feat.get("geometry") or {}
        before = len(points)
        _add_geometry(geom, lines, points)
        label = _feature_label(feat.get("properties") or {})
        labels.extend([label] * (len(points) - before))
        if geom.get("type") not in ("Point", "MultiPoint") and label:
            # lines and polygons get a hover marker at their centre saying what they are
            c = _centroid(geom)
            if c is not None:
                points.append(c)
                labels.append(label)
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    return VectorLayer(path, frame, [ln for ln in lines if len(ln)], pts, labels, len(features))


def read_geojson(path) -> VectorLayer:
    """A GeoJSON file's geometries and its frame (the 2008 ``crs`` member, or none)."""
    path = Path(path)
    doc = json.loads(path.read_text(encoding="utf-8"))
    features = doc.get("features", []) if doc.get("type") == "FeatureCollection" else [doc]
    return _layer_from_features(path, _geojson_frame(doc), features)


def read_geopackage(path) -> list[VectorLayer]:
    """Every layer of a GeoPackage (through pyogrio), each with the CRS the GeoPackage states."""
    import pyogrio
    from pyproj import CRS

    path = Path(path)
    layers = []
    for name, _geom_type in pyogrio.list_layers(str(path)):
        meta, _fids, geometry, field_data = pyogrio.raw.read(str(path), layer=name)
        crs = CRS.from_user_input(meta["crs"]) if meta.get("crs") else None
        props = [dict(zip(meta["fields"], [col[i] for col in field_data])) for i in range(len(geometry))]
        features = [{"geometry": _wkb_to_geojson(g), "properties": p} for g, p in zip(geometry, props)]
        sensor = any(str(p.get("frame", "")).lower().startswith("sensor") for p in props[:5])
        layer = _layer_from_features(path, frame_of_crs(crs, sensor=sensor), features)
        layer.name = name
        layers.append(layer)
    return layers


def _wkb_to_geojson(wkb) -> dict | None:
    if wkb is None:
        return None
    import shapely

    return json.loads(shapely.to_geojson(shapely.from_wkb(wkb)))


def to_crs(layer: VectorLayer, crs) -> VectorLayer:
    """``layer`` reprojected into ``crs`` (pyproj, x/y order), its frame now that CRS."""
    from pyproj import Transformer

    t = Transformer.from_crs(layer.frame.crs, crs, always_xy=True)

    def move(xy):
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        return np.column_stack(t.transform(xy[:, 0], xy[:, 1])) if len(xy) else xy

    return VectorLayer(layer.path, frame_of_crs(crs), [move(ln) for ln in layer.lines], move(layer.points),
                       layer.labels, layer.n_features, layer.name)


def read_vectors(path) -> list[VectorLayer]:
    """The vector layers of a GeoJSON or GeoPackage file."""
    path = Path(path)
    if path.suffix.lower() == ".gpkg":
        return read_geopackage(path)
    return [read_geojson(path)]


# -- tracks and trajectories in CSV -----------------------------------------------------------------------

_XY_COLUMNS = (("national_x", "national_y"), ("x", "y"), ("cx", "cy"))


def _sibling_crs(folder: Path, national: bool):
    """The CRS a simulator or sensor folder states in its meta.json / scene.json, for CSVs beside it.

    A folder whose JSON says its coordinates are a local frame (a phone walk) gives none, unless
    the CSV has national columns."""
    from ..crs import parse_crs

    for name in ("meta.json", "scene.json"):
        try:
            doc = json.loads((folder / name).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if not isinstance(doc, dict) or not doc.get("crs"):
            continue
        if doc.get("local_frame") and not national:
            return None
        try:
            return parse_crs(doc["crs"])
        except Exception:  # an unreadable crs: no CRS rather than a guess
            return None
    return None


def read_csv_layer(path) -> VectorLayer | None:
    """Tracks (``track_id`` + x, y: one line per track, in frame order) or a trajectory
    (``poses.csv`` / ``trajectory.csv``: one line) from a CSV; None when it holds neither."""
    import csv

    path = Path(path)
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        columns = reader.fieldnames or []
        xy_cols = next(((a, b) for a, b in _XY_COLUMNS if a in columns and b in columns), None)
        id_col = "track_id" if "track_id" in columns else None  # not "id": object inventories have one
        is_path = path.name in ("poses.csv", "trajectory.csv")
        if xy_cols is None or (id_col is None and not is_path):
            return None
        rows = [(r.get(id_col, "path") if id_col and not is_path else "path", float(r.get("frame") or k),
                 float(r[xy_cols[0]]), float(r[xy_cols[1]])) for k, r in enumerate(reader)]
    by_track: dict[str, list] = {}
    for track, frame, x, y in rows:
        by_track.setdefault(track, []).append((frame, x, y))
    lines, points, labels = [], [], []
    for track, pts in by_track.items():
        arr = np.array(sorted(pts))[:, 1:]
        if len(arr) > 1:
            lines.append(arr)
        points.append(arr[-1])
        labels.append(f"track {track}" if track != "path" else path.stem)
    crs = _sibling_crs(path.parent, national=xy_cols[0] == "national_x")
    return VectorLayer(path, frame_of_crs(crs), lines, np.asarray(points, float).reshape(-1, 2), labels, len(by_track))
