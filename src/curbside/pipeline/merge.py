"""Vector products (curbs, objects, markings) merged across tile borders without duplicates.

A stage run on a buffered tile finds every feature that its buffer lets it see whole, so a feature
near a border is found by two (or four) tiles.  The rule that keeps exactly one copy is the one
that keeps each point once: a feature belongs to the tile whose *core* holds its anchor (a
representative point: an object's centroid, a marking's first corner, a polyline's midpoint by
length).  Anchors are points, cores are half-open boxes that tile the plane, so every feature found
by at least one tile is kept once, by the tile that saw it with the most context around it.

    >>> merged = merge_features(plan, {"tile_0000_0000": feats_a, "tile_0001_0000": feats_b})

A feature is a GeoJSON-like dict with ``geometry`` {"type": "Point"|"LineString"|"Polygon",
"coordinates": ...}; ``anchor`` may override the default anchor.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np


def _coords(geometry: dict) -> np.ndarray:
    c = geometry["coordinates"]
    kind = geometry["type"]
    if kind == "Point":
        return np.asarray([c], dtype=np.float64)
    if kind == "Polygon":
        return np.asarray(c[0], dtype=np.float64)
    return np.asarray(c, dtype=np.float64)


def default_anchor(feature: dict) -> tuple[float, float]:
    """A feature's anchor: a point's position, a line's midpoint by length, a polygon ring's vertex mean."""
    if "anchor" in feature:
        return tuple(float(v) for v in feature["anchor"][:2])
    geometry = feature["geometry"]
    xy = _coords(geometry)[:, :2]
    if geometry["type"] == "LineString" and len(xy) > 1:
        seg = np.hypot(*np.diff(xy, axis=0).T)
        half = seg.sum() / 2.0
        k = int(np.searchsorted(np.cumsum(seg), half))
        k = min(k, len(seg) - 1)
        before = np.cumsum(seg)[k] - seg[k]
        t = 0.0 if seg[k] == 0 else (half - before) / seg[k]
        return tuple(xy[k] + t * (xy[k + 1] - xy[k]))
    if geometry["type"] == "Polygon" and len(xy) > 1 and np.allclose(xy[0], xy[-1]):
        xy = xy[:-1]  # a closed ring repeats its first vertex
    return tuple(xy.mean(axis=0))


def merge_features(plan, features_by_tile: dict[str, Iterable[dict]],
                   anchor: Callable[[dict], tuple[float, float]] = default_anchor) -> list[dict]:
    """One copy of every feature: each tile keeps the features whose anchor lies in its core.

    Parameters
    ----------
    plan : TilePlan
        The run's tiles (their cores decide ownership).
    features_by_tile : dict
        Tile name -> the features the stage found on that buffered tile.
    anchor : callable
        Feature -> (x, y); :func:`default_anchor` unless a product has a better representative.

    Returns
    -------
    list of dict
        The kept features in tile order, each with ``properties["tile"]`` naming its owner.
    """
    tiles = {t.name: t for t in plan.tiles}
    merged = []
    for tile in plan.tiles:
        for feature in features_by_tile.get(tile.name, ()):
            x, y = anchor(feature)
            if tile.core_mask(np.array([[x, y]]))[0]:
                properties = dict(feature.get("properties", {}), tile=tile.name)
                merged.append({**feature, "properties": properties})
    unknown = sorted(set(features_by_tile) - set(tiles))
    if unknown:
        from ..errors import ParameterError

        raise ParameterError(f"features for {unknown[0]!r}, which is not a tile of this plan")
    return merged
