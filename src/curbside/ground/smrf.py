"""Simple Morphological Filter, SMRF (Pingel, Clarke and McBride 2013, "An improved simple
morphological filter for the terrain classification of airborne LIDAR data", ISPRS Journal of
Photogrammetry and Remote Sensing 77, 21-30): the strongest of curbside's filters on airborne tiles.

1. A minimum-elevation surface on a grid of ``cell`` metres; empty cells are filled by
   interpolation.  Low outliers (cells far below all their neighbours) are dropped first.
2. Progressive opening with disks of radius 1 .. ``window`` m: a cell whose height drops by more
   than ``slope * radius`` under an opening is an object cell.
3. The ground cells are interpolated into a provisional DTM.
4. A point is ground when it lies within ``threshold + scalar * local slope of the DTM`` of it.
5. curbside's extension (``refine_neighbours`` > 0, off by default, on in the airborne preset): a
   ground point that stands more than the same ``threshold + scalar * slope`` above the plane
   through its ``refine_neighbours`` nearest ground neighbours (in plan, itself left out) is
   dropped.  The grid DTM is coarse on slopes, so step 4's slope allowance lets low vegetation on a
   hillside through; the points' own plane does not.  On the ISPRS samples (slope chosen
   leave-one-out, benchmarks/ground_loo.py) mean total error 3.99 % -> 3.71 %.

Defaults are the paper's recommended single parameter set (as in PDAL's ``filters.smrf``).
"""
from __future__ import annotations

import time

import numba
import numpy as np

from ..errors import DataError, ParameterError
from ..params import check_work
from .base import DTMGrid, GroundResult, coordinates, grid_index
from .params import SMRFParams  # noqa: F401 - its home is the light params module; re-exported here


def _disk(radius_cells: int) -> np.ndarray:
    r = np.arange(-radius_cells, radius_cells + 1)
    return (r[:, None] ** 2 + r[None, :] ** 2) <= radius_cells ** 2


def _disk_filter(grid: np.ndarray, radius_cells: int, reduce) -> np.ndarray:
    """Grey erosion (``reduce=np.minimum``) or dilation (``np.maximum``) with a disk, exactly.

    The disk is the union of its rows; row ``a`` spans ``+-b(a)`` cells.  Horizontal extrema of
    half-width b >= 2 come from half-width b-1 by one shifted ``reduce`` (window [x-b, x+b]
    is [x-1-(b-1), x-1+(b-1)] U [x+1-(b-1), x+1+(b-1)]), so the cost is O(radius) array passes
    instead of O(radius^2) per cell.  Edges repeat the border value (mode "nearest").
    """
    r = radius_cells
    ny, nx = grid.shape
    padded = np.pad(grid, r, mode="edge")
    half_width = [int(np.floor(np.sqrt(r * r - a * a) + 1e-9)) for a in range(r + 1)]
    out = None
    h = padded
    for b in range(r + 1):
        if b == 1:
            h = reduce(reduce(h[:, :-2], h[:, 1:-1]), h[:, 2:])
        elif b > 1:
            h = reduce(h[:, :-2], h[:, 2:])
        for a in range(r + 1):
            if half_width[a] != b:
                continue
            for shift in {a, -a}:
                part = h[r + shift:r + shift + ny, r - b:r - b + nx]
                out = part.copy() if out is None else reduce(out, part, out=out)
    return out


def _disk_opening(grid: np.ndarray, radius_cells: int) -> np.ndarray:
    """Grey opening (erosion then dilation) with a disk of ``radius_cells``."""
    return _disk_filter(_disk_filter(grid, radius_cells, np.minimum), radius_cells, np.maximum)


@numba.njit(cache=True)
def _relax(grid, known, sweeps):
    """Gauss-Seidel sweeps of Laplace's equation over the unknown cells (a membrane over holes)."""
    ny, nx = grid.shape
    for _ in range(sweeps):
        for j in range(ny):
            for i in range(nx):
                if known[j, i]:
                    continue
                total = 0.0
                count = 0
                if i > 0:
                    total += grid[j, i - 1]
                    count += 1
                if i < nx - 1:
                    total += grid[j, i + 1]
                    count += 1
                if j > 0:
                    total += grid[j - 1, i]
                    count += 1
                if j < ny - 1:
                    total += grid[j + 1, i]
                    count += 1
                grid[j, i] = total / count


