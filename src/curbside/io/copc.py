"""COPC 1.0 (Cloud Optimized Point Cloud, ``.copc.laz``): bounds queries in, octree LAZ out.

Reading goes through laspy's :class:`laspy.CopcReader`, so a bounds query decompresses only the
octree nodes that touch the box. Writing is curbside's own, on laspy (header, VLRs) and lazrs
(compression). Why not copclib (installed)? Its Python API hands points over as per-point
objects and leaves the octree to the caller, so it would add per-point Python cost and memory
and still need everything below. Here points stay packed LAS records in numpy from input to
file; lazrs compresses whole buffers, one variable-size LAZ chunk per node, in parallel
(``ParLasZipCompressor.compress_chunks``, in a background thread while the next cell's octree
is built); the octree is built by a numba kernel (a stable counting sort by node per level and
a per-node bitmap of taken grid cells: O(n) per level, cache-resident) that returns the points
grouped by node, so each cell costs one gather. Records are packed without laspy's per-field
views (:class:`curbside.io._packer._Packer`, byte-identical to ``fill_record``). Correctness is checked in
the tests by reading back with laspy's CopcReader and with copclib's reader (its own
node-bounds validation). Compression is now about half of the writer's CPU time; see
benchmarks/copc_bench.py and benchmarks/harmonise_bench.py (``--baseline-src``) for figures.

File layout (COPC 1.0): LAS 1.4 header, point format 6/7/8; the ``copc``/1 info VLR first (its
data at byte 429); WKT CRS VLR; the LASzip VLR with variable-size chunks; one LAZ chunk per
octree node; the LAZ chunk table; one ``copc``/1000 hierarchy EVLR (a single page up to
``hierarchy_page_nodes`` entries, else a root page linking one child page per subtree below a
page level, as COPC 1.0 allows, so a bounds query reads only the pages it needs), and the WKT
again as an EVLR (copclib reads the CRS from EVLRs only). The WKT bit is set even when
the CRS is unknown (LAS 1.4 formats 6-10 must use WKT; copclib refuses the file otherwise); no
WKT record is written then, as there is no CRS to state.

Octree: the root is a cube anchored at the data minimum with the longest extent as side (as
PDAL's writer does, so readers that derive node boxes from the LAS header, like copclib, agree
with those that use the info VLR, like laspy and PDAL). Every node lays a ``grid_cells``^3 grid
over itself; the first point (in input order) into each grid cell stays at that node, the rest
go down to the child octant. A node whose points number at most ``max_points_per_node`` keeps
them all (a leaf); a node that would keep more is thinned evenly to that many. So each node is
a spatially uniform subsample, coarse levels give a quick overview, and no node is too big to
fetch. Node keys are derived level by level (child = parent octant containing the point, with
the same float arithmetic laspy uses for node bounds), so a point always lies inside the node
laspy computes for it and a bounds query can never miss it.

Out of core (:func:`write_copc_streaming`): the stream is read once; points are packed into
LAS records and spilled into temporary files in the output folder, one per octree cell at a
spill depth (deeper where a cell is still too big for memory); then each cell's subtree is
built and compressed in memory, and its nodes are appended to the output. Nodes above the
spill depth collect their (grid-sampled, hence few) points from every cell and are written
last; they are not thinned to ``max_points_per_node`` (the grid bounds them: about
``grid_cells``^2 points for street-like 2.5-D data). Peak memory is set by
``points_in_memory`` (and the record size), not by the file size.

Bounds queries (:func:`read_copc`) are inclusive on every side: a point exactly on an edge or
face of the box is returned. Points come back in octree order (the format defines the order).
"""
from __future__ import annotations

import contextlib
import logging
import math
import os
import shutil
import struct
import tempfile
from collections.abc import Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

from .. import params as _params
from ..cloud import Cloud
from ..errors import DataError, FormatError, ParameterError
from ..hashtable import find_or_insert, hash_groups, slot, table_bits
from ._packer import _Packer
from .las import iter_las_chunks, make_header, record_to_cloud
from .registry import Format, atomic_output

log = logging.getLogger(__name__)

_INFO_VLR_SIZE = 160  # COPC 1.0 info VLR payload
_EVLR_HEADER = struct.Struct("<H16sHQ32s")  # 60 bytes
_ENTRY = struct.Struct("<iiiiQii")  # VoxelKey (level, x, y, z), offset, byte size, point count
_MAX_LEVEL = 19  # 3 x 19 bits of node key and 5 of level fit an int64 code
_MAX_OPEN_SPILLS = 512  # spill files held open at once


@dataclass(frozen=True)
class CopcParams:
    """COPC octree layout: grid-per-level subsampling (the scheme of PDAL's writers.copc / untwine)."""

    max_points_per_node: int = field(default=100_000, metadata={
        "help": "most points one octree node holds; bigger nodes are split or thinned", "range": (1, None)})
    grid_cells: int = field(default=128, metadata={
        "help": "cells per side of the sampling grid each node lays over itself (power of two)", "range": (2, 1024)})
    points_in_memory: int = field(default=6_000_000, metadata={
        "help": "most points the streaming writer holds at once (sets the peak memory)", "range": (1000, None)})
    hierarchy_page_nodes: int = field(default=4096, metadata={
        "help": "most entries in the root hierarchy page; a bigger octree's deeper levels go into child pages, "
                "one per subtree, which a bounds query reads only where it needs them", "range": (8, None)})

    def __post_init__(self):
        _params.validate(self)
        if self.grid_cells & (self.grid_cells - 1):
            raise ParameterError(f"CopcParams.grid_cells = {self.grid_cells} must be a power of two (64, 128, 256 ...)")


# -- reading ---------------------------------------------------------------------------------
def _not_copc(path, exc) -> FormatError:
    msg = str(exc)
    if "COPC VLR" in msg:
        return FormatError(f"{path}: not a COPC file ({msg.rstrip('.')}); if it is plain LAZ, name it .laz")
    return FormatError(f"{path}: not a readable COPC file ({type(exc).__name__}: {exc}); the file may be truncated or corrupt")


