"""Stages a tiled run or a pipeline file can name, each with its declared buffer.

A stage here wraps a library stage (``curbside.ground``) for tiles: it names its parameter
dataclass (the same declaration that drives the Python call and the CLI), says how far its
neighbourhood reaches (the buffer a tile needs for results identical to an untiled run), the grid
its filter lays (tiles are aligned to it) and labels a buffered tile.

=================  =====================================  ==========================================
stage              parameters                             buffer it declares
=================  =====================================  ==========================================
``ground.smrf``    :class:`curbside.ground.SMRFParams`    2 x window (opening = erosion + dilation)
                   + ``max_hole``                         + 3 cells (low-outlier ring, slope, bilinear)
                                                          + max_hole (the fill under a region without
                                                          ground reaches across all of it); with the
                                                          terrain-segment test + terrain_search + 1
                                                          cell (its ground search; its segments stay
                                                          in terrain_block blocks, and tiles are
                                                          whole blocks: grid_align)
``ground.csf``     :class:`curbside.ground.CSFParams`     max(tile_overlap, 20 x cloth_resolution);
                                                          NOT a bound: the cloth is not local (its
                                                          stop is global), so tiled CSF can differ
                                                          from untiled (see below)
``objects.segment`` :class:`curbside.objects.SegmentParams` the largest object (max_object_size) + 4
                   + ``max_object_size``, ``model``       ground tiles (see pipeline/object_stage.py);
                                                          a vector stage: per-tile objects merged
                                                          by pipeline.vector_run
``roads.split``    :class:`curbside.roads.SplitParams`,   0, on one tile that is the whole frame (the
                   ``BranchParams`` + ``ground``          split reads a frame around its sensor; see
                                                          pipeline/roads_stage.py)
=================  =====================================  ==========================================

PDAL's names (``filters.smrf``, ``filters.csf``, ``filters.objects``) are accepted as aliases.

Measured (``curbside ground IN OUT`` against ``--tile 64``, same parameters, points matched by x, y,
z; the ISPRS samples of ../shared/data/isprs): with a buffer of 2 x window + 3 cells alone (64 m),
SMRF differed on 2 of 17,845 points of samp51 and 4 of 35,060 of samp61; with 128 m, on none.
SMRF's membrane fill (Gauss-Seidel sweeps, coarse to fine) carries values across a whole connected
region of cells without ground (a building block, water, a gap in the scan), so its reach is the
neighbourhood plus the widest such region: ``max_hole``.  CSF with its declared buffer differed on
3,249 of 38,010 points of samp11 (91.45 % agree) and needed a 256 m buffer there: tiled CSF is
logged with a warning.
"""
from __future__ import annotations

import dataclasses
import inspect
import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import params as _params
from ..errors import ParameterError

log = logging.getLogger(__name__)

# The ground filters' pyramid fill (SMRF's coarse-to-fine membrane) pairs cells in blocks of 2^k from
# the grid's origin: tiles start a whole number of 64-cell blocks from the untiled origin, so blocks
# up to 64 cells (holes up to 64 cells wide) pair the same cells in a tile as in the untiled grid.
GRID_BLOCK_CELLS = 64


@dataclass(frozen=True)
class SMRFReach:
    """What SMRF's reach on a tile depends on beyond its own parameters."""

    max_hole: float = field(default=128.0, metadata={
        "help": "widest region without ground cells (a building block, water, a gap in the scan) that tiled SMRF "
                "bridges as the untiled run does, m: it is added to the tile buffer (SMRF's fill under such a region "
                "reaches across all of it); a file read whole fills every hole whole and has no use for it (a warning says so)",
        "range": (0, None), "strict_lower": False})

    def __post_init__(self):
        _params.validate(self)


CSF_WARNING = ("CSF run tile by tile: the cloth is not local (its stop condition is global), so tiles can differ from "
               "an untiled run even inside the buffer (ISPRS samp11: 91.45 % agreement with a 64 m buffer, 100 % with "
               "256 m); use --method smrf, a larger --buffer, or run untiled")


