"""``objects.segment`` (PDAL-style alias ``filters.objects``): urban objects on the tile engine.

The stage runs :func:`curbside.objects.classify.classify_cloud` (Song et al.'s raster segmentation,
curbside's layered split, the object classifier) on a buffered tile with its rasters laid from the
run's grid origin, so a tile cuts the same cells as the whole scene.  It gives, per tile,

* every point's object class and instance (:meth:`ObjectStage.label` is the class alone, so
  ``pipeline run`` can write a classified cloud), and
* every object it found as a footprint feature anchored at its box centre: the vector run
  (:mod:`curbside.pipeline.vector_run`) keeps each object once, by the tile whose core holds that
  anchor (:func:`curbside.pipeline.merge.merge_features`).

The reach it declares: an object of plan extent up to ``max_object_size`` whose anchor lies in the
core lies whole inside the buffered tile, and the height above ground of its points is decided by
ground tiles within 4 of them (two 3 x 3 neighbourhoods, the median filter and the bilinear
interpolation, and the partly cut edge tile): buffer = max_object_size + 4 x ground_tile.  An
object larger than that can reach the buffer's edge; such objects are counted (``truncated``) and
may differ from an untiled run.  The ground's nearest-tile fill of empty ground tiles has no strict
bound (a hole wider than the buffer is filled from other tiles than in the whole scene).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .. import params as _params
from ..errors import ParameterError

# The extra ground tiles a point's height above ground depends on (see the module docstring).
GROUND_REACH_TILES = 4


@dataclass(frozen=True)
class ObjectTileParams:
    """What the tiled objects stage needs beyond the segmentation's own parameters."""

    max_object_size: float = field(default=30.0, metadata={
        "help": "largest plan extent (m) of an object the tiles must see whole; the buffer is this plus "
                "4 ground tiles (a wall longer than this is counted as truncated); a scene read whole sees every object "
                "whole and has no use for it (a warning says so)", "range": (0, None)})

    def __post_init__(self):
        _params.validate(self)


_MODELS: dict = {}


def _model(path):
    """The classifier at ``path`` (None: the packaged one), loaded once per worker process."""
    from ..objects.classify import load_model

    key = None if path is None else str(path)
    if key not in _MODELS:
        _MODELS[key] = load_model(key)
    return _MODELS[key]


@dataclass(frozen=True)
class ObjectStage:
    """Object segmentation and classification of a buffered tile (picklable: the model travels as its path)."""

    params: object                     # curbside.objects.segment.SegmentParams
    tile_params: ObjectTileParams = ObjectTileParams()
    model: str | None = None           # classifier file; None: the packaged model
    keep_buildings: bool = False       # an airborne tile's class 6 keeps its class and is not segmented

    name = "objects.segment"

    def required_buffer(self) -> float:
        """The halo (m): max_object_size + GROUND_REACH_TILES ground tiles."""
        return float(self.tile_params.max_object_size + GROUND_REACH_TILES * self.params.ground_tile)

    def reach_reason(self) -> str:
        """The buffer's terms in words, for the plan and the log."""
        return (f"the largest object, max_object_size {self.tile_params.max_object_size:g} m, + {GROUND_REACH_TILES} "
                f"ground tiles of {self.params.ground_tile:g} m")

    def grid_align(self) -> float:
        # the rasters are laid from the run's origin whatever the tile (segment_objects' anchor): no rounding
        """0: the rasters are laid from the run's origin whatever the tile, so no alignment is needed."""
        return 0.0

    def describe(self) -> dict:
        """The stage's name, its parameters, model and keep_buildings and its buffer, as a JSON-ready dict."""
        return {"stage": self.name, "params": {**dataclasses.asdict(self.params), **dataclasses.asdict(self.tile_params),
                                               "model": self.model or "packaged", "keep_buildings": self.keep_buildings},
                "buffer_m": self.required_buffer()}

    def classify(self, cloud, origin):
        """The :class:`~curbside.objects.classify.ObjectResult` of the buffered tile ``cloud``."""
        from ..objects.classify import classify_cloud, keep_buildings

        model = _model(self.model)
        if not self.keep_buildings:
            return classify_cloud(cloud, model, self.params, anchor=origin)
        codes = cloud.get("classification")
        buildings = np.zeros(len(cloud), bool) if codes is None else np.asarray(codes) == 6
        return keep_buildings(classify_cloud(cloud.subset(~buildings), model, self.params, anchor=origin), buildings)

    def label(self, cloud, origin) -> np.ndarray:
        """Every point's object class (ground 2, objects their class, the rest 1), as a point stage."""
        return self.classify(cloud, origin).classification

    def tile_result(self, cloud, origin, tile):
        """(the classified buffered cloud, its object features) of one buffered tile.

        Each feature is a footprint polygon with its inventory row, ``local_id`` (the tile's instance
        id), ``anchor`` (the box centre) and ``truncated`` (the object reaches an inner edge of the
        buffer, so the tile may not have seen all of it)."""
        from ..objects.inventory import classified_cloud, footprint_features

        result = self.classify(cloud, origin)
        features = footprint_features(result)
        reach = _reaches_edge(cloud.xyz, result.instance, result.features.ids, tile, self.params.cell_size)
        for feature, box, edge in zip(features, result.features.box, reach):
            feature["local_id"] = int(feature["id"])
            feature["anchor"] = [float(box[0]), float(box[1])]
            feature["truncated"] = bool(edge)
        return classified_cloud(cloud, result), features


