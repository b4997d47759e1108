"""Inference settings of the ``pointrcnn`` detector (:mod:`.learned.pointrcnn`), apart from the learned
package so that the command line declares its options without importing numba or torch (as
:mod:`curbside.evaluation.detection_params` does for the evaluation)."""
from __future__ import annotations

from dataclasses import dataclass, field

from .. import params as _params
from ..errors import ParameterError


#: the test-time views of a proposal's crop, in order: (turned by pi, mirrored across its x axis)
VIEWS = ((False, False), (False, True), (True, False), (True, True))


@dataclass(frozen=True)
class RefineInferenceParams:
    """How ``pointrcnn`` refines at inference (not stored with the weights: any weights take any value).

    ``views`` > 1 is test-time augmentation: each proposal's crop is also refined mirrored across the
    proposal's x axis (2), and turned by pi with and without the mirror (4), which are the same box
    seen otherwise; the residuals are turned back and averaged with the confidence logits. The crop is
    cut once, so a view costs one more pass of the network, not of the proposals.

    ``ped_footprint`` < 1 shrinks the refined pedestrians' footprint. From one to five hits a walker's
    size cannot be told, and the network regresses the common 0.45 m; the simulated walkers are
    0.35-0.47 m, and a box 6 % smaller reaches IoU 0.55 with more of the narrow ones (validation,
    matched pedestrians narrower than 0.42 m: 71 % -> 81 %) for fewer of the others (85 % -> 83 %).

    Validation (seed % 5 == 1, 228 frames; the packaged weights), AP11 car / pedestrian:
    views 1: 70.59 / 61.61; views 2: 71.50 / 62.75; views 4: 71.55 / 63.19; views 4 and footprint 0.94:
    71.55 / 65.14 (R40 68.58 / 59.91 -> 71.20 / 64.54). 0.94 was the best of 0.91-1.0 on each half of
    those frames (seeds // 5 odd or even: +3.2 and +1.0 pedestrian AP11 against 1.0)."""

    views: int = field(default=4, metadata={"help": "test-time views averaged per proposal: 1 as is, 2 + mirrored, "
                                                    "4 + turned by pi (mirrored and not)", "range": (1, 4)})
    ped_footprint: float = field(default=0.94, metadata={
        "help": "a refined pedestrian's length and width are multiplied by this (1: as regressed)",
        "range": (0.5, 1.5)})

    def __post_init__(self):
        _params.validate(self)
        if self.views not in (1, 2, 4):
            raise ParameterError(f"RefineInferenceParams.views = {self.views!r}: must be 1, 2 or 4")
