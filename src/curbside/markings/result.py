"""Markings as results: rectangles with a kind and a status, and their GeoJSON."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..io.vector import SENSOR_FRAME

KINDS = ("dash", "solid", "other")
STATUSES = ("accepted", "rejected", "missing")
SOURCES = ("rgb", "intensity")


@dataclass(frozen=True, eq=False)
class Marking:
    """One marking: a best-fit rectangle in the cloud's frame.

    ``corners`` (4, 3) run counter-clockwise in plan, starting at the rear right corner (heading
    points from the rear edge to the front edge); ``painted_corners`` (4,) says which corners are
    painted ones (False where a long line was cut into pieces or the scan cut the marking, and for
    predicted missing dashes): only those are fit for matching to surveyed corners; ``heading`` is the long axis' direction in
    (-pi/2, pi/2], rad; ``status`` says whether the pattern check accepted it, rejected it (false
    white patch, wrong shape, cut by the scan's edge) or predicts it where no marking was found.
    """

    corners: np.ndarray
    centroid: np.ndarray
    length: float
    width: float
    heading: float
    kind: str
    status: str
    source: str
    reason: str = ""
    rectangularity: float = float("nan")
    edge_support: float = float("nan")
    truncated: bool = False
    painted_corners: np.ndarray = field(default_factory=lambda: np.ones(4, dtype=bool))
    dp_vertices: int = 0     # vertices of the blob's outline after Douglas-Peucker (4 for a clean rectangle)
    time: float = float("nan")  # median gps_time of the marking's points (NaN without gps_time)
    corner_times: np.ndarray = field(default_factory=lambda: np.full(4, np.nan))  # gps_time each corner's height is from

    def with_status(self, status: str, reason: str = "", kind: str | None = None) -> "Marking":
        """A copy of this marking with ``status``, ``reason`` and (when given) ``kind`` replaced.

        Parameters
        ----------
        status : str
            accepted, rejected or missing.
        reason : str
            Why (empty: none given).
        kind : str, optional
            New kind (dash, solid, other); None keeps this one's.

        Returns
        -------
        Marking
        """
        from dataclasses import replace

        return replace(self, status=status, reason=reason, kind=kind or self.kind)


@dataclass
class MarkingResult:
    """All markings found (accepted and rejected) plus the predicted missing ones."""

    markings: list[Marking]
    source: str
    standard: str
    frame: str = "cloud"            # "local" when the cloud has no CRS (the sensor's own frame)
    crs: object = None
    timings: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)

    def by_status(self, status: str) -> list[Marking]:
        """The markings whose status is ``status``.

        Parameters
        ----------
        status : str
            accepted, rejected or missing.

        Returns
        -------
        list of Marking
        """
        return [m for m in self.markings if m.status == status]

    @property
    def accepted(self) -> list[Marking]:
        """The markings the shape and pattern checks accepted."""
        return self.by_status("accepted")

    def summary(self) -> str:
        """One line: source, standard and the count of accepted, rejected and missing markings.

        Returns
        -------
        str
        """
        counts = {s: len(self.by_status(s)) for s in STATUSES}
        return (f"markings ({self.source}, {self.standard}): {counts['accepted']} accepted, "
                f"{counts['rejected']} rejected, {counts['missing']} missing")

    def to_geojson(self, crs=None) -> dict:
        """FeatureCollection of Polygons (the rectangles, closed, counter-clockwise) with properties
        status, kind, length, width, heading, source, reason; each polygon carries its corner
        heights as a third coordinate.  Without a CRS the frame is said to be local.

        Parameters
        ----------
        crs : str or pyproj.CRS, optional
            CRS the coordinates are in (default the result's own); named in the collection's
            ``frame`` property, no ``crs`` member.

        Returns
        -------
        dict
            The FeatureCollection (coordinates unchanged, rounded to 0.1 mm).
        """
        from ..crs import parse_crs

        crs = parse_crs(crs) if isinstance(crs, str) else (crs if crs is not None else self.crs)
        features = []
        for k, m in enumerate(self.markings):
            ring = np.vstack([m.corners, m.corners[:1]])
            props = {"id": k, "status": m.status, "kind": m.kind, "length": round(float(m.length), 3),
                     "width": round(float(m.width), 3), "heading_deg": round(float(np.degrees(m.heading)), 2),
                     "source": m.source, "centroid": np.round(m.centroid, 4).tolist()}
            if m.reason:
                props["reason"] = m.reason
            props["painted_corners"] = [bool(v) for v in m.painted_corners]
            if np.isfinite(m.time):
                props["time"] = round(float(m.time), 3)
                props["corner_times"] = [round(float(v), 3) if np.isfinite(v) else None for v in m.corner_times]
            if m.dp_vertices:
                props["dp_vertices"] = int(m.dp_vertices)
            if np.isfinite(m.rectangularity):
                props["rectangularity"] = round(float(m.rectangularity), 3)
            if crs is None:
                props["frame"] = SENSOR_FRAME
            features.append({"type": "Feature", "properties": props,
                             "geometry": {"type": "Polygon", "coordinates": [np.round(ring, 4).tolist()]}})
        out = {"type": "FeatureCollection", "features": features,
               "properties": {"source": self.source, "standard": self.standard,
                              "frame": "the scan's own frame, no CRS" if crs is None else crs.name}}
        if crs is None:
            out["frame"] = SENSOR_FRAME  # what the report and curbside.io.vector read as the scan's own metres
        return out


def write_geojson(result: MarkingResult, path, crs=None) -> Path:
    """Write the markings to ``path`` atomically.

    With a CRS (``crs``, else the result's) the file is RFC 7946 GeoJSON through
    :func:`curbside.io.vector.write_vector`: WGS 84 longitude/latitude, no ``crs`` member. Without one, ``result.to_geojson()`` in the scan's own frame, said by
    ``frame: "sensor"`` (RFC 7946 has no member for a local frame).

    Parameters
    ----------
    result : MarkingResult
        The markings.
    path : str or Path
        File to write (.geojson, or .gpkg with a CRS).
    crs : str or pyproj.CRS, optional
        CRS of the coordinates (default the result's).

    Returns
    -------
    Path
        The file written.
    """
    from ..crs import parse_crs
    from ..io.registry import atomic_output

    path = Path(path)
    crs = parse_crs(crs) if isinstance(crs, str) else (crs if crs is not None else result.crs)
    if crs is not None:
        from ..io.vector import write_vector  # pyogrio and shapely, only for a placed scan

        return write_vector(result.to_geojson(crs)["features"], path, crs, layer="markings")
    with atomic_output(path) as tmp:
        Path(tmp).write_text(json.dumps(result.to_geojson(None)), encoding="utf-8")
    return path
