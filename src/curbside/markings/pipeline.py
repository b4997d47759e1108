"""extract_markings: the Markings stage from a cloud to accepted, rejected and missing rectangles."""
from __future__ import annotations

import logging
import time

import numpy as np

from ..errors import DataError
from .pattern import predict_missing, shape_class, validate_dashes, zebra_rows
from .extract import Candidate, find_candidates, white_mask_rgb
from .arc import longest_bare, paint_profile, rect_samples
from .neighbours import neighbour_evidence, on_line, painted_pose
from .params import MarkingParams
from .raster import TopDownRaster, rasterize
from .result import Marking, MarkingResult

logger = logging.getLogger(__name__)

NEEDS = "marking extraction needs colour (RGB) or LiDAR intensity"


def pick_source(cloud, wanted: str = "auto") -> str:
    """The channel the markings are read from.

    Parameters
    ----------
    cloud : PointCloud
        The scan.
    wanted : str
        auto (RGB where the cloud has non-zero colour, else intensity), rgb or intensity.

    Returns
    -------
    str
        'rgb' or 'intensity'; DataError naming what is missing where the cloud lacks it.
    """
    names = list(getattr(cloud, "column_names", []))
    has_rgb = "rgb" in names and np.any(cloud["rgb"])
    has_int = "intensity" in names and np.any(cloud["intensity"])
    if wanted == "rgb" and not has_rgb:
        raise DataError(f"cloud has no rgb column (or all zero): {NEEDS}; got columns {', '.join(names)}")
    if wanted == "intensity" and not has_int:
        raise DataError(f"cloud has no intensity column (or all zero): {NEEDS}; got columns {', '.join(names)}")
    if wanted != "auto":
        return wanted
    if has_rgb:
        return "rgb"
    if has_int:
        return "intensity"
    raise DataError(f"cloud has no rgb or intensity column: {NEEDS}; got columns {', '.join(names) or 'none'}")


def _points_on_candidates(cloud, mask, raster: TopDownRaster, cands, chunk: int = 4_000_000):
    """(candidate index, x, y, z, time) of the points that fall on each candidate's pixels, one
    chunked pass over the cloud."""
    ny, nx = raster.shape
    label = np.full(ny * nx, -1, dtype=np.int32)
    for k, c in enumerate(cands):
        label[c.pixels[:, 1] * nx + c.pixels[:, 0]] = k
    parts = []
    times = cloud["gps_time"]
    for start in range(0, len(cloud), chunk):
        xyz, t = cloud.xyz[start:start + chunk], times[start:start + chunk]
        if mask is not None:
            keep = mask[start:start + chunk]
            xyz, t = xyz[keep], t[keep]
        ij = np.floor((xyz[:, :2] - raster.origin) / raster.resolution).astype(np.int64)
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < nx) & (ij[:, 1] >= 0) & (ij[:, 1] < ny)
        lab = np.full(len(xyz), -1, dtype=np.int32)
        lab[ok] = label[ij[ok, 1] * nx + ij[ok, 0]]
        on = lab >= 0
        parts.append(np.column_stack([lab[on], xyz[on], t[on]]))
    return np.concatenate(parts) if parts else np.zeros((0, 5))


