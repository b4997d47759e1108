"""Vector products (curbs, sidewalks, object footprints, markings, tracks) as GIS files.

One writer for every stage::

    from curbside.io.vector import write_vector
    write_vector(features, out_dir / "curbs.gpkg", crs=cloud.crs, layer="curbs")

``features`` are GeoJSON-like dicts (``{"type": "Feature", "geometry": {...}, "properties":
{...}}``) in the coordinates of ``crs``. The format follows the file's extension:

- ``.gpkg`` (the default product format): a GeoPackage through pyogrio (GDAL), the CRS stored
  as WKT (QGIS, geopandas and ArcGIS place it), Z kept in the CRS's own vertical datum, and the
  run's provenance (:mod:`curbside.provenance`) in the layer's metadata.
- ``.geojson`` / ``.json``: RFC 7946 GeoJSON. RFC 7946 GeoJSON is WGS 84 longitude/latitude and
  has no ``crs`` member, so the coordinates are reprojected with pyproj; heights become
  ellipsoidal where PROJ can do it (a compound CRS with its geoid grid), otherwise positions
  are written 2D with a warning (RFC 7946 heights are above the WGS 84 ellipsoid).

A product with no CRS is in the sensor's own frame (metres from the scanner). Its features get
the property ``frame: "sensor"`` and the writer logs a warning naming ``--crs``. GeoPackage keeps
such products (GDAL's "Undefined SRS"); RFC 7946 GeoJSON cannot place sensor metres on the
globe, so :func:`write_vector` refuses it with a :class:`~curbside.errors.CRSError`.

Nested property values (lists, dicts) are stored as JSON text; ``None`` as null.
"""
from __future__ import annotations

import json
import logging
import warnings
from pathlib import Path

import numpy as np

from ..errors import CRSError, FormatError
from .registry import atomic_output

log = logging.getLogger(__name__)

# extension -> GDAL driver
DRIVERS = {".gpkg": "GPKG", ".geojson": "GeoJSON", ".json": "GeoJSON"}
VECTOR_FORMATS = ("gpkg", "geojson")
SENSOR_FRAME = "sensor"
_WGS84 = "EPSG:4326"
_COORDINATE_PRECISION = 8  # decimal degrees: ~1 mm, below the products' own accuracy


def vector_path(out_dir, stem: str, vector_format: str = "gpkg") -> Path:
    """``out_dir / f"{stem}.gpkg"`` (or ``.geojson``): where a stage writes a vector product."""
    if vector_format not in VECTOR_FORMATS:
        raise FormatError(f"vector format {vector_format!r} is not one of {', '.join(VECTOR_FORMATS)}")
    return Path(out_dir) / f"{stem}.{vector_format}"


def add_vector_options(parser) -> None:
    """Add ``--vector-format gpkg|geojson`` to a command's parser (``args.vector_format``)."""
    parser.add_argument("--vector-format", choices=VECTOR_FORMATS, default="gpkg",
                        help="vector products as GeoPackage with the CRS (default) or RFC 7946 GeoJSON "
                             "(WGS 84; needs a CRS)")


