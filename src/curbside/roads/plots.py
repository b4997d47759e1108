"""Plots of a road split: top view coloured by class, sidewalk width along the ride (matplotlib Agg)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import classes
from ..report.furniture import save_figure


def axis_label(name: str, origin: float) -> str:
    """'x (m)', 'x - 121000 (m)' or 'x + 80 (m)': the offset a plot's coordinates are shown from.

    Parameters
    ----------
    name : str
        The axis name.
    origin : float
        The offset subtracted from the coordinates.

    Returns
    -------
    str
    """
    shift = round(float(origin))
    if shift == 0:
        return f"{name} (m)"
    return f"{name} {'-' if shift > 0 else '+'} {abs(shift)} (m)"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def top_view(xyz: np.ndarray, codes: np.ndarray, path, curb_lines: dict | None = None, title: str = "",
             max_points: int = 400_000, seed: int = 0, crs=None, frame: str | None = None) -> Path:
    """Points from above coloured by class (ground family drawn over the rest), curb lines on top.

    The map carries a scale bar, a north arrow (where ``crs`` gives one), the CRS (or ``frame``:
    "sensor" for sensor-frame points) and a legend entry for every class drawn.

    Parameters
    ----------
    xyz : array (N, 3)
        The points.
    codes : array of int (N,)
        Their classes.
    path : str or Path
        The PNG to write (atomically).
    curb_lines : dict, optional
        Per side ("left" / "right"), a list of (M, 2+) polylines.
    title : str
        The plot's title.
    max_points : int
        Points drawn at most (a seeded random sample beyond).
    seed : int
        Seed of that sample.
    crs : optional
        The points' CRS (north arrow and CRS label).
    frame : str, optional
        The frame's name where there is no CRS.

    Returns
    -------
    Path
        ``path``.
    """
    from ..report.furniture import add_map_furniture

    plt = _pyplot()
    n = len(xyz)
    idx = np.arange(n)
    if n > max_points:
        idx = np.sort(np.random.default_rng(seed).choice(n, max_points, replace=False))
    xyz, codes = xyz[idx], np.asarray(codes)[idx]
    # national coordinates make unreadable ticks: plot relative to a round origin, said on the axes
    origin = np.floor(xyz[:, :2].min(axis=0) / 100.0) * 100.0 if n else np.zeros(2)
    xyz = xyz - np.array([origin[0], origin[1], 0.0])
    curb_lines = {side: [np.asarray(r)[:, :2] - origin for r in runs] for side, runs in (curb_lines or {}).items()}
    fam = np.isin(codes, (classes.GROUND, classes.ROAD, classes.SIDEWALK, classes.CURB))
    fig, ax = plt.subplots(figsize=(10, 10))
    for sel, size in ((~fam, 0.3), (fam, 0.6)):
        if sel.any():
            ax.scatter(xyz[sel, 0], xyz[sel, 1], s=size, c=classes.color_table(codes[sel]), linewidths=0, rasterized=True)
    for side, runs in (curb_lines or {}).items():
        for k, run in enumerate(runs):
            ax.plot(run[:, 0], run[:, 1], "-", lw=1.5, color="tab:red" if side == "left" else "tab:blue",
                    label=f"curb {side}" if k == 0 else None)
    # every class drawn gets its legend entry, the street's first, then the rest by frequency
    street_first = [c for c in (classes.ROAD, classes.SIDEWALK, classes.CURB, classes.GROUND) if (codes == c).any()]
    drawn, counts = np.unique(codes, return_counts=True)
    rest = [int(c) for c in drawn[np.argsort(-counts, kind="stable")] if int(c) not in street_first]
    for c in [*street_first, *rest]:
        ax.scatter([], [], s=20, color=classes.color_table([c])[0], label=f"{c} {classes.name_of(c)}")
    ax.legend(loc="upper right", markerscale=1.5, fontsize=8)
    street = np.isin(codes, (classes.ROAD, classes.SIDEWALK, classes.CURB))
    if street.sum() > 100:
        # frame the street, not the far terrain the scanner also saw
        lo, hi = np.percentile(xyz[street, :2], [0.5, 99.5], axis=0)
        pad = 10.0 + 0.05 * float((hi - lo).max())
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel(axis_label("x", origin[0]))
    ax.set_ylabel(axis_label("y", origin[1]))
    ax.grid(alpha=0.25)
    ax.set_title(title or "road / sidewalk split, top view")
    add_map_furniture(ax, crs, frame, origin)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


def sidewalk_width_plot(arc: np.ndarray, widths: dict[str, np.ndarray], offsets: dict[str, np.ndarray], path,
                        truth_offsets: dict[str, np.ndarray] | None = None) -> Path:
    """Sidewalk width and curb offset along the ride, per side (gaps where no sidewalk was found).

    Parameters
    ----------
    arc : array (F,)
        Distance along the ride of each frame, m.
    widths, offsets : dict of str to array (F,)
        Per side, the sidewalk width and the curb offset (NaN where none).
    path : str or Path
        The PNG to write (atomically).
    truth_offsets : dict of str to array (F,), optional
        Per side, the true curb offset, drawn as a line.

    Returns
    -------
    Path
        ``path``.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    for side, color in (("left", "tab:red"), ("right", "tab:blue")):
        axes[0].plot(arc, widths.get(side, np.full(len(arc), np.nan)), ".", ms=2, color=color, label=side)
        axes[1].plot(arc, offsets.get(side, np.full(len(arc), np.nan)), ".", ms=2, color=color, label=f"{side}")
        if truth_offsets and side in truth_offsets:
            axes[1].plot(arc, truth_offsets[side], "-", lw=0.8, color=color, alpha=0.5, label=f"{side} truth")
    axes[0].set_ylabel("sidewalk width (m)")
    axes[1].set_ylabel("curb offset from sensor (m)")
    axes[1].set_xlabel("distance along the ride (m)")
    for a in axes:
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


def confusion_plot(tables: dict[str, dict], path, title: str = "sidewalk presence per frame") -> Path:
    """One 2x2 confusion matrix per side in the paper's layout (rows actual, columns predicted).

    Parameters
    ----------
    tables : dict of dict
        Per side, its presence table.
    path : path-like
        The figure written.
    title : str, optional
        The figure's title.

    Returns
    -------
    Path
    """
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(tables), figsize=(5 * max(len(tables), 1), 4.2))
    axes = np.atleast_1d(axes)
    for ax, (side, t) in zip(axes, tables.items()):
        m = np.array([[t["tp"], t["fn"]], [t["fp"], t["tn"]]], dtype=float)
        ax.imshow(m, cmap="Blues")
        for (r, c), v in np.ndenumerate(m):
            ax.text(c, r, f"{int(v)}", ha="center", va="center", color="black" if v < m.max() / 2 else "white")
        ax.set_xticks([0, 1], ["pred. sidewalk", "pred. none"])
        ax.set_yticks([0, 1], ["sidewalk", "none"])
        ax.set_title(f"{side}: P {t['precision']:.3f}  R {t['recall']:.3f}", fontsize=10)
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)
