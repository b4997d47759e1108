"""The report's interactive figures as plotly.js specifications (plain JSON, no plotly.py needed).

Point arrays travel as base64 typed arrays (``{"b64": ..., "dtype": "f4"}``) that the page decodes
into Float32Array/Uint8Array before handing them to plotly.js: a quarter of the size of numbers
written as text, and coordinates are stored from a round origin so float32 keeps millimetres.
"""
from __future__ import annotations

import base64
import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import classes
from .layers import CloudLayer, Frame, VectorLayer

# Ground-family classes are drawn over the rest in a top view, as in the roads plots: a map of
# the street surface, not of tree crowns over it.
_SURFACE = set(classes.GROUND_FAMILY)
_VECTOR_COLOURS = {"curb": "#d62728", "sidewalk": "#8c564b", "marking": "#e377c2", "object": "#1f77b4",
                   "track": "#ff7f0e", "trajector": "#ff7f0e", "pose": "#2ca02c"}
_PALETTE = ["#9467bd", "#17becf", "#bcbd22", "#7f7f7f", "#2ca02c", "#e377c2"]


def typed(values, dtype: str) -> dict:
    """A numpy array as a base64 typed-array record the page decodes (little-endian)."""
    arr = np.ascontiguousarray(np.asarray(values, dtype=np.dtype(dtype).newbyteorder("<")))
    return {"b64": base64.b64encode(arr.tobytes()).decode("ascii"), "dtype": dtype}


def round_origin(xy: np.ndarray) -> np.ndarray:
    """A round (100 m) origin below the data: ticks stay readable, float32 keeps millimetres."""
    return np.floor(np.asarray(xy)[:, :2].min(axis=0) / 100.0) * 100.0 if len(xy) else np.zeros(2)


def axis_title(name: str, origin: float) -> str:
    """An axis title that says the offset subtracted from the coordinates ("x - 155000 (m)")."""
    shift = round(float(origin))
    return f"{name} (m)" if shift == 0 else f"{name} {'-' if shift > 0 else '+'} {abs(shift)} (m)"


def class_colour(code: int) -> str:
    """The CSS colour of class ``code`` (grey for a code curbside does not know)."""
    r, g, b = classes.color_of(code) if code in classes.BY_CODE else (128, 128, 128)
    return f"rgb({r},{g},{b})"


def cloud_3d(layer: CloudLayer, max_points: int, seed: int = 0) -> dict:
    """A 3D view of ``layer``: one trace per class (legend clicks toggle them), colour modes.

    Returns a record with plotly ``data``/``layout`` and per-trace colour arrays for the page's
    colour switch (class, intensity, RGB where the file has them).
    """
    n = len(layer.xyz)
    pick = np.sort(np.random.default_rng(seed).choice(n, max_points, replace=False)) if n > max_points else np.arange(n)
    xyz = layer.xyz[pick]
    origin = np.r_[round_origin(xyz), 0.0]
    rel = (xyz - origin).astype(np.float32)
    codes = layer.classification[pick] if layer.classification is not None else np.zeros(len(pick), np.uint8)
    intensity = _unit_intensity(layer.intensity[pick]) if layer.intensity is not None else None
    rgb = layer.rgb[pick] if layer.rgb is not None else None
    traces, modes = [], {"class": [], "intensity": [] if intensity is not None else None,
                         "rgb": [] if rgb is not None else None}
    for code in np.unique(codes):
        sel = codes == code
        name = f"{int(code)} {layer.class_names.get(int(code), classes.name_of(int(code)))} ({int(sel.sum()):,})" \
            if layer.classification is not None else f"points ({int(sel.sum()):,})"
        colour = class_colour(int(code)) if layer.classification is not None else "rgb(90,90,90)"
        traces.append({"type": "scatter3d", "mode": "markers", "name": name, "hoverinfo": "name",
                       "x": typed(rel[sel, 0], "f4"), "y": typed(rel[sel, 1], "f4"), "z": typed(rel[sel, 2], "f4"),
                       "marker": {"size": 1.5, "color": colour, "line": {"width": 0}}})
        modes["class"].append(colour)
        if intensity is not None:
            modes["intensity"].append(typed(np.round(intensity[sel] * 255), "u1"))
        if rgb is not None:
            modes["rgb"].append(typed(rgb[sel].reshape(-1), "u1"))
    layout = {"margin": {"l": 0, "r": 0, "t": 30, "b": 0}, "height": 620, "uirevision": "keep",
              "legend": {"itemsizing": "constant", "title": {"text": "class (click to hide)"}},
              "scene": {"aspectmode": "data",
                        "xaxis": {"title": {"text": axis_title("x", origin[0])}},
                        "yaxis": {"title": {"text": axis_title("y", origin[1])}},
                        "zaxis": {"title": {"text": "z (m)"}}},
              "title": {"text": f"{len(pick):,} of {layer.n_points:,} points (random sample) · {layer.frame.label}",
                        "font": {"size": 12}}}
    return {"data": traces, "layout": layout, "colours": {k: v for k, v in modes.items() if v is not None}}