def _open_reader(path):
    import laspy

    from .las import check_header

    check_header(Path(path), whole=False)  # a VLR count or offsets no file could hold
    try:
        reader = laspy.CopcReader.open(str(path))
    except (laspy.errors.LaspyException, ValueError, OSError, RuntimeError, struct.error, EOFError, IndexError,
            OverflowError) as exc:
        raise _not_copc(path, exc) from None
    except MemoryError:  # a corrupt hierarchy size asks laspy for terabytes
        raise FormatError(f"{path}: its COPC records ask for more memory than there is; the file is corrupt") from None
    info = reader.copc_info
    size = os.path.getsize(path)
    _attach_wkt_evlr(reader.header, path, size)
    if info.hierarchy_root_offset + info.hierarchy_root_size > size or info.hierarchy_root_size % _ENTRY.size:
        reader.source.close()
        raise FormatError(f"{path}: COPC hierarchy lies past the end of the file ({size} bytes); the file is truncated")
    return reader


def _attach_wkt_evlr(header, path, size: int) -> None:
    """Give a CopcReader's header the file's WKT EVLR (laspy's CopcReader reads no EVLRs), so the CRS
    of a COPC file that keeps it there, as copclib, PDAL and curbside write it, is found."""
    from laspy.vlrs.known import WktCoordinateSystemVlr
    from laspy.vlrs.vlrlist import VLRList

    if header.evlrs or not header.number_of_evlrs or header.parse_crs() is not None:
        return
    found = []
    at = int(header.start_of_first_evlr)
    with open(path, "rb") as fh:
        for _ in range(min(int(header.number_of_evlrs), 64)):
            if at + _EVLR_HEADER.size > size:
                break
            fh.seek(at)
            _, user, record_id, length, _ = _EVLR_HEADER.unpack(fh.read(_EVLR_HEADER.size))
            if user.rstrip(b"\0") == b"LASF_Projection" and record_id == 2112 and at + _EVLR_HEADER.size + length <= size:
                found.append(WktCoordinateSystemVlr(fh.read(length).rstrip(b"\0").decode("utf-8", "replace")))
            at += _EVLR_HEADER.size + length
    if found:
        header.evlrs = VLRList(found)


