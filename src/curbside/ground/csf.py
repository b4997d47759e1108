"""Cloth Simulation Filter (Zhang, Qi, Wan, Wang, Xie, Wang and Yan 2016, "An easy-to-use airborne
LiDAR data filtering method based on cloth simulation", Remote Sensing 8(6) 501), in numba.

The cloud is turned upside down, a cloth of particles ``cloth_resolution`` apart is dropped onto
it under gravity (Verlet steps of ``time_step``), ``rigidness`` (1-3) sets how strongly each
particle is pulled toward its 16 neighbours (1 and 2 cells away, axis and diagonal), and a
particle that falls below the inverted surface is put back on it and pinned.  The inverted
surface under a particle is the height of the point nearest to it (the original CSF's
"intersection height"); particles with no point take the nearest value along their row or
column.  The run stops after ``iterations`` steps or once no free particle moved more than
``convergence_threshold``; ``slope_smooth`` then pins free patches that join the pinned cloth
smoothly (steep slopes), and points within ``class_threshold`` of the cloth are ground.

Why a native port instead of the ``cloth-simulation-filter`` C++ package:

* per-frame use: a street frame of ~30k points is small, and the C++ code spends most of its time
  on per-particle objects (neighbour vectors, point lists), OpenMP start-up and a breadth-first
  hole search, and it steps every particle every iteration.  Here the cloth is flat arrays, only
  free particles are stepped and a constraint is branch-free, so a frame takes milliseconds after
  compilation (``benchmarks/ground_bench.py`` times both on the same inputs);
* bounded memory: the cloth is exactly the bounding-box grid (plus the paper's 2-cell margin) at
  about 30 bytes a particle instead of several hundred, and ``tile_size`` runs a large area as
  square tiles with an overlap, so memory follows the tile, not the area;
* the cloth itself is returned, as a DTM grid (:class:`curbside.ground.base.DTMGrid`) users can
  write to ``.asc`` or ``.npz``.

Deviations from the C++ code, all deliberate: hole filling takes the *nearest* filled particle
of the four scan directions (the C++ takes the first direction that has one, however far: 11.3 %
instead of 9.1 % mean total error on the ISPRS samples); a constraint between a free and a pinned
particle is applied at the free particle's turn (twice, as the C++ applies it from both
particles' neighbour lists), so pinned particles cost nothing; the constraint passes run in
particle order (the C++ runs them in OpenMP threads that race); after the drop, the free
particles at the foot of a face (a wall, a car) relax without gravity, so the cloth does not sag
there and take the face's foot for ground.  Two opt-in extensions:
``collision_height="lowest"`` and ``slope_scalar`` (a threshold that grows with the cloth's
slope, as in SMRF).
"""
from __future__ import annotations

import logging
import time

import numba
import numpy as np

from ..errors import ParameterError
from .base import MAX_GRID_CELLS, DTMGrid, GroundResult, coordinates
from .params import CSFParams  # noqa: F401 - its home is the light params module; re-exported here

log = logging.getLogger(__name__)

# Constants of the original CSF (Particle.h, CSF.cpp, Cloth.h).
DAMPING = 0.01
GRAVITY = 0.2
CLOTH_START_OFFSET = 0.05  # the cloth starts this far above the highest inverted point
CLOTH_BUFFER_CELLS = 2
MIN_COMPONENT_FOR_SLOPE_SMOOTH = 50
# Fraction of the height difference a constraint corrects after `rigidness` passes, for one
# free particle (single) or two free particles (double), as tabulated in the original.
SINGLE_MOVE = np.array([0, 0.3, 0.51, 0.657, 0.7599, 0.83193, 0.88235, 0.91765, 0.94235, 0.95965,
                        0.97175, 0.98023, 0.98616, 0.99031, 0.99322])
DOUBLE_MOVE = np.array([0, 0.3, 0.42, 0.468, 0.4872, 0.4949, 0.498, 0.4992, 0.4997, 0.4999, 0.4999,
                        0.5, 0.5, 0.5, 0.5])
# Neighbour offsets (di, dj): 1 and 2 cells away along the axes and the diagonals.
_NEIGHBOUR_DI = np.array([1, -1, 0, 0, 1, -1, 1, -1, 2, -2, 0, 0, 2, -2, 2, -2], dtype=np.int64)
_NEIGHBOUR_DJ = np.array([0, 0, 1, -1, 1, -1, -1, 1, 0, 0, 2, -2, 2, -2, -2, 2], dtype=np.int64)