def _reaches_edge(xyz, instance, ids, tile, cell: float) -> np.ndarray:
    """Per object id of ``ids``: whether its points come within a cell of the buffered box's edge.

    Edges the data does not reach past (the scene's own border) count as well: they are harmless but
    cannot be told apart from the tile alone; the vector run clears them against the scene's bounds."""
    if len(ids) == 0:
        return np.zeros(0, bool)
    n = int(max(instance.max(), ids.max())) + 1
    lo = np.full((n, 2), np.inf)
    hi = np.full((n, 2), -np.inf)
    on = instance > 0
    for k in range(2):
        np.minimum.at(lo[:, k], instance[on], xyz[on, k])
        np.maximum.at(hi[:, k], instance[on], xyz[on, k])
    x0, y0, x1, y1 = tile.buffered
    lo, hi = lo[ids], hi[ids]
    return (lo[:, 0] < x0 + cell) | (lo[:, 1] < y0 + cell) | (hi[:, 0] >= x1 - cell) | (hi[:, 1] >= y1 - cell)


def make_object_stage(options: dict) -> ObjectStage:
    """The stage from a pipeline's options: SegmentParams fields, ``max_object_size`` and ``model``."""
    from ..objects.segment import SegmentParams

    options = dict(options)
    model = options.pop("model", None)
    tile_fields = {f.name for f in dataclasses.fields(ObjectTileParams)}
    seg_fields = {f.name for f in dataclasses.fields(SegmentParams)}
    unknown = sorted(set(options) - tile_fields - seg_fields)
    if unknown:
        raise ParameterError(f"stage objects.segment has no option {unknown[0]!r}; its options are "
                             f"{', '.join(sorted(seg_fields | tile_fields | {'model'}))}")
    seg = SegmentParams(**{k: v for k, v in options.items() if k in seg_fields})
    check_tileable(seg)
    return ObjectStage(seg, ObjectTileParams(**{k: v for k, v in options.items() if k in tile_fields}),
                       None if model is None else str(model))


def check_tileable(seg) -> None:
    """ParameterError where the segmentation's ground cannot run tile by tile."""
    if seg.ground_method != "tiles":
        raise ParameterError(f"objects with ground_method {seg.ground_method!r} cannot run tile by tile (that filter's "
                             "grid is not laid from the run's origin); use the built-in ground_method 'tiles', or run "
                             "one file untiled")