def _plane_z(g: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """z at ``xy`` of the least-squares plane through the points ``g`` (columns label, x, y, z, t)."""
    centre = g[:, 1:3].mean(axis=0)
    a = np.column_stack([g[:, 1:3] - centre, np.ones(len(g))])
    coef, *_ = np.linalg.lstsq(a, g[:, 3], rcond=None)
    return (xy - centre) @ coef[:2] + coef[2]


def _one_pass_heights(cloud, mask, raster, cands, markings, window: float = 2.0, near: float = 0.2):
    """Corner heights and times of each found marking as one pass registered them.

    A phone's passes over a marking sit at different heights (IMU drift), and the raster's mean
    height blends them.  Each corner takes the median time of the marking's points within ``near``
    of it, and its height from the plane through the marking's points within ``window`` seconds of
    that time; ``corner_times`` pairs each corner with that time, so a drift correction in time can
    move it with its pass.  The marking's ``time`` is the median time of all its points.
    """
    from dataclasses import replace

    pts = _points_on_candidates(cloud, mask, raster, cands)
    if not len(pts):
        return markings
    pts = pts[np.argsort(pts[:, 0], kind="stable")]
    bounds = np.searchsorted(pts[:, 0], np.arange(len(cands) + 1))
    out = list(markings)
    for k in range(len(cands)):
        g = pts[bounds[k]:bounds[k + 1]]
        if len(g) < 5:
            continue
        m = out[k]
        z, times = m.corners[:, 2].copy(), np.full(4, np.nan)
        for c in range(4):
            close = np.hypot(g[:, 1] - m.corners[c, 0], g[:, 2] - m.corners[c, 1]) <= near
            if close.sum() < 5:
                continue
            times[c] = float(np.median(g[close, 4]))
            same_pass = g[np.abs(g[:, 4] - times[c]) <= window]
            if len(same_pass) >= 5:
                z[c] = _plane_z(same_pass, m.corners[c:c + 1, :2])[0]
        t_med = float(np.median(g[:, 4]))
        same_pass = g[np.abs(g[:, 4] - t_med) <= window]
        zc = _plane_z(same_pass, m.centroid[None, :2])[0] if len(same_pass) >= 5 else m.centroid[2]
        out[k] = replace(m, corners=np.column_stack([m.corners[:, :2], z]),
                         centroid=np.array([m.centroid[0], m.centroid[1], zc]), time=t_med, corner_times=times)
    return out


def surface_params(cloud, source: str):
    """Road-surface parameters for the source: the phone defaults for RGB; for intensity (airborne or
    mobile laser scanning, georeferenced, no IMU drift between passes to separate) plan cells only,
    large enough to hold about 150 points at the cloud's density.

    Parameters
    ----------
    cloud : PointCloud
        The scan (its plan density, for intensity).
    source : str
        'rgb' or 'intensity'.

    Returns
    -------
    RoadSurfaceParams
    """
    from ..clean import RoadSurfaceParams
    from .intensity import point_spacing

    if source == "rgb":
        return RoadSurfaceParams()
    spacing = point_spacing(cloud.xyz[:, :2])
    # airborne heights scatter by some centimetres (AHN: 5 cm): a wider band than the phone's
    return RoadSurfaceParams(time_slice=0.0, cell_size=float(np.clip(spacing * np.sqrt(150.0), 1.0, 10.0)),
                             distance_threshold=0.10, max_height_above_low=0.2)


def _heights(raster: TopDownRaster, pix: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """z at plan points ``xy`` from a plane fitted to the raster heights of pixels ``pix``."""
    z = raster.height[pix[:, 1], pix[:, 0]]
    ok = np.isfinite(z)
    if ok.sum() < 3:
        finite = raster.height[np.isfinite(raster.height)]
        return np.full(len(xy), float(np.median(z[ok])) if ok.any() else float(np.median(finite)))
    p_xy = raster.to_xy(pix[ok, 0], pix[ok, 1])
    centre = p_xy.mean(axis=0)
    a = np.column_stack([p_xy - centre, np.ones(ok.sum())])
    coef, *_ = np.linalg.lstsq(a, z[ok].astype(np.float64), rcond=None)
    return (xy - centre) @ coef[:2] + coef[2]


def _marking(c: Candidate, raster, kind, status, source, reason="") -> Marking:
    xy = np.vstack([c.corners_xy(), c.centre[None]])
    z = _heights(raster, c.pixels, xy)
    pts = np.column_stack([xy, z])
    painted = np.zeros(4, dtype=bool) if status == "missing" else np.asarray(c.painted_corners, dtype=bool)
    return Marking(pts[:4], pts[4], float(c.length), float(c.width), float(c.heading), kind, status, source,
                   reason, float(c.rectangularity), float(c.edge_support), bool(c.truncated), painted, int(c.vertices))


def _missing_markings(lines, raster, covered, accepted_dashes, std, p, source, white=None, solids=()) -> list[Marking]:
    """Dashes the pattern predicts where none was accepted (inside the scanned area).

    Where the white mask shows no dash at the predicted place, the place is searched along the
    road's possible curves from the line's nearest dash (:func:`~curbside.markings.neighbours.painted_pose`):
    a lone dash's heading says nothing of the curve, and one period on a 60 m curve its next dash
    lies a metre off that heading.  A dash found there on an accepted dash is no missing one."""

    def covered_share(centre, heading):
        px, inside = rect_samples(raster, centre, heading, std.dash_length, std.line_width)
        return float(covered[px[inside, 1], px[inside, 0]].sum()) / max(len(px), 1)

    def occupied(centre):
        return any(np.hypot(*(d.centre - centre)) < std.dash_length / 2 for d in accepted_dashes)

    out = []
    for line in lines:
        for centre, heading in predict_missing(line, std, p, covered_share, occupied):
            if white is not None and _pattern_paint(raster, white, centre, heading, std, p, solids) is None:
                anchor = min(line, key=lambda d: float(np.hypot(*(d.centre - centre))))
                u = np.array([np.cos(anchor.heading), np.sin(anchor.heading)])
                found = painted_pose(raster, white, covered, anchor.centre, anchor.heading,
                                     float((centre - anchor.centre) @ u), std, p, solids)
                if found is not None and occupied(found[0]):
                    continue
                if found is not None and _pattern_paint(raster, white, found[0], found[1], std, p, solids):
                    centre, heading = found[0], found[1]
            px, inside = rect_samples(raster, centre, heading, std.dash_length, std.line_width)
            pix = px[inside]
            fake = Candidate(np.asarray(centre), std.dash_length, std.line_width, heading, 0.0, float("nan"), 0,
                             float("nan"), False, pix)
            out.append(_marking(fake, raster, "dash", "missing", source, "predicted by the dash pattern"))
    return out


def classify_candidates(cands: list[Candidate], raster, covered, p: MarkingParams, source: str,
                        white=None) -> list[Marking]:
    """Shape and pattern checks over all candidates; the missing dashes appended.

    Parameters
    ----------
    cands : list of Candidate
        All white blobs of the scan.
    raster : TopDownRaster
        Their raster.
    covered : (ny, nx) bool array
        Scanned pixels.
    p : MarkingParams
        Standard, shape and pattern tolerances.
    source : str
        ``"rgb"`` or ``"intensity"``, written into each marking.
    white : (ny, nx) array, optional
        White mask; with ``p.split_fused`` it confirms which corners are painted.

    Returns
    -------
    list of Marking
        One per candidate (accepted or rejected, with the reason) and one per predicted missing dash.
    """
    std = p.pattern
    kinds = [shape_class(c, std, p) for c in cands]
    dash_idx = [i for i, (k, r) in enumerate(kinds) if k == "dash" and not r]
    zebra_idx = [i for i, (k, _) in enumerate(kinds) if k == "zebra"]
    dashes = [cands[i] for i in dash_idx]
    solids = [(c.centre, c.heading, c.length) for c, (k, r) in zip(cands, kinds) if k == "solid" and not r]
    zebra_ok = zebra_rows([cands[i] for i in zebra_idx], std, p)
    bars = [(cands[i].centre, cands[i].heading, cands[i].length, cands[i].width)
            for k, i in enumerate(zebra_idx) if zebra_ok[k]]
    evidence = neighbour_evidence(dashes, cands, raster, covered, std, p, white, solids, bars)
    verdict, lines = validate_dashes(dashes, std, p, evidence)
    for g in [g for g in lines if len(g) == 1 and evidence(g[0])[0] > evidence(g[0])[1]]:
        # a dash without a partner where the scan covers a place its pattern needs one and shows
        # none, and no other place one period away shows one
        verdict[g[0]] = (False, "no dash one period away, where the scan covers the road")
        lines.remove(g)
    status = {}
    for k, i in enumerate(dash_idx):
        status[i] = ("accepted", "") if verdict[k][0] else ("rejected", verdict[k][1])
    accepted_dashes = [cands[dash_idx[k]] for k in range(len(dash_idx)) if verdict[k][0]]
    for k, i in enumerate(zebra_idx):
        status[i] = ("accepted", "zebra bar") if zebra_ok[k] else ("rejected", "a lone bar: no zebra row")
    out = []
    for i, (c, (kind, reason)) in enumerate(zip(cands, kinds)):
        st, why = status.get(i, ("accepted", "") if not reason else ("rejected", reason))
        out.append(_marking(c, raster, "other" if kind == "zebra" else kind, st, source, why))
    dash_lines = [[cands[dash_idx[k]] for k in g] for g in lines]
    out += _missing_markings(dash_lines, raster, covered, accepted_dashes, std, p, source, white, solids)
    # a worn candidate of its own (observed corners) first; the pattern's rectangle where none is
    out = _confirm_worn(out, std, p)
    if white is not None:
        out = _confirm_painted(out, raster, white, std, p)
    return out


def _pattern_paint(raster, white, centre, heading, std, p: MarkingParams, solids=()) -> str | None:
    """Why a dash the pattern predicts at (``centre``, ``heading``) is painted, or None where it
    is not: paint over ``min_painted`` of its rectangle's core (``core_width`` of the line) (``split_fused``: a zebra bar or a white patch
    painted over it, its stub too short for :mod:`.fused` to split), or worn paint (``accept_worn``):
    patchy white, but along the whole dash (``worn_min_paint`` white and every ``worn_bin_length``
    stretch ``worn_min_bin``, or over ``neighbour_max_bare`` white with no stretch longer than
    ``worn_bin_length`` bare), which a dash line crossing the gaps between zebra bars, or bare road,
    does not show.  Paint on an accepted solid line is no dash of a broken line."""
    if on_line(centre, solids, std):
        return None
    _, core, _ = paint_profile(raster, white, centre, heading, std, p.worn_bin_length, width=p.core_width * std.line_width)
    _, share, weakest = paint_profile(raster, white, centre, heading, std, p.worn_bin_length)
    if p.split_fused and core >= p.min_painted:
        return "inside another marking's paint, placed by the dash pattern"
    if p.accept_worn and share >= p.worn_min_paint and weakest >= p.worn_min_bin:
        return f"worn paint along the whole dash ({share:.0%} white), placed by the dash pattern"
    if p.accept_worn and share > p.neighbour_max_bare and longest_bare(
            raster, white, np.ones(white.shape, bool), centre, heading, std) <= p.worn_bin_length + 1e-9:
        # worn past worn_min_paint, but no stretch of it bare: the profile that makes a neighbour
        # place no bare road (neighbours._straight_place)
        return (f"worn paint along the whole dash ({share:.0%} white, no bare stretch over {p.worn_bin_length:g} m), "
                "placed by the dash pattern")
    return None


def _confirm_painted(markings: list[Marking], raster, white, std, p: MarkingParams) -> list[Marking]:
    """A dash the pattern predicts where the white mask shows it (:func:`_pattern_paint`): accepted
    at the place the pattern gives, with no painted corner."""
    solids = [(m.centroid, m.heading, m.length) for m in markings if m.status == "accepted" and m.kind == "solid"]
    out = []
    for m in markings:
        if m.status == "missing":
            why = _pattern_paint(raster, white, m.centroid[:2], m.heading, std, p, solids)
            if why is not None:
                m = m.with_status("accepted", why, kind="dash")
        out.append(m)
    return out


def _confirm_worn(markings: list[Marking], std, p: MarkingParams) -> list[Marking]:
    """A rejected candidate of a dash's length and width (it failed on rectangularity only: worn
    paint) standing where the dash pattern predicts a missing dash is that dash: accepted, and the
    prediction dropped."""
    out = list(markings)
    for miss in [m for m in out if m.status == "missing"]:
        best, best_d = None, p.phase_tolerance
        for k, m in enumerate(out):
            if m.status != "rejected" or m.truncated:
                continue
            if abs(m.length - std.dash_length) > p.length_tolerance or abs(m.width - std.line_width) > p.width_tolerance:
                continue
            d = float(np.hypot(*(m.centroid[:2] - miss.centroid[:2])))
            if d <= best_d:
                best, best_d = k, d
        if best is not None:
            worn = _placed_worn(out[best], miss.centroid[:2], std, p.worn_end_slack)
            out[best] = worn.with_status("accepted", "worn paint, confirmed by the dash pattern", kind="dash")
            out.remove(miss)
    return out


def _placed_worn(m: Marking, predicted, std, slack_end: float) -> Marking:
    """A worn dash's rectangle: the standard's length and width along the worn paint's axis, where
    the pattern puts it (``predicted``) as far as the paint allows (the rectangle holds all of it).
    Paint worn off an end shortens the blob's own rectangle and moves its centre (0.35 m short on
    dev seed 70); the dash is the standard's size all the same.  An end within ``slack_end``
    (``MarkingParams.worn_end_slack``) past the paint's own end still counts as painted."""
    from dataclasses import replace

    if m.length >= std.dash_length:
        return m
    u = np.array([np.cos(m.heading), np.sin(m.heading)])
    v = np.array([-u[1], u[0]])
    slack = (std.dash_length - m.length) / 2
    along = float(np.clip((np.asarray(predicted) - m.centroid[:2]) @ u, -slack, slack))
    centre = m.centroid[:2] + along * u
    hl, hw = std.dash_length / 2, std.line_width / 2
    xy = np.array([centre - hl * u - hw * v, centre + hl * u - hw * v, centre + hl * u + hw * v, centre - hl * u + hw * v])
    # heights from the plane through the old corners
    a = np.column_stack([m.corners[:, :2] - m.centroid[:2], np.ones(4)])
    coef, *_ = np.linalg.lstsq(a, m.corners[:, 2], rcond=None)
    z = np.column_stack([xy - m.centroid[:2], np.ones(4)]) @ coef
    zc = float(np.array([*(centre - m.centroid[:2]), 1.0]) @ coef)
    # an end is a painted one only where the paint reaches it (the rectangle did not move past it)
    ends = np.array([along - hl >= -m.length / 2 - slack_end, along + hl <= m.length / 2 + slack_end])
    painted = np.asarray(m.painted_corners, dtype=bool) & ends[[0, 1, 1, 0]]
    return replace(m, corners=np.column_stack([xy, z]), centroid=np.array([*centre, zc]), length=std.dash_length,
                   width=std.line_width, painted_corners=painted)


def extract_markings(cloud, params: MarkingParams | None = None) -> MarkingResult:
    """Road markings of ``cloud`` as best-fit rectangles with a status.

    RGB is used where the cloud has colour, else LiDAR intensity (``params.source`` forces one);
    without either a DataError names what is needed.  Corners are in the cloud's own frame.

    Parameters
    ----------
    cloud : PointCloud
        The scan, in a projected frame (metres); ``gps_time`` where present gives each corner the
        height of the one pass that saw it.
    params : MarkingParams, optional
        Extraction and pattern parameters (default ``MarkingParams()``).

    Returns
    -------
    MarkingResult
        Accepted, rejected and predicted missing markings, with the stage timings and the raster's
        size in ``stats``.
    """
    from ..crs import require_projected

    p = params or MarkingParams()
    source = pick_source(cloud, p.source)
    require_projected(cloud, "marking extraction (a 0.02 m raster and marking sizes in metres)")
    timings = {}
    t0 = time.perf_counter()
    mask = None
    if p.road_surface:
        from ..clean import road_surface

        mask = road_surface(cloud, surface_params(cloud, source))
        timings["road_surface"] = time.perf_counter() - t0
    if source == "intensity":
        from .intensity import intensity_candidates

        raster, covered, white, cands, p = intensity_candidates(cloud, mask, p, timings)
    else:
        t = time.perf_counter()
        raster = rasterize(cloud.xyz, cloud["rgb"], p.resolution, mask)
        timings["raster"] = time.perf_counter() - t
        t = time.perf_counter()
        white, ratio, covered = white_mask_rgb(raster, p)
        cands = find_candidates(white, ratio, covered, raster, p)
        timings["extract"] = time.perf_counter() - t
    t = time.perf_counter()
    markings = classify_candidates(cands, raster, covered, p, source, white)
    timings["pattern"] = time.perf_counter() - t
    if "gps_time" in cloud and cands:
        t = time.perf_counter()
        markings = _one_pass_heights(cloud, mask, raster, cands, markings)
        timings["heights"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0
    crs = getattr(cloud, "crs", None)
    result = MarkingResult(markings, source, p.standard, "local" if crs is None else "crs", crs, timings,
                           {"candidates": len(cands), "raster_shape": list(raster.shape),
                            "resolution": raster.resolution})
    logger.info("%s in %.2f s", result.summary(), timings["total"])
    return result
