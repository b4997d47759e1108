"""A 0.5 m DTM GeoTIFF from ground points (seed paper 002: "a digital terrain model at a 0.5 m grid size").

Each pixel's height is a least-squares plane through the ground points that fall in it, taken
at the pixel centre; a pixel with fewer than ``min_points`` points (ALS: 10-20 points/m2 is 2-5
per 0.25 m2 pixel) uses the 3 x 3 pixels around it, and the plane keeps a slope from biasing the
height where the points are unevenly spread. Pixels whose window holds fewer than 6 points (or
collinear ones) and empty pixels within ``max_gap`` of data are interpolated linearly on the
Delaunay triangulation of the occupied pixels' centroids (``sparse="tin"``: on sparse data the
TIN of the points themselves); farther ones stay nodata. Chosen on the five ISPRS samples in
../shared/data/isprs (5-fold hold-out, max_gap 3 m: mean RMSE 0.315 m with the mean-of-neighbours
fill, 0.236 m with the TIN fill, 0.233 m for a plain TIN), then measured on the AHN tile.

Streaming: points are added chunk by chunk; per pixel only the nine plane moments are kept, in
256 x 256-pixel blocks created where ground points fall, so memory follows the area covered.
Pixels are aligned to multiples of the resolution in the CRS (as AHN's own 0.5 m DTM is).

The GeoTIFF is written with rasterio's COG driver (tiled 256 x 256, DEFLATE with floating-point
predictor, internal overviews): float32 heights, nodata -9999, the CRS as WKT.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from ..errors import DataError, InputFileError, ParameterError
from .params import DTMParams  # noqa: F401 - re-exported: the light module declares it

_BLOCK = 256
_NMOM = 9  # n, sx, sy, sz, sxx, sxy, syy, sxz, syz (coordinates relative to the pixel centre)


@dataclass
class Raster:
    """A north-up height grid: ``heights[row, col]`` covers x0 + col*res .. +res, y_top - row*res .. -res."""

    heights: np.ndarray
    x0: float
    y_top: float
    resolution: float
    crs: object = None
    nodata: float = -9999.0

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the height grid."""
        return self.heights.shape

    def transform(self):
        """The rasterio affine transform of the grid (north-up, from its top-left corner)."""
        from rasterio.transform import from_origin

        return from_origin(self.x0, self.y_top, self.resolution, self.resolution)

    def valid(self) -> np.ndarray:
        """(rows, cols) bool: pixels with a height (finite and not ``nodata``)."""
        return np.isfinite(self.heights) & (self.heights != self.nodata)

    def sample(self, x, y) -> np.ndarray:
        """Bilinear height between pixel centres at (x, y); NaN where a needed pixel is nodata or outside."""
        x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
        h = np.where(self.valid(), self.heights, np.nan).astype(np.float64)
        ny, nx = h.shape
        fc = (x - self.x0) / self.resolution - 0.5
        fr = (self.y_top - y) / self.resolution - 0.5
        c0 = np.floor(fc).astype(np.int64)
        r0 = np.floor(fr).astype(np.int64)
        tc, tr = fc - c0, fr - r0
        c0c, c1c = np.clip(c0, 0, nx - 1), np.clip(c0 + 1, 0, nx - 1)
        r0c, r1c = np.clip(r0, 0, ny - 1), np.clip(r0 + 1, 0, ny - 1)
        out = (h[r0c, c0c] * (1 - tc) * (1 - tr) + h[r0c, c1c] * tc * (1 - tr)
               + h[r1c, c0c] * (1 - tc) * tr + h[r1c, c1c] * tc * tr)
        inside = (fc >= -0.5) & (fr >= -0.5) & (fc <= nx - 0.5) & (fr <= ny - 0.5)
        return np.where(inside, out, np.nan)


_DENSE_BLOCK_TABLE = 1 << 20  # most blocks in a chunk's block extent named through a table


@njit(cache=True, nogil=True)
def _pixel_indices(xyz, res):
    """Pixel column and row of every point (floor(x / res)), and the chunk's block extent (low block, blocks per axis)."""
    n = xyz.shape[0]
    i = np.empty(n, np.int64)
    j = np.empty(n, np.int64)
    lo = np.array([np.iinfo(np.int64).max, np.iinfo(np.int64).max])
    hi = np.array([np.iinfo(np.int64).min, np.iinfo(np.int64).min])
    for p in range(n):
        i[p] = np.int64(np.floor(xyz[p, 0] / res))
        j[p] = np.int64(np.floor(xyz[p, 1] / res))
        bi = i[p] // _BLOCK
        bj = j[p] // _BLOCK
        lo[0] = min(lo[0], bi)
        lo[1] = min(lo[1], bj)
        hi[0] = max(hi[0], bi)
        hi[1] = max(hi[1], bj)
    return i, j, lo, hi - lo + 1