# --------------------------------------------------------------------------- numba kernels
@numba.njit(cache=True)
def _bounds(xyz):
    """xmin, ymin, xmax, ymax, zmin in one pass (numpy's strided column reductions cost more
    than the whole cloth on a street frame)."""
    xmin = ymin = zmin = np.inf
    xmax = ymax = -np.inf
    for k in range(xyz.shape[0]):
        x = xyz[k, 0]
        y = xyz[k, 1]
        z = xyz[k, 2]
        xmin = min(xmin, x)
        xmax = max(xmax, x)
        ymin = min(ymin, y)
        ymax = max(ymax, y)
        zmin = min(zmin, z)
    return xmin, ymin, xmax, ymax, zmin


@numba.njit(cache=True)
def _rasterize(x, y, h, x0, y0, res, nx, ny, lowest):
    """Per particle: inverted height of the nearest point, or with ``lowest`` of the lowest
    point (highest inverted) among the points nearest to it; -inf where none."""
    size = nx * ny
    heights = np.full(size, -np.inf)
    best = np.full(size, np.inf)
    for k in range(x.shape[0]):
        col = int((x[k] - x0) / res + 0.5)
        row = int((y[k] - y0) / res + 0.5)
        idx = row * nx + col
        if lowest:
            if h[k] > heights[idx]:
                heights[idx] = h[k]
            continue
        dx = x[k] - (x0 + col * res)
        dy = y[k] - (y0 + row * res)
        d = dx * dx + dy * dy
        if d < best[idx]:
            best[idx] = d
            heights[idx] = h[k]
    return heights


@numba.njit(cache=True, inline="always")
def _axis_neighbour(p, k, nx, ny, sign):
    """Particle ``p``'s axis neighbour ``k`` on the ``nx`` x ``ny`` cloth (k = 0, 1, 2, 3: x - sign,
    x + sign, y - sign, y + sign), or -1 off the cloth.  ``sign`` keeps each caller's visiting order."""
    i = p % nx
    j = p // nx
    ii = i + (-sign if k == 0 else sign if k == 1 else 0)
    jj = j + (-sign if k == 2 else sign if k == 3 else 0)
    if 0 <= ii < nx and 0 <= jj < ny:
        return jj * nx + ii
    return -1


@numba.njit(cache=True)
def _fill_holes(heights, nx, ny, lowest):
    """Give empty particles the value of the nearest filled particle along their row or column
    (with ``lowest``: the lowest terrain, i.e. highest inverted value, of the four directions);
    particles whose row and column are both empty take a breadth-first nearest value."""
    size = nx * ny
    filled = np.isfinite(heights)
    out = heights.copy()
    best = np.full(size, np.int64(1) << 40)

    def take(p, dist, value):
        if lowest:
            if value > out[p] or not np.isfinite(out[p]):
                out[p] = value
        elif dist < best[p]:
            best[p] = dist
            out[p] = value

    for j in range(ny):
        last = -1
        for i in range(nx - 1, -1, -1):  # nearest filled to the right (+x)
            p = j * nx + i
            if filled[p]:
                last = i
            elif last >= 0:
                take(p, last - i, heights[j * nx + last])
        last = -1
        for i in range(nx):  # to the left
            p = j * nx + i
            if filled[p]:
                last = i
            elif last >= 0:
                take(p, i - last, heights[j * nx + last])
    for i in range(nx):
        last = -1
        for j in range(ny):  # below (-y)
            p = j * nx + i
            if filled[p]:
                last = j
            elif last >= 0:
                take(p, j - last, heights[last * nx + i])
        last = -1
        for j in range(ny - 1, -1, -1):  # above
            p = j * nx + i
            if filled[p]:
                last = j
            elif last >= 0:
                take(p, last - j, heights[last * nx + i])
    # Breadth-first from every particle that has a value now, for the rest.
    queue = np.empty(size, dtype=np.int64)
    head = 0
    tail = 0
    for p in range(size):
        if np.isfinite(out[p]):
            queue[tail] = p
            tail += 1
    while head < tail:
        p = queue[head]
        head += 1
        for k in range(4):
            q = _axis_neighbour(p, k, nx, ny, -1)
            if q >= 0 and not np.isfinite(out[q]):
                out[q] = out[p]
                queue[tail] = q
                tail += 1
    return out


