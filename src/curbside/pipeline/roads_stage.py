"""``roads.split``: the road / sidewalk / curb split of one street frame as a pipeline stage.

The stage runs what ``curbside roads FRAME OUT`` runs (:func:`curbside.roads.split.split_frame`
after the frame's ground filter, :func:`curbside.roads.frame_ground.ground_function`) and labels
every point of the frame with the split's classes, so a pipeline can chain it after a ground
stage (``"ground": "column"`` reads the classes the previous stage wrote)::

    ["frame.laz", {"type": "ground.csf"}, {"type": "roads.split", "ground": "column"}, "split.laz"]

Its buffer is 0, but only because its tile is the whole frame: the split reads a frame around
its sensor at (0, 0, 0) (the road axis through the sensor, lateral scans out from it), so a cut
frame is not a smaller frame.  The stage therefore declares ``whole_input``: the run must hold one
input file in one tile (:func:`curbside.pipeline.run.plan_run` refuses anything else in one line).
A folder of frames is a ride: each frame lies in its own sensor frame, so to the tile engine the
frames all overlap; ``curbside roads FOLDER OUT`` runs those (one frame per job, its own pool).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError

GROUND_FILTERS = ("csf", "smrf", "column")  # as ``curbside roads --ground``


def _split_params():
    from ..roads.params import SplitParams

    return SplitParams()


def _branch_params():
    from ..roads.params import BranchParams

    return BranchParams()


@dataclass(frozen=True)
class RoadSplitStage:
    """The road split of one whole frame (picklable: parameters only)."""

    split: object = field(default_factory=_split_params)    # curbside.roads.params.SplitParams
    branch: object = field(default_factory=_branch_params)  # curbside.roads.params.BranchParams
    ground: str = "csf"

    name = "roads.split"
    whole_input = True  # the tile must be the whole frame (see the module docstring)

    def __post_init__(self):
        if self.ground not in GROUND_FILTERS:
            raise ParameterError(f"stage roads.split: ground = {self.ground!r}; use one of {', '.join(GROUND_FILTERS)}")

    def required_buffer(self) -> float:
        """0 m: the stage's tile is the whole frame, so nothing lies beyond it."""
        return 0.0

    def reach_reason(self) -> str:
        """The stage's reach in words: the whole frame around its sensor."""
        return "the whole frame around its sensor at (0, 0, 0), read as one tile"

    def grid_align(self) -> float:
        """0: the split lays its strips along the frame's own road axis, not on a grid of the run."""
        return 0.0

    def check_catalog(self, catalog) -> None:
        """Refuse, from the headers alone, an input whose bounds do not hold its sensor at (0, 0): not a
        frame (a georeferenced tile), which the split's own measure would refuse only once it was read."""
        from ..datakind import DataKindError

        x0, y0, x1, y1 = catalog.bounds
        if not (x0 <= 0.0 <= x1 and y0 <= 0.0 <= y1):
            raise DataKindError(f"{catalog.files[0].path}: roads.split splits a frame around its sensor at (0, 0, 0), "
                                f"and this file spans x {x0:.1f} .. {x1:.1f}, y {y0:.1f} .. {y1:.1f} m, away from it: "
                                "not a sensor-frame scan (for an airborne or georeferenced tile use curbside ground)")

    def label(self, cloud, origin) -> np.ndarray:
        """The split's class of every point of the frame ``cloud`` (``origin`` is unused: no run grid).

        A cloud that is not a frame from a sensor at the origin is refused (DataKindError), as by
        ``curbside roads``."""
        from ..datakind import require
        from ..roads.frame_ground import ground_function
        from ..roads.split import split_frame

        require(cloud, expects="street_frame", command="roads.split", option=None)
        mask = ground_function(self.ground)(cloud)
        return np.asarray(split_frame(cloud, mask, self.split, branch=self.branch).classification, np.uint8)

    def describe(self) -> dict:
        """The stage's name, its split and side-road parameters, its ground filter and its buffer."""
        params = {**dataclasses.asdict(self.split), **dataclasses.asdict(self.branch), "ground": self.ground}
        return {"stage": self.name, "params": params, "buffer_m": 0.0}


def make_road_split_stage(options: dict) -> RoadSplitStage:
    """The stage from a pipeline's options: fields of SplitParams and BranchParams, and ``ground``;
    ParameterError naming an unknown option."""
    from ..roads.params import BranchParams, SplitParams

    split_names = {f.name for f in dataclasses.fields(SplitParams)}
    branch_names = {f.name for f in dataclasses.fields(BranchParams)}
    unknown = sorted(set(options) - split_names - branch_names - {"ground"})
    if unknown:
        known = ", ".join(sorted(split_names | branch_names | {"ground"}))
        raise ParameterError(f"stage roads.split has no option {unknown[0]!r}; its options are {known}")
    split = SplitParams(**{k: v for k, v in options.items() if k in split_names})
    branch = BranchParams(**{k: v for k, v in options.items() if k in branch_names})
    return RoadSplitStage(split, branch, str(options.get("ground", "csf")))
