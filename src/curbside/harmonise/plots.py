"""The report's pictures (seed paper 002): plane deviation (Figure 5), cross-profiles (Figures 6, 7)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io import atomic_output


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _origin(xy: np.ndarray) -> np.ndarray:
    # national coordinates make unreadable ticks: plot from a round origin, said on the axes
    return np.floor(np.asarray(xy)[:, :2].min(axis=0) / 100.0) * 100.0 if len(xy) else np.zeros(2)


def plot_plane_deviation(deviation: dict, path, title: str = "", limit: float = 0.4, corners=None,
                         max_points: int = 300_000, seed: int = 0, crs=None) -> Path:
    """Top view of the scan coloured by its vertical deviation from the marking-corner plane (Figure 5).

    Map furniture: scale bar, north arrow and the CRS (``crs``, the national CRS of the scan).

    Parameters
    ----------
    deviation : dict
        From :func:`plane_deviation`: ``xy``, ``deviation``, ``rmse`` and ``range``.
    path : path-like
        PNG to write (atomically).
    title : str
        Title; empty writes the RMS and p1..p99 range.
    limit : float
        Colour scale limit, m (symmetric).
    corners : (k, 3) array, optional
        Marking corners, drawn as crosses.
    max_points : int
        Most points drawn (a seeded random subset beyond).
    seed : int
        Seed of that subset.
    crs : optional
        CRS named on the map furniture.

    Returns
    -------
    Path
        ``path``.
    """
    from ..report.furniture import add_map_furniture

    plt = _pyplot()
    xy, dev = np.asarray(deviation["xy"]), np.asarray(deviation["deviation"])
    if len(dev) > max_points:
        pick = np.random.default_rng(seed).choice(len(dev), max_points, replace=False)
        xy, dev = xy[pick], dev[pick]
    o = _origin(xy)
    fig, ax = plt.subplots(figsize=(8, 6.5))
    sc = ax.scatter(xy[:, 0] - o[0], xy[:, 1] - o[1], c=dev, s=0.5, cmap="RdBu_r", vmin=-limit, vmax=limit, rasterized=True)
    if corners is not None and len(corners):
        c = np.asarray(corners)
        ax.plot(c[:, 0] - o[0], c[:, 1] - o[1], "k+", ms=5, label="marking corners (plane)")
        ax.legend(loc="upper right", fontsize=8)
    fig.colorbar(sc, ax=ax, label="deviation from the corner plane (m)")
    ax.set_aspect("equal")
    ax.set_xlabel(f"x - {o[0]:.0f} (m)")
    ax.set_ylabel(f"y - {o[1]:.0f} (m)")
    lo, hi = deviation["range"]
    ax.set_title(title or f"vertical deviation from the marking-corner plane: RMS {deviation['rmse']:.3f} m, "
                          f"p1..p99 {lo:+.3f}..{hi:+.3f} m", fontsize=9)
    add_map_furniture(ax, crs, origin=o)
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return Path(path)


_STYLE = {0: dict(s=0.6, alpha=0.5, color="tab:blue"), 1: dict(s=10, alpha=0.9, color="tab:orange", marker="x")}


def plot_profiles(profiles: list[dict], path, title: str = "", z_range: float | None = None) -> Path:
    """One panel per cross-profile, every named cloud's points (across, z) (Figures 6 and 7).

    Parameters
    ----------
    profiles : list of dict
        From :func:`cross_profiles`.
    path : path-like
        PNG to write (atomically).
    title : str
        Figure title (none when empty).
    z_range : float, optional
        Height span of each panel around the first cloud's median; None fits the first cloud's 2nd..98th percentile.

    Returns
    -------
    Path
        ``path``.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(len(profiles), 1, figsize=(9, 2.4 * len(profiles)), squeeze=False)
    for ax, prof in zip(axes[:, 0], profiles):
        zs = []
        for k, (name, (across, z)) in enumerate(prof["clouds"].items()):
            style = _STYLE.get(min(k, 1))
            ax.scatter(across, z, label=f"{name} ({len(z)} pts)", rasterized=True, **style)
            zs.append(z)
        z_all = zs[0] if zs else np.zeros(0)
        if len(z_all) and z_range:
            mid = float(np.median(z_all))
            ax.set_ylim(mid - z_range / 2, mid + z_range / 2)
        elif len(z_all):
            # the surface, not a pole or a wall that the band cuts: the scan's 2nd..98th percentile
            lo, hi = np.percentile(z_all, [2, 98])
            ax.set_ylim(lo - 0.15, hi + 0.15)
        ax.set_title(f"profile {prof['label']}'-{prof['label']}'' at {prof['station']:+.1f} m along the road axis", fontsize=9)
        ax.set_ylabel("z (m)")
        ax.legend(loc="upper right", fontsize=7, markerscale=4)
    axes[-1, 0].set_xlabel("across the road axis (m)")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return Path(path)
