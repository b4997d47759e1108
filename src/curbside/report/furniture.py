"""Map furniture for matplotlib top views: scale bar, north arrow, the CRS, and legend checks.

Every map-like plot curbside draws calls :func:`add_map_furniture` once its limits are set, so a
picture handed on says how big, which way up and in which coordinates it is.
"""
from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

SENSOR_FRAME = "sensor frame, no CRS"
UNSTATED = "CRS not stated (coordinates as in the input)"


def nice_length(span: float, fraction: float = 0.2) -> float:
    """A round scale-bar length (1, 2 or 5 x 10^k) near ``fraction`` of ``span``."""
    target = max(float(span) * fraction, 1e-9)
    base = 10.0 ** math.floor(math.log10(target))
    for step in (5.0, 2.0, 1.0):
        if step * base <= target:
            return step * base
    return base


def _length_text(length: float, unit: str) -> str:
    if unit == "m" and length >= 1000:
        return f"{length / 1000:g} km"
    return f"{length:g} {unit}"


def crs_text(crs=None, frame: str | None = None) -> str:
    """What the plot's coordinates are in: 'Amersfoort / RD New (EPSG:28992)', or the frame said."""
    if crs is None:
        return SENSOR_FRAME if frame == "sensor" else (frame or UNSTATED)
    from pyproj import CRS

    crs = CRS.from_user_input(crs)
    epsg = crs.to_epsg()
    return f"{crs.name} (EPSG:{epsg})" if epsg else crs.name


def true_north_angle(crs, x: float, y: float) -> float | None:
    """Degrees from grid north (the plot's +y) to true north at (x, y), counter-clockwise positive;
    None when ``crs`` is not projected (no north to draw, or it already is +y)."""
    from pyproj import CRS, Transformer

    crs = CRS.from_user_input(crs)
    horizontal = crs.sub_crs_list[0] if crs.is_compound else crs
    if not horizontal.is_projected:
        return 0.0 if horizontal.is_geographic else None
    # step a little north along the meridian through the point and see where it lands on the grid
    to_geo = Transformer.from_crs(horizontal, horizontal.geodetic_crs, always_xy=True)
    to_grid = Transformer.from_crs(horizontal.geodetic_crs, horizontal, always_xy=True)
    lon, lat = to_geo.transform(x, y)
    x2, y2 = to_grid.transform(lon, min(lat + 0.001, 89.999))
    if not all(np.isfinite([x2, y2])):
        return None
    return math.degrees(math.atan2(-(x2 - x), y2 - y))


def add_map_furniture(ax, crs=None, frame: str | None = None, origin=(0.0, 0.0), unit: str = "m") -> dict:
    """Draw a scale bar (lower left), a north arrow (upper left) and the CRS (lower right) on ``ax``.

    Parameters
    ----------
    ax : matplotlib Axes
        A top view with equal aspect, its limits already set, in ``unit`` from ``origin``.
    crs : pyproj CRS or str, optional
        The CRS of the plotted coordinates; None: no CRS (say which with ``frame``).
    frame : str, optional
        "sensor" for sensor-frame coordinates, or a text naming the frame; used when ``crs`` is None.
    origin : (float, float)
        What was subtracted from the coordinates before plotting (for the north arrow's position).
    unit : str
        The coordinates' unit.

    Returns
    -------
    dict
        ``scale_m``, ``north_deg`` (None where no north is known) and ``crs_label``.
    """
    from matplotlib.offsetbox import AnchoredText
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    if ax.get_autoscale_on():
        # room in the corners for the furniture, so it does not sit on the data
        ax.margins(0.2)
        ax.autoscale_view()
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    length = nice_length(abs(x1 - x0))
    bar = AnchoredSizeBar(ax.transData, length, _length_text(length, unit), "lower left", pad=0.5, sep=4,
                          frameon=True, size_vertical=abs(y1 - y0) / 150, color="black", fontproperties={"size": 8})
    bar.patch.set_alpha(0.8)
    ax.add_artist(bar)
    label = crs_text(crs, frame)
    text = AnchoredText(label, loc="lower right", prop={"size": 7}, frameon=True, pad=0.3, borderpad=0.5)
    text.patch.set_alpha(0.8)
    ax.add_artist(text)
    north = None
    if crs is not None:
        north = true_north_angle(crs, origin[0] + (x0 + x1) / 2, origin[1] + (y0 + y1) / 2)
    if north is not None:
        _north_arrow(ax, north)
    else:
        ax.text(0.02, 0.98, "north unknown", transform=ax.transAxes, ha="left", va="top", fontsize=7,
                bbox={"boxstyle": "round", "fc": "white", "alpha": 0.8, "lw": 0.5})
    return {"scale_m": length, "north_deg": north, "crs_label": label}


def _north_arrow(ax, angle_deg: float) -> None:
    """An arrow towards true north in the upper left corner (axes coordinates), 'N' at its tip."""
    import matplotlib.patches  # noqa: F401  (matplotlib.patches below)

    import matplotlib
    cx, cy, r = 0.06, 0.88, 0.06
    a = math.radians(angle_deg)
    dx, dy = -math.sin(a) * r, math.cos(a) * r
    ax.add_patch(matplotlib.patches.FancyBboxPatch((cx - 0.035, cy - 0.035), 0.07, 0.15, transform=ax.transAxes,
                                                   boxstyle="round,pad=0.005", fc="white", ec="0.5", lw=0.5,
                                                   alpha=0.8, zorder=4))
    ax.annotate("", xy=(cx + dx, cy + dy), xytext=(cx - dx * 0.2, cy - dy * 0.2), xycoords="axes fraction",
                arrowprops={"arrowstyle": "-|>", "lw": 1.5, "color": "black", "mutation_scale": 14}, zorder=5)
    ax.text(cx + dx * 1.35, cy + dy * 1.35, "N", transform=ax.transAxes, ha="center", va="center",
            fontsize=9, fontweight="bold", zorder=5)


def legend_colours(ax) -> set[tuple]:
    """RGB colours (rounded to 0.01) named by the axes' legend: markers, lines and patches."""
    from matplotlib.colors import to_rgb

    legend = ax.get_legend()
    out = set()
    if legend is None:
        return out
    for handle in legend.legend_handles:
        for getter in ("get_facecolor", "get_color", "get_markerfacecolor"):
            if hasattr(handle, getter):
                colour = getattr(handle, getter)()
                if not isinstance(colour, str):
                    colour = np.asarray(colour)
                    if colour.ndim == 2 and len(colour):
                        colour = colour[0]
                try:
                    out.add(tuple(np.round(to_rgb(colour), 2)))
                except (ValueError, TypeError):
                    continue
                break
    return out


def save_figure(fig, path, **savefig) -> Path:
    """Write a matplotlib figure to ``path`` as a PNG, whole or not at all (through
    :func:`curbside.io.registry.atomic_output`), and close it; ``savefig``: matplotlib's options
    (``dpi``, ``bbox_inches``). Returns the path."""
    import matplotlib.pyplot as plt

    from ..io.registry import atomic_output

    path = Path(path)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png", **savefig)
    plt.close(fig)
    return path
