"""The harmonisation stage's parameters, light to import: no numba, no kernels.

The CLI builds ``curbside harmonise`` and ``curbside dtm`` from these dataclasses alone, so
``curbside --help`` does not load numba; :mod:`.engine` and :mod:`.dtm` re-export them.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import params as _params
from ..errors import ParameterError


@dataclass(frozen=True)
class HarmoniseParams:
    """Voxel harmonisation (seed paper 002, section 3.6: a 0.025 m voxel grid)."""

    voxel_size: float = field(default=0.025, metadata={"help": "side of the common voxel grid, m", "range": (0.001, 10.0)})
    match_density: bool = field(default=False, metadata={
        "help": "thin the scan's kept points to the national average point spacing (one per cell of that size)"})
    density_cell: float = field(default=1.0, metadata={"help": "2-D cell for the density and spacing statistics (Table 3), m",
                                                       "range": (0.05, 100.0)})
    area_margin: float = field(default=2.0, metadata={
        "help": "national points this far beyond the scan's bounds take part in the vote, m", "range": (0.0, 1000.0),
        "strict_lower": False})
    chunk_points: int = field(default=2_000_000, metadata={"help": "points read and processed at once", "range": (1000, None)})

    def __post_init__(self):
        _params.validate(self)


@dataclass(frozen=True)
class DTMParams:
    """DTM from ground points (seed paper 002: 0.5 m grid)."""

    resolution: float = field(default=0.5, metadata={"help": "pixel size, m", "range": (0.01, 1000.0)})
    ground_classes: str = field(default="2,11,64,65,66", metadata={
        "help": "classes taken as ground, comma-separated (2 ground, 11 road, 64 sidewalk, 65 curb, 66 marking)"})
    min_points: int = field(default=8, metadata={
        "help": "a pixel with at least this many points is fitted on its own; fewer: with its 8 neighbours",
        "range": (1, 10_000)})
    max_gap: float = field(default=1.0, metadata={
        "help": "empty pixels up to this far from data are filled, m (0: none)", "range": (0.0, 1000.0), "strict_lower": False})
    nodata: float = field(default=-9999.0, metadata={"help": "value of pixels without a height"})
    sparse: str = field(default="tin", metadata={
        "help": "pixels too sparse for a plane and small gaps: tin (linear on the Delaunay of the pixel "
                "centroids) or mean (of the filled neighbours, pass by pass)"})

    def __post_init__(self):
        _params.validate(self)
        self.classes()
        if self.sparse not in ("tin", "mean"):
            raise ParameterError(f"--sparse {self.sparse!r}: use tin or mean")

    def classes(self) -> np.ndarray:
        """The ``ground_classes`` codes as uint8; ParameterError when the list is empty or not codes 0-255."""
        try:
            codes = [int(c) for c in str(self.ground_classes).split(",") if c.strip()]
        except ValueError:
            raise ParameterError(f"--ground-classes {self.ground_classes!r}: give class codes like 2,11,64") from None
        if not codes or any(c < 0 or c > 255 for c in codes):
            raise ParameterError(f"--ground-classes {self.ground_classes!r}: give class codes 0-255 like 2,11,64")
        return np.asarray(codes, dtype=np.uint8)
