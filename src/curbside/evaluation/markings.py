"""Marking evaluation on simulated phone scans (seed paper 002, dash validation figure).

Truth: the simulator's ``scene.json`` markings (dashes, edge lines, zebra bars, the white patches
that are no marking, dashes left unpainted) mapped into the scan's own, drifted frame (each
marking at the drift of the time its paint was seen), and ``control_points.csv`` for the corners.

The simulator paints no shadows and only a few false white patches (0.5-2 per 100 m, a 20 m walk
holds none or one), so :func:`perturb` makes a harder copy of a scan: a smooth change of light
over the street, hard shadows (30-65 % of the light, also across markings), colour noise, and
false white paint on the asphalt away from the real markings: blotches, arrows, strips of the
wrong width, text-like strokes and dash-shaped stripes off the dash pattern (beside the dash
line, or in its gaps).  Figures: share of false patches rejected (none of the accepted markings
overlaps them), share of real dashes missed (a dash the scan covers with no accepted dash on
it), plan corner error of the accepted dashes against the truth and against the control points.
"""
from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import classes
from ..errors import InputFileError


@dataclass
class TruthMarking:
    kind: str                 # dash, edge, zebra, white_patch (no marking), fake_* (painted by perturb)
    corners: np.ndarray       # (K, 2) polygon in the scan's frame
    is_marking: bool
    present: bool
    covered: float = 0.0      # share of the polygon the scan saw
    scene_id: int = -1


@dataclass
class ScanTruth:
    markings: list[TruthMarking]
    control_points: list[dict] = field(default_factory=list)
    drift: object = None      # curbside.simulate.phone.Drift of the scan


def _rect_samples(poly: np.ndarray, step: float = 0.04) -> np.ndarray:
    """Points on a grid inside a polygon (matplotlib's point-in-polygon)."""
    from matplotlib.path import Path as MplPath

    lo, hi = poly.min(axis=0), poly.max(axis=0)
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0] + step, step), np.arange(lo[1], hi[1] + step, step))
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    inside = MplPath(poly).contains_points(pts)
    return pts[inside] if inside.any() else poly.mean(axis=0, keepdims=True)


def load_truth(scan_dir, cloud) -> ScanTruth:
    """The scene's markings in the scan's drifted frame, with the share of each the scan covers."""
    from scipy.spatial import cKDTree

    from ..simulate.phone import load_transform

    scan_dir = Path(scan_dir)
    scene_path = scan_dir / "scene.json"
    if not scene_path.exists():
        raise InputFileError(f"{scene_path}: missing; evaluate markings needs a scan from `curbside simulate phone`")
    scene = json.loads(scene_path.read_text())
    meta = json.loads((scan_dir / "meta.json").read_text())
    m, drift, _ = load_transform(scan_dir / "transform.json")
    origin = np.asarray(meta.get("origin", scene.get("origin", [0, 0, 0])), dtype=np.float64)
    to_local = np.linalg.inv(m)
    times = cloud["gps_time"]
    true_xy = drift.remove(cloud.xyz, times)[:, :2]
    tree = cKDTree(true_xy[::4])
    t_sub = times[::4]
    out = []
    lo, hi = true_xy.min(axis=0) - 1, true_xy.max(axis=0) + 1
    for mk in scene["markings"]:
        world = np.asarray(mk["corners"], dtype=np.float64)[:, :2] + origin[:2]
        local = world @ to_local[:2, :2].T + to_local[:2, 3]
        if np.any(local.max(axis=0) < lo) or np.any(local.min(axis=0) > hi):
            continue
        samples = _rect_samples(local)
        dist, idx = tree.query(samples, distance_upper_bound=0.04)
        seen = np.isfinite(dist)
        if not seen.any():
            continue
        t_seen = float(np.median(t_sub[idx[seen]]))
        obs = drift.apply(np.column_stack([local, np.zeros(len(local))]), t_seen)[:, :2]
        out.append(TruthMarking(mk["kind"], obs, bool(mk["is_marking"]), bool(mk["present"]), float(seen.mean()),
                                int(mk["id"])))
    cps = []
    cp_path = scan_dir / "control_points.csv"
    if cp_path.exists():
        with cp_path.open() as f:
            cps = [row for row in csv.DictReader(f) if row["kind"] == "marking_corner"]
    return ScanTruth(out, cps, drift)


# ---------------------------------------------------------------------------------------------
# a harder copy of a scan: light, shadows, noise and false white paint
PAINT = np.array([242, 242, 238], dtype=np.float64) * 257


def _rect(centre, heading, length, width) -> np.ndarray:
    u = np.array([np.cos(heading), np.sin(heading)])
    v = np.array([-u[1], u[0]])
    hl, hw = length / 2, width / 2
    return np.array([centre - hl * u - hw * v, centre + hl * u - hw * v, centre + hl * u + hw * v, centre - hl * u + hw * v])


