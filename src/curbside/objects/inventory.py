"""Object inventory products: a classified LAZ, a CSV table, box footprints (GeoPackage or RFC 7946
GeoJSON, through :mod:`curbside.io.vector`), a top-view PNG."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import classes as C
from ..io import atomic_output

COLUMNS = ("id", "class", "class_code", "probability", "cx", "cy", "cz", "length", "width", "height",
           "yaw_deg", "top_above_ground", "point_count")


def _name(code: int) -> str:
    return "other" if int(code) == C.UNCLASSIFIED else C.name_of(int(code))


def inventory_rows(result) -> list[dict]:
    """One dict per object of an :class:`~curbside.objects.classify.ObjectResult` (yaw in degrees)."""
    f = result.features
    top = f.matrix(("top_above_ground",))[:, 0] if len(f) else np.zeros(0)
    rows = []
    for k in range(len(f)):
        cx, cy, cz, length, width, height, yaw = f.box[k]
        rows.append({
            "id": int(f.ids[k]), "class": _name(result.object_class[k]), "class_code": int(result.object_class[k]),
            "probability": round(float(result.probability[k]), 4),
            "cx": round(float(cx), 3), "cy": round(float(cy), 3), "cz": round(float(cz), 3),
            "length": round(float(length), 3), "width": round(float(width), 3), "height": round(float(height), 3),
            "yaw_deg": round(float(np.degrees(yaw)), 2), "top_above_ground": round(float(top[k]), 3),
            "point_count": int(f.point_count[k]),
        })
    return rows


def write_csv(result, path) -> Path:
    """Write :func:`inventory_rows` as CSV (columns :data:`COLUMNS`) to ``path``, atomically; returns the path."""
    rows = inventory_rows(result)
    with atomic_output(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(",".join(COLUMNS) + "\n")
            for r in rows:
                fh.write(",".join(str(r[c]) for c in COLUMNS) + "\n")
    return Path(path)


def box_corners(box) -> np.ndarray:
    """(4,2) plan corners of a (cx, cy, cz, length, width, height, yaw) box, counter-clockwise."""
    cx, cy, _, length, width, _, yaw = box
    c, s = np.cos(yaw), np.sin(yaw)
    u = np.array([c, s]) * max(length, 0.05) / 2
    v = np.array([-s, c]) * max(width, 0.05) / 2
    centre = np.array([cx, cy])
    return np.array([centre - u - v, centre + u - v, centre + u + v, centre - u + v])


def footprint_features(result) -> list[dict]:
    """GeoJSON-like features: each object's box footprint (a closed polygon) with its inventory row."""
    features = []
    for r, box in zip(inventory_rows(result), result.features.box):
        ring = box_corners(box)
        ring = np.vstack([ring, ring[:1]])
        features.append({"type": "Feature", "id": r["id"], "properties": r, "geometry": {
            "type": "Polygon", "coordinates": [[[round(float(x), 3), round(float(y), 3)] for x, y in ring]]}})
    return features


def write_footprints(result, path, crs=None) -> Path:
    """Box footprints with the inventory attributes as a GeoPackage (``.gpkg``, the CRS stored) or
    RFC 7946 GeoJSON (``.geojson``, WGS 84; refused without a CRS): see :mod:`curbside.io.vector`."""
    from ..io.vector import write_vector

    return write_vector(footprint_features(result), path, crs=crs, layer="objects")


