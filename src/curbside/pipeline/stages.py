"""Stages a tiled run or a pipeline file can name, each with its declared buffer.

A stage here wraps a library stage (``curbside.ground``) for tiles: it names its parameter
dataclass (the same declaration that drives the Python call and the CLI), says how far its
neighbourhood reaches (the buffer a tile needs for results identical to an untiled run), the grid
its filter lays (tiles are aligned to it) and labels a buffered tile.

=================  =====================================  ==========================================
stage              parameters                             buffer it declares
=================  =====================================  ==========================================
``ground.smrf``    :class:`curbside.ground.SMRFParams`    2 x window (opening = erosion + dilation)
                                                          + 3 cells (low-outlier ring, slope, bilinear)
``ground.csf``     :class:`curbside.ground.CSFParams`     the cloth's reach: max(tile_overlap, 20 x
                                                          cloth_resolution); a cloth is not strictly
                                                          local (its stop is global), see csf.py
``objects.segment`` :class:`curbside.objects.SegmentParams` the largest object (max_object_size) + 4
                   + ``max_object_size``, ``model``       ground tiles (see pipeline/object_stage.py);
                                                          a vector stage: per-tile objects merged
                                                          by pipeline.vector_run
=================  =====================================  ==========================================

PDAL's names (``filters.smrf``, ``filters.csf``, ``filters.objects``) are accepted as aliases.
"""
from __future__ import annotations

import dataclasses
import inspect
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ParameterError

# The ground filters' pyramid fill (SMRF's coarse-to-fine membrane) pairs cells in blocks of 2^k from
# the grid's origin: tiles start a whole number of 64-cell blocks from the untiled origin, so blocks
# up to 64 cells (holes up to 64 cells wide) pair the same cells in a tile as in the untiled grid.
GRID_BLOCK_CELLS = 64


@dataclass(frozen=True)
class GroundStage:
    """A ground filter run tile by tile: labels ASPRS class 2 on ground, as ``curbside ground`` does."""

    method: str
    params: Any

    @property
    def name(self) -> str:
        return f"ground.{self.method}"

    @property
    def cell(self) -> float:
        """The filter's grid cell, m (SMRF's cell, CSF's cloth resolution)."""
        return float(self.params.cell if self.method == "smrf" else self.params.cloth_resolution)

    def required_buffer(self) -> float:
        """The halo (m) a tile needs so that its core's labels equal the untiled run's."""
        p = self.params
        if self.method == "smrf":
            return 2.0 * p.window + 3.0 * p.cell
        return max(float(p.tile_overlap), 20.0 * float(p.cloth_resolution))

    def reach_reason(self) -> str:
        if self.method == "smrf":
            return f"2 x window ({self.params.window:g} m) + 3 cells of {self.params.cell:g} m"
        return f"the cloth's reach, max(tile_overlap {self.params.tile_overlap:g} m, 20 x cloth_resolution)"

    def grid_align(self) -> float:
        """Tile size and buffer are whole multiples of this (m), so tile grids line up with the untiled grid."""
        return GRID_BLOCK_CELLS * self.cell

    def label(self, cloud, origin) -> np.ndarray:
        """Classification of every point of the buffered tile ``cloud`` (class 2 ground, others kept or 1).

        ``origin`` is the untiled run's grid origin (x, y): the filter's grid is pinned to it.
        """
        from ..ground import METHODS, apply_ground, classify_ground

        run = METHODS[self.method][1]
        if "origin" in inspect.signature(run).parameters:  # a filter that takes its grid origin
            result = run(cloud, self.params, origin=origin)
            mask = result.mask
        else:
            pinned = _pin_grid(cloud, origin, self.cell)
            result = classify_ground(pinned, self.method, self.params, require_ground=False)
            mask = result.mask[:len(cloud)]
        from ..cloud import Cloud

        # apply_ground copies the cloud it is given: give it only the classes, not every column
        classes = cloud.get("classification")
        light = Cloud(cloud.xyz, {} if classes is None else {"classification": classes})
        return apply_ground(light, type(result)(mask, result.method))["classification"]

    def describe(self) -> dict:
        return {"stage": self.name, "params": dataclasses.asdict(self.params), "buffer_m": self.required_buffer()}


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
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise ParameterError(f"stage ground.{method} has no option {unknown[0]!r}; its options are {', '.join(sorted(known))}")
        return GroundStage(method, cls(**options))
    return build


def _object_stage(options: dict):
    from .object_stage import make_object_stage

    return make_object_stage(options)


#: stage name -> builder(options dict) -> stage object
STAGES = {
    "ground.smrf": _ground_stage("smrf"),
    "ground.csf": _ground_stage("csf"),
    "objects.segment": _object_stage,
}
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
        return " -> ".join(s.name for s in self.stages)

    def required_buffer(self) -> float:
        return sum(s.required_buffer() for s in self.stages)

    def reach_reason(self) -> str:
        return " + ".join(f"{s.name}: {s.reach_reason()}" for s in self.stages)

    def grid_align(self) -> float:
        return max(s.grid_align() for s in self.stages)

    def label(self, cloud, origin) -> np.ndarray:
        labels = None
        for stage in self.stages:
            if labels is not None:
                cloud = cloud.copy()
                cloud["classification"] = labels
            labels = stage.label(cloud, origin)
        return labels

    def describe(self) -> dict:
        parts = [s.describe() for s in self.stages]
        if len(parts) == 1:
            return parts[0]
        return {"stage": self.name, "stages": parts, "buffer_m": self.required_buffer()}
