"""``register_scan``: a phone scan in its drifting local frame -> the control points' national CRS.

Seed paper 002, section 3.5: marking corners are matched to GNSS control points (RANSAC for the
coarse fit, ICP to refine it), then the IMU drift the paper reports (+-0.4 m, passes disagreeing)
is fitted in time to the control points and to the overlap between passes (:mod:`.drift`).
"""
from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from ..errors import DataError
from .coarse import Footprint, coarse_match, refine_assignment
from .control import ControlPoints
from .datum import check_in_area, national_crs
from .drift import DriftModel, PlanPrior, RobustLoss, apply_corrected, corrected_corners, fit_drift
from .icp import apply_transform, icp_point_to_point, rigid_fit
from .params import RegistrationParams
from .residuals import leave_one_out, residual_table

logger = logging.getLogger(__name__)


@dataclass
class Registration:
    """Local (drifting) frame -> national CRS: ``transform`` (4x4) after the drift correction.

    ``apply(xyz, gps_time)`` maps points; ``residuals`` / ``loo_residuals`` are (N, 3) per control
    point (national minus GNSS, NaN where the point matched no corner), ``control_ids`` names them.
    """

    transform: np.ndarray
    drift: DriftModel | None
    crs: object
    control_ids: list
    residuals: np.ndarray
    loo_residuals: np.ndarray
    rigid_transform: np.ndarray
    rigid_residuals: np.ndarray
    rigid_loo_residuals: np.ndarray
    matches: list = field(default_factory=list)
    stats: dict = field(default_factory=dict)

    def apply(self, xyz, gps_time=None) -> np.ndarray:
        """National coordinates of local points ``xyz`` seen at ``gps_time`` (drift removed)."""
        xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        if self.drift is None:
            return apply_transform(self.transform, xyz)
        if gps_time is None:
            raise DataError("this registration corrects drift in time: give the points' gps_time")
        return apply_corrected(self.transform, self.drift, xyz, gps_time)

    def apply_cloud(self, cloud):
        """``cloud`` in the national CRS, every point kept in order: new coordinates, the columns
        shared with ``cloud`` (a registration moves points; copying every column cost as much as
        moving them)."""
        from ..cloud import Cloud

        xyz = self.apply(cloud.xyz, cloud["gps_time"] if self.drift is not None else None)
        out = Cloud(xyz, dict(cloud.columns), crs=self.crs, meta=dict(cloud.meta))
        for key in ("las_offsets", "las_scales"):
            out.meta.pop(key, None)
        return out

    def summary(self) -> dict:
        """Counts and 3D RMS (m) of the fit's residuals, leave-one-out and rigid-only, over the matched points."""
        def rms(a):
            a = a[np.isfinite(a).all(axis=1)]
            return float(np.sqrt(np.mean(np.sum(a ** 2, axis=1)))) if len(a) else None

        return {"control_points": len(self.control_ids), "matched": int(np.isfinite(self.residuals).all(axis=1).sum()),
                "rmse_3d_m": rms(self.residuals), "loo_rmse_3d_m": rms(self.loo_residuals),
                "rigid_rmse_3d_m": rms(self.rigid_residuals), "rigid_loo_rmse_3d_m": rms(self.rigid_loo_residuals)}

    def to_json(self) -> dict:
        """The registration as a JSON-ready dict: CRS, transforms, drift model, summary, per-point residuals."""
        return {
            "crs": self.crs.to_wkt() if self.crs is not None else None,
            "crs_name": self.crs.name if self.crs is not None else None,
            "epsg": self.crs.to_epsg() if self.crs is not None else None,
            "model": "national = transform @ corrected(local, gps_time) (see drift.model)",
            "transform": self.transform.tolist(), "rigid_transform": self.rigid_transform.tolist(),
            "drift": self.drift.to_json() if self.drift is not None else None,
            "summary": self.summary(),
            "control_points": residual_table(self.control_ids, self.residuals, self.loo_residuals,
                                             self.rigid_residuals, self.rigid_loo_residuals, self.matches),
            "stats": self.stats,
        }

    @classmethod
    def from_json(cls, obj: dict) -> "Registration":
        """The registration a :meth:`to_json` dict describes."""
        from ..crs import parse_crs

        def arr(key):
            return np.array([[np.nan if v is None else v for v in row[key]] for row in obj["control_points"]],
                            dtype=np.float64).reshape(-1, 3)

        return cls(np.asarray(obj["transform"]), DriftModel.from_json(obj["drift"]) if obj.get("drift") else None,
                   parse_crs(obj["crs"]) if obj.get("crs") else None, [r["id"] for r in obj["control_points"]],
                   arr("residual"), arr("loo_residual"), np.asarray(obj["rigid_transform"]), arr("rigid_residual"),
                   arr("rigid_loo_residual"), [r.get("corner") for r in obj["control_points"]], obj.get("stats", {}))

    def save(self, path):
        """Write the registration as a JSON sidecar (atomically), stamped with the run's provenance."""
        from ..io.registry import atomic_output
        from ..provenance import stamp

        with atomic_output(path) as tmp:
            tmp.write_text(json.dumps(stamp(self.to_json()), indent=1, default=str), encoding="utf-8")
        return path