def write_vector(features, path, crs=None, *, layer: str | None = None, provenance: dict | None = None) -> Path:
    """Write GeoJSON-like features as a GeoPackage or RFC 7946 GeoJSON (by ``path``'s extension).

    Parameters
    ----------
    features : iterable of dict
        GeoJSON Feature dicts; geometries in ``crs`` coordinates (x east, y north, z up).
    path : str or Path
        ``.gpkg`` or ``.geojson`` / ``.json``; written atomically.
    crs : pyproj.CRS, str or None
        The coordinates' CRS. None: the sensor's frame (``frame: "sensor"`` added, a warning
        logged; refused for GeoJSON).
    layer : str, optional
        Layer name (default: the file's stem).
    provenance : dict, optional
        The run's provenance record; default: the current run's (:func:`curbside.provenance.current`).

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    driver = DRIVERS.get(path.suffix.lower())
    if driver is None:
        raise FormatError(f"{path}: vector products are .gpkg (GeoPackage) or .geojson (RFC 7946); "
                          f"not {path.suffix or 'no extension'}")
    features = [_as_feature(f) for f in features]
    crs = _parse(crs)
    check_placeable(path, crs)
    if crs is None:
        log.warning("%s: no CRS, so the coordinates are sensor-frame metres (property frame=%r); to place the "
                    "product on a map give the input a CRS: --crs EPSG:<code> where the command has it, or label "
                    "the input first (curbside convert IN OUT --assign-crs EPSG:<code>)", path.name, SENSOR_FRAME)
        for f in features:
            f["properties"] = {**f["properties"], "frame": SENSOR_FRAME}
    elif driver == "GeoJSON":
        features = _to_wgs84(features, crs, path.name)
    if provenance is None:
        from .. import provenance as prov

        provenance = prov.for_output()
    _write(features, path, driver, crs, layer or path.name.split(".")[0], provenance)
    return path


def check_placeable(path, crs) -> None:
    """Raise CRSError when ``path`` is RFC 7946 GeoJSON and there is no CRS (call it before a run's
    work, so a run that would end in this refusal stops at once)."""
    if crs is None and DRIVERS.get(Path(path).suffix.lower()) == "GeoJSON":
        raise CRSError(f"{Path(path).name}: RFC 7946 GeoJSON is WGS 84 longitude/latitude and the product is in the "
                       "sensor frame (no CRS): sensor metres cannot be placed on the globe; give the input a CRS (--crs "
                       "EPSG:<code>, or curbside convert IN OUT --assign-crs EPSG:<code>), or write .gpkg")


def _parse(crs):
    if crs is None:
        return None
    from ..crs import parse_crs

    return parse_crs(crs)


def _as_feature(feature: dict) -> dict:
    if not isinstance(feature, dict) or "geometry" not in feature:
        raise FormatError(f"a vector feature must be a GeoJSON Feature dict with a geometry, not {type(feature).__name__}")
    props = dict(feature.get("properties") or {})
    if "id" in feature and "id" not in props:
        props["id"] = feature["id"]
    return {"geometry": feature["geometry"], "properties": props}


def _write(features: list[dict], path: Path, driver: str, crs, layer: str, provenance: dict | None) -> None:
    """Features (in ``crs``; WGS 84 for GeoJSON) through pyogrio into ``path``, atomically."""
    import pyogrio.raw
    import shapely

    geoms = [shapely.geometry.shape(f["geometry"]) if f["geometry"] else None for f in features]
    wkb = np.array([shapely.to_wkb(g) if g is not None else None for g in geoms], dtype=object)
    names, columns, masks = _columns([f["properties"] for f in features])
    options: dict = {}
    meta = None
    if driver == "GeoJSON":
        options = {"RFC7946": "YES", "COORDINATE_PRECISION": str(_COORDINATE_PRECISION), "WRITE_NAME": "NO"}
    elif provenance:
        # On the layer, not the dataset: GDAL keeps a GeoPackage's dataset metadata in a PAM side file,
        # so every program that opened the product (QGIS, geopandas) left a stray .gpkg.aux.xml beside it.
        meta = {"curbside_provenance": json.dumps(provenance, default=str)}
    if driver == "GeoJSON":
        from pyproj import CRS

        crs = CRS.from_user_input(_WGS84)  # already reprojected: GDAL must not transform again
    with atomic_output(path) as tmp, warnings.catch_warnings():
        # pyogrio warns when no CRS is given: a sensor-frame product, already logged above
        warnings.filterwarnings("ignore", message=".*'crs' was not provided", category=UserWarning)
        tmp.unlink()  # GDAL creates the file itself (the GeoJSON driver refuses to open an empty one)
        pyogrio.raw.write(str(tmp), wkb, columns, names, field_mask=masks, layer=layer, driver=driver,
                          geometry_type=_geometry_type(geoms), crs=crs.to_wkt() if crs is not None else None,
                          promote_to_multi=False, layer_metadata=meta, layer_options=options)


def _geometry_type(geoms) -> str:
    kinds = {g.geom_type for g in geoms if g is not None}
    kind = kinds.pop() if len(kinds) == 1 else "Unknown"
    has_z = any(g is not None and g.has_z for g in geoms)
    return f"{kind} Z" if has_z and kind != "Unknown" else kind


def _columns(rows: list[dict]):
    """Field names, one numpy array per field and its null mask (None where nothing is null)."""
    names: list[str] = []
    for r in rows:
        names.extend(k for k in r if k not in names)
    columns, masks = [], []
    for name in names:
        values = [r.get(name) for r in rows]
        null = np.array([v is None for v in values], dtype=bool)
        columns.append(_column(values))
        masks.append(null if null.any() else None)
    return names, columns, masks


def _column(values: list) -> np.ndarray:
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, (bool, np.bool_)) for v in present):
        return np.array([bool(v) if v is not None else False for v in values])
    if present and all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in present):
        return np.array([int(v) if v is not None else 0 for v in values], dtype=np.int64)
    if present and all(isinstance(v, (int, float, np.number)) and not isinstance(v, bool) for v in present):
        return np.array([float(v) if v is not None else np.nan for v in values], dtype=np.float64)
    return np.array([_text(v) for v in values], dtype=object)


def _text(value):
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, (list, tuple, dict)):
        return json.dumps(value, default=_plain)
    return str(value)


def _plain(value):
    return value.item() if isinstance(value, np.generic) else str(value)


def _to_wgs84(features: list[dict], crs, name: str) -> list[dict]:
    """Features reprojected to WGS 84 (RFC 7946): ellipsoidal heights where PROJ can make them, else 2D."""
    from ..crs import transformer_for, vertical_part

    keep_z = vertical_part(crs) is not None
    transformer = None
    if keep_z and not crs.is_compound:
        from pyproj import Transformer

        # a 3D CRS on the ellipsoid: heights are ellipsoidal already (transformer_for's
        # "Z did not change" check would read an ETRS89 -> WGS 84 no-op as a missing grid)
        transformer = Transformer.from_crs(crs, "EPSG:4979", always_xy=True)
    elif keep_z:
        sample = _first_position(features)
        try:
            transformer = transformer_for(crs, "EPSG:4979", sample_xyz=sample)
        except CRSError as exc:
            log.warning("%s: heights dropped from the RFC 7946 GeoJSON (its heights are ellipsoidal): %s; "
                        "write .gpkg to keep them in %s", name, exc, vertical_part(crs).name)
            keep_z = False
    else:
        log.info("%s: %s has no vertical datum, so the RFC 7946 GeoJSON is 2D (write .gpkg to keep Z)", name, crs.name)
    if not keep_z:
        from pyproj import Transformer

        # 2D on purpose (the heights are not written), so no vertical-datum check applies
        transformer = Transformer.from_crs(crs, _WGS84, always_xy=True)
    positions = [p for f in features if f["geometry"] for p in _flatten(f["geometry"])]
    if not positions:
        return features
    xyz = np.array([(p[0], p[1], p[2] if len(p) > 2 else 0.0) for p in positions], dtype=np.float64)
    lon, lat, h = transformer.transform(xyz[:, 0], xyz[:, 1], xyz[:, 2])  # one call for every vertex
    bad = ~(np.isfinite(lon) & np.isfinite(lat))
    if bad.any():
        x, y = xyz[np.argmax(bad), :2]
        raise CRSError(f"{name}: {int(bad.sum())} positions (the first at {x:.3f}, {y:.3f}) lie outside the area "
                       f"of {crs.name}; check the input's CRS")
    moved = iter(zip(lon.tolist(), lat.tolist(), np.asarray(h).tolist()))
    return [{"geometry": _rebuild(f["geometry"], moved, keep_z), "properties": f["properties"]} for f in features]


def _first_position(features):
    for f in features:
        coords = _flatten(f["geometry"]) if f["geometry"] else []
        if coords and len(coords[0]) == 3:
            return coords[0]
    return None


def _is_position(c) -> bool:
    return bool(c) and isinstance(c[0], (int, float, np.number))


def _flatten(geometry) -> list:
    """Every position of a GeoJSON geometry, in document order."""
    if geometry["type"] == "GeometryCollection":
        return [p for g in geometry["geometries"] for p in _flatten(g)]
    out: list = []

    def walk(c):
        if _is_position(c):
            out.append(list(c))
        else:
            for sub in c:
                walk(sub)

    walk(geometry["coordinates"])
    return out


def _rebuild(geometry, moved, keep_z: bool):
    """``geometry`` with its positions taken in document order from ``moved`` (lon, lat, h)."""
    if geometry is None:
        return None
    if geometry["type"] == "GeometryCollection":
        return {"type": "GeometryCollection", "geometries": [_rebuild(g, moved, keep_z) for g in geometry["geometries"]]}

    def walk(c):
        if _is_position(c):
            lon, lat, h = next(moved)
            return [lon, lat, h] if keep_z and len(c) > 2 else [lon, lat]
        return [walk(sub) for sub in c]

    return {"type": geometry["type"], "coordinates": walk(geometry["coordinates"])}
