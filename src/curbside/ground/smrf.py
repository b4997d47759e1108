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
6. curbside's extension (``terrain_slope`` > 0, off by default, on in the airborne preset): the
   points that are ground at the steeper ``terrain_slope`` but not at ``slope`` are linked into
   segments, and a segment that rises gently from the ground beside it (an embankment, a terrace)
   becomes ground; a roof, metres above the ground a few metres away, does not
   (:mod:`curbside.ground.segments`).  Tiled runs (``origin`` given) need it bounded: segments linked
   only within blocks of ``terrain_block`` m on the untiled grid, ground searched within
   ``terrain_search`` m, one ``terrain_spacing`` (the airborne preset: 256 m, 16 m, measured once).
7. curbside's extension (``slope_steepness`` > 0, off by default, on in the airborne preset): step
   2's slope is this factor times the cloud's measured terrain steepness (:func:`terrain_steepness`,
   the median slope of the DTM drawn at the paper's slope 0.15, from the same minimum surface and
   openings), so a hillside city gets a steeper slope than a flat one.  ISPRS, every setting chosen
   leave-one-out (benchmarks/ground_loo.py --steepness): 3.71 % (slope alone) -> 3.96 % (absolute
   slope with the segment test) -> 3.15 % (the slope factor with it) -> 3.08 % (the same, the
   segment test bounded for tiles).  Tiled runs refuse it; the CLI
   measures them once on the mosaic (one file whole; several: a sample of files spread over it, pooled)
   and gives every tile that slope (and that point spacing).