def marking_corners(cloud) -> np.ndarray:
    """Corners (M, 3) of the markings ``curbside.markings`` accepts in ``cloud`` (its frame)."""
    from ..markings import extract_markings

    result = extract_markings(cloud)
    corners = [np.asarray(m.corners, dtype=np.float64).reshape(-1, 3) for m in result.markings
               if getattr(m, "status", "accepted") == "accepted"]
    if not corners:
        raise DataError("no markings found in the scan: registration matches marking corners to the control points "
                        "(the scan needs visible road markings in its RGB)")
    return np.concatenate(corners)


def corner_observations(cloud, corners: np.ndarray, radius: float, min_gap: float, with_passes: bool = False):
    """Height and time of each corner from the scan points within ``radius`` (plan) of it.

    Where several passes saw it (their heights disagree by the drift), the pass with most points speaks.

    Parameters
    ----------
    cloud : Cloud
        The scan; its ``gps_time`` splits the passes (all 0 without one).
    corners : (M, 3) array
        Marking corners, local frame.
    radius : float
        Plan distance (m) within which a point belongs to a corner.
    min_gap : float
        A gap in time (s) longer than this between a corner's points starts a new pass.
    with_passes : bool, optional
        Return every pass's time and weight too.

    Returns
    -------
    tuple
        (corners with that height (M,3), time (M,), points used (M,)), and with ``with_passes``
        also every pass's time (M, G) and weight by points (M, G; rows sum to 1, 0 pads).
    """
    xyz = cloud.xyz
    t = cloud["gps_time"] if "gps_time" in cloud else np.zeros(len(cloud))
    # a cell lookup first: a KD-tree query of every point of the scan cost seconds, the points near
    # a corner are a few thousandths of the scan
    candidates = points_near(xyz, corners, radius)
    d, owner = cKDTree(corners[:, :2]).query(xyz[candidates, :2], distance_upper_bound=radius, workers=-1)
    hit = np.isfinite(d)
    near, owner = candidates[hit], owner[hit]
    order = np.argsort(owner, kind="stable")
    near, owner = near[order], owner[order]
    bounds = np.searchsorted(owner, np.arange(len(corners) + 1))
    out = corners.copy()
    times = np.full(len(corners), np.nan)
    counts = np.zeros(len(corners), dtype=np.int64)
    passes = [[] for _ in range(len(corners))]
    for k in range(len(corners)):
        idx = near[bounds[k]:bounds[k + 1]]
        if len(idx) == 0:
            continue
        tk = t[idx]
        s = np.argsort(tk)
        groups = np.split(idx[s], np.flatnonzero(np.diff(tk[s]) > min_gap) + 1)
        best = max(groups, key=len)
        out[k, 2] = float(np.median(xyz[best, 2]))
        times[k] = float(np.median(t[best]))
        counts[k] = len(best)
        passes[k] = [(float(np.median(t[g])), len(g)) for g in groups]
    G = max(1, max(len(g) for g in passes))
    pass_t = np.repeat(np.nan_to_num(times)[:, None], G, axis=1)
    pass_w = np.zeros((len(corners), G))
    for k, groups in enumerate(passes):
        for g, (tg, ng) in enumerate(groups):
            pass_t[k, g], pass_w[k, g] = tg, ng
        pass_w[k] /= max(pass_w[k].sum(), 1.0)
    return (out, times, counts, pass_t, pass_w) if with_passes else (out, times, counts)