@dataclass(frozen=True)
class GroundStage:
    """A ground filter run tile by tile: labels ASPRS class 2 on ground, as ``curbside ground`` does."""

    method: str
    params: Any
    reach: SMRFReach = SMRFReach()  # SMRF only

    @property
    def name(self) -> str:
        """The stage's pipeline name, ``ground.<method>``."""
        return f"ground.{self.method}"

    @property
    def cell(self) -> float:
        """The filter's grid cell, m (SMRF's cell, CSF's cloth resolution)."""
        return float(self.params.cell if self.method == "smrf" else self.params.cloth_resolution)

    def __post_init__(self):
        if self.method == "smrf" and self.params.terrain_slope:
            check_segment_blocks(self.params)

    def _segment_reach(self) -> float:
        """SMRF's terrain-segment test beyond the core: its nearest-ground search, plus a cell (0 without the
        test).  Its segments add nothing: they stay in their block, and a tile's core is whole blocks."""
        p = self.params
        return float(p.terrain_search) + float(p.cell) if self.method == "smrf" and p.terrain_slope else 0.0

    def required_buffer(self) -> float:
        """The halo (m) a tile needs so that its core's labels equal the untiled run's."""
        p = self.params
        if self.method == "smrf":
            return 2.0 * p.window + 3.0 * p.cell + float(self.reach.max_hole) + self._segment_reach()
        return max(float(p.tile_overlap), 20.0 * float(p.cloth_resolution))

    def point_reach(self):
        """How far (m) past the core a tile needs whole points (pipeline.run.stage_ring; None: in the whole
        buffer).  SMRF's grid steps see only the lowest point per cell; its plane refinement fits each ground
        point to its nearest ground points (2 x window + 3 cells, whole points there), and the segment test
        takes ground points within terrain_search of the core, refined as well."""
        p = self.params
        if self.method != "smrf":
            return None
        refine = 2.0 * p.window + 3.0 * p.cell if p.refine_neighbours else 0.0
        return refine + self._segment_reach()

    def reach_reason(self) -> str:
        """The buffer's terms in words (SMRF: 2 x window + 3 cells + max_hole [+ the segment test's search +
        a cell]; CSF: the cloth's reach)."""
        if self.method == "smrf":
            test = (f" + terrain_search ({self.params.terrain_search:g} m) + a cell" if self._segment_reach() else "")
            return (f"2 x window ({self.params.window:g} m) + 3 cells of {self.params.cell:g} m + max_hole "
                    f"({self.reach.max_hole:g} m){test}")
        return f"the cloth's reach, max(tile_overlap {self.params.tile_overlap:g} m, 20 x cloth_resolution)"

    def grid_align(self) -> float:
        """Tile size and buffer are whole multiples of this (m), so tile grids line up with the untiled grid
        (and, with SMRF's terrain-segment test, a tile's core is whole segment blocks)."""
        block = GRID_BLOCK_CELLS * self.cell
        if self.method == "smrf" and self.params.terrain_slope:
            return max(block, float(self.params.terrain_block))
        return block

    def label(self, cloud, origin) -> np.ndarray:
        """Classification of every point of the buffered tile ``cloud`` (class 2 ground, others kept or 1).

        ``origin`` is the untiled run's grid origin (x, y): the filter's grid is pinned to it.
        """
        from ..ground import METHODS, classify_ground

        run = METHODS[self.method][1]
        if "origin" in inspect.signature(run).parameters:  # a filter that takes its grid origin
            result = run(cloud, self.params, origin=origin)
            mask = result.mask
        else:
            pinned = _pin_grid(cloud, origin, self.cell)
            result = classify_ground(pinned, self.method, self.params, require_ground=False)
            mask = result.mask[:len(cloud)]
        return ground_classes(cloud.get("classification"), mask)

    def describe(self) -> dict:
        """The stage's name, its filter parameters (SMRF: with max_hole) and its buffer, as a JSON-ready dict."""
        params = dataclasses.asdict(self.params)
        if self.method == "smrf":
            params.update(dataclasses.asdict(self.reach))
        return {"stage": self.name, "params": params, "buffer_m": self.required_buffer()}