def _fill(grid: np.ndarray, known: np.ndarray, sweeps: int = 8) -> np.ndarray:
    """Fill unknown cells with a harmonic (Laplace) surface through the known ones, coarse to
    fine: the unknown cells start from a half-resolution fill, then relax.  Pingel et al. fill
    with the same membrane (inpainting); Delaunay on a regular grid is degenerate and slow."""
    if known.all():
        return grid.copy()
    if not known.any():
        raise DataError("SMRF: no grid cell has a point")
    ny, nx = grid.shape
    out = np.where(known, grid, 0.0)
    if ny > 2 or nx > 2:
        py, px = ny + ny % 2, nx + nx % 2
        vals = np.zeros((py, px))
        cnt = np.zeros((py, px))
        vals[:ny, :nx] = out
        cnt[:ny, :nx] = known
        vals = vals.reshape(py // 2, 2, px // 2, 2).sum(axis=(1, 3))
        cnt = cnt.reshape(py // 2, 2, px // 2, 2).sum(axis=(1, 3))
        coarse_known = cnt > 0
        coarse = _fill(np.where(coarse_known, vals / np.maximum(cnt, 1), 0.0), coarse_known, sweeps)
        start = np.repeat(np.repeat(coarse, 2, axis=0), 2, axis=1)[:ny, :nx]
        out = np.where(known, grid, start)
    else:
        out = np.where(known, grid, grid[known].mean())
    _relax(out, known, sweeps)
    return out


def simple_morphological_filter(cloud, params: SMRFParams | None = None) -> GroundResult:
    """Classify ground with SMRF; the result carries the provisional DTM."""
    params = params or SMRFParams()
    xyz = coordinates(cloud, "SMRF")
    t0 = time.perf_counter()
    surface, known, lo = minimum_surface(xyz, params)
    t1 = time.perf_counter()
    c = params.cell
    objects = ~known | (opening_slopes(surface, c, params.window)[-1] > params.slope)
    t2 = time.perf_counter()
    grid, mask = classify_against_dtm(xyz, surface, known, objects, lo, params, getattr(cloud, "crs", None))
    t3 = time.perf_counter()
    timings = {"minimum_surface": t1 - t0, "opening": t2 - t1, "classify": t3 - t2}
    if params.refine_neighbours:
        mask = refine_ground(xyz, mask, params.refine_neighbours, params.threshold, params.scalar)
        timings["refine"] = time.perf_counter() - t3
    return GroundResult(mask, "smrf", grid, params, timings, {"object_cells": int(objects.sum())})


def minimum_surface(xyz: np.ndarray, params: SMRFParams):
    """Step 1: the lowest point per cell, low outliers dropped, empty cells filled.

    Returns (surface, known, lo): the filled (ny, nx) grid, which cells hold a (kept) point, and
    the grid's lower-left corner."""
    from scipy import ndimage

    c = params.cell
    ix, iy, nx, ny, lo = grid_index(xyz, c, "SMRF")
    # opening radius r costs about 4 r passes over the grid (erosion and dilation by rows): 2 R^2 in all,
    # R capped at the grid's size as below
    radius_cells = min(max(int(np.ceil(params.window / c)), 1), max(nx, ny))
    check_work(2.0 * nx * ny * radius_cells ** 2, f"SMRF: openings up to {radius_cells} cells over {nx} x {ny} cells",
               "use a smaller window (--smrf-window) or a larger cell (--smrf-cell)")
    if nx < 3 or ny < 3:
        span = xyz[:, :2].max(axis=0) - xyz[:, :2].min(axis=0)
        raise ParameterError(f"SMRF cell {c:g} m leaves a {nx} x {ny} grid over the cloud's {span[0]:.0f} x {span[1]:.0f} m: "
                             "a slope needs at least 3 x 3 cells; use a smaller --smrf-cell (default 1 m)")
    zmin = np.full(nx * ny, np.inf)
    np.minimum.at(zmin, iy * nx + ix, xyz[:, 2])
    zmin = zmin.reshape(ny, nx)
    known = np.isfinite(zmin)
    if params.low_outlier_depth > 0 and known.sum() > 8:
        # A cell far below the lowest of its 8 neighbours is a low outlier (multipath), not terrain.
        neighbours = np.where(known, zmin, np.inf)
        ring = np.ones((3, 3), dtype=bool)
        ring[1, 1] = False
        lowest_neighbour = ndimage.minimum_filter(neighbours, footprint=ring, mode="constant", cval=np.inf)
        with np.errstate(invalid="ignore"):
            outlier = known & np.isfinite(lowest_neighbour) & (lowest_neighbour - zmin > params.low_outlier_depth)
        known &= ~outlier
    return _fill(zmin, known), known, lo


def opening_slopes(surface: np.ndarray, cell: float, window: float) -> np.ndarray:
    """Step 2: progressive openings with disks of radius 1 .. ``window`` m.

    Returns an (R, ny, nx) array whose slice r-1 is, per cell, the largest drop-over-radius
    (rise over run) seen under the openings of radius 1 .. r cells: a cell is an object cell for
    ``slope`` and a window of r cells where that value exceeds ``slope`` (the paper's test
    ``drop > slope * radius``, taken for every slope at once)."""
    ny, nx = surface.shape
    # a window wider than the grid opens nothing more: cap the radius there
    largest = min(max(int(np.ceil(window / cell)), 1), max(nx, ny))
    out = np.empty((largest,) + surface.shape)
    last = surface
    need = np.zeros(surface.shape)
    for radius in range(1, largest + 1):
        opened = _disk_opening(last, radius)
        np.maximum(need, (last - opened) / (radius * cell), out=need)
        out[radius - 1] = need
        last = opened
    return out


def classify_against_dtm(xyz, surface, known, objects, lo, params: SMRFParams, crs=None):
    """Steps 3-4: the provisional DTM through the ground cells, and the points within
    ``threshold + scalar * slope`` of it.  Returns (DTMGrid, ground mask)."""
    grid, slope_grid = provisional_dtm(surface, known, objects, lo, params.cell, crs)
    return grid, points_near_dtm(xyz, grid, slope_grid, params.threshold, params.scalar)


def provisional_dtm(surface, known, objects, lo, cell: float, crs=None):
    """Step 3: the ground cells' surface filled under the object cells, and its slope, as DTMGrids."""
    ground_cells = ~objects
    if not ground_cells.any():
        ground_cells = known
    dtm = _fill(surface, ground_cells)
    gy, gx = np.gradient(dtm, cell)
    # Grid nodes sit at cell centres.
    grid = DTMGrid((lo[0] + 0.5 * cell, lo[1] + 0.5 * cell), cell, dtm, crs=crs)
    return grid, DTMGrid(grid.origin, cell, np.hypot(gx, gy))


def points_near_dtm(xyz, grid: DTMGrid, slope_grid: DTMGrid, threshold: float, scalar: float) -> np.ndarray:
    """Step 4: points within ``threshold + scalar * local slope`` of the DTM are ground."""
    ground_z = grid.sample(xyz[:, 0], xyz[:, 1])
    allowed = threshold + scalar * slope_grid.sample(xyz[:, 0], xyz[:, 1])
    return np.abs(xyz[:, 2] - ground_z) <= allowed


def refine_ground(xyz: np.ndarray, mask: np.ndarray, neighbours: int, threshold: float, scalar: float,
                  chunk: int = 200_000) -> np.ndarray:
    """Step 5: drop ground points more than ``threshold + scalar * plane slope`` above the least-squares
    plane through their ``neighbours`` nearest ground points in plan (the point itself left out).
    Points are only removed, never added.

    Parameters
    ----------
    xyz : (N, 3) coordinates.
    mask : (N,) ground mask of step 4.
    neighbours : plane points per ground point.
    threshold, scalar : SMRF's elevation threshold and slope scalar.
    chunk : points per batch of plane fits (bounds the (chunk, neighbours, 3) arrays).
    """
    from scipy.spatial import cKDTree

    ground = np.flatnonzero(mask)
    if len(ground) <= neighbours + 3:
        return mask
    g = xyz[ground]
    tree = cKDTree(g[:, :2])
    keep = np.ones(len(ground), dtype=bool)
    for start in range(0, len(ground), chunk):
        q = g[start:start + chunk]
        _, idx = tree.query(q[:, :2], k=neighbours + 1)
        nb = g[idx[:, 1:]]  # the nearest is the point itself
        dx = nb[:, :, 0] - q[:, None, 0]
        dy = nb[:, :, 1] - q[:, None, 1]
        design = np.stack([np.ones_like(dx), dx, dy], axis=2)
        normal = np.einsum("nki,nkj->nij", design, design) + 1e-9 * np.eye(3)
        coef = np.linalg.solve(normal, np.einsum("nki,nk->ni", design, nb[:, :, 2])[..., None])[..., 0]
        keep[start:start + chunk] = q[:, 2] - coef[:, 0] <= threshold + scalar * np.hypot(coef[:, 1], coef[:, 2])
    out = mask.copy()
    out[ground[~keep]] = False
    return out