def _unit_intensity(values) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    lo, hi = np.percentile(values, [1, 99]) if len(values) else (0.0, 1.0)
    return np.clip((values - lo) / max(hi - lo, 1e-9), 0.0, 1.0)


@dataclass
class MapGroup:
    """Products drawn on one map: one frame, and close enough together to be one place."""

    frame: Frame
    clouds: list[CloudLayer] = field(default_factory=list)
    vectors: list[VectorLayer] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def bounds(self) -> np.ndarray:
        """(xmin, ymin, xmax, ymax) over every layer of the group."""
        boxes = np.array([layer.bounds for layer in (*self.clouds, *self.vectors)])
        return np.r_[boxes[:, :2].min(axis=0), boxes[:, 2:].max(axis=0)]


def _gap(a: np.ndarray, b: np.ndarray) -> float:
    """Distance between two (xmin, ymin, xmax, ymax) boxes; 0 where they overlap."""
    dx = max(a[0] - b[2], b[0] - a[2], 0.0)
    dy = max(a[1] - b[3], b[1] - a[3], 0.0)
    return float(np.hypot(dx, dy))


def group_layers(clouds: list[CloudLayer], vectors: list[VectorLayer], root=None) -> list[MapGroup]:
    """Maps to draw: products grouped by frame, and within a frame by place.

    Two products in the same frame whose extents lie further apart than the larger of 50 m and
    the group's own size are drawn on separate maps, with a note giving the distance: without a
    CRS they are most likely in different frames (a sensor frame and a world frame), and with one,
    one map would shrink both to specks.
    """
    groups: list[MapGroup] = []
    keys: dict[int, str] = {}
    for layer in [*clouds, *vectors]:
        if not _has_extent(layer):
            continue
        key = _frame_key(layer)
        home = None
        nearest = None
        for g in groups:
            if keys[id(g)] != key:
                continue
            gb = g.bounds
            gap = _gap(gb, layer.bounds)
            size = max(gb[2] - gb[0], gb[3] - gb[1])
            if gap <= max(50.0, size):
                home = g
                break
            nearest = (g, gap) if nearest is None or gap < nearest[1] else nearest
        if home is None:
            home = MapGroup(layer.frame)
            keys[id(home)] = key
            if not layer.frame.has_crs:
                home.notes.append(f"no CRS: the products of {_rel(layer.path.parent, root) if root else layer.path.parent}/ "
                                  "only; other folders' products without a CRS are not known to share their frame")
            if nearest is not None:
                first = _name(nearest[0], root)
                home.notes.append(f"{_rel(layer.path, root)} lies {nearest[1]:,.0f} m from {first}, in the same "
                                  f"frame ({layer.frame.label}): drawn on its own map"
                                  + ("; without a CRS the two are probably in different frames (sensor vs world)"
                                     if not layer.frame.has_crs else ""))
            groups.append(home)
        (home.clouds if isinstance(layer, CloudLayer) else home.vectors).append(layer)
        if getattr(layer, "note", ""):
            home.notes.append(layer.note)
    return groups


def _frame_key(layer) -> str:
    """Products with a CRS share a map by CRS; without one, only with the products of their own folder
    (one command's outputs): two folders' "no CRS" may be a sensor frame and a phone's local frame."""
    if layer.frame.has_crs:
        return layer.frame.key
    return f"{layer.frame.key}:{Path(str(layer.path).split('#')[0]).parent.resolve()}"


