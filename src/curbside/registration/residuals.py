"""Control-point residuals, and leave-one-out residuals: each point predicted by a fit made without it.

The residual of a point the fit used flatters the fit; the leave-one-out residual is the honest
figure (seed paper 002 reports only the former, 0.039 m and 0.164 m).
"""
from __future__ import annotations

import numpy as np

from .drift import DriftModel, apply_corrected, corrected_corners
from .icp import apply_transform, rigid_fit


def rigid_leave_one_out(corners: np.ndarray, gcp: np.ndarray) -> np.ndarray:
    """(K, 3) residuals of each pair under the rigid (yaw + shift) fit of the other pairs; NaN
    where fewer than 2 others remain."""
    out = np.full((len(corners), 3), np.nan)
    for k in range(len(corners)):
        others = np.arange(len(corners)) != k
        if others.sum() < 2:
            continue
        T = rigid_fit(corners[others], gcp[others], yaw_only=True)
        out[k] = apply_transform(T, corners[k:k + 1])[0] - gcp[k]
    return out


def leave_one_out(fit, T: np.ndarray, corners: np.ndarray, corner_t: np.ndarray, gcp: np.ndarray, plan_t=None,
                  plan_w=None) -> np.ndarray:
    """(K, 3) residuals of each control point under the drift fit re-solved without its rows.

    The overlap pairs and robust weights of the final step are kept (the linearisation point is
    the full fit, one exact re-solve of the linear system without the point's three rows).

    Parameters
    ----------
    fit : DriftFit
        The full fit, with its evidence.
    T : (4, 4) array
        Local -> national transform.
    corners, corner_t : (K, 3), (K,) arrays
        Matched corners (local, drifted) and their times.
    gcp : (K, 3) array
        The control points, national.
    plan_t, plan_w : (K, G) arrays, optional
        Passes that saw each corner (:func:`corrected_corners`).

    Returns
    -------
    (K, 3) array
    """
    ev = fit.evidence
    out = np.full((len(corners), 3), np.nan)
    for k, (Ak, bk) in enumerate(ev.control_rows):
        normal = ev.normal - Ak.T @ Ak
        rhs = ev.rhs - Ak.T @ bk
        delta = ev.solve(normal, rhs)
        model = DriftModel(fit.model.t0, fit.model.step, fit.model.coeffs + delta.reshape(-1, 4))
        sl = slice(k, k + 1)
        out[k] = corrected_corners(T, model, corners[sl], corner_t[sl], None if plan_t is None else plan_t[sl],
                                   None if plan_w is None else plan_w[sl])[0] - gcp[k]
    return out


def residual_table(ids, residuals, loo, rigid, rigid_loo, matches) -> list[dict]:
    """One row per control point for the JSON report (None where a point matched no corner).

    Parameters
    ----------
    ids : list of str
        Control point ids.
    residuals, loo, rigid, rigid_loo : (K, 3) arrays
        Residuals of the fit, leave-one-out, rigid-only and rigid leave-one-out (NaN: no match).
    matches : list or None
        The corner each point matched, or None.

    Returns
    -------
    list of dict
    """
    def vec(a):
        return [None if not np.isfinite(v) else float(v) for v in a]

    rows = []
    for k, cid in enumerate(ids):
        r = residuals[k]
        rows.append({"id": cid, "corner": matches[k] if matches else None, "residual": vec(r), "loo_residual": vec(loo[k]),
                     "rigid_residual": vec(rigid[k]), "rigid_loo_residual": vec(rigid_loo[k]),
                     "residual_3d": float(np.linalg.norm(r)) if np.isfinite(r).all() else None,
                     "loo_residual_3d": float(np.linalg.norm(loo[k])) if np.isfinite(loo[k]).all() else None})
    return rows


def plot_residuals(registration, control, path, scale: float | None = None):
    """PNG of residual vectors per control point: plan arrows (fit and leave-one-out) and heights.

    Parameters
    ----------
    registration : Registration
        The fit, its residuals and control point ids.
    control : ControlPoints
        The control points (their positions place the arrows).
    path : str or Path
        The PNG to write (atomically).
    scale : float, optional
        Arrow exaggeration; None: chosen so the longest leave-one-out arrow is a tenth of the extent.

    Returns
    -------
    str or Path
        ``path``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..io.registry import atomic_output

    xyz = control.xyz
    ok = np.isfinite(registration.residuals).all(axis=1)
    res, loo = registration.residuals, registration.loo_residuals
    mags = np.linalg.norm(np.nan_to_num(loo[ok]), axis=1)
    scale = scale or (0.1 * np.ptp(xyz[:, :2], axis=0).max() / max(mags.max() if len(mags) else 0, 1e-3))
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 5.5), gridspec_kw={"width_ratios": [1.6, 1]})
    x0, y0 = xyz[:, 0].min(), xyz[:, 1].min()
    ax.scatter(xyz[~ok, 0] - x0, xyz[~ok, 1] - y0, marker="x", c="grey", label="not matched")
    ax.quiver(xyz[ok, 0] - x0, xyz[ok, 1] - y0, res[ok, 0], res[ok, 1], angles="xy", scale_units="xy", scale=1 / scale,
              color="tab:blue", label="residual (fit)")
    ax.quiver(xyz[ok, 0] - x0, xyz[ok, 1] - y0, loo[ok, 0], loo[ok, 1], angles="xy", scale_units="xy", scale=1 / scale,
              color="tab:red", alpha=0.7, label="leave-one-out")
    for k in np.flatnonzero(ok):
        ax.annotate(registration.control_ids[k], (xyz[k, 0] - x0, xyz[k, 1] - y0), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_aspect("equal")
    ax.set_xlabel(f"x - {x0:.0f} (m)")
    ax.set_ylabel(f"y - {y0:.0f} (m)")
    ax.set_title(f"plan residuals, arrows x{scale:.0f}")
    ax.legend(fontsize=8, loc="upper right")
    from ..report.furniture import add_map_furniture

    crs = getattr(registration, "crs", None) or getattr(control, "crs", None)
    add_map_furniture(ax, crs, origin=(x0, y0))
    k = np.flatnonzero(ok)
    bx.bar(np.arange(len(k)) - 0.2, res[k, 2] * 100, width=0.4, label="fit", color="tab:blue")
    bx.bar(np.arange(len(k)) + 0.2, loo[k, 2] * 100, width=0.4, label="leave-one-out", color="tab:red")
    bx.set_xticks(np.arange(len(k)), [registration.control_ids[i] for i in k], fontsize=7)
    bx.set_ylabel("height residual (cm)")
    bx.set_xlabel("control point")
    bx.legend(fontsize=8)
    s = registration.summary()
    fig.suptitle(f"registration: RMSE 3D {100 * (s['rmse_3d_m'] or 0):.1f} cm, leave-one-out {100 * (s['loo_rmse_3d_m'] or 0):.1f} cm "
                 f"(rigid alone {100 * (s['rigid_loo_rmse_3d_m'] or 0):.1f} cm)")
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path
