"""Clean stage of the smartphone workflow (seed paper 002, section 3.4): outliers and the road surface.

    >>> keep = remove_outliers(cloud)                  # boolean keep-mask; nothing is dropped here
    >>> road = road_surface(cloud)                     # boolean mask of carriageway points
    >>> clean = cloud.subset(keep & road)              # the caller decides what to drop

* :func:`remove_outliers`: statistical (mean distance to the k nearest neighbours against the
  cloud-wide mean + ``std_ratio`` sigma) and radius (fewest neighbours within a radius) filters,
  on a scipy cKDTree, vectorised;
* :func:`road_surface`: locally fitted RANSAC planes ("the road surface is then separated ... using
  a locally fitted plane"), in cells of plan position and, where the cloud has ``gps_time``, of
  time, so passes that the IMU drift set at different heights are fitted apart; raised surfaces
  beside the road (sidewalks, islands, curb tops) are left out, so the marking search stays on the
  carriageway.
"""
from .outliers import OutlierParams, remove_outliers
from .surface import RoadSurfaceParams, road_surface

__all__ = ["OutlierParams", "RoadSurfaceParams", "remove_outliers", "road_surface"]