def check_segment_blocks(params) -> None:
    """ParameterError unless SMRF's terrain-segment test of ``params`` is bounded for tiles
    (curbside.ground.smrf.check_tile_safe_segments) with blocks of a whole number of the 64-cell grid
    blocks (tiles are whole blocks then: their sizes are multiples of it, from the same origin).

    Parameters
    ----------
    params : SMRFParams
        Settings with ``terrain_slope`` > 0.
    """
    from ..ground.smrf import check_tile_safe_segments

    from .tiles import MAX_TILING_M

    check_tile_safe_segments(params, "stage ground.smrf")
    if params.terrain_block > MAX_TILING_M:  # a tile is whole blocks: no tile could hold one
        raise ParameterError(f"stage ground.smrf: terrain_block {params.terrain_block:g} m is larger than the largest "
                             f"tile ({MAX_TILING_M:g} m), and a tile is whole blocks; give --smrf-terrain-block "
                             f"{MAX_TILING_M:g} or less (the airborne preset: 256)")
    unit = GRID_BLOCK_CELLS * params.cell
    if abs(params.terrain_block / unit - round(params.terrain_block / unit)) > 1e-9:
        raise ParameterError(f"stage ground.smrf: terrain_block {params.terrain_block:g} m is not a whole number of "
                             f"{GRID_BLOCK_CELLS} cells ({unit:g} m), so tiles could cut its blocks; give "
                             f"--smrf-terrain-block {max(round(params.terrain_block / unit), 1) * unit:g}")


def ground_classes(previous, mask) -> np.ndarray:
    """The classes :func:`curbside.ground.apply_ground` gives (2 on ground; 0 and stray 2 become 1), without the
    copy of the whole cloud it makes (24 bytes a point and 1.3 s of a 6.3 M-point tile: scale's profile)."""
    from ..classes import GROUND, UNCLASSIFIED

    mask = np.asarray(mask, dtype=bool)
    labels = np.zeros(len(mask), np.uint8) if previous is None else np.asarray(previous).astype(np.uint8, copy=True)
    labels[~mask & ((labels == 0) | (labels == GROUND))] = UNCLASSIFIED
    labels[mask] = GROUND
    return labels


def _pin_grid(cloud, origin, cell: float):
    """The cloud plus two copies of real points moved onto the untiled grid's lines, so that a filter
    which starts its grid at the data's minimum starts it on a line of the untiled grid.

    Why: the ground filters anchor their grid at ``min(x), min(y)`` of what they are given; a tile's
    minimum is anywhere inside its first cell.  The westmost point p is copied to
    ``x = origin_x + floor((p_x - origin_x) / cell) * cell`` (the west edge of p's own cell), the
    southmost point q likewise in y: each copy lies in the same grid cell as its original with the
    same height, so the lowest point of every cell, and hence the grid, is unchanged.
    """
    from ..cloud import Cloud

    xyz = cloud.xyz
    if len(xyz) == 0:
        return cloud
    p, q = int(np.argmin(xyz[:, 0])), int(np.argmin(xyz[:, 1]))
    extra = xyz[[p, q]].copy()
    extra[0, 0] = origin[0] + np.floor((xyz[p, 0] - origin[0]) / cell + 1e-12) * cell
    extra[1, 1] = origin[1] + np.floor((xyz[q, 1] - origin[1]) / cell + 1e-12) * cell
    return Cloud(np.concatenate([xyz, extra]), crs=cloud.crs)