def _as_bounds(bounds):
    """(xmin, ymin, xmax, ymax), (xmin, ymin, zmin, xmax, ymax, zmax), (mins, maxs) or laspy.Bounds."""
    if hasattr(bounds, "mins") and hasattr(bounds, "maxs"):
        mins, maxs = np.asarray(bounds.mins, float), np.asarray(bounds.maxs, float)
    else:
        arr = np.asarray(bounds, dtype=np.float64)
        if arr.ndim == 2 and arr.shape[0] == 2 and arr.shape[1] in (2, 3):
            mins, maxs = arr[0], arr[1]
        elif arr.ndim == 1 and arr.size in (4, 6):
            mins, maxs = arr[: arr.size // 2], arr[arr.size // 2:]
        else:
            raise ParameterError(
                f"bounds must be (xmin, ymin, xmax, ymax) or (xmin, ymin, zmin, xmax, ymax, zmax); got {bounds!r}")
    if not (np.isfinite(mins).all() and np.isfinite(maxs).all()) or (mins > maxs).any():
        raise ParameterError(f"bounds need finite mins <= maxs; got mins {mins.tolist()}, maxs {maxs.tolist()}")
    return mins, maxs


def read_copc(path: Path, bounds=None, resolution: float | None = None) -> Cloud:
    """Read a COPC file, or only the points inside ``bounds`` (inclusive on every side).

    ``bounds``: ``(xmin, ymin, xmax, ymax)`` (all heights) or ``(xmin, ymin, zmin, xmax, ymax,
    zmax)``, in the file's CRS. ``resolution`` (metres): read only the octree levels needed for
    that point spacing (a uniform subsample), as laspy's ``CopcReader.query`` does.
    """
    import laspy

    if resolution is not None and not resolution > 0:
        raise ParameterError(f"resolution must be a positive spacing in metres; got {resolution!r}")
    box = None if bounds is None else _as_bounds(bounds)
    reader = _open_reader(path)
    with reader:
        try:
            query = None if box is None else laspy.Bounds(box[0], box[1])
            points = reader.query(bounds=query, resolution=resolution)
        except (laspy.errors.LaspyException, ValueError, OSError, RuntimeError, struct.error, EOFError) as exc:
            raise _not_copc(path, exc) from None
        header = reader.header
        if box is None and resolution is None and len(points) != header.point_count:
            raise FormatError(f"{path}: header says {header.point_count} points but the octree holds {len(points)}; the file is damaged")
        if box is not None:
            # laspy rounds the box to the integer grid; filter again on the real coordinates so
            # the answer is exactly "mins <= coordinate <= maxs".
            keep = np.ones(len(points), dtype=bool)
            for axis, name in enumerate("xyz"[: len(box[0])]):
                values = np.asarray(getattr(points, name))
                keep &= (values >= box[0][axis]) & (values <= box[1][axis])
            if not keep.all():
                points = points[keep]
        cloud = record_to_cloud(points, header, path)
        info = reader.copc_info
        cloud.meta["copc"] = {"center": info.center.tolist(), "halfsize": float(info.halfsize), "spacing": float(info.spacing)}
        return cloud


def iter_copc_chunks(path: Path, n_points: int, bounds=None) -> Iterator[Cloud]:
    """Clouds of at most ``n_points`` points; without ``bounds`` the file streams (it is valid LAZ)."""
    if bounds is not None:
        cloud = read_copc(path, bounds=bounds)
        for start in range(0, len(cloud), n_points):
            yield cloud.subset(slice(start, start + n_points))
        return
    _open_reader(path).source.close()  # a clear error for a plain LAZ or a truncated file
    yield from iter_las_chunks(path, n_points)


# -- octree geometry -------------------------------------------------------------------------
@dataclass(frozen=True)
class _Cube:
    """The root cube, with the float arithmetic of laspy's ``VoxelKey.bounds``.

    laspy puts node ``(level, i, j, k)`` at ``mins + key * side`` .. ``mins + (key + 1) * side``
    with ``mins = center - halfsize`` and ``side = (maxs[0] - mins[0]) / 2**level`` on every axis.
    """

    center: np.ndarray
    halfsize: float

    @property
    def mins(self) -> np.ndarray:
        """The cube's low corner (3,)."""
        return self.center - self.halfsize

    @property
    def side0(self) -> float:
        """The root cube's side, m, as laspy computes it (max - min of x)."""
        return float((self.center + self.halfsize)[0] - self.mins[0])

    @property
    def maxs(self) -> np.ndarray:
        """The cube's high corner (3,), min + side as laspy computes it."""
        return self.mins + 1 * self.side0

    def side(self, level: int) -> float:
        """Side of a node's cube at octree ``level``, m."""
        return self.side0 / 2**level

    @staticmethod
    def around(mins, maxs) -> "_Cube":
        """The cube anchored at ``mins`` (as PDAL's writer does) whose side is the longest extent.

        Nudged by a few ulps where rounding would leave a bound point outside laspy's root box.
        """
        mins = np.asarray(mins, float)
        maxs = np.asarray(maxs, float)
        half = float((maxs - mins).max()) / 2 or 5e-4
        center = mins + half
        for _ in range(200):
            cube = _Cube(center, half)
            low = cube.mins > mins
            if low.any():
                center = np.where(low, np.nextafter(center, -np.inf), center)
                continue
            if (cube.maxs < maxs).any():
                half = float(np.nextafter(half, np.inf))
                continue
            return cube
        # Rounding of centre +- half can stay a few ulps short for ever (bounds far from 0 with a
        # small extent): widen by doubling steps instead, from one part in 1e15 of the coordinates.
        step = float(np.abs(np.concatenate([mins, maxs])).max()) * 1e-15 or 1e-15
        for _ in range(200):
            cube = _Cube(center, half)
            if (cube.mins <= mins).all() and (cube.maxs >= maxs).all():
                return cube
            center = np.where(cube.mins > mins, center - step, center)
            half += step
            step *= 2
        raise DataError(f"cannot fit an octree cube around bounds {mins.tolist()} .. {maxs.tolist()}")

    def contains_all(self, p: np.ndarray) -> bool:
        """Whether every point of ``p`` (n, 3) lies inside the cube."""
        lo, hi = _minmax(p)
        return bool((lo >= self.mins).all() and (hi <= self.maxs).all())

    def contains(self, p: np.ndarray) -> np.ndarray:
        """(n,) bool: the points of ``p`` inside the cube."""
        return ((p >= self.mins) & (p <= self.maxs)).all(axis=1)

    def cell_codes(self, p: np.ndarray, level: int) -> np.ndarray:
        """Octree cell of each point at ``level`` as ``(x << 2 level) | (y << level) | z``."""
        return _cell_codes(np.ascontiguousarray(p), np.ascontiguousarray(self.mins), self.side0, level)

    def record_cell_codes(self, array: np.ndarray, header, level: int) -> np.ndarray:
        """:meth:`cell_codes` of packed records, their coordinates computed on the fly (as :func:`_coords`)."""
        scales = np.asarray(header.scales, np.float64)
        offsets = np.asarray(header.offsets, np.float64)
        return _record_cell_codes(array["X"], array["Y"], array["Z"], scales, offsets,
                                  np.ascontiguousarray(self.mins), self.side0, level)


def _decode(code: int, level: int) -> tuple[int, int, int, int]:
    mask = (1 << level) - 1
    return level, code >> (2 * level), (code >> level) & mask, code & mask


@njit(cache=True)
def _cell_codes(p, mins, side0, level):
    # step down from the root with the octree kernel's (and laspy's) arithmetic
    out = np.empty(p.shape[0], np.int64)
    for i in range(p.shape[0]):
        code = np.int64(0)
        for a in range(3):
            k = np.int64(0)
            for lv in range(1, level + 1):
                kk = 2 * k
                mid = mins[a] + (kk + 1) * (side0 / 2.0 ** lv)
                k = kk + 1 if p[i, a] >= mid else kk
            code = (code << level) | k
        out[i] = code
    return out


@njit(cache=True, nogil=True)
def _record_cell_codes(x, y, z, scales, offsets, mins, side0, level):
    # _cell_codes on integer coordinates scaled as laspy scales them (integer * scale + offset)
    out = np.empty(x.shape[0], np.int64)
    p = np.empty(3)
    half = np.empty(level + 1)
    for lv in range(1, level + 1):
        half[lv] = side0 / 2.0 ** lv  # hoisted: the same value _cell_codes computes in its loop
    for i in range(x.shape[0]):
        p[0] = x[i] * scales[0] + offsets[0]
        p[1] = y[i] * scales[1] + offsets[1]
        p[2] = z[i] * scales[2] + offsets[2]
        code = np.int64(0)
        for a in range(3):
            k = np.int64(0)
            for lv in range(1, level + 1):
                kk = 2 * k
                mid = mins[a] + (kk + 1) * half[lv]
                k = kk + 1 if p[a] >= mid else kk
            code = (code << level) | k
        out[i] = code
    return out


@njit(cache=True, nogil=True)
def _counting_order(codes, n_codes):
    """Stable counting sort of ``codes`` in [0, n_codes): (order, group starts, group codes), by code."""
    counts = np.zeros(n_codes + 1, np.int64)
    for c in codes:
        counts[c + 1] += 1
    starts_all = np.cumsum(counts)
    fill = starts_all[:n_codes].copy()
    order = np.empty(codes.shape[0], np.int64)
    for i in range(codes.shape[0]):
        c = codes[i]
        order[fill[c]] = i
        fill[c] += 1
    used = np.flatnonzero(counts[1:])
    starts = np.empty(used.shape[0] + 1, np.int64)
    starts[: used.shape[0]] = starts_all[used]
    starts[used.shape[0]] = codes.shape[0]
    return order, starts, used.astype(np.int64)


@njit(cache=True)
def _group_order(codes):
    """Counting sort by code: (order, group starts, group codes), groups in first-seen order."""
    group, uniq = hash_groups(codes)
    order, starts, _ = _counting_order(group, uniq.shape[0])  # every group id is used
    return order, starts, uniq


def _max_level(cube: _Cube, scales, grid_cells: int) -> int:
    """Deepest useful level: below it the sampling grid is finer than the coordinate quantum."""
    ratio = cube.side0 / (grid_cells * float(np.min(scales)))
    return int(min(_MAX_LEVEL, max(0, math.floor(math.log2(max(ratio, 1.0))))))


def _assign_nodes(p: np.ndarray, cube: _Cube, params: CopcParams, first_ruled: int, max_level: int):
    """The octree nodes of the points ``p`` (all inside one cell at ``first_ruled``).

    Above ``first_ruled`` the nodes also hold points of other cells, so there the leaf and
    thinning rules (which need a node's whole population) are not applied: those levels keep
    only the first point per grid cell.

    Returns
    -------
    order : (n,) int64
        Point indices grouped by node (input order within a node).
    starts : (k + 1,) int64
        Node g holds ``order[starts[g]:starts[g + 1]]``.
    levels : (k,) int32
        Each node's level (nodes by level, then key).
    keys : (k, 3) int32
        Each node's (x, y, z) key.
    """
    if not len(p):
        return np.zeros(0, np.int64), np.zeros(1, np.int64), np.zeros(0, np.int32), np.zeros((0, 3), np.int32)
    return _octree_kernel(np.ascontiguousarray(p), np.ascontiguousarray(cube.mins), cube.side0, params.grid_cells,
                          params.max_points_per_node, first_ruled, max_level)


@njit(cache=True, nogil=True)
def _grow(a, need):
    if need <= a.shape[0]:
        return a
    b = np.empty((max(need, 2 * a.shape[0]),) + a.shape[1:], a.dtype)
    b[: a.shape[0]] = a
    return b


@njit(cache=True, nogil=True)
def _octree_kernel(p, mins, side0, grid, cap, first_ruled, max_level):
    """Level by level: group the remaining points by node (a stable counting sort), keep a leaf whole,
    elsewhere keep the first point (input order) per grid cell, thinned evenly to ``cap``; send the
    rest to the child octant. Grouping by node first lets one ``grid``^3 bitmap (256 KiB at 128,
    cache-resident) mark the cells a node has taken, where a hash table over every (node, cell)
    missed the cache on almost every point; only the bits set are cleared after each node.
    Returns the points grouped by node (``order``, ``starts``) and each node's level and key,
    nodes by level, then key."""
    n = p.shape[0]
    bits = table_bits(n)
    table_code = np.empty(1 << bits, np.int64)
    table_id = np.full(1 << bits, -1, np.int32)
    rem = np.arange(n)
    cur = np.zeros((n, 3), np.int32)
    node_of = np.empty(n, np.int32)
    by_node = np.empty(n, np.int64)
    stay = np.empty(n, np.bool_)
    cell = np.empty(n, np.int64)
    counts = np.zeros(n + 1, np.int64)
    first = np.empty(n, np.int64)
    codes = np.empty(n, np.int64)
    bitmap = np.zeros((grid * grid * grid + 63) // 64, np.uint64)
    order = np.empty(n, np.int64)
    node_level = np.empty(64, np.int32)
    node_key = np.empty((64, 3), np.int32)
    node_start = np.empty(65, np.int64)
    n_nodes = 0
    written = 0
    m = n
    lv = 0
    while m > 0:
        side = side0 / 2.0 ** lv
        cell_side = side / grid
        ruled = lv >= first_ruled
        # group the remaining points by node; consecutive points mostly share one
        lb = table_bits(min(m, 1 << min(3 * lv, 40)))
        lmask = (1 << lb) - 1
        shift = 64 - lb
        k = 0
        last = np.int64(-1)
        g = -1
        for i in range(m):
            code = (np.int64(cur[i, 0]) << (2 * lv)) | (np.int64(cur[i, 1]) << lv) | np.int64(cur[i, 2])
            if code != last:
                g = find_or_insert(table_code, table_id, code, k, shift, lmask)
                if g == k:  # a new node
                    codes[k] = code
                    first[k] = i
                    counts[k] = 0
                    k += 1
                last = code
            node_of[i] = g
            counts[g] += 1
        for g in range(k):  # forget this level's slots (only those used: no full reset per level)
            h = slot(codes[g], shift)
            while table_id[h] != -1:
                table_id[h] = -1
                h = (h + 1) & lmask
        # nodes in key order; each node's points contiguous in by_node, in input order
        rank = np.argsort(codes[:k])
        start = np.empty(k + 1, np.int64)
        fill = np.empty(k, np.int64)
        at = 0
        for r in range(k):
            g = rank[r]
            start[r] = at
            fill[g] = at
            at += counts[g]
        start[k] = at
        for i in range(m):
            g = node_of[i]
            by_node[fill[g]] = i
            fill[g] += 1
        need = n_nodes + k
        node_level = _grow(node_level, need)
        node_key = _grow(node_key, need)
        node_start = _grow(node_start, need + 1)
        for r in range(k):
            s = start[r]
            e = start[r + 1]
            if lv >= max_level or (ruled and e - s <= cap):
                for t in range(s, e):
                    stay[by_node[t]] = True
                kept = e - s
            else:
                kept = 0
                for t in range(s, e):
                    i = by_node[t]
                    j = rem[i]
                    c = np.int64(0)
                    for a in range(3):
                        q = np.int64(np.floor((p[j, a] - (mins[a] + cur[i, a] * side)) / cell_side))
                        q = min(max(q, 0), grid - 1)
                        c = c * grid + q
                    cell[t] = c
                    w = c >> 6
                    b = np.uint64(1) << np.uint64(c & 63)
                    if bitmap[w] & b:
                        stay[i] = False
                    else:
                        bitmap[w] |= b
                        stay[i] = True
                        kept += 1
                for t in range(s, e):
                    if stay[by_node[t]]:
                        bitmap[cell[t] >> 6] = 0
                if ruled and kept > cap:
                    # a sampled node keeping more than cap points: keep cap of them, evenly spread
                    rr = 0
                    for t in range(s, e):
                        i = by_node[t]
                        if stay[i]:
                            if (rr * cap) // kept == ((rr + 1) * cap) // kept:
                                stay[i] = False
                            rr += 1
            # the node's stayers go out, in input order
            node_start[n_nodes] = written
            i0 = by_node[s]
            node_level[n_nodes] = lv
            node_key[n_nodes, 0] = cur[i0, 0]
            node_key[n_nodes, 1] = cur[i0, 1]
            node_key[n_nodes, 2] = cur[i0, 2]
            for t in range(s, e):
                i = by_node[t]
                if stay[i]:
                    order[written] = rem[i]
                    written += 1
            if node_start[n_nodes] < written:
                n_nodes += 1
        # step the others down one level (laspy's float arithmetic), keeping input order
        half = side / 2.0
        w = 0
        for i in range(m):
            if not stay[i]:
                j = rem[i]
                for a in range(3):
                    kk = 2 * np.int64(cur[i, a])
                    mid = mins[a] + (kk + 1) * half
                    cur[w, a] = kk + 1 if p[j, a] >= mid else kk
                rem[w] = j
                w += 1
        m = w
        lv += 1
    node_start[n_nodes] = written
    return order, node_start[: n_nodes + 1].copy(), node_level[:n_nodes].copy(), node_key[:n_nodes].copy()


# -- the file --------------------------------------------------------------------------------
class _CopcFile:
    """Header + VLRs first, node chunks appended as they come, hierarchy and header last."""

    def __init__(self, path: Path, header, cube: _Cube, params: CopcParams):
        import laspy
        import lazrs
        from laspy.vlrs.known import LasZipVlr

        self.header = header
        self.cube = cube
        self.params = params
        self.laz_vlr = lazrs.LazVlr.new_for_compression(
            header.point_format.id, header.point_format.num_extra_bytes, True)
        self.info_vlr = laspy.VLR(user_id="copc", record_id=1, description="COPC info", record_data=bytes(_INFO_VLR_SIZE))
        # The WKT goes into an EVLR after the hierarchy, as copclib's own writer puts it: copclib reads
        # the CRS from EVLRs only (a WKT VLR comes out 6 bytes off, the EVLR header size, and it takes
        # the first record it finds, so a copy in each place does not help). laspy.open and PDAL read
        # EVLRs; laspy's CopcReader does not, so read_copc reads this EVLR itself (_attach_wkt_evlr).
        self.wkt = None
        for vlr in list(header.vlrs):
            if vlr.user_id == "LASF_Projection" and vlr.record_id == 2112:
                self.wkt = vlr.record_data_bytes()
                header.vlrs.remove(vlr)
        header.vlrs.insert(0, self.info_vlr)
        header.vlrs.append(LasZipVlr(self.laz_vlr.record_data()))
        header.are_points_compressed = True
        from .. import provenance

        header.generating_software = provenance.software()
        self.stream = open(path, "w+b")
        header.write_to(self.stream)
        self.compressor = lazrs.ParLasZipCompressor(self.stream, self.laz_vlr)
        self.nodes: list[tuple[tuple[int, int, int, int], int]] = []
        # lazrs compresses without the GIL: one batch compresses (and is written) in this thread while
        # the caller builds the next cell's octree; at most one batch waits, so memory stays bounded
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="copc-compress")
        self._pending = None

    def write_nodes(self, nodes: list[tuple[tuple[int, int, int, int], np.ndarray]]) -> None:
        """Compress the nodes' records (key, records) as LAZ chunks, in order, and note their point counts.

        Returns once the batch is queued; the previous batch is finished first (its errors raise here).
        """
        if not nodes:
            return
        buffers = [np.ascontiguousarray(rec).view(np.uint8) for _, rec in nodes]
        self._wait()
        self.nodes.extend((k, len(rec)) for k, rec in nodes)
        self._pending = self._worker.submit(self.compressor.compress_chunks, buffers)

    def _wait(self) -> None:
        pending, self._pending = self._pending, None
        if pending is not None:
            pending.result()

    def close(self, stats: "_Stats") -> None:
        """Finish the file: check the LAZ chunk table, append the hierarchy (and WKT) EVLRs, rewrite the
        COPC info VLR and the header with ``stats``, and close the stream.
        """
        import lazrs

        f = self.stream
        header = self.header
        self._wait()
        self._worker.shutdown()
        self.compressor.done()
        f.seek(header.offset_to_point_data)
        table = lazrs.read_chunk_table(f, self.laz_vlr)
        if len(table) != len(self.nodes) or any(c != n for (c, _), (_, n) in zip(table, self.nodes)):
            raise FormatError("internal error: LAZ chunk table does not match the octree nodes")
        offset = header.offset_to_point_data + 8
        entries = []
        for ((lv, x, y, z), count), (_, nbytes) in zip(self.nodes, table):
            entries.append((lv, x, y, z, offset, nbytes, count))
            offset += nbytes
        f.seek(0, os.SEEK_END)
        evlr_start = f.tell()
        page, root_size = _hierarchy_pages(entries, evlr_start + _EVLR_HEADER.size, self.params.hierarchy_page_nodes)
        f.write(_EVLR_HEADER.pack(0, b"copc", 1000, len(page), b"EPT hierarchy"))
        f.write(page)
        if self.wkt is not None:
            f.write(_EVLR_HEADER.pack(0, b"LASF_Projection", 2112, len(self.wkt), b"OGC WKT coordinate system"))
            f.write(self.wkt)
        gps_min, gps_max = (stats.gps_min, stats.gps_max) if stats.count else (0.0, 0.0)
        self.info_vlr.record_data = struct.pack(
            "<3dddQQdd11Q", *self.cube.center.tolist(), self.cube.halfsize,
            self.cube.side0 / self.params.grid_cells, evlr_start + _EVLR_HEADER.size, root_size,
            gps_min, gps_max, *([0] * 11))
        header.point_count = stats.count
        header.number_of_points_by_return = stats.by_return
        if stats.count:
            header.mins, header.maxs = stats.mins, stats.maxs
        header.start_of_first_evlr = evlr_start
        header.number_of_evlrs = 1 if self.wkt is None else 2
        f.seek(0)
        header.write_to(f, ensure_same_size=True)
        f.close()

    def abort(self) -> None:
        """Close the stream after an error, ignoring any error of its own."""
        with contextlib.suppress(BaseException):
            self._wait()  # the stream must not be closed under a running batch
        self._worker.shutdown()
        with contextlib.suppress(Exception):
            self.stream.close()


def _hierarchy_pages(entries: list[tuple], start: int, page_nodes: int) -> tuple[bytes, int]:
    """The hierarchy EVLR's data for ``entries`` (level, x, y, z, offset, bytes, points) written at file
    offset ``start``, and the root page's size. Up to ``page_nodes`` entries: one page. More: the
    root page holds the levels above the deepest "page level" at which it still fits (with one
    pointer per node there, point count -1, as COPC 1.0 links child pages), and each node at that
    level heads a child page holding its whole subtree, itself first."""
    if len(entries) <= page_nodes:
        return b"".join(_ENTRY.pack(*e) for e in entries), _ENTRY.size * len(entries)
    by_level = np.bincount([e[0] for e in entries])
    page_level = 1
    while page_level + 1 < len(by_level) and by_level[:page_level + 2].sum() <= page_nodes:
        page_level += 1
    root = [e for e in entries if e[0] < page_level]
    subtrees: dict[tuple[int, int, int], list[tuple]] = {}
    for e in entries:
        if e[0] >= page_level:
            d = e[0] - page_level
            subtrees.setdefault((e[1] >> d, e[2] >> d, e[3] >> d), []).append(e)
    root_size = _ENTRY.size * (len(root) + len(subtrees))
    at = start + root_size
    pointers, pages = [], []
    for key in sorted(subtrees):
        sub = sorted(subtrees[key], key=lambda e: e[0])
        if sub[0][:4] != (page_level, *key):
            # laspy looks a page's head node up in the page: without it the subtree is unreachable
            raise FormatError(f"internal error: COPC node {(page_level, *key)} holds no points but its children do")
        pointers.append(_ENTRY.pack(page_level, *key, at, _ENTRY.size * len(sub), -1))
        pages.append(b"".join(_ENTRY.pack(*e) for e in sub))
        at += _ENTRY.size * len(sub)
    return b"".join(_ENTRY.pack(*e) for e in root) + b"".join(pointers) + b"".join(pages), root_size


class _Stats:
    """Header figures gathered while the points stream past."""

    def __init__(self):
        self.count = 0
        self.mins = np.full(3, np.inf)
        self.maxs = np.full(3, -np.inf)
        self.gps_min, self.gps_max = np.inf, -np.inf
        self.by_return = np.zeros(15, dtype=np.uint64)

    def add(self, array: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        """Add a chunk of packed format 6-8 records ``array`` whose real coordinates span ``lo`` .. ``hi``."""
        if not len(array):
            return
        self.count += len(array)
        self.mins = np.minimum(self.mins, lo)
        self.maxs = np.maximum(self.maxs, hi)
        gps = array["gps_time"]
        self.gps_min, self.gps_max = min(self.gps_min, float(gps.min())), max(self.gps_max, float(gps.max()))
        returns = np.bincount(array["bit_fields"] & 0x0F, minlength=16)  # return_number: bits 0-3 in formats 6+
        self.by_return += returns[1:16].astype(np.uint64)


@njit(cache=True)
def _minmax(p):
    # one pass over the rows; numpy's axis-0 reductions stride badly on (n, 3)
    lo = p[0].copy()
    hi = p[0].copy()
    for i in range(1, p.shape[0]):
        for a in range(3):
            v = p[i, a]
            if v < lo[a]:
                lo[a] = v
            elif v > hi[a]:
                hi[a] = v
    return lo, hi


def _take(array: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``array[index]`` for packed records, through an opaque view (numpy copies those 20x faster)."""
    raw = array.view(f"V{array.dtype.itemsize}")
    return np.take(raw, index).view(array.dtype)


def _coords(array: np.ndarray, header) -> np.ndarray:
    """Real coordinates of packed records, computed as laspy computes ``points.x``."""
    p = np.empty((len(array), 3))
    for axis, name in enumerate("XYZ"):
        np.multiply(array[name], header.scales[axis], out=p[:, axis])
        p[:, axis] += header.offsets[axis]
    return p


# -- spilling --------------------------------------------------------------------------------
class _Spill:
    """Temporary files of packed records, one per octree cell, in a folder beside the output."""

    def __init__(self, folder: Path, header, dtype: np.dtype):
        self.folder = folder
        self.header = header
        self.dtype = dtype
        self.counts: dict[tuple[int, int, int, int], int] = {}
        self._files: dict[tuple[int, int, int, int], object] = {}

    def path(self, cell) -> Path:
        """The spill file of octree ``cell`` (level, x, y, z)."""
        return self.folder / ("cell-%d-%d-%d-%d.bin" % cell)

    def add(self, array: np.ndarray, level: int, codes: np.ndarray) -> None:
        """Append the records ``array`` to the spill files of their cells at ``level`` (``codes``: cell codes)."""
        # a counting sort over the 8^level possible cells where that table is small (spill depths are)
        order, starts, uniq = _counting_order(codes, 8 ** level) if level <= 7 else _group_order(codes)
        grouped = _take(array, order)  # one gather; each cell's records are then a contiguous slice
        if len(self._files) + len(uniq) > _MAX_OPEN_SPILLS:
            self.close_files()  # appended to again by name: deep spills never run out of file handles
        for g, code in enumerate(uniq.tolist()):
            cell = _decode(code, level)
            f = self._files.get(cell)
            if f is None:
                f = self._files[cell] = open(self.path(cell), "ab")
            grouped[starts[g]:starts[g + 1]].tofile(f)
            self.counts[cell] = self.counts.get(cell, 0) + int(starts[g + 1] - starts[g])

    def close_files(self) -> None:
        """Close every open spill file (their contents stay)."""
        for f in self._files.values():
            f.close()
        self._files.clear()

    def load(self, cell, start: int = 0, count: int = -1) -> np.ndarray:
        """``count`` records (-1: all) of ``cell``'s spill file from record ``start``."""
        return np.fromfile(self.path(cell), dtype=self.dtype, count=count, offset=start * self.dtype.itemsize)

    def remove(self, cell) -> None:
        """Delete ``cell``'s spill file and forget its count."""
        self.path(cell).unlink()
        del self.counts[cell]


def _split_depth(count: int, budget: int) -> int:
    # street rides are corridors: occupied cells grow about 2x per level, so size by log2
    return int(min(3, max(1, math.ceil(math.log2(max(count / budget, 1.0))))))


def _first_spill_depth(count: int, budget: int) -> int:
    """Spill depth for ``count`` expected points: one level deeper than the corridor estimate, so
    that few cells need a second pass through the disk (a re-split), at most 5 (32^3 cells; the
    nodes above it gather every cell's coarse samples in memory)."""
    return int(min(5, 1 + math.ceil(math.log2(max(count / budget, 1.0)))))


def _resplit(spill: _Spill, cube: _Cube, budget: int, max_level: int) -> None:
    """Split every spill file that is bigger than the memory budget into deeper cells."""
    while True:
        big = [c for c, n in spill.counts.items() if n > budget and c[0] < max_level]
        if not big:
            return
        cell = big[0]
        count = spill.counts[cell]
        depth = min(max_level, cell[0] + _split_depth(count, budget))
        log.debug("re-splitting COPC spill cell %s (%d points) to depth %d", cell, count, depth)
        batch = max(1, budget // 2)
        for start in range(0, count, batch):
            array = spill.load(cell, start, min(batch, count - start))
            spill.add(array, depth, cube.record_cell_codes(array, spill.header, depth))
        spill.close_files()
        spill.remove(cell)


# -- writing ---------------------------------------------------------------------------------
def _prepare_header(template: Cloud, point_format, scales, offsets, crs):
    if point_format is not None and int(point_format) not in (6, 7, 8):
        raise ParameterError(f"COPC needs LAS point format 6, 7 or 8; got {point_format}")
    if crs is not None:
        from ..crs import parse_crs

        crs = parse_crs(crs)
    # COPC is LAS 1.4 format 6/7/8 whatever the input was (legacy and waveform formats map to the
    # 6/7/8 with the same fields); make_header sets the WKT bit copclib and the LAS 1.4 spec require
    return make_header(template, point_format, scales, offsets, crs, copc=True)


def write_copc(cloud: Cloud, path: Path, point_format: int | None = None, scales=None, offsets=None,
               params: CopcParams | None = None) -> None:
    """Write one cloud as COPC (the registry's writer: ``curbside.write(cloud, "out.copc.laz")``).

    Clouds larger than ``params.points_in_memory`` go through the same out-of-core path as
    :func:`write_copc_streaming`, so the octree build never needs many copies of a big cloud.

    Parameters
    ----------
    cloud : Cloud
        The points.
    path : Path
        Output ``.copc.laz``.
    point_format : int, optional
        LAS 1.4 point format 6, 7 or 8; None chooses from the cloud's columns.
    scales, offsets : (3,) arrays, optional
        LAS scales and offsets; None takes the cloud's own or defaults.
    params : CopcParams, optional
        Octree and memory parameters.

    Returns
    -------
    None
    """
    params = params or CopcParams()
    step = params.points_in_memory
    chunks = (cloud.subset(slice(a, a + step)) for a in range(0, max(len(cloud), 1), step))
    bounds = cloud.bounds() if len(cloud) else None
    _write_stream(chunks, Path(path), cloud, bounds, None, point_format, scales, offsets, len(cloud), params)


def write_copc_streaming(chunks: Iterable[Cloud], path, template: Cloud | None = None, bounds=None, crs=None, *,
                         point_format: int | None = None, scales=None, offsets=None,
                         point_count: int | None = None, params: CopcParams | None = None) -> int:
    """Write a stream of Clouds as one COPC file in bounded memory (the path for big converts).

    ``chunks``: any iterable of Clouds with the same columns, e.g. ``curbside.iter_chunks("big.laz",
    1_000_000)``; it is consumed once. ``template``: the Cloud that sets columns, scales/offsets
    (``meta["las_scales"]``/``["las_offsets"]``) and CRS (default: the first chunk); a LAS
    header's values can also be given as ``scales``/``offsets``/``crs``. ``bounds``: the data's
    ``(mins, maxs)`` (e.g. the source LAS header's ``mins``, ``maxs``); without them the points
    are spilled once more to find the bounds. ``point_count``: the expected total, used only to
    size the spill. The file is written atomically (temporary file, then rename); temporary
    spill files live in a hidden folder beside it and are removed.

    Returns the number of points written (every input point, once). Pass ``bounds`` as they are
    after any reprojection, or None.

    Parameters
    ----------
    chunks : iterable of Cloud
        As above.
    path : path-like
        Output ``.copc.laz``.
    template : Cloud, optional
        As above.
    bounds : (mins, maxs), optional
        As above.
    crs : optional
        CRS of the output where the template names none.
    point_format : int, optional
        LAS 1.4 point format 6, 7 or 8; None chooses from the columns.
    scales, offsets : (3,) arrays, optional
        As above.
    point_count : int, optional
        As above.
    params : CopcParams, optional
        Octree and memory parameters.

    Returns
    -------
    int
        Points written.
    """
    params = params or CopcParams()
    with atomic_output(path) as tmp:
        summary = _write_stream(iter(chunks), tmp, template, bounds, crs, point_format, scales, offsets, point_count, params)
    log.info("wrote %s: %d points in %d octree nodes, deepest level %d", path, summary["points"], summary["nodes"], summary["depth"])
    return summary["points"]


def _write_stream(chunks, path: Path, template, bounds, crs, point_format, scales, offsets, point_count, params) -> dict:
    chunks = iter(chunks)
    first = next(chunks, None)
    if template is None:
        template = first if first is not None else Cloud(np.empty((0, 3)))
    header = _prepare_header(template, point_format, scales, offsets, crs)
    budget = params.points_in_memory

    # small inputs never touch the disk: buffer up to the budget first
    buffered: list[np.ndarray] = []
    stats = _Stats()
    packer = _Packer(header)
    held = 0
    pending = first
    exhausted = False
    while held <= budget:
        if pending is None:
            pending = next(chunks, None)
            if pending is None:
                exhausted = True
                break
        array, lo, hi = packer.pack(pending)
        stats.add(array, lo, hi)
        buffered.append((array, lo, hi))
        held += len(array)
        pending = None

    if exhausted:
        array = np.concatenate([b[0] for b in buffered]) if buffered else np.zeros(0, dtype=packer.dtype)
        del buffered
        p = _coords(array, header)
        # all points in hand: the cube comes from their own bounds (any given bounds only size the spill)
        cube = _Cube.around(stats.mins, stats.maxs) if stats.count else _Cube(np.zeros(3), 1.0)
        out = _CopcFile(path, header, cube, params)
        try:
            summary = _write_cell(out, array, p, cube, params, 0, _max_level(cube, header.scales, params.grid_cells), {})
            summary["nodes"] = len(out.nodes)
            out.close(stats)
        except BaseException:
            out.abort()
            raise
        return summary

    # the writer's process id in the name: a later run removes the folder of a killed one
    folder = Path(tempfile.mkdtemp(prefix=f".copc-spill-p{os.getpid()}_", dir=Path(path).parent))
    spill = _Spill(folder, header, packer.dtype)
    try:
        return _write_spilled(chunks, buffered, packer, path, bounds, stats, point_count, params, spill)
    finally:
        spill.close_files()
        shutil.rmtree(folder, ignore_errors=True)


def _snap_outward(mins, maxs, header):
    """Given bounds moved out to the coordinate grid, computed as stored points are.

    A LAS header's bounds are usually exact stored coordinates (then nothing moves and the cube
    is the one readers derive from the output header); bounds taken before quantisation may
    lie up to half a unit inside the stored extremes, and the snap covers those.
    """
    s, o = np.asarray(header.scales, float), np.asarray(header.offsets, float)
    lo = np.floor((np.asarray(mins, float) - o) / s + 1e-7) * s + o
    hi = np.ceil((np.asarray(maxs, float) - o) / s - 1e-7) * s + o
    return lo, hi


def _check_inside(cube: _Cube, p: np.ndarray, bounds) -> None:
    if not len(p) or cube.contains_all(p):
        return
    inside = cube.contains(p)
    if not inside.all():
        bad = p[~inside][0]
        raise DataError(f"{int((~inside).sum())} points lie outside the bounds given to the COPC writer "
                        f"({np.asarray(bounds).tolist()}), e.g. {bad.round(3).tolist()}; pass the data's true bounds or none")


def _write_spilled(chunks, buffered, packer: _Packer, path, bounds, stats: _Stats, point_count, params,
                   spill: _Spill) -> dict:
    budget = params.points_in_memory
    header = packer.header

    def stream():
        while buffered:
            yield buffered.pop(0)
        for cloud in chunks:
            array, lo, hi = packer.pack(cloud)
            stats.add(array, lo, hi)
            yield array, lo, hi

    if bounds is None:
        # bounds unknown: one pass into a single file, then split it like an over-full cell
        for array, _, _ in stream():
            spill.add(array, 0, np.zeros(len(array), dtype=np.int64))
        spill.close_files()
        cube = _Cube.around(stats.mins, stats.maxs)
    else:
        mins, maxs = _as_bounds(bounds)
        if mins.size != 3:
            raise ParameterError(f"the COPC writer needs 3-D bounds (mins, maxs); got {bounds!r}")
        cube = _Cube.around(*_snap_outward(mins, maxs, header))
        depth = _first_spill_depth(point_count, budget) if point_count else 3
        for array, lo, hi in stream():
            if len(array) and not ((lo >= cube.mins).all() and (hi <= cube.maxs).all()):
                _check_inside(cube, _coords(array, header), bounds)
            spill.add(array, depth, cube.record_cell_codes(array, header, depth))
        spill.close_files()
    max_level = max(_max_level(cube, header.scales, params.grid_cells), max(c[0] for c in spill.counts))
    _resplit(spill, cube, budget, max_level)

    out = _CopcFile(path, header, cube, params)
    try:
        coarse: dict[tuple[int, int, int, int], list[np.ndarray]] = {}
        deepest = 0
        for cell in sorted(spill.counts):
            array = spill.load(cell)
            spill.path(cell).unlink()
            summary = _write_cell(out, array, _coords(array, header), cube, params, cell[0], max_level, coarse)
            deepest = max(deepest, summary["depth"])
            del array
        nodes = [(k, np.concatenate(parts)) for k, parts in sorted(coarse.items())]
        out.write_nodes(nodes)
        out.close(stats)
    except BaseException:
        out.abort()
        raise
    return {"points": stats.count, "nodes": len(out.nodes), "depth": deepest}


def _write_cell(out: _CopcFile, array, p, cube, params, first_ruled: int, max_level: int, coarse: dict) -> dict:
    """Build one cell's subtree; write its own nodes, keep those shared with other cells in ``coarse``."""
    if not len(array):
        return {"points": 0, "nodes": 0, "depth": 0}
    order, starts, levels, keys = _assign_nodes(p, cube, params, first_ruled, max_level)
    del p
    grouped = _take(array, order)  # one gather: every node is then a contiguous slice
    nodes = []
    for g in range(len(levels)):
        k = (int(levels[g]), int(keys[g, 0]), int(keys[g, 1]), int(keys[g, 2]))
        records = grouped[starts[g]:starts[g + 1]]
        if k[0] < first_ruled:
            coarse.setdefault(k, []).append(records.copy())  # a copy: a slice would keep the whole cell alive
        else:
            nodes.append((k, records))
    out.write_nodes(nodes)
    return {"points": len(array), "nodes": len(nodes), "depth": int(levels.max())}


FORMAT = Format(name="copc", read=read_copc, write=write_copc, iter_chunks=iter_copc_chunks)
