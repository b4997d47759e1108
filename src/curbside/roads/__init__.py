"""Road / sidewalk / curb split per frame and curb maps over a ride (Bhatia et al. 2025).

    from curbside.roads import SplitParams, split_frame
    result = split_frame(cloud, ground_mask)          # FrameSplit: classification, sides[...]

The parameters (:mod:`curbside.roads.params`) import light, without numba; the split's names are
loaded from :mod:`curbside.roads.split` when first used, so ``import curbside.roads.params`` (the
CLI's start-up) does not compile or load the kernels.
"""
from .params import BranchParams, FusionParams, RoadParams, SplitParams

_FROM_SPLIT = ("split_frame", "FrameSplit", "SideResult")

__all__ = ["SplitParams", "BranchParams", "FusionParams", "RoadParams", *_FROM_SPLIT]


def __getattr__(name: str):
    # PEP 562: the split (numba kernels) is imported on first use of one of its names.
    if name in _FROM_SPLIT:
        from . import split

        return getattr(split, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