def _fake_shape(kind: str, centre, heading, rng) -> np.ndarray:
    """Polygon of one false white patch."""
    if kind == "fake_blotch":
        a, b, t = rng.uniform(0.15, 0.6), rng.uniform(0.1, 0.4), rng.uniform(0, np.pi)
        ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        e = np.column_stack([a * np.cos(ang), b * np.sin(ang)])
        r = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
        return centre + e @ r.T
    u = np.array([np.cos(heading), np.sin(heading)])
    v = np.array([-u[1], u[0]])
    if kind == "fake_arrow":
        shaft = rng.uniform(1.5, 3.0)
        head_l, head_w, w = 0.8, 0.6, 0.15
        pts = [(-shaft / 2, -w / 2), (shaft / 2, -w / 2), (shaft / 2, -head_w / 2), (shaft / 2 + head_l, 0),
               (shaft / 2, head_w / 2), (shaft / 2, w / 2), (-shaft / 2, w / 2)]
        return centre + np.array([a * u + b * v for a, b in pts])
    if kind == "fake_strip":
        return _rect(centre, heading, rng.uniform(1.0, 4.0), rng.uniform(0.25, 0.45))
    if kind == "fake_stroke":
        return _rect(centre, heading + rng.uniform(-1.2, 1.2), rng.uniform(0.4, 1.6), rng.uniform(0.08, 0.2))
    if kind == "fake_dash":
        return _rect(centre, heading, 3.0, 0.15)
    raise ValueError(kind)


def _road_heading(truth: ScanTruth, xy) -> float:
    """Heading of the nearest line-like truth marking (the road's direction there)."""
    best, heading = np.inf, 0.0
    for t in truth.markings:
        if t.kind not in ("dash", "edge") or len(t.corners) != 4:
            continue
        d = np.hypot(*(t.corners.mean(axis=0) - xy))
        if d < best:
            e = t.corners[1] - t.corners[0]
            best, heading = d, float(np.arctan2(e[1], e[0]))
    return heading


def _fake_centres(truth: ScanTruth, kind: str, road_xy, rng):
    """Candidate (centre, heading) for a fake: dash-shaped ones beside or in the gaps of a real dash
    line, the others on random asphalt."""
    dashes = [t for t in truth.markings if t.kind == "dash" and t.present and t.covered > 0.5]
    if kind == "fake_dash" and dashes:
        d = dashes[rng.integers(len(dashes))]
        e = d.corners[1] - d.corners[0]
        h = float(np.arctan2(e[1], e[0]))
        u, v = np.array([np.cos(h), np.sin(h)]), np.array([-np.sin(h), np.cos(h)])
        c = d.corners.mean(axis=0)
        if rng.uniform() < 0.5:  # beside the dash line
            return c + rng.choice([-1, 1]) * rng.uniform(0.6, 1.5) * v + rng.uniform(-4, 4) * u, h
        return c + rng.choice([-1, 1]) * rng.uniform(4.5, 7.5) * u, h  # in the gap
    xy = road_xy[rng.integers(len(road_xy))]
    return xy, _road_heading(truth, xy)