Defaults are the paper's recommended single parameter set (as in PDAL's ``filters.smrf``).
"""
from __future__ import annotations

import dataclasses
import time

import numba
import numpy as np

from ..errors import DataError, ParameterError
from ..params import check_work
from .base import DTMGrid, GroundResult, coordinates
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


@numba.njit(cache=True)
def _disk_erosion(grid, r, half_width):
    """Grey erosion with the disk of ``r`` cells (row ``a`` spanning +-``half_width[a]``), edges
    repeated: :func:`_disk_filter`'s algorithm (each half-width's row minima from the previous
    one's in one pass) row by row, so that the 2r + 1 rows a cell's minimum needs stay in cache
    (a ring of padded rows) instead of a dozen passes over the whole grid per radius."""
    ny, nx = grid.shape
    W = nx + 2 * r
    rows = 2 * r + 1
    ring = np.empty((rows, r + 1, nx))  # per padded row in the window: its horizontal minima per half-width
    line = np.empty(W)
    h = np.empty(W)
    out = np.empty((ny, nx))
    for j in range(ny + 2 * r):
        src = grid[min(max(j - r, 0), ny - 1)]
        for i in range(W):
            line[i] = src[min(max(i - r, 0), nx - 1)]
        slot = ring[j % rows]
        for i in range(nx):
            slot[0, i] = line[i + r]
        for i in range(W):
            h[i] = line[i]
        for b in range(1, r + 1):
            # h[i] becomes the minimum over line[i - b .. i + b] for i in [b, W - b)
            if b == 1:
                prev = h[0]
                for i in range(1, W - 1):
                    cur = h[i]
                    h[i] = min(min(prev, cur), h[i + 1])
                    prev = cur
            else:
                prev = h[b - 1]
                for i in range(b, W - b):
                    cur = h[i]
                    h[i] = min(prev, h[i + 1])
                    prev = cur
            for i in range(nx):
                slot[b, i] = h[i + r]
        if j < 2 * r:
            continue
        y = j - 2 * r
        o = out[y]
        first = ring[(y + r) % rows, half_width[0]]
        for i in range(nx):
            o[i] = first[i]
        for a in range(1, r + 1):
            b = half_width[a]
            up, down = ring[(y + r + a) % rows, b], ring[(y + r - a) % rows, b]
            for i in range(nx):
                o[i] = min(o[i], min(up[i], down[i]))
    return out


def _half_widths(radius_cells: int) -> np.ndarray:
    r = radius_cells
    return np.array([int(np.floor(np.sqrt(r * r - a * a) + 1e-9)) for a in range(r + 1)], dtype=np.int64)


def _disk_opening(grid: np.ndarray, radius_cells: int) -> np.ndarray:
    """Grey opening (erosion then dilation) with a disk of ``radius_cells``.

    Minima and maxima are exact whatever the order they are taken in, so the kernel gives
    :func:`_disk_filter`'s values (the tests compare them); dilation is the erosion of the negated
    grid, negated (exact).  A grid with NaN keeps the numpy path (np.minimum's NaN rule)."""
    if not np.isfinite(grid).all():
        return _disk_filter(_disk_filter(grid, radius_cells, np.minimum), radius_cells, np.maximum)
    widths = _half_widths(radius_cells)
    grid = np.ascontiguousarray(grid, dtype=np.float64)
    eroded = _disk_erosion(grid, radius_cells, widths)
    return -_disk_erosion(-eroded, radius_cells, widths)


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


def simple_morphological_filter(cloud, params: SMRFParams | None = None, origin=None) -> GroundResult:
    """Classify ground with SMRF; the result carries the provisional DTM.

    Parameters
    ----------
    cloud : Cloud or (N, 3) array
        The points, in metres.
    params : SMRFParams, optional
        The filter's settings; None takes the paper's defaults.
    origin : (float, float), optional
        A larger grid's corner (a tiled run's untiled origin).  The grid then starts on the line of
        that grid at or below the data's minimum, so a tile's cells are the untiled run's cells;
        without it the grid starts at the data's minimum.  With ``terrain_slope`` > 0 it needs
        ``terrain_block``, ``terrain_search`` and ``terrain_spacing`` > 0 (the segment blocks start there).

    Returns
    -------
    GroundResult
        The ground mask, the provisional DTM as ``surface``, the parameters run (with
        ``slope_steepness``: the measured slope, see :func:`with_measured_slope`; with the segment test
        and ``terrain_spacing`` 0: the spacing measured, :func:`measured_spacing`), timings per step and
        ``info["object_cells"]`` (and ``info["terrain_points"]``, the points the segment test took back;
        ``info["steepness"]``, the terrain steepness measured).
    """
    params = params or SMRFParams()
    if params.terrain_slope and origin is not None:
        check_tile_safe_segments(params)
    if params.slope_steepness and origin is not None:
        raise ParameterError("SMRF's slope_steepness measures the whole cloud's terrain, which one tile does not see: "
                             "measure it once (curbside.ground.smrf.terrain_steepness) and give the slope, or run untiled")
    xyz = coordinates(cloud, "SMRF")
    crs = getattr(cloud, "crs", None)
    t0 = time.perf_counter()
    surface, known, lo = minimum_surface(xyz, params, origin)
    t1 = time.perf_counter()
    need = _largest_slopes(surface, params.cell, params.window)
    extra = {}
    if params.slope_steepness:  # the same surface and openings measure the terrain: no second pass
        extra["steepness"] = _steepness(surface, known, need, lo, params.cell, params.steepness_slope)
        params = with_measured_slope(params, extra["steepness"])
    if params.terrain_slope and not params.terrain_spacing:  # one spacing, recorded: the run repeats as plain settings
        params = dataclasses.replace(params, terrain_spacing=measured_spacing(xyz))
    objects = ~known | (need > params.slope)
    t2 = time.perf_counter()
    grid, mask = classify_against_dtm(xyz, surface, known, objects, lo, params, crs)
    t3 = time.perf_counter()
    timings = {"minimum_surface": t1 - t0, "opening": t2 - t1, "classify": t3 - t2}
    if params.refine_neighbours:
        mask = refine_ground(xyz, mask, params.refine_neighbours, params.threshold, params.scalar)
        timings["refine"] = time.perf_counter() - t3
    extra["object_cells"] = int(objects.sum())
    if params.terrain_slope:
        t4 = time.perf_counter()
        corner = lo if origin is None else origin  # the blocks' grid: the untiled run's, on a tile too
        grid, mask, taken = _terrain_step(xyz, mask, surface, known, need, lo, params, crs, corner)
        timings["terrain_segments"] = time.perf_counter() - t4
        extra["terrain_points"] = taken
    return GroundResult(mask, "smrf", grid, params, timings, extra)


def check_tile_safe_segments(params: SMRFParams, where: str = "SMRF on a tile") -> None:
    """ParameterError where the terrain-segment test of ``params`` is not bounded (a tile sees whole
    segments only within blocks, ``terrain_block``, with the nearest ground searched within
    ``terrain_search``, counted in one ``terrain_spacing`` for every tile).

    Parameters
    ----------
    params : SMRFParams
        Settings with ``terrain_slope`` > 0.
    where : str
        What runs it, for the message.
    """
    missing = [f"terrain_{k} (--smrf-terrain-{k})" for k in ("block", "search", "spacing")
               if not getattr(params, f"terrain_{k}")]
    if missing:
        raise ParameterError(f"{where}: the terrain-segment test (terrain_slope) runs tile by tile only with its reach "
                             f"bounded: give {', '.join(missing)} > 0, or terrain_slope 0")


def measured_spacing(xyz: np.ndarray) -> float:
    """The point spacing the terrain-segment test counts in when ``terrain_spacing`` is 0: the median plan
    distance to the nearest point (:func:`curbside.ground.segments.point_spacing`), to 4 significant digits
    (the value printed repeats the run exactly; a tiled run measures it once and gives every tile that).

    Parameters
    ----------
    xyz : (N, 3) array
        Points, m.

    Returns
    -------
    float
        The spacing, m.
    """
    from .segments import point_spacing

    return float(f"{point_spacing(xyz):.4g}")


def rounded_spacing(distances: np.ndarray) -> float:
    """:func:`measured_spacing` from nearest-neighbour distances (:func:`curbside.ground.segments.nearest_distances`,
    several clouds' pooled): their median, the positive ones where it is 0, to 4 significant digits.

    Parameters
    ----------
    distances : (M,) array
        Plan distances to the nearest point, m.

    Returns
    -------
    float
        The spacing, m (1.0 without distances).
    """
    from .segments import spacing_of

    return float(f"{spacing_of(distances):.4g}")


def _terrain_step(xyz, mask, surface, known, need, lo, params: SMRFParams, crs, corner):
    """Step 6 (``terrain_slope``): the same filter at the steeper slope, its extra ground kept where the
    segment test (:mod:`curbside.ground.segments`) calls it terrain; the DTM redrawn with the cells those
    points fall in as ground cells.  ``corner``: the blocks' grid origin.  Returns (DTMGrid, mask, number
    of points taken back)."""
    from .segments import terrain_segments

    steep_objects = ~known | (need > params.terrain_slope)
    _, steep = classify_against_dtm(xyz, surface, known, steep_objects, lo, params)
    if params.refine_neighbours:
        # only the candidates need the steeper run's refinement: ground in both stays out of the test
        steep = refine_ground(xyz, steep, params.refine_neighbours, params.threshold, params.scalar, only=steep & ~mask)
    taken = terrain_segments(xyz, mask, steep, params.terrain_link, params.terrain_edge, params.terrain_gradient,
                             spacing=params.terrain_spacing, block=params.terrain_block, origin=corner,
                             search=params.terrain_search)
    if not taken.any():
        grid, _ = provisional_dtm(surface, known, ~known | (need > params.slope), lo, params.cell, crs)
        return grid, mask, 0
    ny, nx = surface.shape
    cells = np.zeros(ny * nx, dtype=bool)
    cells[cell_of(xyz[taken], lo, params.cell, nx, ny)] = True
    objects = (~known | (need > params.slope)) & ~(cells.reshape(ny, nx) & ~steep_objects)
    grid, _ = provisional_dtm(surface, known, objects, lo, params.cell, crs)
    return grid, mask | taken, int(taken.sum())


def cell_of(xyz: np.ndarray, lo, cell: float, nx: int, ny: int) -> np.ndarray:
    """Flat index (row * nx + column) of each point's cell, clamped as :func:`_cell_minimum` does.

    Parameters
    ----------
    xyz : (N, 3) array
        Points (only x and y are used).
    lo : (float, float)
        The grid's lower-left corner.
    cell : float
        Cell side, m.
    nx, ny : int
        Columns and rows of the grid; points outside it take the nearest edge cell.

    Returns
    -------
    (N,) int64 array
        Each point's cell, ``row * nx + column``.
    """
    i = np.clip(np.floor((xyz[:, 0] - lo[0]) / cell).astype(np.int64), 0, nx - 1)
    j = np.clip(np.floor((xyz[:, 1] - lo[1]) / cell).astype(np.int64), 0, ny - 1)
    return j * nx + i


@numba.njit(cache=True)
def _xy_bounds(xyz):
    """(xmin, ymin, xmax, ymax) in one pass (numpy's column min/max on an (N, 3) array reads it four times)."""
    x0 = x1 = xyz[0, 0]
    y0 = y1 = xyz[0, 1]
    for k in range(1, xyz.shape[0]):
        x, y = xyz[k, 0], xyz[k, 1]
        if x < x0:
            x0 = x
        elif x > x1:
            x1 = x
        if y < y0:
            y0 = y
        elif y > y1:
            y1 = y
    return x0, y0, x1, y1


@numba.njit(cache=True)
def _cell_minimum(xyz, lo0, lo1, cell, nx, ny):
    """The lowest z per cell (inf where a cell holds no point), cells numbered as ``base.grid_index`` does."""
    zmin = np.full(ny * nx, np.inf)
    for k in range(xyz.shape[0]):
        i = min(max(int(np.floor((xyz[k, 0] - lo0) / cell)), 0), nx - 1)
        j = min(max(int(np.floor((xyz[k, 1] - lo1) / cell)), 0), ny - 1)
        v = j * nx + i
        if xyz[k, 2] < zmin[v]:
            zmin[v] = xyz[k, 2]
    return zmin.reshape(ny, nx)


def _grid_frame(xyz: np.ndarray, cell: float, origin=None):
    """(nx, ny, lo) of the SMRF grid: ``base.grid_index``'s frame and checks, without its per-point
    index arrays (16 bytes a point; the kernels here find each point's cell on the fly).

    With ``origin`` the corner moves down onto that grid's lines, ``lo = origin + floor((min -
    origin) / cell) * cell``, the corner the tile engine's pinned copies of the westmost and
    southmost points gave (stages._pin_grid)."""
    from ..params import check_memory
    from .base import MAX_GRID_CELLS

    x0, y0, x1, y1 = _xy_bounds(xyz)
    lo = np.array([x0, y0])
    if origin is not None:
        for k, value in enumerate((x0, y0)):
            lo[k] = min(value, origin[k] + np.floor((value - origin[k]) / cell + 1e-12) * cell)
    extent = np.array([x1, y1]) - lo
    nx, ny = (int(v) + 1 for v in np.floor(extent / cell))
    check_memory(40.0 * nx * ny, f"SMRF: a {cell:g} m cell over {extent[0]:.0f} x {extent[1]:.0f} m ({nx} x {ny} cells)",
                 "use a larger cell (or tile the area)")
    if nx * ny > MAX_GRID_CELLS:
        raise ParameterError(f"SMRF: a {cell:g} m cell over {extent[0]:.0f} x {extent[1]:.0f} m gives {nx} x {ny} cells; "
                             "use a larger cell (or tile the area)")
    return nx, ny, lo


def minimum_surface(xyz: np.ndarray, params: SMRFParams, origin=None):
    """Step 1: the lowest point per cell, low outliers dropped, empty cells filled.

    Parameters
    ----------
    xyz : (N, 3) array
        Points, m.
    params : SMRFParams
        Gives ``cell``, ``window`` (for the work check) and ``low_outlier_depth``.
    origin : (float, float), optional
        A larger grid's corner: see :func:`simple_morphological_filter`.

    Returns
    -------
    surface : (ny, nx) float array
        The lowest height per cell, empty and low-outlier cells filled.
    known : (ny, nx) bool array
        Which cells hold a kept point.
    lo : (float, float)
        The grid's lower-left corner.
    """
    from scipy import ndimage

    c = params.cell
    xyz = np.ascontiguousarray(xyz, dtype=np.float64)
    nx, ny, lo = _grid_frame(xyz, c, origin)
    # opening radius r costs about 4 r passes over the grid (erosion and dilation by rows): 2 R^2 in all,
    # R capped at the grid's size as below
    radius_cells = min(max(int(np.ceil(params.window / c)), 1), max(nx, ny))
    check_work(2.0 * nx * ny * radius_cells ** 2, f"SMRF: openings up to {radius_cells} cells over {nx} x {ny} cells",
               "use a smaller window (--smrf-window) or a larger cell (--smrf-cell)")
    if nx < 3 or ny < 3:
        x0, y0, x1, y1 = _xy_bounds(xyz)
        raise ParameterError(f"SMRF cell {c:g} m leaves a {nx} x {ny} grid over the cloud's {x1 - x0:.0f} x {y1 - y0:.0f} m: "
                             "a slope needs at least 3 x 3 cells; use a smaller --smrf-cell (default 1 m)")
    zmin = _cell_minimum(xyz, lo[0], lo[1], c, nx, ny)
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


def terrain_steepness(xyz: np.ndarray, params: SMRFParams | None = None) -> float:
    """How steep a cloud's terrain is: the median slope (rise over run) over the cells of the DTM that
    SMRF draws at ``params.steepness_slope`` (the paper's slope 0.15), on ``params``' cell, window and
    low-outlier depth.  A measure of the data, made before any setting is chosen: ``slope_steepness``
    scales SMRF's slope by it.

    Parameters
    ----------
    xyz : (N, 3) array
        Points, m.
    params : SMRFParams, optional
        Gives ``cell``, ``window``, ``low_outlier_depth`` and ``steepness_slope``; None takes the paper's.

    Returns
    -------
    float
        The median DTM slope (ISPRS samples 0.045-0.35, the AHN tile in ../shared/data 0.025).
    """
    return float(np.median(steepness_cells(xyz, params)))


def steepness_cells(xyz: np.ndarray, params: SMRFParams | None = None) -> np.ndarray:
    """The slope of every cell of the DTM :func:`terrain_steepness` takes the median of (so that several
    clouds, a mosaic's files, pool their cells into one median).

    Parameters
    ----------
    xyz : (N, 3) array
        Points, m.
    params : SMRFParams, optional
        As :func:`terrain_steepness`.

    Returns
    -------
    (cells,) float array
        The DTM's slope (rise over run) per cell.
    """
    params = params or SMRFParams()
    surface, known, lo = minimum_surface(coordinates(xyz, "SMRF"), params)
    need = _largest_slopes(surface, params.cell, params.window)
    return _steepness_grid(surface, known, need, lo, params.cell, params.steepness_slope).ravel()


def _steepness_grid(surface, known, need, lo, cell: float, slope: float) -> np.ndarray:
    _, slope_grid = provisional_dtm(surface, known, ~known | (need > slope), lo, cell)
    return slope_grid.heights


def _steepness(surface, known, need, lo, cell: float, slope: float) -> float:
    """terrain_steepness from SMRF's minimum surface and opening slopes (a run's own, reused)."""
    return float(np.median(_steepness_grid(surface, known, need, lo, cell, slope)))


def with_measured_slope(params: SMRFParams, steepness: float) -> SMRFParams:
    """``params`` with ``slope_steepness`` applied: the slope ``slope_steepness * steepness`` to 4
    significant digits (at least ``min_measured_slope``), ``slope_steepness`` 0, and the terrain-segment test off (terrain_slope 0)
    where the terrain slope is not steeper than that slope (a steep tile); the result repeats the run
    as plain settings (a tiled run gives every tile the slope measured once on the mosaic).

    Parameters
    ----------
    params : SMRFParams
        Settings with ``slope_steepness`` > 0 (returned unchanged where it is 0).
    steepness : float
        The cloud's :func:`terrain_steepness`.

    Returns
    -------
    SMRFParams
        The settings the filter runs.
    """
    if not params.slope_steepness:
        return params
    # 4 significant digits: the slope printed (curbside ground's parameters line) repeats the run exactly
    slope = max(float(f"{params.slope_steepness * steepness:.4g}"), params.min_measured_slope)
    terrain = params.terrain_slope if params.terrain_slope > slope else 0.0
    return dataclasses.replace(params, slope=slope, slope_steepness=0.0, terrain_slope=terrain)


def _openings(surface: np.ndarray, cell: float, window: float):
    """Per radius r = 1 .. R cells, the largest drop-over-radius seen under the openings of radius
    1 .. r (one array, updated in place and yielded after each radius)."""
    ny, nx = surface.shape
    # a window wider than the grid opens nothing more: cap the radius there
    largest = min(max(int(np.ceil(window / cell)), 1), max(nx, ny))
    last = surface
    need = np.zeros(surface.shape)
    for radius in range(1, largest + 1):
        opened = _disk_opening(last, radius)
        np.maximum(need, (last - opened) / (radius * cell), out=need)
        yield need
        last = opened


def opening_slopes(surface: np.ndarray, cell: float, window: float) -> np.ndarray:
    """Step 2: progressive openings with disks of radius 1 .. ``window`` m.

    Parameters
    ----------
    surface : (ny, nx) float array
        The minimum surface of :func:`minimum_surface`.
    cell : float
        Cell side, m.
    window : float
        Largest opening radius, m.

    Returns
    -------
    (R, ny, nx) float array
        Slice r-1 is, per cell, the largest drop-over-radius (rise over run) seen under the
        openings of radius 1 .. r cells: a cell is an object cell for ``slope`` and a window of r
        cells where that value exceeds ``slope`` (the paper's test ``drop > slope * radius``, taken
        for every slope at once).
    """
    return np.stack([need.copy() for need in _openings(surface, cell, window)])


def _largest_slopes(surface: np.ndarray, cell: float, window: float) -> np.ndarray:
    """``opening_slopes(...)[-1]`` without keeping the other R - 1 slices (R times the grid's memory)."""
    need = None
    for need in _openings(surface, cell, window):
        pass
    return need


def classify_against_dtm(xyz, surface, known, objects, lo, params: SMRFParams, crs=None):
    """Steps 3-4: the provisional DTM through the ground cells, and the points within
    ``threshold + scalar * slope`` of it.  Returns (DTMGrid, ground mask).

    Parameters
    ----------
    xyz : (n, 3) array
        Points.
    surface : (ny, nx) array
        The filled minimum surface.
    known : (ny, nx) bool array
        Cells that hold a point.
    objects : (ny, nx) bool array
        Cells the morphological filter called object.
    lo : (2,) array
        The grid's low corner.
    params : SMRFParams
        ``cell``, ``threshold`` and ``scalar``.
    crs : optional
        CRS given to the DTM.

    Returns
    -------
    grid : DTMGrid
    mask : (n,) bool array
        Ground points.
    """
    grid, slope_grid = provisional_dtm(surface, known, objects, lo, params.cell, crs)
    return grid, points_near_dtm(xyz, grid, slope_grid, params.threshold, params.scalar)


def provisional_dtm(surface, known, objects, lo, cell: float, crs=None):
    """Step 3: the ground cells' surface filled under the object cells, and its slope, as DTMGrids.

    Parameters
    ----------
    surface : (ny, nx) array
        The filled minimum surface.
    known : (ny, nx) bool array
        Cells that hold a point (the ground cells when every cell is an object).
    objects : (ny, nx) bool array
        Object cells, filled from the ground cells around them.
    lo : (2,) array
        The grid's low corner.
    cell : float
        Cell size, m.
    crs : optional
        CRS given to the DTM.

    Returns
    -------
    grid : DTMGrid
        Heights at cell centres.
    slope_grid : DTMGrid
        The DTM's slope (rise over run) on the same nodes.
    """
    ground_cells = ~objects
    if not ground_cells.any():
        ground_cells = known
    dtm = _fill(surface, ground_cells)
    gy, gx = np.gradient(dtm, cell)
    # Grid nodes sit at cell centres.
    grid = DTMGrid((lo[0] + 0.5 * cell, lo[1] + 0.5 * cell), cell, dtm, crs=crs)
    return grid, DTMGrid(grid.origin, cell, np.hypot(gx, gy))


@numba.njit(cache=True)
def _near_dtm(xyz, heights, slopes, ox, oy, res, threshold, scalar):
    """Step 4 per point in one pass: both grids sampled bilinearly as ``DTMGrid.sample`` does (the
    same clamping and the same arithmetic, term by term, so the labels are the same bits) and the
    threshold test, without the float64 temporaries per point the array version makes."""
    ny, nx = heights.shape
    out = np.empty(xyz.shape[0], dtype=np.bool_)
    top_i, top_j = max(nx - 2, 0), max(ny - 2, 0)
    for k in range(xyz.shape[0]):
        fx = (xyz[k, 0] - ox) / res
        fx = 0.0 if fx < 0.0 else (nx - 1.0 if fx > nx - 1.0 else fx)
        fy = (xyz[k, 1] - oy) / res
        fy = 0.0 if fy < 0.0 else (ny - 1.0 if fy > ny - 1.0 else fy)
        i0 = min(int(fx), top_i)
        j0 = min(int(fy), top_j)
        i1 = min(i0 + 1, nx - 1)
        j1 = min(j0 + 1, ny - 1)
        tx = fx - i0
        ty = fy - j0
        ground = (heights[j0, i0] * (1 - tx) * (1 - ty) + heights[j0, i1] * tx * (1 - ty)
                  + heights[j1, i0] * (1 - tx) * ty + heights[j1, i1] * tx * ty)
        slope = (slopes[j0, i0] * (1 - tx) * (1 - ty) + slopes[j0, i1] * tx * (1 - ty)
                 + slopes[j1, i0] * (1 - tx) * ty + slopes[j1, i1] * tx * ty)
        out[k] = abs(xyz[k, 2] - ground) <= threshold + scalar * slope
    return out


def points_near_dtm(xyz, grid: DTMGrid, slope_grid: DTMGrid, threshold: float, scalar: float) -> np.ndarray:
    """Step 4: points within ``threshold + scalar * local slope`` of the DTM are ground.

    Parameters
    ----------
    xyz : (n, 3) array
        Points.
    grid : DTMGrid
        The DTM.
    slope_grid : DTMGrid
        Its slope; on the DTM's nodes the compiled kernel is used, else both are sampled.
    threshold : float
        Height tolerance on flat ground, m.
    scalar : float
        Extra tolerance per unit of slope, m.

    Returns
    -------
    (n,) bool array
        Ground points.
    """
    same_frame = grid.heights.shape == slope_grid.heights.shape and grid.resolution == slope_grid.resolution and \
        tuple(grid.origin) == tuple(slope_grid.origin)
    if not same_frame:
        ground_z = grid.sample(xyz[:, 0], xyz[:, 1])
        allowed = threshold + scalar * slope_grid.sample(xyz[:, 0], xyz[:, 1])
        return np.abs(xyz[:, 2] - ground_z) <= allowed
    return _near_dtm(np.ascontiguousarray(xyz, dtype=np.float64), np.ascontiguousarray(grid.heights, dtype=np.float64),
                     np.ascontiguousarray(slope_grid.heights, dtype=np.float64), float(grid.origin[0]),
                     float(grid.origin[1]), float(grid.resolution), float(threshold), float(scalar))


@numba.njit(cache=True)
def _plane_keep(xyz, ground, rows, idx, threshold, scalar, keep):
    """Step 5 per tested point: the least-squares plane z = c0 + c1 dx + c2 dy through its neighbours
    (idx[:, 1:], numbers of ground points, the point xyz[ground[i]]; idx[:, 0] is itself), normal
    equations + 1e-9 I solved with partial pivoting, and the test; writes keep[rows[r]]."""
    k = idx.shape[1]
    for r in range(rows.shape[0]):
        q = ground[rows[r]]
        qx, qy, qz = xyz[q, 0], xyz[q, 1], xyz[q, 2]
        a = np.zeros((3, 4))
        for m in range(1, k):  # the nearest is the point itself
            p = ground[idx[r, m]]
            dx, dy, z = xyz[p, 0] - qx, xyz[p, 1] - qy, xyz[p, 2]
            a[0, 0] += 1.0; a[0, 1] += dx; a[0, 2] += dy
            a[1, 1] += dx * dx; a[1, 2] += dx * dy; a[2, 2] += dy * dy
            a[0, 3] += z; a[1, 3] += dx * z; a[2, 3] += dy * z
        a[1, 0] = a[0, 1]; a[2, 0] = a[0, 2]; a[2, 1] = a[1, 2]
        for d in range(3):
            a[d, d] += 1e-9
        for c in range(3):  # partial pivoting
            piv = c
            for rr in range(c + 1, 3):
                if abs(a[rr, c]) > abs(a[piv, c]):
                    piv = rr
            if piv != c:
                for cc in range(4):
                    a[c, cc], a[piv, cc] = a[piv, cc], a[c, cc]
            for rr in range(c + 1, 3):
                f = a[rr, c] / a[c, c]
                for cc in range(c, 4):
                    a[rr, cc] -= f * a[c, cc]
        c2 = a[2, 3] / a[2, 2]
        c1 = (a[1, 3] - a[1, 2] * c2) / a[1, 1]
        c0 = (a[0, 3] - a[0, 1] * c1 - a[0, 2] * c2) / a[0, 0]
        keep[rows[r]] = qz - c0 <= threshold + scalar * np.hypot(c1, c2)


def refine_ground(xyz: np.ndarray, mask: np.ndarray, neighbours: int, threshold: float, scalar: float,
                  chunk: int = 200_000, only: np.ndarray | None = None) -> np.ndarray:
    """Step 5: drop ground points more than ``threshold + scalar * plane slope`` above the least-squares
    plane through their ``neighbours`` nearest ground points in plan (the point itself left out; found on a
    grid, :class:`curbside.ground.neighbours.PlanNeighbours`).  Points are only removed, never added.

    Parameters
    ----------
    xyz : (N, 3) array
        Coordinates.
    mask : (N,) bool array
        Ground mask of step 4.
    neighbours : int
        Plane points per ground point.
    threshold, scalar : float
        SMRF's elevation threshold and slope scalar.
    chunk : int
        Points per batch of plane fits (bounds the (chunk, neighbours, 3) arrays).
    only : (N,) bool array, optional
        Test only these ground points (the others keep their label; each tested point gets the
        label the full run gives it).

    Returns
    -------
    (N,) bool array
        ``mask`` with the dropped points False (a new array; ``mask`` itself as given when there
        are too few ground points to fit planes).
    """
    from .neighbours import PlanNeighbours

    ground = np.flatnonzero(mask)
    if len(ground) <= neighbours + 3:
        return mask
    xyz = np.ascontiguousarray(xyz, dtype=np.float64)
    # the grid holds the ground's plan coordinates only, read through the indices (a copy of the ground's
    # x, y, z beside it cost 24 bytes a ground point: about 100 MiB of a worker's peak on a 512 m AHN tile)
    grid = PlanNeighbours(xyz, ground)
    keep = np.ones(len(ground), dtype=bool)
    tested = None if only is None else np.flatnonzero(only[ground])  # None: every ground point
    for start in range(0, len(ground) if tested is None else len(tested), chunk):
        rows = np.arange(start, min(start + chunk, len(ground))) if tested is None else tested[start:start + chunk]
        idx = grid.query(xyz[ground[rows], :2], neighbours + 1)
        # the fits in one pass per point: no (chunk, k, 3) temporaries (a third of the peak memory of a tile)
        _plane_keep(xyz, ground, rows, idx, float(threshold), float(scalar), keep)
    out = mask.copy()
    out[ground[~keep]] = False
    return out
