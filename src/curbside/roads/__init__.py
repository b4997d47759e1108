"""Road / sidewalk / curb split per frame and curb maps over a ride (Bhatia et al. 2025).

    from curbside.roads import RoadParams, split_frame
    result = split_frame(cloud, ground_mask)          # FrameSplit: classification, sides[...]
"""
from .split import FrameSplit, RoadParams, SideResult, split_frame

__all__ = ["RoadParams", "split_frame", "FrameSplit", "SideResult"]
