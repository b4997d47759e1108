"""Local-plane ground filter (the ground segmentation of the smartphone paper, seed 002: "the road
surface is then separated from the elevation data ... using a locally fitted plane").

The cloud is cut into square cells of ``cell_size``; in each cell RANSAC (``iterations`` random
triples, seeded) looks for the plane with most points within ``distance_threshold`` among the
planes that are (a) no steeper than ``max_slope_deg`` and (b) pass within ``max_height_above_low``
of the cell's low points, so a car roof or a wall cannot win over the road.  The winner is
refitted to its inliers by least squares; the inliers are ground.  Cells too small for a plane
(fewer than ``min_points``) take their neighbours' plane.
"""
from __future__ import annotations

import math
import time

import numba
import numpy as np

from ..params import check_work
from .base import DTMGrid, GroundResult, coordinates, grid_index
from .params import PlaneParams  # noqa: F401 - its home is the light params module; re-exported here


@numba.njit(cache=True)
def _det3(a):
    """Determinant of a 3 x 3 matrix (cofactors; np.linalg in a kernel costs a LAPACK compile of many seconds)."""
    return (a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]) - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
            + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]))


@numba.njit(cache=True)
def _solve3(a, b, det):
    """x with a x = b for a 3 x 3 ``a`` of determinant ``det`` != 0 (Cramer's rule)."""
    out = np.empty(3)
    m = np.empty((3, 3))
    for c in range(3):
        for r in range(3):
            for q in range(3):
                m[r, q] = b[r] if q == c else a[r, q]
        out[c] = _det3(m) / det
    return out


@numba.njit(cache=True)
def _fit_cells(xyz, order, starts, seeds, iterations, threshold, min_nz, max_above, min_points, cx, cy):
    """Per cell: plane z = a x + b y + c (about the cell centre) and a fitted flag."""
    n_cells = starts.shape[0] - 1
    planes = np.zeros((n_cells, 3))
    fitted = np.zeros(n_cells, dtype=np.bool_)
    for cell in range(n_cells):
        s0 = starts[cell]
        s1 = starts[cell + 1]
        n = s1 - s0
        if n < min_points:
            continue
        idx = order[s0:s1]
        zs = np.sort(xyz[idx, 2])
        low = zs[int(0.05 * (n - 1))]
        ox = cx[cell]
        oy = cy[cell]
        state = np.uint64(seeds[cell]) | np.uint64(1)
        best = -1
        ba = 0.0
        bb = 0.0
        bc = 0.0
        pick = np.empty(3, dtype=np.int64)
        for _ in range(iterations):
            for t in range(3):  # xorshift64: a small, seedable generator inside the kernel
                state ^= state << np.uint64(13)
                state ^= state >> np.uint64(7)
                state ^= state << np.uint64(17)
                pick[t] = idx[int(state % np.uint64(n))]
            i1, i2, i3 = pick[0], pick[1], pick[2]
            ux = xyz[i2, 0] - xyz[i1, 0]
            uy = xyz[i2, 1] - xyz[i1, 1]
            uz = xyz[i2, 2] - xyz[i1, 2]
            vx = xyz[i3, 0] - xyz[i1, 0]
            vy = xyz[i3, 1] - xyz[i1, 1]
            vz = xyz[i3, 2] - xyz[i1, 2]
            nx = uy * vz - uz * vy
            ny = uz * vx - ux * vz
            nz = ux * vy - uy * vx
            norm = math.sqrt(nx * nx + ny * ny + nz * nz)
            if norm < 1e-12:
                continue
            if abs(nz) / norm < min_nz:
                continue
            a = -nx / nz
            b = -ny / nz
            c = xyz[i1, 2] - a * (xyz[i1, 0] - ox) - b * (xyz[i1, 1] - oy)
            if c - low > max_above:
                continue
            # Vertical distance scaled to the plane normal.
            scale = abs(nz) / norm
            count = 0
            for k in range(n):
                p = idx[k]
                d = (xyz[p, 2] - (a * (xyz[p, 0] - ox) + b * (xyz[p, 1] - oy) + c)) * scale
                if abs(d) <= threshold:
                    count += 1
            if count > best:
                best = count
                ba = a
                bb = b
                bc = c
        if best < 3:
            continue
        # Least-squares refit on the inliers.
        ata = np.zeros((3, 3))
        atb = np.zeros(3)
        scale = 1.0 / math.sqrt(ba * ba + bb * bb + 1.0)
        for k in range(n):
            p = idx[k]
            x = xyz[p, 0] - ox
            y = xyz[p, 1] - oy
            d = (xyz[p, 2] - (ba * x + bb * y + bc)) * scale
            if abs(d) <= threshold:
                row = (x, y, 1.0)
                for r in range(3):
                    atb[r] += row[r] * xyz[p, 2]
                    for q in range(3):
                        ata[r, q] += row[r] * row[q]
        det = _det3(ata)
        if abs(det) > 1e-9:
            sol = _solve3(ata, atb, det)
            if 1.0 / math.sqrt(sol[0] * sol[0] + sol[1] * sol[1] + 1.0) >= min_nz:
                ba, bb, bc = sol[0], sol[1], sol[2]
        planes[cell, 0] = ba
        planes[cell, 1] = bb
        planes[cell, 2] = bc
        fitted[cell] = True
    return planes, fitted


