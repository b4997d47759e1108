"""Comparisons of a registered scan with the national cloud (seed paper 002, sections 3.7 and 4.2).

* :func:`cloud_to_cloud`: CloudCompare-style C2C distance with a local model: for each compared
  point, the distance to the least-squares plane through its ``k`` nearest reference points
  (the ALS is 10-20 points/m2, so the plain nearest-neighbour distance would mostly measure the
  ALS spacing, 0.1-0.3 m, not the surfaces' disagreement).
* :func:`plane_deviation`: vertical deviation of points from a plane fitted through marking
  corners (the paper's "fictitious linear plane", Figure 5 and Table 4's relative accuracy).
* :func:`cross_profiles`: points in thin bands across the road's main axis (Figures 6 and 7).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..errors import DataError


def cloud_to_cloud(compared: np.ndarray, reference: np.ndarray, k: int = 8, max_distance: float = 1.0,
                   max_points: int | None = 200_000, seed: int = 0) -> dict:
    """Distances from ``compared`` to local planes of ``reference`` (both (N, 3), one CRS).

    Parameters
    ----------
    compared, reference : point arrays
    k : reference neighbours per local plane (at least 3)
    max_distance : compared points farther than this (plan) from the k-th neighbour are left out
        (no reference surface there)
    max_points : compared points drawn at random (seeded) when there are more

    Returns
    -------
    dict with ``mean`` (mean absolute distance, the paper's "ICP cloud to cloud average
    difference"), ``median``, ``rmse``, ``signed_mean`` (compared above reference > 0),
    ``points`` used and ``distances`` (signed, along the plane normal pointing up).
    """
    compared = np.asarray(compared, np.float64).reshape(-1, 3)
    reference = np.asarray(reference, np.float64).reshape(-1, 3)
    if len(reference) < max(k, 3) or len(compared) == 0:
        raise DataError(f"cloud-to-cloud needs at least {max(k, 3)} reference points and one compared point")
    if max_points and len(compared) > max_points:
        compared = compared[np.random.default_rng(seed).choice(len(compared), max_points, replace=False)]
    centre = reference.mean(axis=0)
    ref = reference - centre
    pts = compared - centre
    d, idx = cKDTree(ref).query(pts, k=max(k, 3))
    ok = d[:, -1] <= max_distance
    if not ok.any():
        raise DataError(f"no compared point has {k} reference points within {max_distance} m: the clouds do not overlap")
    nb = ref[idx[ok]]
    mu = nb.mean(axis=1)
    cov = np.einsum("nki,nkj->nij", nb - mu[:, None], nb - mu[:, None])
    _, vec = np.linalg.eigh(cov)
    normal = vec[:, :, 0]
    normal *= np.where(normal[:, 2] < 0, -1.0, 1.0)[:, None]
    dist = np.einsum("ni,ni->n", pts[ok] - mu, normal)
    return {"mean": float(np.mean(np.abs(dist))), "median": float(np.median(np.abs(dist))),
            "rmse": float(np.sqrt(np.mean(dist ** 2))), "signed_mean": float(np.mean(dist)),
            "points": int(ok.sum()), "distances": dist}


def fit_plane(points: np.ndarray) -> np.ndarray:
    """Least-squares plane z = a x + b y + c through ``points`` (relative to their centroid): (a, b, c, x0, y0)."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    if len(p) < 3:
        raise DataError(f"a plane needs at least 3 corner points; got {len(p)}")
    x0, y0 = p[:, 0].mean(), p[:, 1].mean()
    a = np.column_stack([p[:, 0] - x0, p[:, 1] - y0, np.ones(len(p))])
    coef, *_ = np.linalg.lstsq(a, p[:, 2], rcond=None)
    return np.array([coef[0], coef[1], coef[2], x0, y0])


def plane_height(plane: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Heights of the plane ``(a, b, c, x0, y0)`` (z = a (x - x0) + b (y - y0) + c) at the plan points ``xy``."""
    a, b, c, x0, y0 = plane
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    return a * (xy[:, 0] - x0) + b * (xy[:, 1] - y0) + c


def plane_deviation(points: np.ndarray, corners: np.ndarray, max_distance: float | None = None) -> dict:
    """Vertical deviation of ``points`` from the plane through ``corners`` (Figure 5, Table 4).

    ``max_distance``: only points within this plan distance of a corner (the marked road); None: all.
    Returns ``rmse``, ``range`` (1st and 99th percentile), ``mean`` and the per-point ``deviation``.
    """
    plane = fit_plane(corners)
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    if max_distance is not None:
        d, _ = cKDTree(np.asarray(corners)[:, :2]).query(pts[:, :2], distance_upper_bound=max_distance)
        pts = pts[np.isfinite(d)]
    if len(pts) == 0:
        raise DataError("no points lie near the marking corners: nothing to compare with their plane")
    dev = pts[:, 2] - plane_height(plane, pts[:, :2])
    lo, hi = np.percentile(dev, [1, 99])
    return {"rmse": float(np.sqrt(np.mean(dev ** 2))), "mean": float(dev.mean()), "range": [float(lo), float(hi)],
            "points": int(len(pts)), "deviation": dev, "xy": pts[:, :2], "plane": plane.tolist()}


def main_axis(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centre, along unit, across unit) of points in plan: the road's main direction by PCA."""
    xy = np.asarray(xy, np.float64)[:, :2]
    centre = xy.mean(axis=0)
    _, _, vt = np.linalg.svd(xy - centre, full_matrices=False)
    u = vt[0] / np.linalg.norm(vt[0])
    return centre, u, np.array([-u[1], u[0]])


def cross_profiles(clouds: dict, axis_xy: np.ndarray, stations=(0.25, 0.5, 0.75), half_width=0.1) -> list[dict]:
    """Points of each named cloud in bands across the main axis of ``axis_xy`` (Figures 6 and 7).

    ``half_width``: half the band's width, m; one number or one per cloud name.

    Returns one dict per station: ``label`` (A, B, ...), ``station`` (m along the axis from the
    centre), ``start``/``end`` (plan ends of the profile line) and, per cloud, (across, z) arrays.

    Parameters
    ----------
    clouds : dict
        Name -> (n, 3) points.
    axis_xy : (n, 2+) array
        Points whose main axis the profiles cross (the road's).
    stations : sequence of float
        Stations as shares of the axis' 2nd..98th percentile extent.
    half_width : float or dict
        Half the band's width, m (missing names take 0.1).

    Returns
    -------
    list of dict
        One per station, as above.
    """
    centre, u, v = main_axis(axis_xy)
    along = (np.asarray(axis_xy)[:, :2] - centre) @ u
    across = (np.asarray(axis_xy)[:, :2] - centre) @ v
    lo, hi = np.percentile(along, [2, 98])
    profiles = []
    for k, f in enumerate(stations):
        s = lo + f * (hi - lo)
        item = {"label": chr(ord("A") + k), "station": float(s),
                "start": (centre + s * u + across.min() * v).tolist(), "end": (centre + s * u + across.max() * v).tolist(),
                "clouds": {}}
        for name, xyz in clouds.items():
            xyz = np.asarray(xyz, np.float64).reshape(-1, 3)
            rel = xyz[:, :2] - centre
            hw = half_width.get(name, 0.1) if isinstance(half_width, dict) else half_width
            band = np.abs(rel @ u - s) <= hw
            item["clouds"][name] = (rel[band] @ v, xyz[band, 2])
        profiles.append(item)
    return profiles