@njit(cache=True, nogil=True)
def _dense_block_slots(i, j, lo, nb):
    """Each point's block as a slot 0..k-1 (blocks in (column, row) order) and each slot's table index."""
    table = np.full(nb[0] * nb[1], -1, np.int64)
    for p in range(i.shape[0]):
        table[(i[p] // _BLOCK - lo[0]) * nb[1] + (j[p] // _BLOCK - lo[1])] = 0
    used = np.flatnonzero(table == 0)
    for k in range(used.shape[0]):
        table[used[k]] = k
    slot = np.empty(i.shape[0], np.int64)
    for p in range(i.shape[0]):
        slot[p] = table[(i[p] // _BLOCK - lo[0]) * nb[1] + (j[p] // _BLOCK - lo[1])]
    return slot, used


@njit(cache=True, nogil=True)
def _accumulate_moments(xyz, i, j, slot, res, z_ref, out):
    """Add every point's plane moments (relative to its pixel centre and ``z_ref``) to ``out[slot]``, in point order."""
    for p in range(xyz.shape[0]):
        bi = i[p] // _BLOCK
        bj = j[p] // _BLOCK
        local = (j[p] - bj * _BLOCK) * _BLOCK + (i[p] - bi * _BLOCK)
        dx = xyz[p, 0] - (i[p] + 0.5) * res
        dy = xyz[p, 1] - (j[p] + 0.5) * res
        dz = xyz[p, 2] - z_ref
        s = slot[p]
        out[s, local, 0] += 1.0
        out[s, local, 1] += dx
        out[s, local, 2] += dy
        out[s, local, 3] += dz
        out[s, local, 4] += dx * dx
        out[s, local, 5] += dx * dy
        out[s, local, 6] += dy * dy
        out[s, local, 7] += dx * dz
        out[s, local, 8] += dy * dz


class DTMBuilder:
    """Add ground points chunk by chunk (:meth:`add`), then :meth:`finish` for the :class:`Raster`."""

    def __init__(self, params: DTMParams | None = None, crs=None):
        self.params = params or DTMParams()
        self.crs = crs
        self.blocks: dict[tuple[int, int], np.ndarray] = {}
        self.z_ref: float | None = None  # heights are summed relative to it (float64 precision)
        self.points = 0

    def add(self, xyz: np.ndarray) -> None:
        """Add a chunk of ground points (n, 3): their plane-fit moments are summed per pixel, block by block."""
        xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        if len(xyz) == 0:
            return
        if self.z_ref is None:
            self.z_ref = float(np.median(xyz[:, 2]))
        xyz = np.ascontiguousarray(xyz)
        res = self.params.resolution
        i, j, lo, nb = _pixel_indices(xyz, res)
        span = nb[0] * nb[1]
        if span <= _DENSE_BLOCK_TABLE:  # the chunk's blocks named through a table over its block extent
            slot, used = _dense_block_slots(i, j, lo, nb)
            idents = [(int(lo[0] + u // nb[1]), int(lo[1] + u % nb[1])) for u in used.tolist()]
        else:  # points spread over a huge extent: name the occupied blocks by sorting
            bkey = (np.floor_divide(i, _BLOCK) << 32) ^ (np.floor_divide(j, _BLOCK) & 0xFFFFFFFF)
            keys, first, slot = np.unique(bkey, return_index=True, return_inverse=True)
            idents = [(int(i[f] // _BLOCK), int(j[f] // _BLOCK)) for f in first.tolist()]
        # this chunk's moments summed from zero, then added to the blocks: the sums bincount made
        # (point order within a pixel), so the DTM is the same to the last bit
        # (blocks, pixels, moments): a point's nine sums share a cache line
        part = np.zeros((len(idents), _BLOCK * _BLOCK, _NMOM))
        _accumulate_moments(xyz, i, j, np.ascontiguousarray(slot, dtype=np.int64), res, float(self.z_ref), part)
        part = part.transpose(0, 2, 1)
        for k, ident in enumerate(idents):
            block = self.blocks.get(ident)
            if block is None:
                self.blocks[ident] = np.ascontiguousarray(part[k])
            else:
                block += part[k]
        self.points += len(xyz)

    def finish(self) -> "Raster":
        """Fit every pixel, fill small gaps and return the north-up raster."""
        if not self.blocks:
            raise DataError("no ground points to build a DTM from; classify ground first (curbside ground IN OUT)")
        mom, i0, j0 = self._dense()
        res = self.params.resolution
        heights, fitted = _fit_in_bands(mom, res, self.params.min_points)
        if self.params.sparse == "tin":
            heights = _tin_fill(heights, fitted, mom, res, self.params.max_gap)
        else:
            heights = _fill_gaps(heights, int(math.ceil(self.params.max_gap / res - 1e-9)))
        heights = heights + self.z_ref
        ny = heights.shape[0]
        north_up = heights[::-1].astype(np.float32)
        north_up[~np.isfinite(north_up)] = self.params.nodata
        return Raster(north_up, i0 * res, (j0 + ny) * res, res, self.crs, self.params.nodata)

    def _dense(self):
        """The blocks' moments on one grid over their extent: (9, ny, nx), first column, first row."""
        bis = [b[0] for b in self.blocks]
        bjs = [b[1] for b in self.blocks]
        bi0, bj0 = min(bis), min(bjs)
        nbx, nby = max(bis) - bi0 + 1, max(bjs) - bj0 + 1
        dense = np.zeros((_NMOM, nby * _BLOCK, nbx * _BLOCK))
        for (bi, bj), block in self.blocks.items():
            r, c = (bj - bj0) * _BLOCK, (bi - bi0) * _BLOCK
            dense[:, r:r + _BLOCK, c:c + _BLOCK] = block.reshape(_NMOM, _BLOCK, _BLOCK)
        # crop to the pixels holding points, plus the gap-fill margin
        rows = np.flatnonzero(dense[0].any(axis=1))
        cols = np.flatnonzero(dense[0].any(axis=0))
        pad = int(math.ceil(self.params.max_gap / self.params.resolution)) + 1
        r0, r1 = max(rows[0] - pad, 0), min(rows[-1] + pad + 1, dense.shape[1])
        c0, c1 = max(cols[0] - pad, 0), min(cols[-1] + pad + 1, dense.shape[2])
        return dense[:, r0:r1, c0:c1], bi0 * _BLOCK + c0, bj0 * _BLOCK + r0


def _shifted(mom: np.ndarray, ox: float, oy: float) -> np.ndarray:
    """Moments of a neighbour pixel re-expressed about a centre (ox, oy) metres away from its own."""
    n, sx, sy, sz, sxx, sxy, syy, sxz, syz = mom
    return np.stack([n, sx + n * ox, sy + n * oy, sz, sxx + 2 * ox * sx + n * ox * ox,
                     sxy + ox * sy + oy * sx + n * ox * oy, syy + 2 * oy * sy + n * oy * oy,
                     sxz + ox * sz, syz + oy * sz])


def _window(mom: np.ndarray, res: float) -> np.ndarray:
    """Sum of the 3 x 3 neighbours' moments about each pixel's centre."""
    padded = np.pad(mom, ((0, 0), (1, 1), (1, 1)))
    ny, nx = mom.shape[1:]
    total = np.zeros_like(mom)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            neighbour = padded[:, 1 + dr:1 + dr + ny, 1 + dc:1 + dc + nx]
            # the neighbour's centre lies (dc, dr) pixels away: its points sit that much further off
            total += _shifted(neighbour, dc * res, dr * res)
    return total


def _fit_in_bands(mom: np.ndarray, res: float, min_points: int, band: int = 64):
    """:func:`_fit_pixels` over bands of rows (with a one-row halo): the 3 x 3 window sums and the
    per-pixel systems are a few arrays of a band each, not of the whole raster (a 2 km street's
    raster held 1 GiB of them at once)."""
    ny = mom.shape[1]
    heights = np.full(mom.shape[1:], np.nan)
    fitted = np.zeros(mom.shape[1:], dtype=bool)
    for r0 in range(0, ny, band):
        r1 = min(r0 + band, ny)
        a, b = max(r0 - 1, 0), min(r1 + 1, ny)
        h, ok = _fit_pixels(mom[:, a:b], res, min_points)
        heights[r0:r1], fitted[r0:r1] = h[r0 - a:r1 - a], ok[r0 - a:r1 - a]
    return heights, fitted


def _fit_pixels(mom: np.ndarray, res: float, min_points: int) -> np.ndarray:
    """Plane height at every pixel centre (relative to z_ref); NaN where no point is near."""
    use = np.where(mom[0] >= min_points, mom, _window(mom, res))
    n, sx, sy, sz, sxx, sxy, syy, sxz, syz = use
    out = np.full(n.shape, np.nan)
    has = n > 0
    out[has] = sz[has] / n[has]
    a = np.stack([np.stack([n, sx, sy], -1), np.stack([sx, sxx, sxy], -1), np.stack([sy, sxy, syy], -1)], -2)
    b = np.stack([sz, sxz, syz], -1)
    # a well-spread set of points: the 3 x 3 system is far from singular (relative to its scale)
    det = np.linalg.det(a)
    scale = np.maximum(n, 1) ** 3 * (res * res / 12.0) ** 2
    # fewer than 6 points: a plane through noisy points tilts wildly at the edge of the data; use the mean
    ok = (n >= 6) & (np.abs(det) > 1e-3 * scale)
    if ok.any():
        out[ok] = np.linalg.solve(a[ok], b[ok][..., None])[:, 0, 0]
    return out, ok


# Pixels around the pixels to fill whose centroids the first local triangulation takes: a fill
# pixel whose triangle's circumcircle does not fit inside them goes to one _TIN_GROWTH times wider
# (a one-pixel hole's triangles span about a pixel; a wide hole's go to the wider rounds).
_TIN_MARGIN = 4
_TIN_GROWTH = 3


def _tin_fill(heights: np.ndarray, fitted: np.ndarray, mom: np.ndarray, res: float, max_gap: float) -> np.ndarray:
    """Pixels without a plane fit, within ``max_gap`` of data: linear interpolation on the Delaunay
    triangulation of every occupied pixel's centroid (mean x, y, z of its points). Where the data
    are sparse (under a point per pixel) the centroids are the points, so this is the TIN of the
    data; where they are dense it is the TIN of local means.

    Why local: a national tile's DTM has a million occupied pixels and a few to fill, and the
    triangulation of them all was most of the fill's time. The centroids near the pixels to fill
    are triangulated instead (:func:`_tin_local`), and a fill pixel takes that value only where
    it is provably the whole triangulation's: its triangle's circumcircle lies inside the pixels
    taken, holds none of their centroids but its corners (no four on one circle), so the
    triangle is also a Delaunay triangle of all the centroids. The others go to a wider
    neighbourhood, and at last to the triangulation of every centroid (:func:`_tin_all`).
    """
    from scipy.ndimage import distance_transform_edt

    occupied = mom[0] > 0
    need = ~fitted & (distance_transform_edt(~occupied) * res <= max_gap + 1e-9)
    out = np.where(fitted, heights, np.nan)
    if not need.any():
        return out
    jj, ii = np.nonzero(occupied)
    n = mom[0][occupied]
    pts = np.column_stack([(ii + 0.5) * res + mom[1][occupied] / n, (jj + 0.5) * res + mom[2][occupied] / n])
    cz = mom[3][occupied] / n
    qj, qi = np.nonzero(need)
    q = np.column_stack([(qi + 0.5) * res, (qj + 0.5) * res])
    z = np.full(len(q), np.nan)
    todo = np.ones(len(q), dtype=bool)
    planar = len(pts) >= 3 and np.linalg.matrix_rank(pts - pts.mean(axis=0)) == 2
    hull = None
    margin = _TIN_MARGIN
    while todo.any() and planar and margin < max(occupied.shape):
        pending = np.zeros_like(need)
        pending[qj[todo], qi[todo]] = True
        region = distance_transform_edt(~pending) <= margin
        take = region[jj, ii]
        if take.sum() > len(pts) // 2:
            break  # most of them: triangulate them all
        if hull is None:
            hull = _hull_of(occupied, pts)
        index = np.flatnonzero(todo)
        z[index], ok = _tin_local(pts[take], cz[take], q[index], region, res, hull)
        todo[index[ok]] = False
        margin *= _TIN_GROWTH
    if todo.any():
        z[todo] = _tin_all(pts, cz, q[todo], planar)
    out[qj, qi] = z
    return out


def _tin_all(pts: np.ndarray, cz: np.ndarray, q: np.ndarray, planar: bool) -> np.ndarray:
    """Linear interpolation at ``q`` on the triangulation of all ``pts``; the nearest one beyond its hull."""
    from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator

    z = LinearNDInterpolator(pts, cz)(q) if planar else np.full(len(q), np.nan)
    outside = ~np.isfinite(z)  # beyond the triangulation's hull: the nearest centroid
    if outside.any():
        z[outside] = NearestNDInterpolator(pts, cz)(q[outside])
    return z


def _hull_of(occupied: np.ndarray, pts: np.ndarray):
    """The convex hull of all the centroids, from those of pixels with an empty 8-neighbour only (a
    centroid whose 8 neighbours are all occupied lies inside theirs, so it is no hull vertex)."""
    from scipy.ndimage import binary_erosion
    from scipy.spatial import ConvexHull

    inner = binary_erosion(occupied, structure=np.ones((3, 3), bool), border_value=0)
    edge = ~inner[occupied]
    return ConvexHull(pts[edge] if edge.sum() >= 3 else pts)


def _tin_local(pts, cz, q, region, res: float, hull):
    """Heights at ``q`` from the triangulation of ``pts`` (the centroids in ``region``'s pixels), and
    which of them are provably those of the triangulation of every centroid (see :func:`_tin_fill`)."""
    from scipy.interpolate import LinearNDInterpolator
    from scipy.ndimage import distance_transform_edt
    from scipy.spatial import Delaunay, cKDTree

    z, ok = np.full(len(q), np.nan), np.zeros(len(q), dtype=bool)
    if len(pts) < 3 or np.linalg.matrix_rank(pts - pts.mean(axis=0)) < 2:
        return z, ok
    # room[r, c]: how far a centroid in pixel (r, c) is sure to lie from any centroid not taken
    room = distance_transform_edt(region) * res - 1.5 * res
    tri, tree = Delaunay(pts), cKDTree(pts)
    s = tri.find_simplex(q)
    inside = np.flatnonzero(s >= 0)
    if len(inside):
        corners = pts[tri.simplices[s[inside]]]  # (m, 3, 2)
        centre, radius = _circumcircles(corners)
        fits = _room_at(room, centre, res) > radius
        on_circle = tree.query_ball_point(centre, radius * (1 + 1e-7) + 1e-12, return_length=True)
        good = inside[fits & (on_circle == 3)]
        z[good] = LinearNDInterpolator(tri, cz)(q[good])
        ok[good] = np.isfinite(z[good])
    outside = np.flatnonzero(s < 0)
    if len(outside):
        # beyond every centroid's hull (clearly, not on its edge): the nearest centroid, where it is surely taken
        beyond = (hull.equations[:, :2] @ q[outside].T + hull.equations[:, 2:3]).max(axis=0) > 1e-9 * res
        dist, near = tree.query(q[outside])
        sure = beyond & (dist < _room_at(room, q[outside], res))
        z[outside[sure]] = cz[near[sure]]
        ok[outside[sure]] = True
    return z, ok


def _circumcircles(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres (m, 2) and radii (m,) of the circles through each triangle's corners (m, 3, 2)."""
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    bx, by = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    cx, cy = c[:, 0] - a[:, 0], c[:, 1] - a[:, 1]
    d = 2 * (bx * cy - by * cx)
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (cy * (bx * bx + by * by) - by * (cx * cx + cy * cy)) / d
        uy = (bx * (cx * cx + cy * cy) - cx * (bx * bx + by * by)) / d
    radius = np.hypot(ux, uy)
    return np.column_stack([a[:, 0] + ux, a[:, 1] + uy]), np.where(np.isfinite(radius), radius, np.inf)


def _room_at(room: np.ndarray, xy: np.ndarray, res: float) -> np.ndarray:
    """``room`` at the pixels holding ``xy`` (m, in the raster's frame); a place beyond the raster
    takes the room of the nearest place on it (every centroid lies on the raster, and moving a
    point onto a rectangle brings it no farther from any point of the rectangle); -inf where
    ``xy`` is not finite."""
    finite = np.isfinite(xy).all(axis=1)
    got = np.full(len(xy), -np.inf)
    c = np.clip(np.floor(xy[finite, 0] / res), 0, room.shape[1] - 1).astype(np.int64)
    r = np.clip(np.floor(xy[finite, 1] / res), 0, room.shape[0] - 1).astype(np.int64)
    got[finite] = room[r, c]
    return got


def _fill_gaps(heights: np.ndarray, passes: int) -> np.ndarray:
    """Grow the heights into empty pixels: each pass, an empty pixel with filled 8-neighbours takes their mean."""
    h = heights.copy()
    for _ in range(max(passes, 0)):
        empty = ~np.isfinite(h)
        if not empty.any():
            break
        padded = np.pad(h, 1, constant_values=np.nan)
        total = np.zeros_like(h)
        count = np.zeros_like(h)
        ny, nx = h.shape
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                if dr == dc == 0:
                    continue
                v = padded[1 + dr:1 + dr + ny, 1 + dc:1 + dc + nx]
                good = np.isfinite(v)
                total[good] += v[good]
                count[good] += 1
        grow = empty & (count > 0)
        h[grow] = total[grow] / count[grow]
    return h


def ground_mask(cloud, params: DTMParams) -> np.ndarray:
    """Points whose class is one of ``params.ground_classes`` (none when the cloud has no classes)."""
    if "classification" not in cloud:
        return np.zeros(len(cloud), dtype=bool)
    return np.isin(cloud["classification"], params.classes())


def build_dtm(cloud, params: DTMParams | None = None, crs=None) -> Raster:
    """The DTM of a Cloud's ground points (its classes ``params.ground_classes``)."""
    params = params or DTMParams()
    builder = DTMBuilder(params, crs if crs is not None else getattr(cloud, "crs", None))
    mask = ground_mask(cloud, params)
    if not mask.any():
        raise DataError(f"no point has a ground class ({params.ground_classes}); classify ground first "
                        "(curbside ground IN OUT) or name the classes with --ground-classes")
    builder.add(cloud.xyz[mask])
    return builder.finish()


def write_geotiff(raster: Raster, path, source: str = "curbside harmonise dtm") -> Path:
    """Write the raster as a Cloud Optimized GeoTIFF (float32, nodata, CRS, tiled, overviews), atomically.

    ``source``: the file's SOURCE tag, the stage that made it ("curbside harmonise dtm", "curbside
    ground", ...). TIFFTAG_SOFTWARE names curbside and its version, and the run's provenance
    record (:mod:`curbside.provenance`: the command and its parameters) is the CURBSIDE_PROVENANCE tag.
    """
    import json

    import rasterio.shutil
    from rasterio.io import MemoryFile

    from .. import provenance
    from ..io import atomic_output

    path = Path(path)
    if path.suffix.lower() not in (".tif", ".tiff"):
        raise ParameterError(f"{path}: the DTM is a GeoTIFF; name it .tif")
    ny, nx = raster.shape
    profile = {"driver": "GTiff", "width": nx, "height": ny, "count": 1, "dtype": "float32", "nodata": raster.nodata,
               "transform": raster.transform(), "crs": _rasterio_crs(raster.crs)}
    record = json.dumps(provenance.for_output(), separators=(",", ":"), default=str)
    with atomic_output(path) as tmp, MemoryFile() as mem:
        with mem.open(**profile) as ds:
            ds.write(raster.heights.astype(np.float32), 1)
            ds.update_tags(AREA_OR_POINT="Area", SOURCE=str(source), TIFFTAG_SOFTWARE=provenance.software(),
                           CURBSIDE_PROVENANCE=record)
        with mem.open() as src:
            rasterio.shutil.copy(src, tmp, driver="COG", compress="DEFLATE", predictor="FLOATING_POINT",
                                 blocksize=_BLOCK, overview_resampling="average")
    return path


def _rasterio_crs(crs):
    if crs is None:
        return None
    from rasterio.crs import CRS

    from ..crs import parse_crs

    crs = parse_crs(crs)
    epsg = crs.to_epsg()
    # by code where there is one: GDAL's WKT import renames NAP's datum (it read back as "Ibiza")
    return CRS.from_epsg(epsg) if epsg else CRS.from_wkt(crs.to_wkt())


def read_geotiff(path) -> Raster:
    """Read a single-band GeoTIFF DTM back as a :class:`Raster` (its CRS as a pyproj CRS or None)."""
    import rasterio

    try:
        with rasterio.open(path) as ds:
            heights = ds.read(1)
            t = ds.transform
            crs = ds.crs
            nodata = ds.nodata if ds.nodata is not None else -9999.0
    except rasterio.errors.RasterioIOError as exc:
        raise InputFileError(f"{path}: not a readable GeoTIFF ({exc})") from None
    from pyproj import CRS

    return Raster(heights, t.c, t.f, t.a, CRS.from_wkt(crs.to_wkt()) if crs else None, nodata)
