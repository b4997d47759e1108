"""Exact rotated IoU of upright boxes in the tracker's state order.

Tracker boxes are rows ``(x, y, z, theta, l, w, h)``: centre, heading about +z (radians,
0 = along +x), length along the heading, width, height (seed paper 003's state order). The
geometry is :mod:`curbside.detection.boxes` (exact Sutherland-Hodgman clipping, numba), whose
convention is ``x y z l w h yaw``; this module only reorders the columns.
"""
from __future__ import annotations

import numpy as np

# tracker order (x y z theta l w h) -> detection order (x y z l w h yaw)
_TO_DETECTION = [0, 1, 2, 4, 5, 6, 3]


def to_detection_boxes(boxes) -> np.ndarray:
    """(N, 7) tracker boxes as :mod:`curbside.detection.boxes` boxes."""
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 7)[:, _TO_DETECTION]


def bev_corners(boxes) -> np.ndarray:
    """(N, 4, 2) BEV corners, counter-clockwise."""
    from ..detection.boxes import bev_corners as corners

    return corners(to_detection_boxes(boxes))


def iou_bev(a, b) -> np.ndarray:
    """(N, M) exact bird's-eye-view IoU of rotated boxes."""
    from ..detection.boxes import iou_bev as iou

    return iou(to_detection_boxes(a), to_detection_boxes(b))


def iou_3d(a, b) -> np.ndarray:
    """(N, M) exact 3D IoU of upright rotated boxes (BEV intersection x height overlap over the union)."""
    from ..detection.boxes import iou_3d as iou

    return iou(to_detection_boxes(a), to_detection_boxes(b))
