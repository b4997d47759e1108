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
    cut once, so a view costs one more pass of the network, not of the proposals."""

    views: int = field(default=4, metadata={"help": "test-time views averaged per proposal: 1 as is, 2 + mirrored, "
                                                    "4 + turned by pi (mirrored and not)", "range": (1, 4)})

    def __post_init__(self):
        _params.validate(self)
        if self.views not in (1, 2, 4):
            raise ParameterError(f"RefineInferenceParams.views = {self.views!r}: must be 1, 2 or 4")
