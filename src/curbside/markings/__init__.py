"""Road markings from a top-down raster (seed paper 002, section 3.4).

    >>> result = extract_markings(cloud)               # RGB where the cloud has it, else intensity
    >>> [m.corners for m in result.accepted]           # (4, 3) rectangles in the cloud's frame
    >>> write_geojson(result, "markings.geojson")

Steps: road surface (``curbside.clean.road_surface``) -> top-down raster at 0.02 m (``raster``) ->
white pixels against the local background, shadow-proof (``extract``) -> one best-fit rectangle
per blob, four corners and one centroid (``extract``); a dash fused with a zebra bar split from it
(``fused``) -> pattern check: dashes, solid lines, zebra bars accepted, false white patches
rejected, missing dashes predicted, a predicted dash on paint accepted (``pattern``); what the scan
shows one period before and after each dash, along the road's curve (``neighbours``, ``arc``).  The
intensity path (``intensity``) does the same on LiDAR intensity (AHN, MLS).
"""
from __future__ import annotations

from .params import STANDARDS, MarkingParams, MarkingStandard
from .result import Marking, MarkingResult, write_geojson
from .pipeline import extract_markings

__all__ = ["STANDARDS", "Marking", "MarkingParams", "MarkingResult", "MarkingStandard", "extract_markings",
           "write_geojson"]
