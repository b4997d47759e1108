"""The whole smartphone workflow behind ``curbside harmonise`` (seed paper 002, Figure 1).

1. markings on a sample of the scan (``curbside.markings``), in the scan's frame;
2. with control points: registration of the scan to them, drift corrected (``curbside.registration``);
3. streamed voxel harmonisation with the national tiles -> ``harmonised.copc.laz`` (:mod:`.pipeline`);
4. the DTM of the harmonised ground -> ``dtm.tif``;
5. markings in the national CRS -> ``markings.gpkg`` (GeoPackage with the CRS; ``markings.geojson``,
   RFC 7946 WGS 84, with ``vector_format="geojson"``, through :mod:`curbside.io.vector`); ``report.json`` with Table 3, the vote,
   the registration residuals and the quality figures; the pictures (Figures 5-7, residuals).
"""
from __future__ import annotations

import logging
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..cloud import Cloud
from ..errors import DataError
from .dtm import DTMParams
from .engine import HarmoniseParams
from .pipeline import FileInputs, harmonise_files, quality_figures, write_report
from .score import Weights

log = logging.getLogger(__name__)

MARKINGS_STEM, REPORT_NAME = "markings", "report.json"


def read_sample(path, budget: int, chunk_points: int = 2_000_000) -> Cloud:
    """The whole file when it holds at most ``budget`` points, else every k-th point (k to fit)."""
    import curbside

    from .workflow import peek

    count = peek(path).count
    if count is not None and count <= budget:
        return curbside.read(path)
    step = max(1, int(np.ceil((count or budget) / budget)))
    parts, seen = [], 0
    for chunk in curbside.iter_chunks(path, chunk_points):
        start = (-seen) % step
        parts.append(chunk.subset(slice(start, None, step)))
        seen += len(chunk)
    out = Cloud.concat(parts)
    out.meta = parts[0].meta if parts else {}
    out.crs = parts[0].crs if parts else None
    return out


def find_markings(sample: Cloud, required: bool):
    """MarkingResult of the sample, or None where the scan shows none and none are required."""
    from ..errors import CurbsideError
    from ..markings import extract_markings

    try:
        return extract_markings(sample)
    except CurbsideError as exc:
        if required:
            raise
        log.warning("no markings from the scan (%s); no markings product is written", exc)
        return None


def accepted_corners(markings) -> np.ndarray:
    """(k, 3) corners of the accepted markings of ``markings`` (a MarkingResult or None)."""
    corners = [np.asarray(m.corners, np.float64).reshape(-1, 3) for m in (markings.accepted if markings else [])]
    return np.concatenate(corners) if corners else np.zeros((0, 3))


def register(sample: Cloud, control_path, crs, markings, nationals: list):
    """Fit the registration of the sample to the control points (marking corners from ``markings``).

    Parameters
    ----------
    sample : Cloud
        Sample of the scan, in its local frame.
    control_path : path-like
        CSV of GNSS control points (id,x,y,z).
    crs
        CRS of the control points.
    markings : MarkingResult
        Markings extracted from the sample; their accepted corners are matched to the control points.
    nationals : list of Cloud
        National samples whose ground near the control points helps the fit.

    Returns
    -------
    tuple
        (registration result, control points).

    Raises
    ------
    DataError
        When the scan has no accepted marking.
    """
    from ..registration import read_control_points, register_scan

    control = read_control_points(control_path, crs)
    corners = accepted_corners(markings)
    if len(corners) == 0:
        raise DataError("no markings found in the scan: registration matches marking corners to the control points "
                        "(the scan needs road markings visible in its RGB or intensity)")
    return register_scan(sample, control, corners=corners, national=_national_ground(nationals, control.xyz)), control


def _national_ground(paths: list, control_xyz: np.ndarray):
    """The national tiles' ground points around the control points (anchors the heights), or None."""
    from .workflow import national_in_area

    if not paths:
        return None
    lo, hi = control_xyz.min(axis=0), control_xyz.max(axis=0)
    box = np.array([lo[0] - 30, lo[1] - 30, hi[0] + 30, hi[1] + 30])
    parts = [national_in_area(p, box, 2_000_000) for p in paths]
    parts = [c.subset(c["classification"] == 2) for c in parts if len(c) and "classification" in c]
    parts = [c for c in parts if len(c)]
    return Cloud.concat(parts) if parts else None