def _has_extent(layer) -> bool:
    if isinstance(layer, CloudLayer):
        return len(layer.xyz) > 0
    return bool(layer.lines) or len(layer.points) > 0


def _rel(path, root) -> str:
    try:
        return str(path.relative_to(root)) if root is not None else str(path)
    except ValueError:
        return str(path)


def _name(group: MapGroup, root) -> str:
    first = (group.clouds or group.vectors)[0]
    return _rel(first.path, root)


def top_view_image(clouds: list[CloudLayer], origin: np.ndarray, bounds: np.ndarray, max_pixels: int = 1400) -> dict | None:
    """The group's clouds from above as a PNG data URI, placed in the map's coordinates.

    Parameters
    ----------
    clouds : list of CloudLayer
        Drawn in order, each in its draw order (later points over earlier ones).
    origin : array (2,)
        The map's origin: the image is placed relative to it.
    bounds : array (4,)
        xmin, ymin, xmax, ymax the image covers.
    max_pixels : int
        Pixels along the longer side, at most (a pixel is never below 0.05 m).

    Returns
    -------
    dict or None
        A Plotly layout image (source, placement and size in map units); None when no cloud has points.
    """
    xy_all = [c.xyz[:, :2] for c in clouds if len(c.xyz)]
    if not xy_all:
        return None
    width, height = bounds[2] - bounds[0], bounds[3] - bounds[1]
    pixel = max(width, height, 1.0) / max_pixels
    pixel = max(pixel, 0.05)
    nx, ny = int(np.ceil(width / pixel)) + 1, int(np.ceil(height / pixel)) + 1
    img = np.zeros((ny, nx, 4), np.uint8)
    for c in clouds:
        colours = _top_colours(c)
        order = _draw_order(c)
        col = ((c.xyz[order, 0] - bounds[0]) / pixel).astype(int).clip(0, nx - 1)
        row = ((bounds[3] - c.xyz[order, 1]) / pixel).astype(int).clip(0, ny - 1)
        img[row, col, :3] = colours[order]
        img[row, col, 3] = 255
    img = _grow_into_empty(img)
    import matplotlib.image as mpimg

    buf = io.BytesIO()
    mpimg.imsave(buf, img, format="png")
    uri = "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")
    return {"source": uri, "xref": "x", "yref": "y", "x": float(bounds[0] - origin[0]), "y": float(bounds[3] - origin[1]),
            "sizex": float(nx * pixel), "sizey": float(ny * pixel), "sizing": "stretch", "layer": "below",
            "xanchor": "left", "yanchor": "top"}


def _grow_into_empty(img: np.ndarray) -> np.ndarray:
    """Empty pixels next to a drawn one take its colour (once): a sampled cloud reads as a surface,
    not as dust, and no pixel already drawn changes."""
    out = img.copy()
    padded = np.pad(img, ((1, 1), (1, 1), (0, 0)))  # no wrap-around at the edges
    ny, nx = img.shape[:2]
    for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        shifted = padded[1 + dy:1 + dy + ny, 1 + dx:1 + dx + nx]
        fill = (out[..., 3] == 0) & (shifted[..., 3] > 0)
        out[fill] = shifted[fill]
    return out


def _top_colours(c: CloudLayer) -> np.ndarray:
    if c.classification is not None:
        return np.round(np.asarray(classes.color_table(c.classification)) * 255).astype(np.uint8)
    if c.rgb is not None:
        return c.rgb
    grey = np.round(_unit_intensity(c.intensity) * 255).astype(np.uint8) if c.intensity is not None \
        else np.full(len(c.xyz), 90, np.uint8)
    return np.repeat(grey[:, None], 3, axis=1)


def _draw_order(c: CloudLayer) -> np.ndarray:
    """Points in the order they are painted: by height, then the street surface over the rest."""
    order = np.argsort(c.xyz[:, 2], kind="stable")
    if c.classification is not None:
        surface = np.isin(c.classification[order], list(_SURFACE))
        order = np.r_[order[~surface], order[surface]]
    return order


def _is_projected(crs) -> bool:
    horizontal = crs.sub_crs_list[0] if crs.is_compound else crs
    return bool(horizontal.is_projected)