def points_near(xyz: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    """Indices of the points of ``xyz`` in the plan cells (side ``radius``) that a disc of ``radius``
    about any of ``centres`` touches: every point within ``radius`` (plan) of a centre, and some more."""
    lo = centres[:, :2].min(axis=0) - radius
    cell = max(float(radius), 1e-3)
    shape = np.floor((centres[:, :2].max(axis=0) + radius - lo) / cell).astype(np.int64) + 1
    table = np.zeros(shape, dtype=bool)
    first = np.floor((centres[:, :2] - radius - lo) / cell).astype(np.int64)
    last = np.floor((centres[:, :2] + radius - lo) / cell).astype(np.int64)
    for (i0, j0), (i1, j1) in zip(first, last):
        table[max(i0, 0):i1 + 1, max(j0, 0):j1 + 1] = True
    u = (xyz[:, 0] - lo[0]) / cell
    v = (xyz[:, 1] - lo[1]) / cell
    inside = np.flatnonzero((u >= 0) & (u < shape[0]) & (v >= 0) & (v < shape[1]))
    return inside[table[u[inside].astype(np.int64), v[inside].astype(np.int64)]]


def _check_inputs(cloud, control: ControlPoints) -> None:
    if len(cloud) == 0:
        raise DataError("the scan holds no points")
    if not np.isfinite(cloud.xyz).all():
        raise DataError("the scan holds NaN or infinite coordinates; clean it first")
    if len(control) < 3:
        raise DataError(f"{len(control)} control point(s) given: registration needs at least 3 usable control points")


def register_scan(cloud, control: ControlPoints, params: RegistrationParams | None = None, corners=None,
                  national=None) -> Registration:
    """Register a scan in its local frame to GNSS control points on its road markings.

    Parameters
    ----------
    cloud : Cloud
        The scan (local frame); ``gps_time`` drives the drift correction.
    control : ControlPoints
        GNSS points on marking corners, in their national CRS; which corner each lies on is unknown.
    params : RegistrationParams, optional
    corners : (M, 3) array, optional
        Marking corners in the scan's frame; by default those :func:`curbside.markings.extract_markings` accepts.
    national : Cloud, optional
        An ALS tile in the control points' CRS: its ground anchors the heights between control points.

    Returns
    -------
    Registration
    """
    p = params or RegistrationParams()
    _check_inputs(cloud, control)
    crs = national_crs(control.crs)
    check_in_area(control.xyz, crs)
    corners = marking_corners(cloud) if corners is None else np.asarray(corners, dtype=np.float64).reshape(-1, 3)
    if len(corners) == 0:
        raise DataError("no markings found: registration needs marking corners to match to the control points")
    has_time = "gps_time" in cloud and float(np.ptp(cloud["gps_time"])) > 0
    obs, corner_t, seen, pass_t, pass_w = corner_observations(cloud, corners, p.corner_radius, p.min_pass_gap,
                                                              with_passes=True)
    if p.pole_feet and has_time:
        obs, corner_t, seen, pass_t, pass_w = _with_pole_feet(cloud, p, (obs, corner_t, seen, pass_t, pass_w))
    keep = seen > 0
    if not keep.any():
        raise DataError("no scan points lie at the marking corners given: are they in the scan's frame?")
    obs, corner_t, corner_index = obs[keep], corner_t[keep], np.flatnonzero(keep)
    pass_t, pass_w = pass_t[keep], pass_w[keep]
    g = control.xyz
    # the scan's plan footprint breaks ties of a repeating pattern (every 10th point: cells of 0.5 m)
    footprint = Footprint.from_points(cloud.xyz[::10] if len(cloud) > 100_000 else cloud.xyz)
    coarse = coarse_match(obs, g, p.coarse_tolerance, p.coarse_tolerance_z, p.ransac_iterations, seed=p.seed,
                          footprint=footprint)
    _check_far(coarse, control, p)
    T0, icp_stats = icp_point_to_point(obs, g, init=coarse.transform, max_distance=p.icp_distance, yaw_only=True)
    # the ICP pairs every corner with its nearest control point (both corners of a dash's end with
    # one point): the pairs and the rigid fit are then settled together, one-to-one
    T_rigid, pairs, _ = refine_assignment(obs, g, [coarse.transform, T0], p.coarse_tolerance, p.coarse_tolerance_z)
    inside = _check_support(len(pairs), control, footprint.inside(apply_transform(np.linalg.inv(T_rigid), g)), p)
    gi, ci = pairs[:, 0], pairs[:, 1]
    rigid_res = apply_transform(T_rigid, obs[ci]) - g[gi]
    from .residuals import rigid_leave_one_out

    rigid_loo = rigid_leave_one_out(obs[ci], g[gi])
    stats = {"corners": int(len(corners)), "corners_seen": int(keep.sum()), "pole_feet": int(len(seen) - len(corners)), "coarse_hypotheses": coarse.hypotheses,
             "corner_times": corner_t[ci].tolist(),
             "coarse_matched": int(len(coarse.pairs)), "icp": icp_stats.to_json(), "matched": int(len(pairs)),
             "control_inside_scan": inside}
    drift = None
    T = T_rigid
    res, loo = rigid_res, rigid_loo
    anchor = _national_ground(national, crs, T_rigid, cloud) if national is not None else None
    if p.drift and has_time:
        pass_mean = p.corner_pass_mean if p.plan_drift else bool(p.plan_span_points)
        plan_passes = (pass_t[ci], pass_w[ci]) if pass_mean else (None, None)
        drift, res, loo, stats["drift_fit"] = _fit_drift(cloud, p, T_rigid, obs[ci], corner_t[ci], g[gi], anchor,
                                                         *plan_passes)
        stats["drift_fit"]["national_ground_points"] = 0 if anchor is None else int(len(anchor))
    elif p.drift:
        logger.warning("the scan has no gps_time: drift cannot be corrected, one rigid transform is fitted")
    N = len(control)
    full = [np.full((N, 3), np.nan) for _ in range(4)]
    for arr, vals in zip(full, (res, loo, rigid_res, rigid_loo)):
        arr[gi] = vals
    matches = [None] * N
    for a, b in zip(gi, ci):
        matches[a] = int(corner_index[b])
    return Registration(T, drift, crs, list(control.ids), full[0], full[1], T_rigid, full[2], full[3], matches, stats)


def _with_pole_feet(cloud, p, observations):
    """The marking corners' observations (obs, times, counts, pass times, pass weights) with the feet
    of the scan's posts appended (:mod:`.poles`), each seen by the one pass it was taken from; a
    control point on a post's foot then pairs with it as with a corner (corner indices past the
    markings' corners are feet)."""
    from .poles import find_pole_feet

    obs, corner_t, seen, pass_t, pass_w = observations
    feet = find_pole_feet(cloud.xyz, cloud["gps_time"], p)
    if len(feet) == 0:
        return observations
    logger.info("%d post feet found in the scan", len(feet))
    add_t = np.zeros((len(feet), pass_t.shape[1]))
    add_t[:] = feet.times[:, None]
    add_w = np.zeros_like(add_t)
    add_w[:, 0] = 1.0
    return (np.vstack([obs, feet.xyz]), np.concatenate([corner_t, feet.times]), np.concatenate([seen, feet.counts]),
            np.vstack([pass_t, add_t]), np.vstack([pass_w, add_w]))


def _check_support(matched: int, control, inside: np.ndarray, p) -> int:
    """Refuse a rigid fit that too few of the control points support: fewer than 3 pairs, fewer
    than ``min_matched_share`` of the control points given paired, or fewer than
    ``min_inside_share`` of them inside the scan's footprint under the fit (``inside``: which are);
    returns how many are inside.

    A match at the wrong place can still pair a few: dev walk 921 put 4 of its 11 control points,
    two dash ends, on the corners of two other dash ends 5.3 m off, with 4 of the 11 outside the
    scanned area (the right place pairs 3: the others lie on worn dashes the markings stage did not
    accept), and nothing else told. Its leave-one-out (0.090 m) did not set it apart: dev walk 906,
    matched in the right place, had 0.100."""
    n, n_in = len(control), int(inside.sum())
    if matched < 3:
        raise DataError(f"only {matched} of {n} control points lie on a marking corner of the scan: "
                        "registration needs at least 3 usable control points")
    problems = []
    if matched < p.min_matched_share * n:
        problems.append(f"only {matched} of {n} control points match a marking corner or post foot of the scan "
                        f"(--min-matched-share {p.min_matched_share:g})")
    if n_in < p.min_inside_share * n:
        problems.append(f"only {n_in} of {n} control points lie inside the scanned area under that match "
                        f"(--min-inside-share {p.min_inside_share:g})")
    if problems:
        raise DataError(" and ".join(problems) + ": the match is likely in the wrong place; check --crs and the "
                        "control file (drop control points that lie off this scan), and check with `curbside markings "
                        "SCAN OUT.geojson` that the markings under them are accepted")
    return n_in


def _check_far(coarse, control, p) -> None:
    from ..errors import CRSError

    if len(coarse.pairs) < 3 or float(np.median(coarse.residual_xy)) > p.far_distance:
        med = float(np.median(coarse.residual_xy)) if len(coarse.residual_xy) else float("nan")
        if len(coarse.pairs) < 3:
            raise DataError(f"only {len(coarse.pairs)} of {len(control)} control points lie on a marking corner after the "
                            "coarse fit: registration needs at least 3 usable control points (are they in "
                            f"{control.crs.name}, on this site's markings?)")
        raise CRSError(f"the control points sit {med:.2f} m (median) from the scan's marking corners after the coarse fit: "
                       f"they are not in {control.crs.name} as declared, or not on this site; give their CRS with --crs")


def _national_ground(national, crs, T, cloud) -> np.ndarray:
    """Ground points (class 2, or all where unclassified) of a national tile, mapped into the scan's
    local frame by the rigid fit and cropped to the scan (+1 m)."""
    from .datum import reproject_points

    xyz = national.xyz
    if "classification" in national and np.any(national["classification"] == 2):
        xyz = xyz[national["classification"] == 2]
    if national.crs is not None and not national.crs.equals(crs):
        xyz = reproject_points(xyz, national.crs, crs)
    local = apply_transform(np.linalg.inv(T), xyz)
    lo, hi = cloud.xyz[:, :2].min(axis=0) - 1.0, cloud.xyz[:, :2].max(axis=0) + 1.0
    inside = np.all((local[:, :2] >= lo) & (local[:, :2] <= hi), axis=1)
    if inside.sum() < 3:
        raise DataError("the national tile does not overlap the scan: give the tile that covers the control points")
    return local[inside]


def _fit_drift(cloud, p, T, corners, corner_t, gcp, anchor=None, plan_t=None, plan_w=None):
    from .residuals import leave_one_out

    idx = fit_subsample(cloud, p.fit_points, p.edge_share, p.seed)
    inv = np.linalg.inv(T)
    targets = apply_transform(inv, gcp)
    fit = fit_drift(cloud.xyz[idx], cloud["gps_time"][idx], corners, corner_t, targets, p.gnss_sigma_xy, p.gnss_sigma_z,
                    p.knot_spacing, p.smoothness, smoothness_xy=p.smoothness_xy, iterations=p.drift_iterations, min_dt=p.min_pass_gap,
                    radius=p.overlap_radius, sigma_overlap=p.overlap_sigma, lift=_lift(cloud, idx, p.colour_lift),
                    max_flatness=p.max_flatness, anchor=anchor,
                    sigma_anchor=p.national_sigma, seed=p.seed, plan_t=plan_t, plan_w=plan_w,
                    robust=RobustLoss(p.robust_loss, p.huber_k, p.control_huber_k), sigma_along=p.corner_sigma_along,
                    smoothness_xy_choices=p.smoothness_xy_values() if p.plan_drift else None, **_plan_options(p))
    res = corrected_corners(T, fit.model, corners, corner_t, plan_t, plan_w) - gcp
    loo = leave_one_out(fit, T, corners, corner_t, gcp, plan_t, plan_w)
    plan = fit.evidence.plan
    stats = {"points": int(len(idx)), "knots": int(len(fit.model.coeffs)), "steps": fit.iterations,
             "plan_knot_times": plan.knot_times.tolist() if plan is not None else None,
             "smoothness_xy": fit.smoothness.to_json() if fit.smoothness is not None else None}
    if p.plan_drift:
        stats["plan_unsupported_s"] = _unsupported(cloud["gps_time"][idx], fit.evidence.plan_times, corner_t)
    return fit.model, res, loo, stats


def _unsupported(t, plan_times, control_times) -> list:
    """The walk's stretches whose plan rests on the smoothness prior alone (:mod:`.evidence`), logged."""
    from .evidence import unsupported_spans

    spans = unsupported_spans(float(t.min()), float(t.max()), plan_times, control_times)
    if spans:
        total = sum(b - a for a, b in spans)
        logger.warning("the plan drift has no evidence of its own over %.0f s of %.0f s of walk (%s): no control point "
                       "and no paint shared with another pass; its plan there is interpolated (expect centimetres); "
                       "a control point in those stretches would hold it", total, float(np.ptp(t)),
                       ", ".join(f"{a:.0f}-{b:.0f} s" for a, b in spans))
    return [list(s) for s in spans]


def _plan_options(p) -> dict:
    """fit_drift's plan options: coarse plan knots (``plan_span_points``) unless ``plan_drift`` asks
    for plan drift on every knot."""
    prior = PlanPrior(p.prior_xy, float(np.radians(p.prior_yaw_deg)))
    if p.plan_drift:
        if p.unsupported_prior_xy > 0:
            prior = PlanPrior(prior.xy, prior.yaw, (p.unsupported_prior_xy, float(np.radians(p.unsupported_prior_yaw_deg))))
        return {"prior": prior}
    if p.plan_span_points == 0:
        return {"prior": PlanPrior(1e-5, 1e-7)}    # plan held to the rigid fit
    return {"prior": prior, "plan_per_span": p.plan_span_points, "plan_min_span": p.plan_min_span}


def fit_subsample(cloud, n_fit: int, edge_share: float, seed: int, cell: float = 0.1, contrast: float = 0.25) -> np.ndarray:
    """Sorted indices of the points the drift fit sees: ``n_fit`` at most, ``edge_share`` of them
    from plan cells where the paint meets the road, the rest uniform over the scan.

    The paint edges are the only plan evidence a flat road's overlap holds (kerbs and walls are seen
    by one pass): a uniform subsample left a few hundred of their points, and pairs between passes
    there were rare (seed 2: 1,000 plan pairs from 1 M uniform points, 25 from 100 k). Edge cells
    (``cell`` m, lightness range above ``contrast``) are found on every fourth point.

    Parameters
    ----------
    cloud : Cloud
        The scan; without ``rgb`` the subsample is uniform.
    n_fit : int
        Points to keep.
    edge_share : float
        Share of them from edge cells (0: uniform).
    seed : int
        Seed of the draws.
    cell, contrast : float, optional
        Edge cell size (m) and the lightness range (0..1) that makes one.

    Returns
    -------
    (M,) array of int
    """
    rng = np.random.default_rng(seed)
    n = len(cloud)
    if n <= n_fit:
        return np.arange(n)
    n_edge = int(n_fit * edge_share) if "rgb" in cloud else 0
    edge = np.zeros(0, dtype=np.int64)
    if n_edge > 0:
        stride = np.arange(0, n, 4)
        xy = cloud.xyz[stride, :2]
        rgb = cloud["rgb"][stride]
        light = rgb.mean(axis=1) / (65535.0 if rgb.max() > 255 else 255.0)
        ij = np.floor((xy - xy.min(axis=0)) / cell).astype(np.int64)
        # cells numbered by the occupied ones only: a table over the whole bounding box grows with
        # its area (a long diagonal walk at 0.1 m cells: gigabytes), the occupied cells with the points
        _, key = np.unique(ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1], return_inverse=True)
        hi = np.full(int(key.max()) + 1, -1.0)
        lo = np.full(int(key.max()) + 1, 2.0)
        np.maximum.at(hi, key, light)
        np.minimum.at(lo, key, light)
        edge = stride[(hi - lo)[key] > contrast]
        if len(edge) > n_edge:
            edge = rng.choice(edge, n_edge, replace=False)
    rest = rng.choice(n, n_fit - len(edge), replace=False)
    return np.unique(np.concatenate([edge, rest]))


def _lift(cloud, idx, height: float):
    """Lightness (0..1, mean of R, G, B) times ``height`` for the subsample, or None without colour."""
    if height <= 0 or "rgb" not in cloud:
        return None
    rgb = cloud["rgb"][idx].astype(np.float64)
    top = max(float(rgb.max()), 1.0)
    return height * rgb.mean(axis=1) / (65535.0 if top > 255 else 255.0)
