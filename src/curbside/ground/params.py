"""The ground filters' parameters, light to import: no numba, no kernels.

The CLI builds its parser from these dataclasses alone (``curbside ground --help`` does not load
numba); the filters in :mod:`curbside.ground.csf`, ``smrf``, ``plane`` and ``histogram`` import
their kernels at the top and re-export their parameter class from here.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import ParameterError
from ..params import validate


@dataclass(frozen=True)
class CSFParams:
    """Cloth Simulation Filter (Zhang et al. 2016); defaults as in the paper and its C++ code."""

    cloth_resolution: float = field(default=1.0, metadata={
        "help": "horizontal spacing of the cloth particles, m", "range": (0, None)})
    rigidness: int = field(default=3, metadata={
        "help": "cloth stiffness: 1 steep or rugged terrain, 2 relief, 3 flat terrain", "range": (1, 3)})
    time_step: float = field(default=0.65, metadata={
        "help": "simulation time step (gravity displacement per step is 0.2 * time_step^2)", "range": (0, None)})
    class_threshold: float = field(default=0.5, metadata={
        "help": "points within this height of the cloth are ground, m", "range": (0, None)})
    iterations: int = field(default=500, metadata={"help": "maximum simulation steps", "range": (1, 100_000)})
    slope_smooth: bool = field(default=True, metadata={
        "help": "post-process steep slopes (pin free cloth patches that join the terrain smoothly)"})
    height_diff_threshold: float = field(default=0.3, metadata={
        "help": "slope_smooth: largest terrain step between neighbouring particles, m", "range": (0, None)})
    convergence_threshold: float = field(default=0.005, metadata={
        "help": "stop once no free particle moves more than this in one step, m", "range": (0, None)})
    collision_height: str = field(default="nearest", metadata={
        "help": "terrain under a particle: 'nearest' point (the original CSF) or 'lowest' point of its cell "
                "(empty cells then take the lowest of their row/column neighbours)"})
    slope_scalar: float = field(default=0.0, metadata={
        "help": "curbside extension: class_threshold grows by this times the cloth's local slope "
                "(as SMRF's scalar); 0 = the paper's fixed threshold", "range": (0, None), "strict_lower": False})
    tile_size: float = field(default=0.0, metadata={
        "help": "process areas larger than this (m) in square tiles with an overlap; 0 = one cloth",
        "range": (0, None), "strict_lower": False})
    tile_overlap: float = field(default=20.0, metadata={
        "help": "overlap of neighbouring tiles, m (each point is classified by the tile it is central in)",
        "range": (0, None), "strict_lower": False})

    def __post_init__(self):
        validate(self)
        if self.collision_height not in ("nearest", "lowest"):
            raise ParameterError(f"CSFParams.collision_height = {self.collision_height!r}: use 'nearest' or 'lowest'")


@dataclass(frozen=True)
class HistogramParams:
    """Elevation-histogram peak + height threshold (ground removal of the object paper, seed 001)."""

    bin_size: float = field(default=0.1, metadata={"help": "histogram bin height, m", "range": (0.001, None)})
    height_threshold: float = field(default=0.25, metadata={
        "help": "points up to this far above the histogram peak are ground, m", "range": (0, None)})
    cell_size: float = field(default=0.0, metadata={
        "help": "one histogram per square cell of this size, m (0: one per cloud, as in the paper)",
        "range": (0, None), "strict_lower": False})
    min_points: int = field(default=30, metadata={
        "help": "cells with fewer points use the whole cloud's peak", "range": (1, None)})

    def __post_init__(self):
        validate(self)


@dataclass(frozen=True)
class PlaneParams:
    """RANSAC local plane per cell (ground segmentation of the smartphone paper, seed 002)."""

    cell_size: float = field(default=5.0, metadata={"help": "side of the square cells, m", "range": (0, None)})
    distance_threshold: float = field(default=0.15, metadata={
        "help": "points within this distance of the cell's plane are ground, m", "range": (0, None)})
    iterations: int = field(default=100, metadata={"help": "RANSAC triples tried per cell", "range": (1, 100_000)})
    max_slope_deg: float = field(default=20.0, metadata={
        "help": "steepest plane accepted as ground, degrees", "range": (0, 90)})
    max_height_above_low: float = field(default=0.5, metadata={
        "help": "the plane must pass within this height of the cell's 5th-percentile point, m",
        "range": (0, None)})
    min_points: int = field(default=10, metadata={"help": "fewest points to fit a cell's plane", "range": (3, None)})
    seed: int = field(default=0, metadata={"help": "random seed of RANSAC (0 to 2**32 - 1)", "range": (0, 2 ** 32 - 1),
                                           "strict_lower": False})

    def __post_init__(self):
        validate(self)


@dataclass(frozen=True)
class SMRFParams:
    """Simple Morphological Filter (Pingel et al. 2013); defaults as in the paper."""

    cell: float = field(default=1.0, metadata={"help": "grid cell size, m", "range": (0, None)})
    slope: float = field(default=0.15, metadata={
        "help": "terrain slope allowed by the opening (rise over run)", "range": (0, None)})
    window: float = field(default=18.0, metadata={
        "help": "largest opening radius, m (about half the largest building)", "range": (0, None)})
    threshold: float = field(default=0.5, metadata={
        "help": "elevation threshold above the provisional DTM, m", "range": (0, None)})
    scalar: float = field(default=1.25, metadata={
        "help": "threshold grows by this times the local DTM slope", "range": (0, None), "strict_lower": False})
    low_outlier_depth: float = field(default=1.0, metadata={
        "help": "a cell this far (m) below every neighbour is a low outlier, not terrain; 0 disables",
        "range": (0, None), "strict_lower": False})
    refine_neighbours: int = field(default=0, metadata={
        "help": "curbside extension: drop ground points standing above the plane of this many nearest ground "
                "points by more than the threshold (0 = the paper's filter)", "range": (0, 256), "strict_lower": False})
    slope_steepness: float = field(default=0.0, metadata={
        "help": "curbside extension: > 0 sets the slope to this times the cloud's measured terrain steepness (the "
                "median slope of the DTM SMRF draws at the paper's slope 0.15), so steep terrain gets a steeper "
                "slope; --smrf-slope is then not used (giving it turns this off); 0 = the slope as given; untiled "
                "runs only (a tiled run measures it once on the mosaic)", "range": (0, None), "strict_lower": False})
    steepness_slope: float = field(default=0.15, metadata={
        "help": "slope_steepness: the slope of the SMRF run whose DTM measures the terrain steepness (the paper's "
                "0.15; the airborne factor 0.3536 was tuned against it)", "range": (0, None)})
    min_measured_slope: float = field(default=0.005, metadata={
        "help": "slope_steepness: the least slope it gives (a flat synthetic plane measures steepness 0)",
        "range": (0, None)})
    terrain_slope: float = field(default=0.0, metadata={
        "help": "curbside extension: points ground at this steeper slope but not at --smrf-slope become ground where "
                "their segment rises gently from the ground around it (embankments, terraces); 0 = off (the paper's "
                "filter); tiled runs need --smrf-terrain-block and --smrf-terrain-search > 0",
        "range": (0, None), "strict_lower": False})
    terrain_gradient: float = field(default=0.7, metadata={
        "help": "terrain_slope: a segment is terrain when the median rise over run from its edge points to the "
                "nearest ground point is at most this", "range": (0, None)})
    terrain_link: float = field(default=2.5, metadata={
        "help": "terrain_slope: points within this many point spacings of each other in plan share a segment (at most "
                "64: every point links with about 3 x link^2 others, all held at once)",
        "range": (0, 64)})
    terrain_edge: float = field(default=2.5, metadata={
        "help": "terrain_slope: a segment's edge points lie within this many point spacings of its closest approach "
                "to the ground",
        "range": (0, None)})
    terrain_spacing: float = field(default=0.0, metadata={
        "help": "terrain_slope: the point spacing link and edge count in, m; 0 = measured on the cloud (the median "
                "plan distance to the nearest point; a tiled run measures it once on the mosaic and gives every tile that)",
        "range": (0, None), "strict_lower": False})
    terrain_block: float = field(default=0.0, metadata={
        "help": "terrain_slope: segments are linked only within square blocks of this side, m, on SMRF's grid from "
                "its origin, so a tile of whole blocks sees whole segments (a tiled run needs it: a whole number of "
                "64 cells); 0 = no blocks", "range": (0, None), "strict_lower": False})
    terrain_search: float = field(default=0.0, metadata={
        "help": "terrain_slope: a segment point's nearest ground point is searched within this distance, m (it bounds "
                "the test's reach past a tile's core; a tiled run needs it); 0 = anywhere",
        "range": (0, None), "strict_lower": False})

    def __post_init__(self):
        validate(self)
        if not self.slope_steepness and 0 < self.terrain_slope <= self.slope:
            raise ParameterError(f"SMRFParams.terrain_slope = {self.terrain_slope:g} is not steeper than slope "
                                 f"{self.slope:g}: give a steeper terrain slope, or 0 to turn the segment test off")



#: method name -> parameter class (the filter functions: :data:`curbside.ground.METHODS`)
PARAM_CLASSES = {"csf": CSFParams, "histogram": HistogramParams, "plane": PlaneParams, "smrf": SMRFParams}

#: One parameter set per method for airborne tiles, chosen on the five ISPRS reference samples in
#: ../shared/data/isprs (same set for every sample; tests/ground/test_isprs.py holds the errors).
#: SMRF: the slope is 0.3536 times the cloud's measured terrain steepness (``slope_steepness``: the
#: median slope of the DTM SMRF draws at the paper's slope 0.15; ISPRS 0.045-0.35, so slopes
#: 0.016-0.123), with the plane refinement (12 neighbours) and the terrain-segment test, bounded so
#: that tiles give the untiled labels (segments linked within 256 m blocks, ground searched within
#: 16 m; fixed by design, not tuned: the widest segment taken on ISPRS spans 281 m, the farthest edge
#: point lies 7.6 m from its ground; blocks of 64-128 m cut samp61's embankments, in-sample 3.0-3.4 %).  Every
#: tuned setting is chosen leave-one-out by benchmarks/ground_loo.py --steepness (the slope factor,
#: terrain slope, gradient and link = edge: 2,058 grid cells, each setting's choice inside its
#: grid): each sample scored with the settings best on the other four gives a mean total error of
#: 3.08 % with the bounds, and the same run tiled (benchmarks/ground_loo.py --tiled, 256 m tiles:
#: every point as untiled); 3.30 % with the blocks shifted 128 m (--block-shift 128); 3.15 %
#: unbounded; 3.33 % with link and edge chosen apart on 2, 2.5, 3 spacings; 3.96 % with an absolute
#: slope on that grid, 3.71 % for the slope alone.  The values here
#: are the ones best on all five (2.94 % in-sample, bounded or not).  On the AHN tile in
#: ../shared/data/ahn: 0.72 % (0.81 % with the previous airborne SMRF, 0.88 % with session 17's
#: absolute slope 0.05 and the test); nothing was fitted on it, but it has been looked at once for
#: each design since session 17 (four designs, this one included) and used to choose between them.
AIRBORNE_PARAMS = {
    "csf": CSFParams(slope_scalar=1.0),
    "smrf": SMRFParams(slope_steepness=0.3536, refine_neighbours=12, terrain_slope=0.4, terrain_gradient=0.6,
                       terrain_link=4.0, terrain_edge=4.0, terrain_block=256.0, terrain_search=16.0),
}
#: The previous tiled fallback (sessions 17-18, when tiles could not run the terrain-segment test): slope
#: 0.125 with the plane refinement (12 neighbours), leave-one-out 3.71 % (benchmarks/ground_loo.py --tiled).
#: No run picks it now; benchmarks/scale_bench.py --smrf-preset airborne-tiled still measures it.
AIRBORNE_TILED_SMRF = SMRFParams(slope=0.125, refine_neighbours=12)
#: CSF for single VLP-16 street frames, chosen on simulated bicycle frames (curbside.simulate) and
#: synthetic street canyons: a 2 m cloth is enough for a road and 4-8x faster than 1 m.
STREET_FRAME_PARAMS = {
    "csf": CSFParams(cloth_resolution=2.0, class_threshold=0.3),
}
#: Named parameter sets (``curbside ground --preset NAME``).
PRESETS = {"airborne": AIRBORNE_PARAMS, "street-frame": STREET_FRAME_PARAMS}
