"""Numba kernels of the tile engine, in a module of their own so that importing the engine (which
every command's ``--help`` does, for the pipeline stages' options) does not import numba: the
engine's modules import these inside the functions that run them.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def scale_and_shift(raw, scale, offset, shift, out):
    """``out = raw * scale + offset`` (float64: the coordinates ``curbside.io.las.record_to_cloud`` computes, the
    same two roundings, no fused multiply-add), then ``raw += shift`` in place; False, with ``raw``
    partly moved, when a moved value would leave int32 (the caller then drops the records).  One
    pass instead of numpy's four.

    Parameters
    ----------
    raw : (n,) int32 array
        One axis of the records (X, Y or Z), moved in place.
    scale, offset : float
        The file's scale and offset of that axis.
    shift : int
        Whole scale steps the records move by (0: not moved).
    out : (n,) float64 array
        Receives the coordinates.

    Returns
    -------
    bool
    """
    lo, hi = -2 ** 31, 2 ** 31 - 1
    for i in range(raw.shape[0]):
        v = raw[i]
        out[i] = v * scale + offset
        if shift != 0:
            moved = np.int64(v) + shift
            if moved < lo or moved > hi:
                return False
            raw[i] = moved
    return True


@njit(cache=True)
def ring_lowest(fu, fv, z, edge_cells):
    """Per point (u, v in cells): kept if within ``edge_cells`` of a cell line, or the lowest of the
    other points of its cell (the first of equals); cells counted on a dense grid over the points'
    bounds, or by one sort where that grid would be much larger than the points.

    Parameters
    ----------
    fu, fv : (n,) float arrays
        The points' plan position in cells.
    z : (n,) float array
        Their heights.
    edge_cells : float
        Points this close to a cell line (in cells) are all kept.

    Returns
    -------
    (n,) bool array
    """
    n = fu.shape[0]
    keep = np.zeros(n, dtype=np.bool_)
    if n == 0:
        return keep
    cu = np.floor(fu)
    cv = np.floor(fv)
    u0, u1, v0, v1 = cu.min(), cu.max(), cv.min(), cv.max()
    width, height = int(u1 - u0) + 1, int(v1 - v0) + 1
    if width * height <= 4 * n + 1024:
        best = np.full(width * height, -1, dtype=np.int64)
        for k in range(n):
            du, dv = fu[k] - cu[k], fv[k] - cv[k]
            if du < edge_cells or du > 1 - edge_cells or dv < edge_cells or dv > 1 - edge_cells:
                keep[k] = True
                continue
            c = int(cv[k] - v0) * width + int(cu[k] - u0)
            b = best[c]
            if b < 0 or z[k] < z[b]:
                best[c] = k
        for c in range(best.shape[0]):
            if best[c] >= 0:
                keep[best[c]] = True
        return keep
    key = (cv - v0) * (u1 - u0 + 1) + (cu - u0)
    order = np.argsort(key, kind="mergesort")
    start = 0
    while start < n:
        stop = start
        lowest = -1
        while stop < n and key[order[stop]] == key[order[start]]:
            k = order[stop]
            du, dv = fu[k] - cu[k], fv[k] - cv[k]
            if du < edge_cells or du > 1 - edge_cells or dv < edge_cells or dv > 1 - edge_cells:
                keep[k] = True
            elif lowest < 0 or z[k] < z[lowest] or (z[k] == z[lowest] and k < lowest):
                lowest = k
            stop += 1
        if lowest >= 0:
            keep[lowest] = True
        start = stop
    return keep
