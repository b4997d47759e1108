"""The detection evaluation's parameters, in a light module: ``curbside evaluate detection --help``
builds its options from them without loading the box geometry's numba kernels."""
from __future__ import annotations

from dataclasses import dataclass, field

from .. import params as _params


@dataclass(frozen=True)
class DetectionEvalParams:
    """What is scored: the region around the sensor and the fewest points a truth box must hold."""

    max_range: float = field(default=50.0, metadata={
        "help": "score boxes whose centre lies within this horizontal distance of the sensor, m (50 m at 50 m "
                "altitude: 45 degrees off nadir); 0 scores the whole frame", "range": (0.0, None), "strict_lower": False})
    min_points: int = field(default=1, metadata={
        "help": "a truth box with fewer points is ignored (DontCare), as Waymo's levels do", "range": (0, None),
        "strict_lower": False})

    def __post_init__(self):
        _params.validate(self)