FREE, PINNED, ABSENT = 1, 0, 2


@numba.njit(cache=True)
def _simulate(terrain, nx, ny, start, rigidness, time_step, iterations, convergence, di, dj, single, double,
              face_step):
    """Drop the cloth onto the inverted terrain; returns positions, free flags, steps run.

    The cloth lives in a grid padded by two absent particles on every side, so a neighbour is
    one table offset away and needs no bounds test, and a constraint is branch-free: particle p
    moves by ``d * pull_self[state[q]]`` and q by ``-d * pull_other[state[q]]`` (d = q - p), with
    the original's factors for a free or a pinned q and zero for an absent one.  Only free
    particles are stepped.
    """
    pad = 2
    wide = nx + 2 * pad
    size = wide * (ny + 2 * pad)
    state = np.full(size, ABSENT, dtype=np.int8)
    pos = np.full(size, start)
    old = np.full(size, start)
    ground = np.full(size, -np.inf)
    active = np.empty(nx * ny, dtype=np.int64)
    n_active = 0
    for j in range(ny):
        for i in range(nx):
            p = (j + pad) * wide + i + pad
            state[p] = FREE
            ground[p] = terrain[j * nx + i]
            active[n_active] = p
            n_active += 1
    offsets = dj * wide + di
    n_nb = offsets.shape[0]
    accel = -GRAVITY * time_step * time_step
    sm = single[rigidness]
    dm = double[rigidness]
    pull_self = np.zeros(3)
    pull_other = np.zeros(3)
    pull_self[FREE] = dm
    pull_other[FREE] = dm
    # A free-pinned constraint is applied from both of its ends in the original: twice.
    pull_self[PINNED] = 1.0 - (1.0 - sm) * (1.0 - sm)
    steps = 0
    for _ in range(iterations):
        steps += 1
        for a in range(n_active):
            p = active[a]
            current = pos[p]
            pos[p] = current + (current - old[p]) * (1.0 - DAMPING) + accel
            old[p] = current
        for a in range(n_active):
            p = active[a]
            here = pos[p]
            for k in range(n_nb):
                q = p + offsets[k]
                s = state[q]
                d = pos[q] - here
                here += d * pull_self[s]
                pos[q] -= d * pull_other[s]
            pos[p] = here
        max_diff = 0.0
        w = 0
        for a in range(n_active):
            p = active[a]
            d = abs(old[p] - pos[p])
            if d > max_diff:
                max_diff = d
            if pos[p] < ground[p]:
                pos[p] = ground[p]
                state[p] = PINNED
            else:
                active[w] = p
                w += 1
        n_active = w
        if n_active == 0 or (max_diff != 0.0 and max_diff < convergence):
            break
    # After the drop, ``rigidness`` constraint passes without gravity for the free particles beside a
    # face. A free particle whose inverted terrain steps by more than ``face_step`` (the class
    # threshold) to an axis neighbour sits at the foot of a face (a wall, a car's flank): its nearest
    # point is on the face, so it never pins and hangs off its pinned neighbours, sagged by the last
    # gravity steps, and points of the face's foot just above the threshold are taken for ground.
    # Relaxing only these particles pulls the sag out. Elsewhere free cloth follows a slope or
    # bridges a pit, and the same relaxation would lower it onto the slope or the objects, so the
    # rest is held in place (street frame 8.89 -> 8.64 % total error, ISPRS mean 9.09 -> 9.00 % with
    # the paper's defaults and 8.19 -> 8.01 % with the airborne set: benchmarks/ground_bench.py).
    n_move = 0
    held = np.empty(n_active, dtype=np.int64)
    n_held = 0
    for a in range(n_active):
        p = active[a]
        step = 0.0
        for k in range(4):  # the axis neighbours (the first four offsets)
            q = p + offsets[k]
            if state[q] != ABSENT:
                step = max(step, abs(ground[q] - ground[p]))
        if step > face_step:
            active[n_move] = p
            n_move += 1
        else:  # held: a pinned neighbour for the passes, free again after them
            state[p] = PINNED
            held[n_held] = p
            n_held += 1
    for _ in range(rigidness):
        w = 0
        for a in range(n_move):
            p = active[a]
            here = pos[p]
            for k in range(offsets.shape[0]):
                q = p + offsets[k]
                s = state[q]
                d = pos[q] - here
                here += d * pull_self[s]
                pos[q] -= d * pull_other[s]
            if here < ground[p]:
                here = ground[p]
                state[p] = PINNED
            else:
                active[w] = p
                w += 1
            pos[p] = here
        n_move = w
    for a in range(n_held):
        state[held[a]] = FREE
    out_pos = np.empty(nx * ny)
    out_free = np.empty(nx * ny, dtype=np.bool_)
    for j in range(ny):
        for i in range(nx):
            p = (j + pad) * wide + i + pad
            out_pos[j * nx + i] = pos[p]
            out_free[j * nx + i] = state[p] == FREE
    return out_pos, out_free, steps


