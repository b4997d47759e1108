"""Exact, vectorised ray casting against a street scene (numba kernels).

Two kinds of geometry:

* **Objects** are analytic primitives (oriented boxes, vertical cylinders, ellipsoids), each with
  a class, an instance id and a material. Rays find them through a uniform 2D grid over the
  primitives' plan footprints, walked cell by cell with a 2D DDA (Amanatides & Woo), so the cost
  per ray depends on the few primitives along its path, not on the size of the scene.
* **The ground** (road, sidewalk, curb, terrain) is a height field defined analytically along a
  curved centerline: a point's station ``s`` and signed lateral offset ``d`` (left positive) give
  the height through the cross-section profile (crossfall, curb step, ramp, sidewalk, terrain).
  There is no closed-form ray intersection with such a surface (the station of a point along a
  curved polyline is itself a nearest-segment search), so rays **march** it: each step is the
  current height gap divided by the fastest rate at which the gap can close (the ray's descent
  plus a bound ``slope_bound`` on the surface slope times its horizontal speed), which is safe on
  the continuous parts and converges geometrically towards the surface; once a step ends below
  the surface, **bisection** pins the crossing to well below a millimetre. Curbs are vertical
  steps (no slope bound holds there): a step that jumps past a curb still ends below the sidewalk
  and bisection then converges onto the discontinuity itself; such a hit, where the surface
  height jumps across the final bracket, is a curb face (CURB). Per-segment planes would be exact
  too but need a case per profile piece and per curved segment; marching handles every profile
  with one code path (``benchmarks/simulate_bench.py`` times it).

Every hit gets a class, an instance (0 for the ground) and a material; road hits are checked
against the painted markings, which are rectangles in (s, d).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .geometry import (  # noqa: F401  (constants shared with the scene generator)
    BOX, CYLINDER, ELLIPSOID, JUNCTION, M_ASPHALT, M_CONCRETE, M_CURBSTONE, M_GRASS, M_NONE, M_PAINT, M_WHITE, N_SC,
    RAMP, SC_CROSSFALL, SC_HALF_WIDTH, SC_SLOPE_BOUND, SC_SW_SLOPE, SC_TAPER, SC_TERRAIN_SLOPE, SC_UND_AMP,
    SC_UND_PHASE, SC_ZMAX, SC_ZMIN, SIDEWALK, VERGE, _CURB, _GROUND, _MARKING, _ROAD, _SIDEWALK,
)

_TMIN = 1e-6
_INF = np.inf


# ---------------------------------------------------------------------------------------------
# ground: centerline location and cross-section profile
# ---------------------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _locate(cl, x, y, i):
    """Station s, signed lateral offset d (left +), centerline height z and segment of (x, y).

    ``i`` is a hint (the segment of a nearby point): the walk moves one way only, so it stops at
    the first local minimum; rays call this with the segment of their previous sample.
    cl columns: x, y, z, s, tx, ty, length, grade.
    """
    nseg = cl.shape[0] - 1
    if i < 0:
        i = 0
    if i > nseg - 1:
        i = nseg - 1
    direction = 0
    u = 0.0
    for _ in range(nseg + 1):
        u = (x - cl[i, 0]) * cl[i, 4] + (y - cl[i, 1]) * cl[i, 5]
        if u < 0.0 and i > 0 and direction <= 0:
            i -= 1
            direction = -1
            continue
        if u > cl[i, 6] and i < nseg - 1 and direction >= 0:
            i += 1
            direction = 1
            continue
        break
    tx = cl[i, 4]
    ty = cl[i, 5]
    rx = x - cl[i, 0]
    ry = y - cl[i, 1]
    cross = tx * ry - ty * rx
    uc = u
    # the street extends straight beyond both ends; inside, clamp to the segment
    if i > 0 and uc < 0.0:
        uc = 0.0
    if i < nseg - 1 and uc > cl[i, 6]:
        uc = cl[i, 6]
    if uc != u:
        px = rx - uc * tx
        py = ry - uc * ty
        d = math.sqrt(px * px + py * py)
        if cross < 0.0:
            d = -d
    else:
        d = cross
    s = cl[i, 3] + uc
    zc = cl[i, 2] + uc * cl[i, 7]
    return s, d, zc, i


@njit(cache=True, inline="always")
def _section(sec_s, nsec, side, s):
    """Index of the section of ``side`` containing station s (binary search, clamped)."""
    lo = 0
    hi = nsec[side] - 1
    if s <= sec_s[side, 0]:
        return 0
    while lo < hi:
        mid = (lo + hi + 1) >> 1
        if sec_s[side, mid] <= s:
            lo = mid
        else:
            hi = mid - 1
    return lo


@njit(cache=True, inline="always")
def _terrain(sc, s, u):
    """Terrain height above the outer edge of the cross-section at distance u beyond it."""
    ramp_in = u * 0.5
    if ramp_in > 1.0:
        ramp_in = 1.0
    uu = u
    if uu > 12.0:
        uu = 12.0
    # grass is not paved: a centimetre-scale tussock texture (smooth enough for the secant search)
    texture = 0.012 * math.sin(5.3 * s + 1.7 * u) * math.sin(4.1 * u - 2.3 * s) * min(u * 4.0, 1.0)
    return (sc[SC_TERRAIN_SLOPE] * uu + sc[SC_UND_AMP] * math.sin(0.13 * s + sc[SC_UND_PHASE]) * math.sin(0.7 * u) * ramp_in
            + texture)


@njit(cache=True, inline="always")
def _profile(sec_s, sec_v, nsec, sc, s, d):
    """Height of the surface above the centerline height at (s, d), its class and material."""
    a = abs(d)
    half = sc[SC_HALF_WIDTH]
    cf = sc[SC_CROSSFALL]
    if a <= half:
        return -cf * a, _ROAD, M_ASPHALT
    side = 0 if d > 0.0 else 1
    k = _section(sec_s, nsec, side, s)
    kind = int(sec_v[side, k, 0])
    edge = -cf * half
    u = a - half
    if kind == JUNCTION:
        return edge - 0.005 * min(u, 10.0), _ROAD, M_ASPHALT
    if kind == VERGE:
        return edge - 0.03 * min(u, 1.0) + _terrain(sc, s, u), _GROUND, M_GRASS
    hc = sec_v[side, k, 1]
    width = sec_v[side, k, 2]
    if kind == RAMP:
        # the curb step tapers to nothing inside the ramp; the rest of the rise is a smooth ramp
        f = min(s - sec_s[side, k], sec_s[side, k + 1] - s) / sc[SC_TAPER]
        if f < 0.0:
            f = 0.0
        if f > 1.0:
            f = 1.0
        step = hc * (1.0 - f)
        r = u / sec_v[side, k, 3]
        if r > 1.0:
            r = 1.0
        base = edge + step + (hc - step) * r * r * (3.0 - 2.0 * r)
    else:
        base = edge + hc
    if u <= width:
        return base + sc[SC_SW_SLOPE] * u, _SIDEWALK, M_CONCRETE
    return base + sc[SC_SW_SLOPE] * width + _terrain(sc, s, u - width), _GROUND, M_GRASS


@njit(cache=True, inline="always")
def _height(cl, sec_s, sec_v, nsec, sc, x, y, i):
    s, d, zc, i = _locate(cl, x, y, i)
    h, cls, mat = _profile(sec_s, sec_v, nsec, sc, s, d)
    return zc + h, cls, mat, i, s, d


@njit(cache=True)
def ground_height_kernel(cl, sec_s, sec_v, nsec, sc, x, y, hints, out_z, out_cls, out_s, out_d):
    """Ground height, class, station and offset under plan points, written into the ``out_`` arrays.

    Parameters
    ----------
    cl, sec_s, sec_v, nsec, sc :
        The scene's centerline, cross-section tables and scalars (``Scene._cl``, ``_sec_s``,
        ``_sec_v``, ``_nsec``, ``_sc``).
    x, y : (N,) arrays
        Plan points.
    hints : (N,) array of int
        Centerline vertex each point's station search starts from.
    out_z, out_cls, out_s, out_d : (N,) arrays
        Receive the height, the surface class, the station and the signed lateral offset.

    Returns
    -------
    None
    """
    for k in range(x.shape[0]):
        z, cls, mat, i, s, d = _height(cl, sec_s, sec_v, nsec, sc, x[k], y[k], hints[k])
        out_z[k] = z
        out_cls[k] = cls
        out_s[k] = s
        out_d[k] = d


@njit(cache=True)
def station_kernel(cl, x, y, hints, out_s, out_d, out_segment):
    """Station, signed lateral offset and centerline segment of plan points (the walk of
    ``_locate`` from each hint), without the cross-section's height.

    Parameters
    ----------
    cl : array
        The scene's centerline (``Scene._cl``).
    x, y : (N,) arrays
        Plan points.
    hints : (N,) array of int
        Centerline vertex each search starts from.
    out_s, out_d, out_segment : (N,) arrays
        Receive the station, the offset and the segment index.

    Returns
    -------
    None
    """
    for k in range(x.shape[0]):
        s, d, zc, i = _locate(cl, x[k], y[k], hints[k])
        out_s[k] = s
        out_d[k] = d
        out_segment[k] = i


@njit(cache=True)
def profile_kernel(sec_s, sec_v, nsec, sc, s, d, out_h, out_cls):
    """Cross-section height and class at stations s and offsets d (no centerline needed).

    Parameters
    ----------
    sec_s, sec_v, nsec, sc :
        The scene's cross-section tables and scalars.
    s, d : (N,) arrays
        Stations and signed lateral offsets, m.
    out_h, out_cls : (N,) arrays
        Receive the height above the centerline and the surface class.

    Returns
    -------
    None
    """
    for k in range(s.shape[0]):
        h, cls, mat = _profile(sec_s, sec_v, nsec, sc, s[k], d[k])
        out_h[k] = h
        out_cls[k] = cls


# ---------------------------------------------------------------------------------------------
# markings: rectangles in (s, d), bucketed by station
# ---------------------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _wear_hash(s, d):
    # blotchy 5 cm cells: worn paint comes off in patches, not per point
    qs = math.floor(s * 20.0)
    qd = math.floor(d * 20.0)
    v = math.sin(qs * 12.9898 + qd * 78.233) * 43758.5453
    return v - math.floor(v)


@njit(cache=True, inline="always")
def _marking_at(mk, mk_start, mk_items, mk_meta, s, d):
    """Index of the marking under (s, d) or -1. mk columns: s0, s1, d0, d1, is_marking, wear."""
    b = int(math.floor((s - mk_meta[0]) / mk_meta[1]))
    if b < 0 or b >= mk_start.shape[0] - 1:
        return -1
    for j in range(mk_start[b], mk_start[b + 1]):
        m = mk_items[j]
        if mk[m, 0] <= s <= mk[m, 1] and mk[m, 2] <= d <= mk[m, 3]:
            return m
    return -1


# ---------------------------------------------------------------------------------------------
# primitives
# ---------------------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _slab(p, v, e, this_axis, tnear, tfar, axis, sign):
    """One slab (|coordinate| <= e along one box axis) of the slab test of a ray against a box.

    ``p`` and ``v`` are the ray's origin and direction along that axis in the box frame; ``tnear``,
    ``tfar``, ``axis`` and ``sign`` are the entry/exit distances so far, the axis of the entry face
    and the sign of its outward normal. Returns (False, ...) when a ray parallel to the slab lies
    outside it, else True and the entry/exit narrowed by this slab.
    """
    if abs(v) < 1e-12:
        if p < -e or p > e:
            return False, tnear, tfar, axis, sign
        return True, tnear, tfar, axis, sign
    t1 = (-e - p) / v
    t2 = (e - p) / v
    sg = -1.0
    if t1 > t2:
        t1, t2 = t2, t1
        sg = 1.0
    if t1 > tnear:
        tnear = t1
        axis = this_axis
        sign = sg
    if t2 < tfar:
        tfar = t2
    return True, tnear, tfar, axis, sign


@njit(cache=True)
def _hit_prim(pf, p, ox, oy, oz, dx, dy, dz):
    """Nearest entry distance of the ray into primitive p (inf if none) and the surface normal.

    pf columns: type, cx, cy, cz, ex, ey, ez, cos(yaw), sin(yaw). A ray that starts inside a
    primitive ignores it (a sensor inside a passing car or a crown sees out, not a wall at 0 m).
    """
    typ = int(pf[p, 0])
    c = pf[p, 7]
    sn = pf[p, 8]
    rx = ox - pf[p, 1]
    ry = oy - pf[p, 2]
    px = rx * c + ry * sn
    py = -rx * sn + ry * c
    pz = oz - pf[p, 3]
    vx = dx * c + dy * sn
    vy = -dx * sn + dy * c
    vz = dz
    ex = pf[p, 4]
    ey = pf[p, 5]
    ez = pf[p, 6]
    if typ == BOX:
        tnear = -_INF
        tfar = _INF
        axis = -1
        sign = 0.0
        in_x, tnear, tfar, axis, sign = _slab(px, vx, ex, 0, tnear, tfar, axis, sign)
        in_y, tnear, tfar, axis, sign = _slab(py, vy, ey, 1, tnear, tfar, axis, sign)
        in_z, tnear, tfar, axis, sign = _slab(pz, vz, ez, 2, tnear, tfar, axis, sign)
        if not (in_x and in_y and in_z) or tnear > tfar or tnear < _TMIN:
            return _INF, 0.0, 0.0, 0.0
        lx = 0.0
        ly = 0.0
        lz = 0.0
        if axis == 0:
            lx = sign
        elif axis == 1:
            ly = sign
        else:
            lz = sign
        return tnear, lx * c - ly * sn, lx * sn + ly * c, lz
    if typ == CYLINDER:
        r = ex
        best = _INF
        nx = 0.0
        ny = 0.0
        nz = 0.0
        if px * px + py * py <= r * r and abs(pz) <= ez:
            return _INF, 0.0, 0.0, 0.0
        a = vx * vx + vy * vy
        if a > 1e-18:
            b = px * vx + py * vy
            cc = px * px + py * py - r * r
            disc = b * b - a * cc
            if disc >= 0.0:
                t = (-b - math.sqrt(disc)) / a
                if t > _TMIN:
                    z = pz + t * vz
                    if -ez <= z <= ez:
                        best = t
                        hx = (px + t * vx) / r
                        hy = (py + t * vy) / r
                        nx = hx * c - hy * sn
                        ny = hx * sn + hy * c
                        nz = 0.0
        if abs(vz) > 1e-12:
            for capz in (ez, -ez):
                t = (capz - pz) / vz
                if _TMIN < t < best:
                    hx = px + t * vx
                    hy = py + t * vy
                    if hx * hx + hy * hy <= r * r:
                        best = t
                        nx = 0.0
                        ny = 0.0
                        nz = 1.0 if capz > 0.0 else -1.0
        return best, nx, ny, nz
    # ellipsoid: scale to the unit sphere
    qx = px / ex
    qy = py / ey
    qz = pz / ez
    wx = vx / ex
    wy = vy / ey
    wz = vz / ez
    cc = qx * qx + qy * qy + qz * qz - 1.0
    if cc <= 0.0:
        return _INF, 0.0, 0.0, 0.0
    a = wx * wx + wy * wy + wz * wz
    b = qx * wx + qy * wy + qz * wz
    disc = b * b - a * cc
    if disc < 0.0:
        return _INF, 0.0, 0.0, 0.0
    t = (-b - math.sqrt(disc)) / a
    if t < _TMIN:
        return _INF, 0.0, 0.0, 0.0
    gx = (qx + t * wx) / ex
    gy = (qy + t * wy) / ey
    gz = (qz + t * wz) / ez
    norm = math.sqrt(gx * gx + gy * gy + gz * gz)
    gx /= norm
    gy /= norm
    gz /= norm
    return t, gx * c - gy * sn, gx * sn + gy * c, gz


@njit(cache=True)
def build_grid(pf, x0, y0, cell, nx, ny):
    """CSR lists of the primitives whose plan bounding box overlaps each grid cell.

    Parameters
    ----------
    pf : (P, F) array
        The primitives' float table (type, centre, sizes, orientation).
    x0, y0 : float
        The grid's lower-left corner, m.
    cell : float
        Cell size, m.
    nx, ny : int
        Cells along x and y.

    Returns
    -------
    tuple of arrays
        (cell_start (nx*ny + 1,), cell_items: primitive indices, cell k's from cell_start[k] to
        cell_start[k + 1]; lowest and highest z of each cell's primitives (nx*ny,), inf/-inf for none).
    """
    n = pf.shape[0]
    lo_x = np.empty(n, np.int64)
    hi_x = np.empty(n, np.int64)
    lo_y = np.empty(n, np.int64)
    hi_y = np.empty(n, np.int64)
    counts = np.zeros(nx * ny + 1, np.int64)
    for p in range(n):
        typ = int(pf[p, 0])
        if typ == BOX:
            rad_x = abs(pf[p, 4] * pf[p, 7]) + abs(pf[p, 5] * pf[p, 8])
            rad_y = abs(pf[p, 4] * pf[p, 8]) + abs(pf[p, 5] * pf[p, 7])
        elif typ == CYLINDER:
            rad_x = pf[p, 4]
            rad_y = pf[p, 4]
        else:
            rad_x = max(pf[p, 4], pf[p, 5])
            rad_y = rad_x
        a = int(math.floor((pf[p, 1] - rad_x - x0) / cell))
        b = int(math.floor((pf[p, 1] + rad_x - x0) / cell))
        c = int(math.floor((pf[p, 2] - rad_y - y0) / cell))
        d = int(math.floor((pf[p, 2] + rad_y - y0) / cell))
        lo_x[p] = max(a, 0)
        hi_x[p] = min(b, nx - 1)
        lo_y[p] = max(c, 0)
        hi_y[p] = min(d, ny - 1)
        for gy in range(lo_y[p], hi_y[p] + 1):
            for gx in range(lo_x[p], hi_x[p] + 1):
                counts[gy * nx + gx + 1] += 1
    zlo = np.full(nx * ny, np.inf)
    zhi = np.full(nx * ny, -np.inf)
    for p in range(n):
        typ = int(pf[p, 0])
        if typ == BOX:
            # a yawed box is upright: its z extent is ez
            bot = pf[p, 3] - pf[p, 6]
            top = pf[p, 3] + pf[p, 6]
        else:
            bot = pf[p, 3] - pf[p, 6]
            top = pf[p, 3] + pf[p, 6]
        for gy in range(lo_y[p], hi_y[p] + 1):
            for gx in range(lo_x[p], hi_x[p] + 1):
                k = gy * nx + gx
                zlo[k] = min(zlo[k], bot)
                zhi[k] = max(zhi[k], top)
    for k in range(nx * ny):
        counts[k + 1] += counts[k]
    items = np.empty(counts[nx * ny], np.int64)
    fill = counts[:-1].copy()
    for p in range(n):
        for gy in range(lo_y[p], hi_y[p] + 1):
            for gx in range(lo_x[p], hi_x[p] + 1):
                k = gy * nx + gx
                items[fill[k]] = p
                fill[k] += 1
    return counts, items, zlo, zhi


@njit(cache=True, inline="always")
def _clip_to_slab(o, d, lo, hi, t0, t1):
    """Clip the ray interval [t0, t1] to lo <= o + t d <= hi along one axis.

    Returns (False, t0, t1) when a ray parallel to the axis lies outside, else True and the clipped
    interval (which may be empty: t0 > t1).
    """
    if abs(d) < 1e-12:
        return not (o < lo or o > hi), t0, t1
    ta = (lo - o) / d
    tb = (hi - o) / d
    if ta > tb:
        ta, tb = tb, ta
    return True, max(t0, ta), min(t1, tb)


@njit(cache=True, inline="always")
def _dda_start(o, d, i, lo, cell):
    """Amanatides & Woo set-up along one axis for a ray in cell ``i`` of a grid starting at ``lo``.

    Returns (step, t_max, t_delta): the cell step (+1, -1 or 0), the ray distance to the first cell
    boundary and the distance between boundaries (inf for a ray parallel to the axis).
    """
    if d > 1e-12:
        return 1, ((i + 1) * cell + lo - o) / d, cell / d
    if d < -1e-12:
        return -1, (i * cell + lo - o) / d, -cell / d
    return 0, _INF, _INF


@njit(cache=True)
def _objects(pf, grid_meta, cell_start, cell_items, cell_zlo, cell_zhi, ox, oy, oz, dx, dy, dz, t_limit):
    """Nearest primitive along the ray within t_limit: (t, primitive, nx, ny, nz)."""
    best = _INF
    best_p = -1
    bnx = 0.0
    bny = 0.0
    bnz = 0.0
    if pf.shape[0] == 0:
        return best, best_p, bnx, bny, bnz
    x0 = grid_meta[0]
    y0 = grid_meta[1]
    cell = grid_meta[2]
    nx = int(grid_meta[3])
    ny = int(grid_meta[4])
    x1 = x0 + nx * cell
    y1 = y0 + ny * cell
    # clip the ray to the grid rectangle
    t0 = 0.0
    t1 = t_limit
    in_x, t0, t1 = _clip_to_slab(ox, dx, x0, x1, t0, t1)
    in_y, t0, t1 = _clip_to_slab(oy, dy, y0, y1, t0, t1)
    if not (in_x and in_y) or t0 > t1:
        return best, best_p, bnx, bny, bnz
    ix = int((ox + t0 * dx - x0) / cell)
    iy = int((oy + t0 * dy - y0) / cell)
    ix = min(max(ix, 0), nx - 1)
    iy = min(max(iy, 0), ny - 1)
    step_x, t_max_x, t_delta_x = _dda_start(ox, dx, ix, x0, cell)
    step_y, t_max_y, t_delta_y = _dda_start(oy, dy, iy, y0, cell)
    z_top = grid_meta[5]
    t_in = t0
    while True:
        k = iy * nx + ix
        t_exit = min(t_max_x, t_max_y)
        # skip cells whose primitives lie wholly above or below the ray's pass through them
        za = oz + t_in * dz
        zb = oz + min(t_exit, t1) * dz
        if za > zb:
            za, zb = zb, za
        if zb < cell_zlo[k] or za > cell_zhi[k]:
            pass
        else:
            for j in range(cell_start[k], cell_start[k + 1]):
                p = cell_items[j]
                t, hx, hy, hz = _hit_prim(pf, p, ox, oy, oz, dx, dy, dz)
                if t < best and t <= t_limit:
                    best = t
                    best_p = p
                    bnx = hx
                    bny = hy
                    bnz = hz
        if best <= t_exit or t_exit > t1:
            break
        if dz > 0.0 and oz + t_exit * dz > z_top:
            break
        t_in = t_exit
        if t_max_x < t_max_y:
            ix += step_x
            if ix < 0 or ix >= nx:
                break
            t_max_x += t_delta_x
        else:
            iy += step_y
            if iy < 0 or iy >= ny:
                break
            t_max_y += t_delta_y
    return best, best_p, bnx, bny, bnz


# ---------------------------------------------------------------------------------------------
# the kernel
# ---------------------------------------------------------------------------------------------
@njit(cache=True)
def _ground(cl, sec_s, sec_v, nsec, sc, ox, oy, oz, dx, dy, dz, hint, t_start, t_stop):
    """March the ray over the ground height field in [t_start, t_stop], then pin the crossing.

    Returns (t, class, material, s, d, face); t is inf where the ray stays above the ground.
    """
    slope_bound = sc[SC_SLOPE_BOUND]
    t_ground = _INF
    g_cls = 0
    g_mat = 0
    g_s = 0.0
    g_d = 0.0
    face = False
    i = hint
    if t_start < t_stop:
        hl = math.sqrt(dx * dx + dy * dy)
        # the fastest the gap between ray and ground can close
        rate = slope_bound * hl - dz
        climbing = rate <= 1e-9
        if climbing:
            rate = 1e-9

        t = t_start
        z_s, c_s, m_s, i, s_s, d_s = _height(cl, sec_s, sec_v, nsec, sc, ox + t * dx, oy + t * dy, i)
        gap = oz + t * dz - z_s
        # a ray climbing faster than the ground can rise, from higher than any curb, never meets it
        if climbing and gap > 0.3:
            gap = -1.0
        if gap > 0.0:
            while True:
                # a long minimum step is safe here: overshooting past a curb still ends below the
                # sidewalk (a descending ray only gets lower), and the bracket is then pinned exactly
                step = gap / rate
                if step < 0.5:
                    step = 0.5
                elif step > 8.0:
                    step = 8.0
                tn = t + step
                last = False
                if tn >= t_stop:
                    tn = t_stop
                    last = True
                z_n, c_n, m_n, i, s_n, d_n = _height(cl, sec_s, sec_v, nsec, sc, ox + tn * dx, oy + tn * dy, i)
                gap_n = oz + tn * dz - z_n
                if gap_n <= 0.0:
                    lo = t
                    hi = tn
                    z_lo = z_s
                    z_hi = z_n
                    g_lo = gap
                    g_hi = gap_n
                    c_hi = c_n
                    m_hi = m_n
                    s_hi = s_n
                    d_hi = d_n
                    # secant steps (one suffices on a plane) alternating with bisection
                    # steps (which always shrink the bracket, and converge onto curb faces)
                    converged = False
                    for it in range(40):
                        if (it & 1) == 0 and g_lo - g_hi > 0.0:
                            mid = lo + (hi - lo) * g_lo / (g_lo - g_hi)
                            margin = 1e-3 * (hi - lo)
                            if mid < lo + margin:
                                mid = lo + margin
                            elif mid > hi - margin:
                                mid = hi - margin
                        else:
                            mid = 0.5 * (lo + hi)
                        z_m, c_m, m_m, i, s_m, d_m = _height(cl, sec_s, sec_v, nsec, sc, ox + mid * dx, oy + mid * dy, i)
                        g_m = oz + mid * dz - z_m
                        if abs(g_m) < 2e-5:
                            converged = True
                            lo = mid
                            hi = mid
                            c_hi = c_m
                            m_hi = m_m
                            s_hi = s_m
                            d_hi = d_m
                            break
                        if g_m > 0.0:
                            lo = mid
                            z_lo = z_m
                            g_lo = g_m
                        else:
                            hi = mid
                            z_hi = z_m
                            g_hi = g_m
                            c_hi = c_m
                            m_hi = m_m
                            s_hi = s_m
                            d_hi = d_m
                        if hi - lo < 2e-4:
                            break
                    # a height jump across a sub-millimetre bracket is a vertical face
                    face = (not converged) and (z_hi - z_lo) > 0.01 and c_hi != _ROAD
                    if converged:
                        t_ground = lo
                    elif face or g_lo - g_hi <= 0.0:
                        t_ground = 0.5 * (lo + hi)
                    else:
                        t_ground = lo + (hi - lo) * g_lo / (g_lo - g_hi)
                    g_cls = c_hi
                    g_mat = m_hi
                    g_s = s_hi
                    g_d = d_hi
                    break
                if last:
                    break
                t = tn
                gap = gap_n
                z_s = z_n
    return t_ground, g_cls, g_mat, g_s, g_d, face


@njit(cache=True, parallel=True)
def raycast_kernel(origins, dirs, t_max, hints,
                   cl, sec_s, sec_v, nsec, sc,
                   mk, mk_start, mk_items, mk_meta,
                   pf, pi, grid_meta, cell_start, cell_items, cell_zlo, cell_zhi, pcol, mat_rgb,
                   out_t, out_cls, out_inst, out_mat, out_prim, out_mark, out_normal, out_point, out_color):
    """The first surface each ray meets (ground marched and bisected, primitives through the grid).

    Every output is written per ray, in parallel over the rays.

    Parameters
    ----------
    origins, dirs : (N, 3) arrays
        Ray origins and unit directions.
    t_max : float
        Longest ray, m.
    hints : (N,) array of int
        Centerline vertex each ray's station search starts from.
    cl, sec_s, sec_v, nsec, sc :
        The scene's centerline, cross-section tables and (local) scalars.
    mk, mk_start, mk_items, mk_meta :
        The packed road markings (rectangles in (s, d)) and their lookup by station.
    pf, pi, grid_meta, cell_start, cell_items, cell_zlo, cell_zhi :
        The primitives (float and integer tables) and their grid (:func:`build_grid`; ``grid_meta`` =
        x0, y0, cell, nx, ny, top z).
    pcol, mat_rgb :
        Colour per primitive and per material.
    out_t, out_cls, out_inst, out_mat, out_prim, out_mark, out_normal, out_point, out_color :
        Receive per ray: distance (inf: no hit), class, instance (0: ground), material, primitive
        (-1: ground), marking (-1: none), normal, hit point and colour.

    Returns
    -------
    None
    """
    n = origins.shape[0]
    zmax = sc[SC_ZMAX]
    zmin = sc[SC_ZMIN]
    for r in prange(n):
        ox = origins[r, 0]
        oy = origins[r, 1]
        oz = origins[r, 2]
        dx = dirs[r, 0]
        dy = dirs[r, 1]
        dz = dirs[r, 2]
        hl = math.sqrt(dx * dx + dy * dy)
        # the ground lies within [zmin, zmax]: march only where the ray is inside that band
        t_start = 0.0
        t_stop = t_max
        if dz < 0.0:
            if oz > zmax:
                t_start = (oz - zmax) / -dz
            t_stop = min(t_stop, (oz - zmin) / -dz + 1e-6) if oz > zmin else -1.0
        elif dz > 0.0:
            t_stop = -1.0 if oz > zmax else min(t_stop, (zmax - oz) / dz + 1e-6)
        elif oz > zmax or oz < zmin:
            t_stop = -1.0
        # a descending ray usually ends on the ground: find that first and walk the object grid
        # only up to it; a rising ray can only meet the ground beyond the objects in its way
        # _ground is (inf, 0, 0, 0, 0, False) over an empty interval
        if dz < 0.0:
            t_ground, g_cls, g_mat, g_s, g_d, face = _ground(cl, sec_s, sec_v, nsec, sc, ox, oy, oz, dx, dy, dz,
                                                             hints[r], t_start, t_stop)
            t_lim = min(t_max, t_ground, max(t_stop, 0.0))
            t_obj, prim, nx, ny, nz = _objects(pf, grid_meta, cell_start, cell_items, cell_zlo, cell_zhi,
                                               ox, oy, oz, dx, dy, dz, t_lim)
            t_end = min(t_obj, t_max)
        else:
            t_obj, prim, nx, ny, nz = _objects(pf, grid_meta, cell_start, cell_items, cell_zlo, cell_zhi,
                                               ox, oy, oz, dx, dy, dz, t_max)
            t_end = min(t_obj, t_max)
            t_ground, g_cls, g_mat, g_s, g_d, face = _ground(cl, sec_s, sec_v, nsec, sc, ox, oy, oz, dx, dy, dz,
                                                             hints[r], t_start, min(t_stop, t_end))
        out_mark[r] = -1
        if t_ground < t_end:
            out_t[r] = t_ground
            out_inst[r] = 0
            out_prim[r] = -1
            if face:
                out_cls[r] = _CURB
                out_mat[r] = M_CURBSTONE
                if hl > 1e-12:
                    out_normal[r, 0] = -dx / hl
                    out_normal[r, 1] = -dy / hl
                else:
                    out_normal[r, 0] = 0.0
                    out_normal[r, 1] = 0.0
                out_normal[r, 2] = 0.0
            else:
                out_cls[r] = g_cls
                out_mat[r] = g_mat
                out_normal[r, 0] = 0.0
                out_normal[r, 1] = 0.0
                out_normal[r, 2] = 1.0
                if g_cls == _ROAD and mk.shape[0] > 0:
                    m = _marking_at(mk, mk_start, mk_items, mk_meta, g_s, g_d)
                    if m >= 0:
                        out_mark[r] = m
                        if mk[m, 4] > 0.5:
                            if _wear_hash(g_s, g_d) >= mk[m, 5]:
                                out_cls[r] = _MARKING
                                out_mat[r] = M_PAINT
                        else:
                            out_mat[r] = M_WHITE
        elif prim >= 0 and t_obj <= t_max:
            out_t[r] = t_obj
            out_cls[r] = pi[prim, 0]
            out_inst[r] = pi[prim, 1]
            out_mat[r] = pi[prim, 2]
            out_prim[r] = prim
            out_normal[r, 0] = nx
            out_normal[r, 1] = ny
            out_normal[r, 2] = nz
        else:
            out_t[r] = _INF
            out_cls[r] = 0
            out_inst[r] = 0
            out_mat[r] = 0
            out_prim[r] = -1
            out_normal[r, 0] = 0.0
            out_normal[r, 1] = 0.0
            out_normal[r, 2] = 0.0
        tr = out_t[r]
        if tr < _INF:
            out_point[r, 0] = ox + tr * dx
            out_point[r, 1] = oy + tr * dy
            out_point[r, 2] = oz + tr * dz
        else:
            out_point[r, 0] = np.nan
            out_point[r, 1] = np.nan
            out_point[r, 2] = np.nan
        pr = out_prim[r]
        for c in range(3):
            out_color[r, c] = pcol[pr, c] if pr >= 0 else mat_rgb[out_mat[r], c]
