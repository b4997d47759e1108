"""numba kernels of :mod:`curbside.detection.boxes`: convex polygon clipping for exact rotated IoU.

Sutherland-Hodgman clipping of one counter-clockwise rectangle by the four half-planes of the
other, area by the shoelace formula; a circumradius test skips pairs that cannot overlap.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def poly_area(px, py, n):
    """Area of the polygon of the first ``n`` vertices (``px``, ``py``), by the shoelace formula.

    Parameters
    ----------
    px, py : numpy.ndarray
        Vertex coordinates, in order round the polygon.
    n : int
        Vertices used.

    Returns
    -------
    float
        The area (absolute).
    """
    a = 0.0
    for i in range(n):
        j = (i + 1) % n
        a += px[i] * py[j] - px[j] * py[i]
    return 0.5 * abs(a)


@njit(cache=True)
def clip_area(ca, cb):
    """Area of the intersection of two convex counter-clockwise quads (4, 2).

    Parameters
    ----------
    ca, cb : numpy.ndarray
        (4, 2) corners of each quad, counter-clockwise.

    Returns
    -------
    float
        The intersection's area (Sutherland-Hodgman clipping of ``ca`` by each edge of ``cb``).
    """
    # up to 8 vertices after four clips; 16 leaves room
    px = np.empty(16)
    py = np.empty(16)
    qx = np.empty(16)
    qy = np.empty(16)
    n = 4
    for i in range(4):
        px[i] = ca[i, 0]
        py[i] = ca[i, 1]
    for e in range(4):
        ax, ay = cb[e, 0], cb[e, 1]
        bx, by = cb[(e + 1) % 4, 0], cb[(e + 1) % 4, 1]
        ex, ey = bx - ax, by - ay
        m = 0
        for i in range(n):
            j = (i + 1) % n
            si = ex * (py[i] - ay) - ey * (px[i] - ax)  # >= 0: inside (left of a ccw edge)
            sj = ex * (py[j] - ay) - ey * (px[j] - ax)
            if si >= 0:
                qx[m] = px[i]
                qy[m] = py[i]
                m += 1
            if (si >= 0) != (sj >= 0):
                t = si / (si - sj)
                qx[m] = px[i] + t * (px[j] - px[i])
                qy[m] = py[i] + t * (py[j] - py[i])
                m += 1
        n = m
        for i in range(n):
            px[i] = qx[i]
            py[i] = qy[i]
        if n < 3:
            return 0.0
    return poly_area(px, py, n)


@njit(cache=True)
def pairwise(ca, cb, za, zb, area_a, area_b, va, vb, rad_a, rad_b, xya, xyb, mode):
    """Pairwise overlaps of two sets of rotated boxes, as an (A, B) array.

    Pairs whose BEV centres lie further apart than the sum of their circumradii are skipped (left 0).

    Parameters
    ----------
    ca, cb : numpy.ndarray
        (A, 4, 2) and (B, 4, 2) counter-clockwise BEV corners.
    za, zb : numpy.ndarray
        (A, 2) and (B, 2) z intervals (bottom, top).
    area_a, area_b : numpy.ndarray
        (A,) and (B,) BEV areas.
    va, vb : numpy.ndarray
        (A,) and (B,) volumes.
    rad_a, rad_b : numpy.ndarray
        (A,) and (B,) BEV circumradii.
    xya, xyb : numpy.ndarray
        (A, 2) and (B, 2) BEV centres.
    mode : int
        0: BEV IoU, 1: 3D IoU, 2: BEV intersection area, 3: 3D intersection volume.

    Returns
    -------
    numpy.ndarray
        (A, B) float64 of the quantity ``mode`` names.
    """
    na, nb = ca.shape[0], cb.shape[0]
    out = np.zeros((na, nb))
    for i in range(na):
        for j in range(nb):
            dx = xya[i, 0] - xyb[j, 0]
            dy = xya[i, 1] - xyb[j, 1]
            r = rad_a[i] + rad_b[j]
            if dx * dx + dy * dy >= r * r:
                continue
            dz = min(za[i, 1], zb[j, 1]) - max(za[i, 0], zb[j, 0])
            if mode % 2 == 1 and dz <= 0:
                continue
            area = clip_area(ca[i], cb[j])
            if area <= 0:
                continue
            if mode == 2:
                out[i, j] = area
            elif mode == 0:
                out[i, j] = area / (area_a[i] + area_b[j] - area)
            else:
                inter = area * dz
                if mode == 3:
                    out[i, j] = inter
                else:
                    out[i, j] = inter / (va[i] + vb[j] - inter)
    return out