@numba.njit(cache=True)
def _slope_smooth(pos, movable, terrain, nx, ny, smooth_threshold, height_threshold, min_component):
    """The original's post-processing: in each free patch larger than ``min_component``, pin
    particles next to pinned cloth where the terrain steps less than ``smooth_threshold``, then
    grow from them through the patch while the terrain stays smooth."""
    size = nx * ny
    component = np.full(size, -1, dtype=np.int64)
    members = np.empty(size, dtype=np.int64)
    queue = np.empty(size, dtype=np.int64)
    visited = np.zeros(size, dtype=np.bool_)
    n_component = 0
    for start in range(size):
        if not movable[start] or component[start] >= 0:
            continue
        # Collect the 4-connected free patch.
        count = 0
        component[start] = n_component
        members[count] = start
        count += 1
        head = 0
        while head < count:
            p = members[head]
            head += 1
            for k in range(4):
                q = _axis_neighbour(p, k, nx, ny, 1)
                if q >= 0 and movable[q] and component[q] < 0:
                    component[q] = n_component
                    members[count] = q
                    count += 1
        if count > min_component:
            # Edge particles: next to pinned cloth over smooth terrain.
            tail = 0
            for m in range(count):
                p = members[m]
                for k in range(4):
                    q = _axis_neighbour(p, k, nx, ny, 1)
                    if (q >= 0 and not movable[q] and abs(terrain[p] - terrain[q]) < smooth_threshold
                            and pos[p] - terrain[p] < height_threshold):
                        pos[p] = terrain[p]
                        movable[p] = False
                        visited[p] = True
                        queue[tail] = p
                        tail += 1
                        break
            head = 0
            while head < tail:
                p = queue[head]
                head += 1
                for k in range(4):
                    q = _axis_neighbour(p, k, nx, ny, 1)
                    if q < 0 or component[q] != n_component:
                        continue
                    if abs(terrain[p] - terrain[q]) < smooth_threshold and abs(pos[q] - terrain[q]) < height_threshold:
                        if movable[q]:
                            pos[q] = terrain[q]
                            movable[q] = False
                        if not visited[q]:
                            visited[q] = True
                            queue[tail] = q
                            tail += 1
        n_component += 1


@numba.njit(cache=True)
def _classify(x, y, h, cloth, x0, y0, res, nx, threshold):
    """Ground where the inverted point height is within ``threshold`` of the bilinear cloth."""
    n = x.shape[0]
    ground = np.empty(n, dtype=np.bool_)
    for k in range(n):
        fx = (x[k] - x0) / res
        fy = (y[k] - y0) / res
        i = int(fx)
        j = int(fy)
        tx = fx - i
        ty = fy - j
        p = j * nx + i
        c = (cloth[p] * (1 - tx) * (1 - ty) + cloth[p + 1] * tx * (1 - ty)
             + cloth[p + nx] * (1 - tx) * ty + cloth[p + nx + 1] * tx * ty)
        ground[k] = abs(c - h[k]) < threshold
    return ground


# --------------------------------------------------------------------------- Python side
@numba.njit(cache=True)
def _bilinear(grid, fx, fy):
    """``DTMGrid.sample``'s bilinear value at grid coordinates (fx, fy), term by term the same arithmetic."""
    ny, nx = grid.shape
    fx = 0.0 if fx < 0.0 else (nx - 1.0 if fx > nx - 1.0 else fx)
    fy = 0.0 if fy < 0.0 else (ny - 1.0 if fy > ny - 1.0 else fy)
    i0 = min(int(fx), max(nx - 2, 0))
    j0 = min(int(fy), max(ny - 2, 0))
    i1 = min(i0 + 1, nx - 1)
    j1 = min(j0 + 1, ny - 1)
    tx = fx - i0
    ty = fy - j0
    return (grid[j0, i0] * (1 - tx) * (1 - ty) + grid[j0, i1] * tx * (1 - ty)
            + grid[j1, i0] * (1 - tx) * ty + grid[j1, i1] * tx * ty)