def local_plane(cloud, params: PlaneParams | None = None) -> GroundResult:
    """Classify ground as the inliers of RANSAC planes fitted per cell.

    Parameters
    ----------
    cloud : Cloud or (N, 3) array
        The points, in metres.
    params : PlaneParams, optional
        The filter's settings; None takes the paper's defaults.

    Returns
    -------
    GroundResult
        The ground mask, each cell's plane height at its centre as ``surface``, the parameters,
        timings and ``info["cells_fitted"]`` of ``info["cells"]``.
    """
    params = params or PlaneParams()
    xyz = coordinates(cloud, "local plane")
    t0 = time.perf_counter()
    c = params.cell_size
    # each triple is tested against every point of its cell: iterations x points steps in all
    check_work(float(params.iterations) * len(xyz), f"local plane: {params.iterations} RANSAC triples per cell over "
               f"{len(xyz)} points", "use fewer iterations (--plane-iterations) or tile the cloud")
    ix, iy, nx, ny, lo = grid_index(xyz, c, "local plane")
    cell = iy * nx + ix
    order = np.argsort(cell, kind="stable")
    starts = np.searchsorted(cell[order], np.arange(nx * ny + 1))
    seeds = np.random.default_rng(params.seed).integers(1, 2**63 - 1, size=nx * ny, dtype=np.int64)
    centres_x = lo[0] + c * (np.arange(nx * ny) % nx + 0.5)
    centres_y = lo[1] + c * (np.arange(nx * ny) // nx + 0.5)
    planes, fitted = _fit_cells(xyz, order, starts, seeds, int(params.iterations), float(params.distance_threshold),
                                float(np.cos(np.radians(params.max_slope_deg))), float(params.max_height_above_low),
                                int(params.min_points), centres_x, centres_y)
    if not fitted.any():
        mask = np.zeros(len(xyz), dtype=bool)
    else:
        if not fitted.all():
            # Cells without a plane borrow the nearest fitted cell's plane.
            from scipy import ndimage

            _, (nj, ni) = ndimage.distance_transform_edt(~fitted.reshape(ny, nx), return_indices=True)
            source = (nj * nx + ni).ravel()
            planes = planes[source]
            planes[:, 2] += (planes[:, 0] * (centres_x - centres_x[source])
                             + planes[:, 1] * (centres_y - centres_y[source]))
        a, b, c0 = planes[cell, 0], planes[cell, 1], planes[cell, 2]
        surface_z = a * (xyz[:, 0] - centres_x[cell]) + b * (xyz[:, 1] - centres_y[cell]) + c0
        distance = (xyz[:, 2] - surface_z) / np.sqrt(a * a + b * b + 1.0)
        mask = np.abs(distance) <= params.distance_threshold
    heights = np.where(fitted.any(), planes[:, 2], np.nan).reshape(ny, nx)
    surface = DTMGrid((float(lo[0] + 0.5 * c), float(lo[1] + 0.5 * c)), c, heights, crs=getattr(cloud, "crs", None))
    return GroundResult(mask, "plane", surface, params, {"ransac": time.perf_counter() - t0},
                        {"cells_fitted": int(fitted.sum()), "cells": int(nx * ny)})
