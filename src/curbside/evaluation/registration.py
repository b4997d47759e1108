"""Registration accuracy on simulated phone scans, where every point's true position is known.

``score_registration`` compares every registered point with its true national position (the
simulator's ``transform.json``: the true local -> national transform and the per-frame drift),
for the drift-corrected fit and for its rigid transform alone, and summarises the control-point
residuals (fit and leave-one-out, against the GNSS the fit saw and against the truth).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import DataError


def _rms3(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(e ** 2, axis=1))))


def _stats(e: np.ndarray) -> dict:
    norm = np.linalg.norm(e, axis=1)
    return {"rmse_3d_m": _rms3(e), "rmse_xy_m": float(np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1)))),
            "rmse_z_m": float(np.sqrt(np.mean(e[:, 2] ** 2))), "mean_z_m": float(np.mean(e[:, 2])),
            "p95_3d_m": float(np.percentile(norm, 95)), "max_3d_m": float(norm.max())}


def true_national(xyz, gps_time, local_to_national, drift) -> np.ndarray:
    """True national coordinates of drifted local points (the simulator's truth).

    Parameters
    ----------
    xyz : (N, 3) array
        Drifted local coordinates.
    gps_time : (N,) array
        Each point's time, s.
    local_to_national : (4, 4) array
        The true local -> national transform.
    drift : object
        The simulated drift; its ``remove(xyz, gps_time)`` gives the undrifted local points.

    Returns
    -------
    (N, 3) array
    """
    true_local = drift.remove(xyz, gps_time)
    return true_local @ local_to_national[:3, :3].T + local_to_national[:3, 3]


def score_registration(registration, cloud, local_to_national, drift, control=None, control_truth=None,
                       chunk: int = 2_000_000) -> dict:
    """Accuracy of ``registration`` on every point of ``cloud`` against the simulator's truth.

    Parameters
    ----------
    registration : curbside.registration.Registration
    cloud : Cloud
        The scan in its local frame, with ``gps_time`` (as simulated).
    local_to_national, drift : (4, 4) array, curbside.simulate.phone.Drift
        The truth (``curbside.simulate.phone.load_transform``).
    control, control_truth : ControlPoints, (N, 3) array, optional
        The control points the fit saw (GNSS, with its error) and their true positions (the
        simulator's ``x, y, z``) in the same order: the leave-one-out prediction error is then also
        given against the truth, beside the GNSS error itself.
    chunk : int
        Points per block (bounds memory).

    Returns
    -------
    dict
        ``points`` (every point: drift-corrected and rigid-only errors), ``control`` (residuals).
    """
    if "gps_time" not in cloud:
        raise DataError("scoring needs the scan's gps_time (the simulator writes it)")
    sums = {"fit": np.zeros(4), "rigid": np.zeros(4)}
    norms = {"fit": [], "rigid": []}
    # the drift-corrected height error per 10 s of walk: where a fit fails, when it failed
    t_all = cloud["gps_time"]
    edges = np.arange(np.floor(t_all.min() / 10) * 10, t_all.max() + 10, 10.0)
    z_bins = np.zeros((3, len(edges) - 1))
    rng = np.random.default_rng(0)
    for start in range(0, len(cloud), chunk):
        xyz, t = cloud.xyz[start:start + chunk], cloud["gps_time"][start:start + chunk]
        truth = true_national(xyz, t, local_to_national, drift)
        for key, pred in (("fit", registration.apply(xyz, t)), ("rigid", xyz @ registration.rigid_transform[:3, :3].T
                                                                          + registration.rigid_transform[:3, 3])):
            e = pred - truth
            if key == "fit":
                b = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(edges) - 2)
                for row, w in enumerate((np.ones(len(e)), e[:, 2], e[:, 2] ** 2)):
                    z_bins[row] += np.bincount(b, weights=w, minlength=len(edges) - 1)
            sums[key] += [np.sum(e[:, 0] ** 2), np.sum(e[:, 1] ** 2), np.sum(e[:, 2] ** 2), np.sum(e[:, 2])]
            norms[key].append(np.linalg.norm(e[rng.random(len(e)) < 0.05], axis=1))
    n = len(cloud)
    points = {}
    for key, s in sums.items():
        nr = np.concatenate(norms[key])
        points[key] = {"rmse_3d_m": float(np.sqrt(s[:3].sum() / n)), "rmse_xy_m": float(np.sqrt(s[:2].sum() / n)),
                       "rmse_z_m": float(np.sqrt(s[2] / n)), "mean_z_m": float(s[3] / n),
                       "p95_3d_m": float(np.percentile(nr, 95)) if len(nr) else None}
    out = {"points": n, "registered": points["fit"], "rigid_only": points["rigid"], "control": registration.summary()}
    seen = z_bins[0] > 0
    out["z_error_by_time"] = {"t0_s": edges[:-1][seen].tolist(), "points": z_bins[0][seen].astype(int).tolist(),
                              "mean_m": (z_bins[1][seen] / z_bins[0][seen]).tolist(),
                              "rms_m": np.sqrt(z_bins[2][seen] / z_bins[0][seen]).tolist()}
    if control is not None and control_truth is not None:
        ct = np.asarray(control_truth, dtype=np.float64).reshape(-1, 3)
        ok = np.isfinite(registration.loo_residuals).all(axis=1)
        gnss_error = control.xyz - ct
        # residual = predicted - gnss, so predicted - truth = residual + (gnss - truth)
        for key, res in (("loo_vs_truth_rmse_3d_m", registration.loo_residuals),
                         ("fit_vs_truth_rmse_3d_m", registration.residuals),
                         ("rigid_loo_vs_truth_rmse_3d_m", registration.rigid_loo_residuals)):
            out["control"][key] = _rms3(res[ok] + gnss_error[ok]) if ok.any() else None
        out["control"]["gnss_error_rmse_3d_m"] = _rms3(gnss_error[ok]) if ok.any() else None
    return out


def score_simulated(registration, sim_dir, control=None) -> dict:
    """:func:`score_registration` on a ``curbside simulate phone`` folder (reads phone.laz, transform.json
    and control_points.csv's true x, y, z for the control points in ``control``'s order)."""
    import csv

    from .. import read
    from ..simulate.phone import load_transform

    sim = Path(sim_dir)
    M, drift, _ = load_transform(sim / "transform.json")
    cloud = read(sim / "phone.laz")
    truth = None
    if control is not None:
        with open(sim / "control_points.csv", encoding="utf-8") as fh:
            rows = {r["id"]: r for r in csv.DictReader(fh)}
        truth = np.array([[float(rows[i][c]) for c in ("x", "y", "z")] for i in control.ids])
    return score_registration(registration, cloud, M, drift, control=control, control_truth=truth)