@numba.njit(cache=True)
def _near_cloth(x, y, inverted, cloth, slope, x0, y0, res, threshold, scalar):
    """Ground where the cloth lies within ``threshold + scalar * slope`` of a point, both grids sampled
    bilinearly as ``DTMGrid.sample`` does: one pass, no per-point float64 temporaries."""
    out = np.empty(x.shape[0], dtype=np.bool_)
    for k in range(x.shape[0]):
        fx = (x[k] - x0) / res
        fy = (y[k] - y0) / res
        out[k] = abs(_bilinear(cloth, fx, fy) - inverted[k]) < threshold + scalar * _bilinear(slope, fx, fy)
    return out


def _cloth_grid(xy_min, xy_max, res):
    x0 = xy_min[0] - CLOTH_BUFFER_CELLS * res
    y0 = xy_min[1] - CLOTH_BUFFER_CELLS * res
    nx = int(np.floor((xy_max[0] - xy_min[0]) / res)) + 2 * CLOTH_BUFFER_CELLS
    ny = int(np.floor((xy_max[1] - xy_min[1]) / res)) + 2 * CLOTH_BUFFER_CELLS
    from ..params import check_memory

    # per particle: position, old position, terrain, ground height, state, queues (about 60 bytes)
    check_memory(60.0 * nx * ny, f"CSF: a {res:g} m cloth over {xy_max[0] - xy_min[0]:.0f} x {xy_max[1] - xy_min[1]:.0f} m "
                 f"({nx} x {ny} particles)", "use a larger cloth_resolution (--csf-cloth-resolution) or tile_size")
    if nx * ny > MAX_GRID_CELLS:
        raise ParameterError(f"CSF: a {res:g} m cloth over this area needs {nx} x {ny} particles; "
                             "use a larger cloth_resolution or tile_size")
    return x0, y0, nx, ny


def _run_cloth(xyz: np.ndarray, params: CSFParams, timings: dict):
    """One cloth over the whole of ``xyz``: ground mask, cloth heights (ny, nx), origin, steps."""
    res = float(params.cloth_resolution)
    t = time.perf_counter()
    x = xyz[:, 0]
    y = xyz[:, 1]
    inverted = -xyz[:, 2]
    xmin, ymin, xmax, ymax, zmin = _bounds(xyz)
    x0, y0, nx, ny = _cloth_grid((xmin, ymin), (xmax, ymax), res)
    from ..params import check_work

    # at worst (no convergence) every particle moves in every step
    check_work(float(nx) * ny * params.iterations, f"CSF: {params.iterations} steps of a {nx} x {ny} cloth",
               "use fewer iterations (--csf-iterations) or a coarser cloth (--csf-cloth-resolution)")
    lowest = params.collision_height == "lowest"
    terrain = _fill_holes(_rasterize(x, y, inverted, x0, y0, res, nx, ny, lowest), nx, ny, lowest)
    t1 = time.perf_counter()
    pos, movable, steps = _simulate(terrain, nx, ny, float(-zmin + CLOTH_START_OFFSET),
                                    int(params.rigidness), float(params.time_step), int(params.iterations),
                                    float(params.convergence_threshold), _NEIGHBOUR_DI, _NEIGHBOUR_DJ,
                                    SINGLE_MOVE, DOUBLE_MOVE, float(params.class_threshold))
    t2 = time.perf_counter()
    if params.slope_smooth:
        _slope_smooth(pos, movable, terrain, nx, ny, float(params.height_diff_threshold), 9999.0,
                      MIN_COMPONENT_FOR_SLOPE_SMOOTH)
    t3 = time.perf_counter()
    mask = _classify(x, y, inverted, pos, x0, y0, res, nx, float(params.class_threshold))
    if params.slope_scalar > 0:
        # Steep terrain: the cloth lags behind the slope, so allow more distance where it is steep.
        cloth = pos.reshape(ny, nx)
        gy, gx = np.gradient(cloth, res)
        mask = _near_cloth(x, y, inverted, np.ascontiguousarray(cloth), np.hypot(gx, gy), float(x0), float(y0), res,
                           float(params.class_threshold), float(params.slope_scalar))
    t4 = time.perf_counter()
    log.debug("CSF: %d points, %d x %d cloth at %g m, %d steps, %d particles free", len(xyz), nx, ny, res, steps,
              int(movable.sum()))
    for key, dt in (("rasterize", t1 - t), ("simulate", t2 - t1), ("slope_smooth", t3 - t2), ("classify", t4 - t3)):
        timings[key] = timings.get(key, 0.0) + dt
    return mask, -pos.reshape(ny, nx), (x0, y0), steps