def markings_to_national(markings, registration, sample: Cloud):
    """The markings with corners and centroids mapped by the registration (at the times the scan saw them)."""
    from ..markings import MarkingResult
    from ..registration import corner_observations

    if markings is None:
        return None
    moved = []
    for m in markings.markings:
        corners = np.asarray(m.corners, np.float64).reshape(-1, 3)
        t = None
        if getattr(registration, "drift", None) is not None:
            _, t, seen = corner_observations(sample, corners, 0.1, 5.0)
            fallback = float(np.nanmedian(t)) if np.isfinite(t).any() else float(np.median(sample["gps_time"]))
            t = np.where(np.isfinite(t), t, fallback)
        c = registration.apply(corners, t)
        centroid = registration.apply(np.asarray(m.centroid, np.float64).reshape(1, 3),
                                      None if t is None else np.array([np.mean(t)]))[0]
        moved.append(replace(m, corners=c, centroid=centroid))
    return MarkingResult(moved, markings.source, markings.standard, frame="crs", crs=registration.crs,
                         timings=markings.timings, stats=markings.stats)


def run_harmonise(inputs: FileInputs, out_dir, control=None, weights: Weights | None = None,
                  params: HarmoniseParams | None = None, dtm_params: DTMParams | None = None,
                  fit_points: int = 6_000_000, pictures: bool = True, vector_format: str = "gpkg") -> dict:
    """Markings, registration (with ``control``), harmonisation, DTM and report into ``out_dir``.

    Parameters
    ----------
    inputs : scan, national tiles, dates, default CRS (of the control points and of tiles without one)
    out_dir : output folder
    control : GNSS control-point CSV (id,x,y,z); None when the scan is already in the national CRS
    weights, params, dtm_params : the vote, the harmonisation, the DTM
    fit_points : scan points sampled for the markings and the registration fit
    pictures : draw the PNGs
    vector_format : "gpkg" (markings.gpkg, the CRS stored) or "geojson" (markings.geojson, RFC 7946)

    Returns
    -------
    The report (as written to ``report.json``).
    """
    from ..io.vector import check_placeable, vector_path

    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    markings_path = vector_path(out_dir, MARKINGS_STEM, vector_format)
    sample = read_sample(inputs.scan, fit_points)
    if control is None:
        check_placeable(markings_path, sample.crs)  # RFC 7946 needs a CRS: refused before the work
    markings = find_markings(sample, required=control is not None)
    registration = ctrl = None
    scan_bounds = None
    if control is not None:
        registration, ctrl = register(sample, control, inputs.crs, markings, inputs.nationals)
        t = sample["gps_time"] if registration.drift is not None else None
        registered = registration.apply(sample.xyz, t)
        scan_bounds = (registered.min(axis=0), registered.max(axis=0))
    t_fit = time.perf_counter()
    result = harmonise_files(inputs, out_dir, registration=registration, params=params, weights=weights,
                             dtm_params=dtm_params, scan_bounds=scan_bounds)
    national_markings = markings_to_national(markings, registration, sample) if registration else markings
    report = result.to_json()
    report.pop("samples", None)
    crs = registration.crs if registration is not None else sample.crs
    if national_markings is not None:
        report["outputs"]["markings"] = str(write_markings(national_markings, markings_path, crs))
        report["markings"] = {s: len(national_markings.by_status(s)) for s in ("accepted", "rejected", "missing")}
    corners = accepted_corners(national_markings)
    if registration is not None:
        report["registration"] = registration.to_json()
        if pictures:
            from ..registration import plot_residuals

            report["outputs"]["residuals_png"] = str(plot_residuals(registration, ctrl, out_dir / "residuals.png"))
    report["quality"] = quality_figures(result, out_dir, corners if len(corners) >= 3 else None, pictures, crs=crs)
    report["seconds"]["markings_and_registration"] = t_fit - t0
    report["seconds"]["total"] = time.perf_counter() - t0
    report["inputs"] = {"scan": str(inputs.scan), "national": [str(p) for p in inputs.nationals],
                        "control": str(control) if control else None}
    write_report(report, out_dir / REPORT_NAME)
    return report


def write_markings(markings, path, crs) -> Path:
    """The markings (polygons with corner heights, status, kind, sizes) through
    :func:`curbside.io.vector.write_vector`: a GeoPackage with ``crs``, or RFC 7946 GeoJSON.

    The polygon is the marking; its ``centroid`` property (coordinates of the scan's CRS, which an
    RFC 7946 file would not be in) is left out, and ``painted_corners`` is written as 0/1 per corner
    (GDAL reads a JSON list of booleans back as one boolean, which pyogrio cannot load).
    """
    from ..io.vector import write_vector

    features = []
    for f in markings.to_geojson(crs)["features"]:
        props = {k: v for k, v in f["properties"].items() if k != "centroid"}
        if "painted_corners" in props:
            props["painted_corners"] = [int(bool(v)) for v in props["painted_corners"]]
        features.append({**f, "properties": props})
    return write_vector(features, path, crs=crs, layer="markings")