def vector_colour(name: str, k: int) -> str:
    """The CSS colour of a vector layer: by what its name says it holds (curbs, sidewalk, ...), else the ``k``-th of a palette."""
    low = name.lower()
    for key, colour in _VECTOR_COLOURS.items():
        if key in low:
            return colour
    return _PALETTE[k % len(_PALETTE)]


def map_2d(group: MapGroup, root=None) -> dict:
    """A top-view map of one group: the clouds as a picture below, each vector layer a trace."""
    bounds = group.bounds
    geographic = group.frame.has_crs and not _is_projected(group.frame.crs)
    # degrees are not shifted to a round origin; a degree of longitude is cos(latitude) of one of latitude
    origin = np.zeros(2) if geographic else round_origin(bounds.reshape(2, 2))
    ratio = 1.0 / max(np.cos(np.radians((bounds[1] + bounds[3]) / 2)), 0.01) if geographic else 1.0
    titles = ("longitude (°)", "latitude (°)") if geographic else (axis_title("x", origin[0]), axis_title("y", origin[1]))
    traces = []
    classes_drawn: dict[int, str] = {}
    for c in group.clouds:
        if c.classification is not None:
            classes_drawn.update({k: v for k, v in c.class_names.items()})
    # the picture's colours in the legend (legend-only traces: the picture itself is one image)
    for code, name in sorted(classes_drawn.items()):
        traces.append({"type": "scatter", "mode": "markers", "x": [None], "y": [None], "name": f"{code} {name}",
                       "legendgroup": "cloud", "legendgrouptitle": {"text": "cloud (picture)"},
                       "marker": {"color": class_colour(code), "size": 9, "symbol": "square"},
                       "hoverinfo": "skip", "showlegend": True})
    for k, v in enumerate(group.vectors):
        label = _rel(v.path, root) + (f" [{v.name}]" if v.name else "")
        colour = vector_colour(label, k)
        if v.lines:
            xs, ys = [], []
            for line in v.lines:
                xs += [*(line[:, 0] - origin[0]).round(3).tolist(), None]
                ys += [*(line[:, 1] - origin[1]).round(3).tolist(), None]
            traces.append({"type": "scatter", "mode": "lines", "x": xs, "y": ys, "name": f"{label} ({v.n_features})",
                           "legendgroup": label, "line": {"color": colour, "width": 2}, "hoverinfo": "name"})
        if len(v.points):
            traces.append({"type": "scatter", "mode": "markers", "x": (v.points[:, 0] - origin[0]).round(3).tolist(),
                           "y": (v.points[:, 1] - origin[1]).round(3).tolist(), "text": v.labels,
                           "name": f"{label} ({v.n_features})" if not v.lines else f"{label}: labels",
                           "legendgroup": label, "showlegend": not v.lines,
                           "marker": {"color": colour, "size": 6 if not v.lines else 4}, "hoverinfo": "text+name"})
    image = top_view_image(group.clouds, origin, bounds)
    pad = 0.03 * float(max(bounds[2] - bounds[0], bounds[3] - bounds[1], 1e-4 if geographic else 1.0))
    north = ("N ↑ (grid north of the CRS)" if group.frame.has_crs else "no CRS: north unknown")
    layout = {"height": 640, "margin": {"l": 60, "r": 10, "t": 40, "b": 50}, "uirevision": "keep",
              # the picture does not take part in autorange: the axes span the whole group
              "xaxis": {"title": {"text": titles[0]}, "showgrid": True, "zeroline": False,
                        "range": [float(bounds[0] - origin[0] - pad), float(bounds[2] - origin[0] + pad)]},
              "yaxis": {"title": {"text": titles[1]}, "scaleanchor": "x", "scaleratio": ratio,
                        "showgrid": True, "zeroline": False,
                        "range": [float(bounds[1] - origin[1] - pad), float(bounds[3] - origin[1] + pad)]},
              "images": [image] if image else [],
              "legend": {"title": {"text": "layers (click to hide)"}},
              "title": {"text": f"top view · {group.frame.label}", "font": {"size": 12}},
              "annotations": [{"text": north, "xref": "paper", "yref": "paper", "x": 0.01, "y": 0.99,
                               "showarrow": False, "xanchor": "left", "yanchor": "top",
                               "bgcolor": "rgba(255,255,255,0.8)", "font": {"size": 11}}]}
    return {"data": traces, "layout": layout, "notes": group.notes, "frame": group.frame.label}