def _ground_stage(method: str):
    def build(options: dict) -> GroundStage:
        from ..ground import METHODS

        cls = METHODS[method][0]
        reach = {f.name for f in dataclasses.fields(SMRFReach)} if method == "smrf" else set()
        known = {f.name for f in dataclasses.fields(cls)} | reach
        unknown = sorted(set(options) - known)
        if unknown:
            raise ParameterError(f"stage ground.{method} has no option {unknown[0]!r}; its options are {', '.join(sorted(known))}")
        bounds = ("terrain_block", "terrain_search", "terrain_spacing")
        if method == "smrf" and float(options.get("terrain_slope", 0) or 0) > 0 and \
                not all(float(options.get(k, 0) or 0) > 0 for k in bounds):
            # without blocks, a search radius and one spacing the test links points across the whole cloud
            raise ParameterError("stage ground.smrf: option 'terrain_slope' cannot run tile by tile without "
                                 f"{', '.join(repr(k) for k in bounds)} > 0 (unbounded, its segments span the "
                                 "cloud); give them (e.g. 256, 16 and the point spacing in m), or leave terrain_slope out")
        if method == "smrf" and float(options.get("slope_steepness", 0) or 0) > 0:
            # the measured steepness is a property of the whole cloud; a tile's would differ from its neighbour's
            raise ParameterError("stage ground.smrf: option 'slope_steepness' cannot run tile by tile (it measures the "
                                 "whole cloud's terrain); give a plain 'slope' instead, or run `curbside ground` on the "
                                 "file untiled")
        if method == "csf":
            log.warning("%s", CSF_WARNING)
        given = {k: v for k, v in options.items() if k in reach}
        return GroundStage(method, cls(**{k: v for k, v in options.items() if k not in reach}), SMRFReach(**given))
    return build


def _object_stage(options: dict):
    from .object_stage import make_object_stage

    return make_object_stage(options)


def _roads_stage(options: dict):
    from .roads_stage import make_road_split_stage

    return make_road_split_stage(options)


def _marking_stage(options: dict):
    from .marking_stage import make_marking_stage

    return make_marking_stage(options)


#: stage name -> builder(options dict) -> stage object
STAGES = {
    "ground.smrf": _ground_stage("smrf"),
    "ground.csf": _ground_stage("csf"),
    "objects.segment": _object_stage,
    "markings.extract": _marking_stage,
    "roads.split": _roads_stage,
}
#: file suffixes that make a pipeline's output a merged vector product (its one stage's features)
VECTOR_SUFFIXES = {".gpkg": "gpkg", ".geojson": "geojson"}
ALIASES = {"filters.smrf": "ground.smrf", "filters.csf": "ground.csf", "filters.objects": "objects.segment"}


def make_stage(name: str, options: dict | None = None):
    """The stage ``name`` (or its PDAL alias) with ``options``; ParameterError naming an unknown stage or option."""
    key = ALIASES.get(name, name)
    if key not in STAGES:
        raise ParameterError(f"unknown stage {name!r}; tiled stages are {', '.join(sorted(STAGES))} "
                             f"(PDAL names {', '.join(sorted(ALIASES))} also work)")
    return STAGES[key](dict(options or {}))


@dataclass(frozen=True)
class StageChain:
    """Stages run one after the other on each tile (a pipeline's filters).

    The reach of a chain is the sum of its stages' reaches: the second stage's neighbourhood looks
    at labels the first stage made from its own neighbourhood."""

    stages: tuple

    @property
    def name(self) -> str:
        """The stages' names joined by `` -> ``."""
        return " -> ".join(s.name for s in self.stages)

    def required_buffer(self) -> float:
        """The halo (m): the sum of the stages' buffers."""
        return sum(s.required_buffer() for s in self.stages)

    def reach_reason(self) -> str:
        """Each stage's buffer terms in words, joined by `` + ``."""
        return " + ".join(f"{s.name}: {s.reach_reason()}" for s in self.stages)

    def grid_align(self) -> float:
        """The largest of the stages' grid alignments, m."""
        return max(s.grid_align() for s in self.stages)

    @property
    def whole_input(self) -> bool:
        """Whether a stage of the chain must see its input whole, as one tile (roads.split)."""
        return any(getattr(s, "whole_input", False) for s in self.stages)

    def label(self, cloud, origin) -> np.ndarray:
        """Run the stages in turn on the buffered tile ``cloud``; returns the last stage's labels.

        Each stage after the first sees the previous stage's labels as the cloud's classification.
        """
        labels = None
        for stage in self.stages:
            if labels is not None:
                cloud = cloud.copy()
                cloud["classification"] = labels
            labels = stage.label(cloud, origin)
        return labels

    def describe(self) -> dict:
        """A single stage's description, or the chain's name, its stages' descriptions and its buffer."""
        parts = [s.describe() for s in self.stages]
        if len(parts) == 1:
            return parts[0]
        return {"stage": self.name, "stages": parts, "buffer_m": self.required_buffer()}