def cloth_simulation_filter(cloud, params: CSFParams | None = None) -> GroundResult:
    """Classify ground with the Cloth Simulation Filter; the result carries the cloth as a DTM.

    Parameters
    ----------
    cloud : Cloud or (N, 3) array
        The points, in metres.
    params : CSFParams, optional
        The filter's settings; None takes the paper's defaults.

    Returns
    -------
    GroundResult
        The ground mask, the cloth as ``surface``, the parameters, timings, ``info["steps"]`` (simulation
        steps) and ``info["tiles"]``.
    """
    params = params or CSFParams()
    xyz = coordinates(cloud, "CSF")
    timings: dict[str, float] = {}
    crs = getattr(cloud, "crs", None)
    xmin, ymin, xmax, ymax, _ = _bounds(xyz)
    if params.tile_size <= 0 or max(xmax - xmin, ymax - ymin) <= params.tile_size:
        mask, heights, origin, steps = _run_cloth(xyz, params, timings)
        surface = DTMGrid(origin, params.cloth_resolution, heights, crs=crs)
        return GroundResult(mask, "csf", surface, params, timings, {"steps": steps, "tiles": 1})
    return _csf_tiled(xyz, params, timings, crs)


def _csf_tiled(xyz, params: CSFParams, timings, crs) -> GroundResult:
    """Tiles on a grid aligned with the cloth: each tile runs its own cloth over the tile plus
    ``tile_overlap``; a point takes the label of the tile it falls in, the surface the tile's core."""
    res = params.cloth_resolution
    lo = xyz[:, :2].min(axis=0)
    hi = xyz[:, :2].max(axis=0)
    x0, y0, nx, ny = _cloth_grid(lo, hi, res)
    heights = np.full((ny, nx), np.nan)
    mask = np.zeros(len(xyz), dtype=bool)
    core_cells = max(int(round(params.tile_size / res)), 1)
    halo = params.tile_overlap
    tile_i = np.floor((xyz[:, 0] - x0) / (core_cells * res)).astype(np.int64)
    tile_j = np.floor((xyz[:, 1] - y0) / (core_cells * res)).astype(np.int64)
    n_tiles = 0
    steps = 0
    for tj in range(int(tile_j.max()) + 1):
        for ti in range(int(tile_i.max()) + 1):
            core = (tile_i == ti) & (tile_j == tj)
            if not core.any():
                continue
            cx0 = x0 + ti * core_cells * res
            cy0 = y0 + tj * core_cells * res
            cx1 = cx0 + core_cells * res
            cy1 = cy0 + core_cells * res
            inside = ((xyz[:, 0] >= cx0 - halo) & (xyz[:, 0] < cx1 + halo)
                      & (xyz[:, 1] >= cy0 - halo) & (xyz[:, 1] < cy1 + halo))
            idx = np.flatnonzero(inside)
            if len(idx) < 3:
                continue
            tile_mask, tile_heights, (tx0, ty0), tile_steps = _run_cloth(xyz[idx], params, timings)
            n_tiles += 1
            steps = max(steps, tile_steps)
            core_in_tile = core[idx]
            mask[idx[core_in_tile]] = tile_mask[core_in_tile]
            # Copy the tile's cloth into the global grid over the tile's core nodes.
            surface = DTMGrid((tx0, ty0), res, tile_heights)
            gi0 = ti * core_cells
            gj0 = tj * core_cells
            gi1 = min(gi0 + core_cells, nx)
            gj1 = min(gj0 + core_cells, ny)
            gx = x0 + res * np.arange(gi0, gi1)
            gy = y0 + res * np.arange(gj0, gj1)
            gxx, gyy = np.meshgrid(gx, gy)
            heights[gj0:gj1, gi0:gi1] = surface.sample(gxx, gyy)
    return GroundResult(mask, "csf", DTMGrid((x0, y0), res, heights, crs=crs), params, timings,
                        {"steps": steps, "tiles": n_tiles})
