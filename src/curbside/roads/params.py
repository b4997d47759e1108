"""Parameters of the road split, the junction (side-road) search and the ride's curb fusion.

A light module: it imports only the standard library and :mod:`curbside.params`, so the CLI can
build its options from these declarations without importing numpy-heavy code or numba.

    from curbside.roads.params import SplitParams, BranchParams, FusionParams
    split_frame(cloud, ground, SplitParams(strip_width=0.2), branch=BranchParams(branch_step_deg=0))

Lengths are in metres, angles carry ``_deg`` in their names.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field

from ..errors import ParameterError
from ..params import add_arguments as _add_arguments
from ..params import check_memory, from_args as _from_args, validate

# Degrees between side-road candidate axes, at the finest: each candidate axis may cost a split,
# so 0.01 degrees would be 18,000 of them a frame.
MIN_BRANCH_STEP_DEG = 2.0
# Memory per strip-by-segment cell and side: a few dozen float64 / int64 per-cell arrays (heights,
# counts, bands, labels, the surface fit's grids) with their temporaries.
BYTES_PER_CELL = 400


@dataclass(frozen=True)
class SplitParams:
    """Road / sidewalk split of one frame (Bhatia et al. 2025, ISPRS Archives XLVIII-G-2025, section 4.2).

    The paper gives the method but not its numbers; the defaults below are those that resolve a
    10-20 cm curb with a VLP-16 at 1-2 m height.
    """

    strip_width: float = field(default=0.25, metadata={"help": "strip width Δs across the road, m", "range": (0.01, 2.0)})
    angle_threshold_deg: float = field(default=15.0, metadata={"help": "normal angle between adjacent strips that marks a transition, degrees", "range": (0, 90)})
    min_step: float = field(default=0.05, metadata={"help": "height rise above the road that marks a sidewalk, m", "range": (0, 1.0)})
    max_curb_height: float = field(default=0.40, metadata={"help": "a rise above this is an obstacle or wall, not a curb, m", "range": (0, 2.0)})
    persist_strips: int = field(default=3, metadata={"help": "strips a new level must persist over (rejects cones, pedestrians)", "range": (1, 20)})
    roughness_threshold: float = field(default=0.025, metadata={"help": "height spread of a strip above which it is rough terrain, m", "range": (0, 1.0)})
    segment_length: float = field(default=4.0, metadata={"help": "length of the road segments the strips are cut into, m", "range": (0.1, 50.0)})
    max_lateral: float = field(default=20.0, metadata={"help": "lateral extent analysed on each side, m", "range": (0, 100.0)})
    max_along: float = field(default=50.0, metadata={"help": "extent analysed along the road, each way, m", "range": (0, 500.0)})
    frame_window: float = field(default=12.0, metadata={"help": "along-road window that decides a frame's sidewalk presence, m", "range": (0, 100.0)})
    min_strip_points: int = field(default=4, metadata={"help": "points a cell needs to count", "range": (1, 10000)})
    outlier_k: float = field(default=3.0, metadata={"help": "inlier band in robust standard deviations", "range": (0, 20.0)})
    min_band: float = field(default=0.03, metadata={"help": "narrowest inlier band around a cell's median height, m", "range": (0, 1.0)})
    max_outlier_fraction: float = field(default=0.4, metadata={"help": "cells with more outliers than this are skipped", "range": (0, 1.0)})
    seed_band: float = field(default=1.5, metadata={"help": "half-width around the axis assumed to be road for the surface fit, m", "range": (0, 20.0)})
    max_cross_slope: float = field(default=0.06, metadata={"help": "steepest cross slope followed as the same surface", "range": (0, 1.0)})
    curb_face_tolerance: float = field(default=0.15, metadata={"help": "lateral half-width of the curb face band, m", "range": (0, 1.0)})
    obstacle_height: float = field(default=0.25, metadata={"help": "ground points this far above their surface are left unlabelled, m", "range": (0, 5.0)})
    road_intensity_ratio: float = field(default=2.0, metadata={"help": "a strip this many times brighter than the road's asphalt (lower-quartile intensity) is not road; 0 = ignore intensity", "range": (0, 100.0), "strict_lower": False})
    material_change: float = field(default=0.25, metadata={"help": "relative change of intensity that ends a sidewalk (paving to grass at the same height); 0 = ignore. Above the 8-bit step of a dark surface (1/255 of 0.13 is 3 percent)", "range": (0, 10.0), "strict_lower": False})
    grass_contrast: float = field(default=0.3, metadata={"help": "a sidewalk cell or point this much brighter (relative) than the frame's paving (the cells just behind its curbs) is other ground (grass); 0 = ignore", "range": (0, 10.0), "strict_lower": False})
    open_road: float = field(default=12.0, metadata={"help": "a side whose road runs this far without an edge has no sidewalk; short of it with no edge seen, presence is unknown, m", "range": (0, 100.0)})
    min_points: int = field(default=50, metadata={"help": "ground points a frame needs to be split", "range": (1, None)})

    def __post_init__(self):
        validate(self)
        self._check_budget()

    def _check_budget(self) -> None:
        """Refuse a strip-by-segment grid that would not fit in memory (a 1 um strip), before a frame is read."""
        strips = math.ceil(self.max_lateral / self.strip_width)
        segments = math.ceil(2 * self.max_along / self.segment_length)
        cells = 2 * strips * segments
        check_memory(BYTES_PER_CELL * cells, f"the road split: {strips} strips (--strip-width {self.strip_width:g}) x "
                     f"{segments} segments (--segment-length {self.segment_length:g}) a side",
                     "use wider strips, longer segments or a smaller --max-lateral / --max-along")


@dataclass(frozen=True)
class BranchParams:
    """Side roads of a junction, searched when no road axis is given."""

    branch_step_deg: float = field(default=10.0, metadata={"help": "without a given axis, angle between the candidate axes tried for side roads of a junction, degrees; 0 = one PCA axis (the paper)", "range": (0, 90.0), "strict_lower": False})
    branch_reach: float = field(default=20.0, metadata={"help": "distance from the sensor a candidate axis must stay on road over to count as a side road, m", "range": (0, 200.0)})
    branch_leftover: float = field(default=0.1, metadata={"help": "side roads are searched when more than this fraction of the ground is left as other ground by the main axis", "range": (0, 1.0), "strict_lower": False})

    def __post_init__(self):
        validate(self)
        if 0 < self.branch_step_deg < MIN_BRANCH_STEP_DEG:
            raise ParameterError(f"BranchParams.branch_step_deg = {self.branch_step_deg!r} is out of range: must be 0 "
                                 f"(off) or >= {MIN_BRANCH_STEP_DEG:g} degrees")


@dataclass(frozen=True)
class FusionParams:
    """Curb fusion over a ride with poses."""

    curb_smoothing: float = field(default=1.0, metadata={"help": "with poses, half-length of ride over which each frame's fused curb offset is a running median (removes one-frame hooks), m; 0 = none", "range": (0, 50.0), "strict_lower": False})

    def __post_init__(self):
        validate(self)


@dataclass(frozen=True)
class RoadParams:
    """The three parameter sets of ``curbside roads`` together (what the CLI builds and the ride takes)."""

    split: SplitParams = field(default_factory=SplitParams)
    branch: BranchParams = field(default_factory=BranchParams)
    fusion: FusionParams = field(default_factory=FusionParams)


PARTS = (SplitParams, BranchParams, FusionParams)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add one option per field of :class:`SplitParams`, :class:`BranchParams` and :class:`FusionParams`.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The parser.
    """
    for cls in PARTS:
        _add_arguments(parser, cls)


def from_args(args: argparse.Namespace) -> RoadParams:
    """:class:`RoadParams` from arguments parsed with :func:`add_arguments` (validated; a bad value names its option).

    Parameters
    ----------
    args : argparse.Namespace
        Parsed arguments.

    Returns
    -------
    RoadParams
    """
    split, branch, fusion = (_from_args(cls, args) for cls in PARTS)
    return RoadParams(split=split, branch=branch, fusion=fusion)