def perturb(cloud, truth: ScanTruth, seed: int, n_fakes: int = 12):
    """A copy of ``cloud`` with changed light, shadows, colour noise and false white patches.

    Returns (cloud copy, list of fake TruthMarking).  Fakes keep 0.4 m from every real marking and
    lie where the scan saw the whole of them.

    Parameters
    ----------
    cloud : PointCloud
        Simulated scan with ``rgb`` and ``classification`` (fakes are painted on road points only).
    truth : ScanTruth
        The scan's true markings, which the fakes keep clear of.
    seed : int
        Seed of the placement, light and noise.
    n_fakes : int
        How many false patches (blotches, arrows, strips, strokes, dash-like patches) to try to place.

    Returns
    -------
    cloud : PointCloud
        The perturbed copy (``rgb`` clipped to uint16).
    fakes : list of TruthMarking
        The false patches placed (fewer than ``n_fakes`` where no free place was found).
    """
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    out = cloud.copy()
    xy = cloud.xyz[:, :2]
    rgb = cloud["rgb"].astype(np.float64)
    road = cloud["classification"] == classes.ROAD
    road_xy = xy[road][::50]
    seen = cKDTree(xy[::3])
    real = np.concatenate([_rect_samples(t.corners, 0.05) for t in truth.markings] or [np.zeros((0, 2))])
    real_tree = cKDTree(real) if len(real) else None
    kinds = ["fake_blotch"] * 3 + ["fake_arrow"] * 2 + ["fake_strip"] * 2 + ["fake_stroke"] * 2 + ["fake_dash"] * 3
    kinds = (kinds * (n_fakes // len(kinds) + 1))[:n_fakes]
    fakes = []
    for kind in kinds:
        for _ in range(200):  # tries to place it
            centre, heading = _fake_centres(truth, kind, road_xy, rng)
            poly = _fake_shape(kind, centre, heading, rng)
            samples = _rect_samples(poly, 0.04)
            if real_tree is not None and np.isfinite(real_tree.query(samples, distance_upper_bound=0.4)[0]).any():
                continue
            if any(np.isfinite(cKDTree(f.corners).query(samples, distance_upper_bound=0.6)[0]).any()
                   or _inside(samples, f.corners).any() for f in fakes):
                continue
            if not np.isfinite(seen.query(samples, distance_upper_bound=0.04)[0]).all():
                continue
            fakes.append(TruthMarking(kind, poly, False, True, 1.0))
            break
    for f in fakes:
        lo, hi = f.corners.min(axis=0), f.corners.max(axis=0)
        near = np.flatnonzero(np.all((xy >= lo) & (xy <= hi), axis=1) & road)
        inside = near[_inside(xy[near], f.corners)]
        rgb[inside] = PAINT
    rgb *= _light(xy, rng)[:, None]
    rgb *= rng.normal(1.0, 0.03, rgb.shape)
    out["rgb"] = np.clip(rgb, 0, 65535).astype(np.uint16)
    return out, fakes


def _inside(points, poly) -> np.ndarray:
    from matplotlib.path import Path as MplPath

    return MplPath(poly).contains_points(points) if len(points) else np.zeros(0, dtype=bool)


def _light(xy, rng) -> np.ndarray:
    """Light factor per point: a smooth change over the street (0.7-1.2) times hard shadows."""
    light = np.ones(len(xy))
    for _ in range(2):
        k = rng.normal(size=2)
        k *= 2 * np.pi / rng.uniform(15, 40) / np.linalg.norm(k)
        light += rng.uniform(0.05, 0.12) * np.sin(xy @ k + rng.uniform(0, 2 * np.pi))
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    for _ in range(int(rng.integers(3, 7))):
        c = rng.uniform(lo, hi)
        poly = _rect(c, rng.uniform(0, np.pi), rng.uniform(1.0, 5.0), rng.uniform(0.5, 3.0))
        box = np.all((xy >= poly.min(axis=0)) & (xy <= poly.max(axis=0)), axis=1)
        idx = np.flatnonzero(box)
        light[idx[_inside(xy[idx], poly)]] *= rng.uniform(0.30, 0.65)
    return light


# ---------------------------------------------------------------------------------------------
# scoring
def _overlaps(marking, poly_samples) -> bool:
    return bool(_inside(poly_samples, marking.corners[:, :2]).any())


def _corner_errors(marking, truth_poly) -> np.ndarray:
    """Plan distance from each truth corner to the nearest marking corner."""
    d = np.linalg.norm(truth_poly[:, None, :] - marking.corners[None, :, :2], axis=2)
    return d.min(axis=1)


def score(result, truth: ScanTruth, fakes: list[TruthMarking] = (), min_covered: float = 0.98) -> dict:
    """Dash validation figures of one scan (see the module docstring).

    Parameters
    ----------
    result : MarkingResult
        What the extraction returned for the scan.
    truth : ScanTruth
        The scan's true markings.
    fakes : list of TruthMarking
        False patches :func:`perturb` painted, counted with the scan's own false patches.
    min_covered : float
        Share of a real dash the scan must cover for it to count.

    Returns
    -------
    dict
        Counts (real dashes and found, fused, false patches and rejected, accepted on no marking,
        unpainted dashes predicted missing) and corner errors (rms, p95 and all, m).
    """
    accepted = [m for m in result.markings if m.status == "accepted"]
    acc_dash = [m for m in accepted if m.kind == "dash"]
    missing = [m for m in result.markings if m.status == "missing"]
    real = [t for t in truth.markings if t.kind == "dash" and t.is_marking and t.present and t.covered >= min_covered]
    found, corner_err, fused, fused_found = 0, [], 0, 0
    others = [_rect_samples(o.corners, 0.05) for o in truth.markings if o.is_marking and o.present and o.kind != "dash"]
    for t in real:
        c = t.corners.mean(axis=0)
        hit = [m for m in acc_dash if np.hypot(*(m.centroid[:2] - c)) < 0.5]
        # a dash the simulator painted into another marking (a zebra bar) is one white blob with it
        is_fused = any(_inside(o, t.corners).any() for o in others)
        fused += is_fused
        if hit:
            found += 1
            fused_found += is_fused
            corner_err.append(_corner_errors(hit[0], t.corners))
    false = [t for t in truth.markings if not t.is_marking and t.covered >= 0.5] + list(fakes)
    false_accepted = []
    for t in false:
        samples = _rect_samples(t.corners, 0.03)
        if any(_overlaps(m, samples) for m in accepted):
            false_accepted.append(t.kind)
    unpainted = [t for t in truth.markings if t.kind == "dash" and not t.present and t.covered >= 0.8]
    predicted = sum(any(np.hypot(*(m.centroid[:2] - t.corners.mean(axis=0))) < 1.0 for m in missing) for t in unpainted)
    all_truth = [_rect_samples(t.corners, 0.05) for t in truth.markings if t.is_marking]
    spurious = sum(not any(_overlaps(m, s) for s in all_truth) for m in accepted
                   if not any(_overlaps(m, _rect_samples(f.corners, 0.03)) for f in false))
    ce = np.concatenate(corner_err) if corner_err else np.zeros(0)
    return {
        "real_dashes": len(real), "real_dashes_found": found,
        "real_dashes_fused": int(fused), "real_dashes_fused_found": int(fused_found),
        "false_patches": len(false), "false_patches_rejected": len(false) - len(false_accepted),
        "false_accepted_kinds": false_accepted,
        "accepted": len(accepted), "accepted_on_no_marking": int(spurious),
        "unpainted_dashes": len(unpainted), "unpainted_predicted_missing": int(predicted),
        "missing_predicted": len(missing),
        "corner_error_rms_m": float(np.sqrt(np.mean(ce ** 2))) if ce.size else None,
        "corner_error_p95_m": float(np.percentile(ce, 95)) if ce.size else None,
        "corner_errors": ce.tolist(),
        "control_point_error": _control_point_errors(result, truth),
    }


def _control_point_errors(result, truth: ScanTruth) -> dict:
    """Plan distance from each marking-corner control point (where it appears in the scan) to the
    nearest painted corner of an accepted marking within 0.2 m, how many have one, and the height
    error of those corners: a corner's height is that of the pass it was taken from, so it is
    compared with the true height plus the drift at the corner's own time (``corner_times``)."""
    acc = [m for m in result.markings if m.status == "accepted"]
    corners = np.concatenate([m.corners[m.painted_corners] for m in acc] or [np.zeros((0, 3))])
    times = np.concatenate([m.corner_times[m.painted_corners] for m in acc] or [np.zeros(0)])
    if not truth.control_points or not len(corners):
        return {"control_points": len(truth.control_points), "matched": 0}
    cp = np.array([[float(r[k]) for k in ("observed_x", "observed_y", "observed_z", "local_z")] for r in truth.control_points])
    d = np.linalg.norm(cp[:, None, :2] - corners[None, :, :2], axis=2)
    j = d.argmin(axis=1)
    dist = d[np.arange(len(cp)), j]
    ok = dist < 0.2
    expected = cp[ok, 2].copy()
    t = times[j[ok]]
    if truth.drift is not None and np.isfinite(t).any():
        has = np.isfinite(t)
        expected[has] = cp[ok, 3][has] + truth.drift.at(t[has])[0][:, 2]
    dz = expected - corners[j[ok], 2]
    return {"control_points": len(cp), "matched": int(ok.sum()),
            "plan_rms_m": float(np.sqrt(np.mean(dist[ok] ** 2))) if ok.any() else None,
            "plan_p95_m": float(np.percentile(dist[ok], 95)) if ok.any() else None,
            "height_rms_m": float(np.sqrt(np.mean(dz ** 2))) if ok.any() else None}


def summarise(per_scan: list[dict]) -> dict:
    """Totals over scans: share of false patches rejected, of real dashes missed, corner errors."""
    tot = {k: sum(s[k] for s in per_scan) for k in ("real_dashes", "real_dashes_found", "real_dashes_fused",
                                                    "real_dashes_fused_found", "false_patches",
                                                    "false_patches_rejected", "accepted_on_no_marking",
                                                    "unpainted_dashes", "unpainted_predicted_missing")}
    ce = np.concatenate([np.asarray(s["corner_errors"]) for s in per_scan]) if per_scan else np.zeros(0)
    tot["false_rejected_share"] = tot["false_patches_rejected"] / tot["false_patches"] if tot["false_patches"] else None
    tot["real_missed_share"] = 1 - tot["real_dashes_found"] / tot["real_dashes"] if tot["real_dashes"] else None
    apart = tot["real_dashes"] - tot["real_dashes_fused"]
    tot["real_missed_share_not_fused"] = (1 - (tot["real_dashes_found"] - tot["real_dashes_fused_found"]) / apart
                                          if apart else None)
    tot["corner_error_rms_m"] = float(np.sqrt(np.mean(ce ** 2))) if ce.size else None
    tot["corner_error_p95_m"] = float(np.percentile(ce, 95)) if ce.size else None
    return tot
