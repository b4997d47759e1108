"""Exact rotated IoU of upright boxes in the tracker's frame (bird's-eye view and 3D).

Boxes are rows ``(x, y, z, theta, l, w, h)``: centre, heading about +z (radians, 0 = along +x),
length along the heading, width, height; the tracker's state order (seed paper 003).

The BEV intersection is Sutherland-Hodgman clipping of one rectangle by the other (both convex,
so the clipped polygon is exact); a small numba kernel, because the pairs are few but per-pair
polygon work is branchy and does not vectorise in numpy.
"""
from __future__ import annotations

import numpy as np

def bev_corners(boxes) -> np.ndarray:
    """(N, 4, 2) BEV corners, counter-clockwise."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    c, s = np.cos(b[:, 3]), np.sin(b[:, 3])
    hl, hw = b[:, 4] / 2, b[:, 5] / 2
    local = np.array([[1, -1], [1, 1], [-1, 1], [-1, -1]], dtype=np.float64)
    dx = local[None, :, 0] * hl[:, None]
    dy = local[None, :, 1] * hw[:, None]
    x = b[:, None, 0] + c[:, None] * dx - s[:, None] * dy
    y = b[:, None, 1] + s[:, None] * dx + c[:, None] * dy
    return np.stack([x, y], axis=-1)


def intersection_bev(a, b) -> np.ndarray:
    """(N, M) area of the BEV intersection of boxes ``a`` (N, 7) and ``b`` (M, 7), m^2."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 7)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 7)
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    ra = np.hypot(a[:, 4], a[:, 5]) / 2
    rb = np.hypot(b[:, 4], b[:, 5]) / 2
    from .kernels import kernel

    return kernel("bev_intersections")(bev_corners(a), bev_corners(b), ra, rb)


def iou_bev(a, b) -> np.ndarray:
    """(N, M) exact bird's-eye-view IoU of rotated boxes."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 7)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 7)
    inter = intersection_bev(a, b)
    union = (a[:, 4] * a[:, 5])[:, None] + (b[:, 4] * b[:, 5])[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def iou_3d(a, b) -> np.ndarray:
    """(N, M) exact 3D IoU of upright rotated boxes (BEV intersection x height overlap over the union)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 7)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 7)
    inter = intersection_bev(a, b)
    top = np.minimum(a[:, None, 2] + a[:, None, 6] / 2, b[None, :, 2] + b[None, :, 6] / 2)
    bottom = np.maximum(a[:, None, 2] - a[:, None, 6] / 2, b[None, :, 2] - b[None, :, 6] / 2)
    vol_i = inter * np.clip(top - bottom, 0, None)
    vol_a = a[:, 4] * a[:, 5] * a[:, 6]
    vol_b = b[:, 4] * b[:, 5] * b[:, 6]
    union = vol_a[:, None] + vol_b[None, :] - vol_i
    return np.where(union > 0, vol_i / np.maximum(union, 1e-12), 0.0)
