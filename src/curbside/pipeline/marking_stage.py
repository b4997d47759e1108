"""``markings.extract``: road markings (:func:`curbside.markings.pipeline.extract_markings`) tile by tile.

A vector stage for :func:`curbside.pipeline.vector_run.run_vector_tiled`: each buffered tile gives
its markings (best-fit rectangles with a status: accepted, rejected, missing) as polygons anchored
at their centroid; the run keeps each once, by the tile whose core holds that anchor, into
``<stem>_markings.gpkg``.  It labels no points.

The reach it declares: the longest marking (``max_marking_length``: a zebra bar across a road, a
stop line) whose anchor lies in the core lies whole in the buffered tile, and the dash-pattern
check and the missing-dash prediction look one period (dash + gap of the standard) along the line
either way, and the background brightness ``background_window`` around a pixel:
buffer = max_marking_length + 2 x period + background_window.

Not exact, unlike the ground and objects stages: the top-down raster starts at the tile's own
points (:func:`curbside.markings.raster.rasterize`), so a tile's pixels are shifted against the
untiled raster's by a fraction of a pixel and corners can move by up to a pixel (2 cm); the road
surface's local planes are fitted on the tile's points.  A marking is flagged ``truncated`` where
it reaches an inner edge of the buffer.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .. import params as _params
from ..errors import ParameterError


@dataclass(frozen=True)
class MarkingTileParams:
    """What the tiled markings stage needs beyond the extraction's own parameters."""

    max_marking_length: float = field(default=12.0, metadata={
        "help": "longest marking (m) a tile must see whole: a zebra bar across the road, a stop line; longer "
                "solid lines are pieces already", "range": (0, None)})

    def __post_init__(self):
        _params.validate(self)


@dataclass(frozen=True)
class MarkingStage:
    """Road-marking extraction on a buffered tile (a vector stage: no point labels)."""

    params: object                          # curbside.markings.params.MarkingParams
    tile_params: MarkingTileParams = MarkingTileParams()

    name = "markings.extract"
    product = "markings"
    vector_only = True  # labels no points: a pipeline must end in a .gpkg/.geojson

    def required_buffer(self) -> float:
        """The halo (m): the longest marking + 2 periods of the standard's dash pattern + the background window."""
        from ..markings.params import STANDARDS

        period = STANDARDS[self.params.standard].period
        return float(self.tile_params.max_marking_length + 2 * period + self.params.background_window)

    def reach_reason(self) -> str:
        """The buffer's terms in words, for the plan and the log."""
        return (f"the longest marking ({self.tile_params.max_marking_length:g} m) + 2 periods of the "
                f"{self.params.standard} dash pattern + the background window")

    def grid_align(self) -> float:
        """0: marking extraction lays no grid that tiles must line up with."""
        return 0.0

    def describe(self) -> dict:
        """The stage's name, its marking and tile parameters and its buffer, as a JSON-ready dict."""
        return {"stage": self.name, "params": {**dataclasses.asdict(self.params), **dataclasses.asdict(self.tile_params)},
                "buffer_m": self.required_buffer()}

    def label(self, cloud, origin):
        """Refuse with ParameterError: a vector stage labels no points (``vector_run`` writes its markings)."""
        raise ParameterError("markings.extract labels no points: it is a vector stage "
                             "(curbside.pipeline.vector_run.run_vector_tiled writes its markings)")

    def tile_result(self, cloud, origin, tile):
        """(None: no point output, the tile's markings as anchored polygon features)."""
        from ..markings.pipeline import extract_markings

        result = extract_markings(cloud, self.params)
        features = result.to_geojson(cloud.crs)["features"]
        x0, y0, x1, y1 = tile.buffered
        edge = 2 * self.params.resolution
        for k, (feature, marking) in enumerate(zip(features, result.markings)):
            xy = np.asarray(marking.corners)[:, :2]
            feature["local_id"] = k
            feature["anchor"] = [float(marking.centroid[0]), float(marking.centroid[1])]
            feature["truncated"] = bool((xy[:, 0] < x0 + edge).any() or (xy[:, 1] < y0 + edge).any()
                                        or (xy[:, 0] >= x1 - edge).any() or (xy[:, 1] >= y1 - edge).any())
        return None, features


def make_marking_stage(options: dict | None = None) -> MarkingStage:
    """The stage from options: MarkingParams fields and ``max_marking_length``."""
    from ..markings.params import MarkingParams

    options = dict(options or {})
    tile_fields = {f.name for f in dataclasses.fields(MarkingTileParams)}
    fields = {f.name for f in dataclasses.fields(MarkingParams)}
    unknown = sorted(set(options) - tile_fields - fields)
    if unknown:
        raise ParameterError(f"stage markings.extract has no option {unknown[0]!r}; its options are "
                             f"{', '.join(sorted(fields | tile_fields))}")
    return MarkingStage(MarkingParams(**{k: v for k, v in options.items() if k in fields}),
                        MarkingTileParams(**{k: v for k, v in options.items() if k in tile_fields}))
