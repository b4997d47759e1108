"""What ``curbside info`` reports about a file: counts, bounds, columns, CRS, classes, density.

Reads every point (so a truncated file is noticed) chunk by chunk, in bounded memory.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import classes
from .registry import detect_format, iter_chunks

# Occupancy grid for the density estimate: 1 m cells (the set of occupied cells is kept, not a raster).
_DENSITY_CELL = 1.0


def resolve_format(name: str | None) -> str | None:
    """A format's registry name from what a user types: a format (``las``, ``copc``) or an
    extension (``laz``, ``.bin``, ``copc.laz``)."""
    if name is None:
        return None
    from .registry import format_names

    from ..errors import InputFileError

    text = name.strip().lower().lstrip(".")
    if text in format_names():
        return text
    try:
        return detect_format(Path(f"input.{text}"))
    except InputFileError:
        raise InputFileError(f"format {name!r} is not one curbside reads; name a format ({', '.join(format_names())}) "
                             "or an extension (laz, bin, txt, ...)") from None


def summarize(path, chunk_points: int = 2_000_000, format: str | None = None) -> dict:
    """Describe the point-cloud file ``path`` (see the module docstring); ``format`` names its
    format where the extension does not (``las``, ``laz``, ``copc``, ``kitti``, ...)."""
    path = Path(path)
    fmt = detect_format(path, resolve_format(format))
    if fmt in ("pcap", "rosbag"):
        return _summarize_frames(path, fmt)
    n = 0
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    hist = np.zeros(256, dtype=np.int64)
    columns: dict[str, str] = {}
    crs = None
    meta: dict = {}
    cells: list[np.ndarray] = []
    nonfinite = 0
    for chunk in iter_chunks(path, chunk_points, format=fmt):
        crs = chunk.crs if crs is None else crs
        meta = meta or dict(chunk.meta)
        for name in chunk.column_names:
            values = chunk[name]
            columns.setdefault(name, f"{values.dtype}" + (f"[{values.shape[1]}]" if values.ndim == 2 else ""))
        if len(chunk) == 0:
            continue
        finite = np.isfinite(chunk.xyz).all(axis=1)
        nonfinite += int((~finite).sum())
        xyz = chunk.xyz[finite]
        n += len(chunk)
        if len(xyz):
            lo = np.minimum(lo, xyz.min(axis=0))
            hi = np.maximum(hi, xyz.max(axis=0))
            cells.append(np.unique(np.floor(xyz[:, :2] / _DENSITY_CELL).astype(np.int64), axis=0))
            if len(cells) > 8:  # merge now and then: memory follows the occupied area, not the file size
                cells = [np.unique(np.concatenate(cells), axis=0)]
        if "classification" in chunk:
            hist += np.bincount(chunk["classification"].astype(np.int64), minlength=256)[:256]
    result: dict = {
        "file": str(path),
        "format": fmt,
        "points": n,
        "columns": columns,
        "crs": None if crs is None else {"name": crs.name, "epsg": crs.to_epsg(), "wkt": crs.to_wkt()},
    }
    for key in ("las_version", "las_point_format", "las_scales", "las_offsets"):
        if key in meta:
            result[key.removeprefix("las_")] = meta[key]
    if nonfinite:
        result["nonfinite_points"] = nonfinite
    if n and np.isfinite(lo).all():
        result["bounds"] = {"min": lo.tolist(), "max": hi.tolist()}
        occupied = np.unique(np.concatenate(cells), axis=0).shape[0] if cells else 0
        area = occupied * _DENSITY_CELL**2
        if crs is not None and crs.is_geographic:
            result["density_per_m2"] = "n/a (geographic CRS, degrees)"
        elif area > 0:
            density = n / area
            result["density_per_m2"] = density
            # ASPRS nominal point spacing: the side of the mean area per point
            result["point_spacing_m"] = float(1.0 / np.sqrt(density))
            result["occupied_area_m2"] = area
    if hist.any():
        codes = np.flatnonzero(hist)
        names = _class_names(codes, meta)
        # numeric keys (JSON writes them as "2"), the name beside the count
        result["classes"] = {int(code): {"name": names[int(code)], "count": int(hist[code])} for code in codes}
    return result


def _class_names(codes, meta: dict) -> dict[int, str]:
    """The ASPRS names (0-63); for 64+ the file's classification lookup, curbside's names only where
    its provenance says curbside classified it, else "user class 65"."""
    return classes.file_class_names(codes, meta)


def _summarize_frames(path: Path, fmt: str) -> dict:
    if fmt == "pcap":
        from . import pcap

        info = pcap.pcap_summary(path)
    else:
        from . import rosbag

        info = rosbag.bag_summary(path)
    return {"file": str(path), "format": fmt, **info}


def format_summary(info: dict) -> str:
    """Human-readable lines, in the spirit of ``pdal info``."""
    lines = [f"{info['file']}  ({info['format']})"]
    for key, value in info.items():
        if key in ("file", "format", "crs", "classes", "columns", "bounds"):
            continue
        if isinstance(value, float):
            value = f"{value:.3f}"
        lines.append(f"  {key:<18} {value}")
    if "bounds" in info:
        b = info["bounds"]
        lines.append("  bounds min         " + "  ".join(f"{v:.3f}" for v in b["min"]))
        lines.append("  bounds max         " + "  ".join(f"{v:.3f}" for v in b["max"]))
    if "columns" in info:
        lines.append("  dimensions         " + ", ".join(f"{k} ({v})" for k, v in info["columns"].items()))
    if "crs" in info:
        crs = info["crs"]
        if crs is None:
            crs_text = "none (no CRS record)"
        elif crs.get("epsg"):
            crs_text = f"{crs['name']} (EPSG:{crs['epsg']})"
        else:
            crs_text = f"{crs['name']} (no EPSG code; WKT in the file)"
        lines.append("  crs                " + crs_text)
    if info.get("classes"):
        lines.append("  classes")
        for code, entry in info["classes"].items():
            label = f"{code} {entry['name']}"
            lines.append(f"    {label:<28} {entry['count']}")
    return "\n".join(lines)