def plot_top_view(xyz, classification, result, path, max_points: int = 250_000, title: str = "", crs=None) -> Path:
    """Top view of the points coloured by class, with every object's box and class label.

    Map furniture: scale bar, north arrow and the CRS (``crs``, the cloud's), or "sensor frame, no
    CRS" where the cloud has none.

    Parameters
    ----------
    xyz, classification : the points and their classes
    result : the :class:`~curbside.objects.classify.ObjectResult` (the boxes drawn)
    path : the PNG
    max_points : points drawn at most (a seeded random subset beyond)
    title : the plot's title (default: the object count)
    crs : the coordinates' CRS; None: the sensor's frame

    Returns
    -------
    Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xyz = np.asarray(xyz)
    n = len(xyz)
    take = np.arange(n)
    if n > max_points:
        take = np.random.default_rng(0).choice(n, max_points, replace=False)
    # Plot in metres from a round origin: national coordinates make unreadable tick labels.
    origin = np.floor(xyz[:, :2].min(axis=0) / 10.0) * 10.0 if n else np.zeros(2)
    plan = xyz[:, :2] - origin
    span = np.ptp(plan, axis=0) if n else np.array([10.0, 10.0])
    aspect = float(np.clip(span[1] / max(span[0], 1e-6), 0.25, 4.0))
    fig, ax = plt.subplots(figsize=(12, max(3.0, 12 * aspect)), dpi=110)
    codes = np.asarray(classification)[take]
    # Ground as a pale backdrop, objects drawn over it in their class colours.
    ground = codes == C.GROUND
    ax.scatter(plan[take[ground], 0], plan[take[ground], 1], c="#d4d4d4", s=0.2, linewidths=0, rasterized=True)
    obj = take[~ground]
    ax.scatter(plan[obj, 0], plan[obj, 1], c=C.color_table(codes[~ground]), s=1.2, linewidths=0, rasterized=True)
    for box, code in zip(result.features.box, result.object_class):
        ring = box_corners(box)[:, :2] - origin
        ring = np.vstack([ring, ring[:1]])
        ax.plot(ring[:, 0], ring[:, 1], color=C.color_table([code])[0], lw=0.9)
    present = sorted(set(int(c) for c in np.unique(codes)))
    handles = [plt.Line2D([], [], ls="", marker="o", color="#d4d4d4" if c == C.GROUND else C.color_table([c])[0],
                          label=_name(c)) for c in present]
    ax.legend(handles=handles, loc="upper right", fontsize=8, markerscale=1.5, framealpha=0.9)
    ax.set_aspect("equal")
    from ..roads.plots import axis_label

    ax.set_xlabel(axis_label("x", origin[0]))
    ax.set_ylabel(axis_label("y", origin[1]))
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_title(title or f"{len(result.features)} objects")
    from ..report.furniture import add_map_furniture, save_figure

    add_map_furniture(ax, crs, frame=None if crs is not None else "sensor", origin=tuple(origin))
    return save_figure(fig, path, bbox_inches="tight")


def classified_cloud(cloud, result):
    """A copy of ``cloud`` with the object classes and instances; earlier columns are kept as ``input_*``
    (where the cloud is itself an output and has ``input_*`` already, those first ones are kept)."""
    out = cloud.copy()
    for name in ("classification", "instance"):
        if name in out.columns:
            earlier = out.columns.pop(name)
            out.columns.setdefault(f"input_{name}", earlier)
    out["classification"] = result.classification
    out["instance"] = result.instance
    out.meta["classes_by"] = "curbside"  # the written file names the classes as curbside does
    return out


def write_products(cloud, result, out_dir, stem: str = "scene", vector_format: str = "gpkg") -> dict[str, Path]:
    """Write ``<stem>_objects.laz``, ``.csv``, ``.gpkg`` (or ``.geojson``) and ``_top.png`` into ``out_dir``.

    ``vector_format``: "gpkg" (GeoPackage with the cloud's CRS; a cloud with no CRS gives sensor-frame
    footprints marked ``frame: "sensor"``) or "geojson" (RFC 7946, WGS 84; needs a CRS).

    Parameters
    ----------
    cloud : Cloud
        The classified scene (its CRS places the footprints).
    result : ObjectResult
        Its classification.
    out_dir : str or Path
        Created when missing.
    stem : str
        Prefix of the file names.
    vector_format : str
        "gpkg" or "geojson".

    Returns
    -------
    dict of str to Path
        The files written, keyed "laz", "csv", ``vector_format`` and "png".
    """
    from .. import io as cio
    from ..io.vector import check_placeable, vector_path

    out_dir = Path(out_dir)
    vector = vector_path(out_dir, f"{stem}_objects", vector_format)
    check_placeable(vector, cloud.crs)  # before anything is written
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "laz": out_dir / f"{stem}_objects.laz",
        "csv": out_dir / f"{stem}_objects.csv",
        vector_format: vector,
        "png": out_dir / f"{stem}_objects_top.png",
    }
    cio.write(classified_cloud(cloud, result), paths["laz"])
    write_csv(result, paths["csv"])
    write_footprints(result, vector, crs=cloud.crs)
    plot_top_view(cloud.xyz, result.classification, result, paths["png"], title=f"{stem}: {len(result.features)} objects",
                  crs=cloud.crs)
    return paths
