"""Exact rotated IoU of upright boxes in the tracker's frame (bird's-eye view and 3D).

Boxes are rows ``(x, y, z, theta, l, w, h)``: centre, heading about +z (radians, 0 = along +x),
length along the heading, width, height; the tracker's state order (seed paper 003).

The BEV intersection is Sutherland-Hodgman clipping of one rectangle by the other (both convex,
so the clipped polygon is exact); a small numba kernel, because the pairs are few but per-pair
polygon work is branchy and does not vectorise in numpy.
"""
from __future__ import annotations

import numpy as np

_KERNEL = None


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


def _kernel():
    global _KERNEL
    if _KERNEL is None:
        import numba

        @numba.njit(cache=True)
        def clip_area(p, q):  # pragma: no cover - compiled
            # clip polygon p (4, 2) by convex polygon q (4, 2), both counter-clockwise
            poly = np.empty((16, 2))
            out = np.empty((16, 2))
            n = 4
            for i in range(4):
                poly[i, 0] = p[i, 0]
                poly[i, 1] = p[i, 1]
            for e in range(4):
                ax, ay = q[e, 0], q[e, 1]
                bx, by = q[(e + 1) % 4, 0], q[(e + 1) % 4, 1]
                m = 0
                for i in range(n):
                    cx, cy = poly[i, 0], poly[i, 1]
                    dx, dy = poly[(i + 1) % n, 0], poly[(i + 1) % n, 1]
                    sc = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
                    sd = (bx - ax) * (dy - ay) - (by - ay) * (dx - ax)
                    if sc >= 0:
                        out[m, 0] = cx
                        out[m, 1] = cy
                        m += 1
                    if (sc >= 0) != (sd >= 0):
                        t = sc / (sc - sd)
                        out[m, 0] = cx + t * (dx - cx)
                        out[m, 1] = cy + t * (dy - cy)
                        m += 1
                n = m
                for i in range(n):
                    poly[i, 0] = out[i, 0]
                    poly[i, 1] = out[i, 1]
                if n == 0:
                    return 0.0
            area = 0.0
            for i in range(n):
                j = (i + 1) % n
                area += poly[i, 0] * poly[j, 1] - poly[j, 0] * poly[i, 1]
            return abs(area) / 2.0

        @numba.njit(cache=True)
        def pairwise(ca, cb, ra, rb):  # pragma: no cover - compiled
            out = np.zeros((ca.shape[0], cb.shape[0]))
            for i in range(ca.shape[0]):
                for j in range(cb.shape[0]):
                    # bounding circles apart: no overlap, skip the clipping
                    dx = ca[i, :, 0].mean() - cb[j, :, 0].mean()
                    dy = ca[i, :, 1].mean() - cb[j, :, 1].mean()
                    if dx * dx + dy * dy > (ra[i] + rb[j]) ** 2:
                        continue
                    out[i, j] = clip_area(ca[i], cb[j])
            return out

        _KERNEL = pairwise
    return _KERNEL


def intersection_bev(a, b) -> np.ndarray:
    """(N, M) area of the BEV intersection of boxes ``a`` (N, 7) and ``b`` (M, 7), m^2."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 7)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 7)
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    ra = np.hypot(a[:, 4], a[:, 5]) / 2
    rb = np.hypot(b[:, 4], b[:, 5]) / 2
    return _kernel()(bev_corners(a), bev_corners(b), ra, rb)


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
