"""Reading a tile's points in bounded memory.

A LAS/LAZ file has no spatial index, so a tile cannot ask it for a box.  Reading the whole file once
per tile would decompress a city's worth of points per tile; instead each input file is streamed
once in chunks (laspy's ``chunk_iterator``) and every chunk's raw point records are appended to the
spill file of each tile whose buffered box holds them (a point near a border goes to up to four
tiles).  A tile then reads only its own records.  COPC inputs skip this: their octree answers a
bounds query directly (:func:`curbside.io.copc.read_copc`).

Spill files hold the file's own record layout (``header.point_format.dtype()``), so nothing is
converted twice; they live in the run's work folder and are removed when the run finishes.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..cloud import Cloud
from .tileio import take_records
from .usage import process_usage, settle_allocator

CHUNK_POINTS = 1_000_000
# A chunk meeting at most this many tiles is split with one mask per tile; one meeting more (a long
# flight line over small tiles) by one sort of its points' tile keys.
MASKED_TILES = 16


def spill_path(spill_dir, tile_name: str, file_index: int) -> Path:
    """The spill file of tile ``tile_name`` holding input file ``file_index``'s records, under ``spill_dir``."""
    return Path(spill_dir) / tile_name / f"{file_index:06d}.bin"


def _tile_keys(x, y, origin, size: float, buffer: float):
    """(col, row) pairs of every tile whose buffered box [c*S - B, (c+1)*S + B) holds each point.

    Yields (point indices, col, row) per offset; a point lies in floor((u-B)/S) .. floor((u+B)/S).
    """
    u, v = x - origin[0], y - origin[1]
    c_lo = np.floor((u - buffer) / size).astype(np.int64)
    r_lo = np.floor((v - buffer) / size).astype(np.int64)
    c_hi = np.floor((u + buffer) / size).astype(np.int64)
    r_hi = np.floor((v + buffer) / size).astype(np.int64)
    span = int(math.ceil(2 * buffer / size)) + 1
    for dc in range(span):
        for dr in range(span):
            c, r = c_lo + dc, r_lo + dr
            ok = np.flatnonzero((c <= c_hi) & (r <= r_hi))
            if ok.size:
                yield ok, c[ok], r[ok]


def _chunk_tiles(x, y, origin, size, buffer, wanted):
    """(tile name, sorted point indices, or None for all of them) for every wanted tile that holds
    points of this chunk; the indices are in file order, so a tile's spill keeps the file's order."""
    whole = _whole_chunk_tiles(x, y, origin, size, buffer, wanted)
    if whole is not None:
        yield from whole
        return
    u, v = x - origin[0], y - origin[1]
    c_lo = np.floor((u - buffer) / size).astype(np.int64)
    c_hi = np.floor((u + buffer) / size).astype(np.int64)
    r_lo = np.floor((v - buffer) / size).astype(np.int64)
    r_hi = np.floor((v + buffer) / size).astype(np.int64)
    candidates = [(c, r) for c in range(int(c_lo.min()), int(c_hi.max()) + 1)
                  for r in range(int(r_lo.min()), int(r_hi.max()) + 1) if (c, r) in wanted]
    if len(candidates) <= MASKED_TILES:
        # a chunk across a few tiles' edges: one mask per tile, the same test as _tile_keys
        for c, r in candidates:
            idx = np.flatnonzero((c_lo <= c) & (c <= c_hi) & (r_lo <= r) & (r <= r_hi))
            if idx.size:
                yield wanted[(c, r)], idx
        return
    parts: dict[str, list] = {}
    for idx, cols, rows in _tile_keys(x, y, origin, size, buffer):
        key = (rows.astype(np.int64) << 32) + cols
        if key[0] == key.min() == key.max():  # the usual case: a LAZ chunk is one patch of ground
            groups = [(key[0], idx)]
        else:
            order = np.argsort(key, kind="stable")  # group one offset's points per tile in one sort
            uniq, starts = np.unique(key[order], return_index=True)
            ends = np.append(starts[1:], len(order))
            groups = [(value, idx[order[s0:s1]]) for value, s0, s1 in zip(uniq, starts, ends)]
        for value, members in groups:
            name = wanted.get((int(value & 0xFFFFFFFF), int(value >> 32)))
            if name is not None:
                parts.setdefault(name, []).append(members)
    for name, pieces in parts.items():
        yield name, pieces[0] if len(pieces) == 1 else np.sort(np.concatenate(pieces))


def _whole_chunk_tiles(x, y, origin, size, buffer, wanted):
    """[(tile name, None), ...] when every point of the chunk lies in the same tiles' buffered
    boxes, else None.

    A tile holds u = x - origin when floor((u - B) / S) <= col <= floor((u + B) / S) (the test of
    :func:`_tile_keys`, kept so that the same points are spilled).  Both bounds are
    non-decreasing in u (a subtraction and a division by S > 0, each rounded, then a floor), so
    when they agree at the chunk's smallest and largest u (and v) they agree at every point: the
    chunk's records then go to each of those tiles whole, with no per-point test and no copy.
    """
    if not len(x):
        return []
    lo_u, hi_u = float(x.min()) - origin[0], float(x.max()) - origin[0]
    lo_v, hi_v = float(y.min()) - origin[1], float(y.max()) - origin[1]

    def bounds(u):
        return math.floor((u - buffer) / size), math.floor((u + buffer) / size)

    cols, rows = bounds(lo_u), bounds(lo_v)
    if cols != bounds(hi_u) or rows != bounds(hi_v):
        return None
    return [(wanted[(c, r)], None) for c in range(cols[0], cols[1] + 1) for r in range(rows[0], rows[1] + 1)
            if (c, r) in wanted]


def _check_inside(path, x, y, origin, size, shape) -> None:
    from ..errors import FormatError

    if not len(x):
        return
    # column and row are non-decreasing in x and y: the chunk's extremes decide for all its points
    c_lo, c_hi = math.floor((float(x.min()) - origin[0]) / size), math.floor((float(x.max()) - origin[0]) / size)
    r_lo, r_hi = math.floor((float(y.min()) - origin[1]) / size), math.floor((float(y.max()) - origin[1]) / size)
    if c_lo >= 0 and c_hi < shape[0] and r_lo >= 0 and r_hi < shape[1]:
        return
    col = np.floor((x - origin[0]) / size)
    row = np.floor((y - origin[1]) / size)
    outside = (col < 0) | (col >= shape[0]) | (row < 0) | (row >= shape[1])
    if outside.any():
        k = int(np.flatnonzero(outside)[0])
        raise FormatError(f"{path}: point ({x[k]:.3f}, {y[k]:.3f}) lies outside the bounds its header states "
                          f"({int(outside.sum())} such points in one chunk); fix the header (e.g. curbside convert) first")


# A point closer than this (in cells) to a cell line is kept whole in a reduced ring: the stage's own
# cell index of it, computed from another corner, could round to the neighbouring cell.
RING_EDGE_CELLS = 1e-6


def _on_cell_lines(values, cell: float) -> bool:
    """Whether every value (m) is a whole number of ``cell``: box edges on the cells' lines."""
    return all(abs(v / cell - round(v / cell)) < 1e-9 for v in values)


class ChunkLowest:
    """The ring candidates of one chunk, found once for all the tiles it feeds: per point, whether it
    is its cell's lowest (of the chunk's points) or lies within RING_EDGE_CELLS of a cell line.

    Why it equals the per-tile search: where the tile size, the buffer and the point reach are whole
    numbers of cells (the plan aligns tiles and buffers to the stage's grid blocks), every cell lies
    wholly inside or outside a tile's inner box and its buffered box, so the chunk's points of a cell
    in a tile's ring are exactly the tile's ring points of that cell (a point on a cell line is kept
    whatever side it is counted on).  ``usable`` is False otherwise, and reduce_ring searches per tile.
    """

    def __init__(self, x, y, z, origin, size: float, buffer: float, ring):
        self.usable = _on_cell_lines((size, buffer, ring[0]), ring[1])
        self._args = (x, y, z, origin, ring[1])
        self._mask = self._indices = None

    def indices(self) -> np.ndarray:
        """Sorted indices of the candidates (a chunk in several tiles' rings asks for them in each)."""
        if self._indices is None:
            self._indices = np.flatnonzero(self.mask())
        return self._indices

    def mask(self) -> np.ndarray:
        """(n,) bool over the chunk's points, computed on first use."""
        if self._mask is None:
            from ._kernels import ring_lowest  # numba: compiled (and cached) on first use

            x, y, z, origin, cell = self._args
            self._mask = ring_lowest((x - origin[0]) / cell, (y - origin[1]) / cell, z, RING_EDGE_CELLS)
        return self._mask


def reduce_ring(x, y, z, sel, col: int, row: int, origin, size: float, ring, lowest: ChunkLowest | None = None
                ) -> np.ndarray | None:
    """The points of one tile's share of a chunk (``sel``: indices, None for all) to spill, in file order.

    Within ``ring[0]`` m of the tile's core every point; beyond it (the rest of the buffer) the
    lowest point of each ``ring[1]`` m cell of the untiled grid, and every point within
    RING_EDGE_CELLS of a cell line.  A stage whose labels depend on that part of the buffer only
    through the lowest point per cell (SMRF's minimum surface) then sees the same grid: each
    cell's lowest point is either kept as its cell's lowest interior point or kept as an edge
    point, whichever corner the stage counts its cells from.

    Parameters
    ----------
    x, y, z : np.ndarray
        The chunk's coordinates, one value per point.
    sel : np.ndarray or None
        Indices into the chunk of the points in the tile's buffered box; None for all of them.
    col, row : int
        The tile's column and row in the plan's grid.
    origin : sequence of float
        The grid's origin (x, y), m.
    size : float
        Tile size, m.
    ring : tuple of float
        (reach, cell): the distance from the core within which every point is kept, and the cell of
        the lowest-point grid beyond it, m.
    lowest : ChunkLowest, optional
        The chunk's ring candidates, shared by the tiles it feeds (used where ``lowest.usable``).

    Returns
    -------
    np.ndarray or None
        Sorted indices into the chunk of the points to spill; ``sel`` itself (None for all) when every
        point lies within the reach.
    """
    reach, cell = ring
    lo_u, hi_u = col * size - reach, (col + 1) * size + reach
    lo_v, hi_v = row * size - reach, (row + 1) * size + reach
    px, py = (x, y) if sel is None else (x[sel], y[sel])
    if not len(px):
        return sel
    # bounds first: u = x - origin is non-decreasing in x, so the extremes decide for a whole chunk
    bu0, bu1 = float(px.min()) - origin[0], float(px.max()) - origin[0]
    bv0, bv1 = float(py.min()) - origin[1], float(py.max()) - origin[1]
    if bu0 >= lo_u and bu1 < hi_u and bv0 >= lo_v and bv1 < hi_v:
        return sel  # all inside the point reach
    away = bu1 < lo_u or bu0 >= hi_u or bv1 < lo_v or bv0 >= hi_v  # no point within the reach
    if lowest is not None and lowest.usable:
        # the chunk's own candidates: a mask and one pass, no concatenation and no sort (sel is sorted)
        candidate = lowest.mask()
        if away:
            return lowest.indices() if sel is None else sel[candidate[sel]]
        u, v = px - origin[0], py - origin[1]
        keep = (u >= lo_u) & (u < hi_u) & (v >= lo_v) & (v < hi_v)
        keep |= candidate if sel is None else candidate[sel]
        return np.flatnonzero(keep) if sel is None else sel[keep]
    idx = np.arange(len(x)) if sel is None else np.asarray(sel)
    u, v = px - origin[0], py - origin[1]
    if away:
        inner = np.zeros(len(idx), dtype=bool)  # all in the ring
    else:
        inner = (u >= lo_u) & (u < hi_u) & (v >= lo_v) & (v < hi_v)
    outer = idx[~inner]
    from ._kernels import ring_lowest  # numba: compiled (and cached) on first use

    keep = ring_lowest(u[~inner] / cell, v[~inner] / cell, z[outer], RING_EDGE_CELLS)
    return np.sort(np.concatenate([idx[inner], outer[keep]])) if inner.any() else outer[keep]


def bucket_file(job) -> dict:
    """Stream one input file once and append its records to the spill file of every wanted tile.

    ``job`` = (file_index, path, origin, tile_size, buffer, wanted {(col, row): tile name}, spill_dir,
    (columns, rows) of the tile grid[, (point buffer, cell): a reduced ring, see reduce_ring]).  A point outside the grid (its header's bounds were wrong) is a
    FormatError naming the file: it would otherwise be silently missing from every tile.
    Returns ({tile name: points written}, CPU seconds it took, (pid, the process's CPU seconds so far)).
    Runs in a worker process.
    """
    import time

    import laspy

    cpu0 = time.process_time()

    file_index, path, origin, size, buffer, wanted, spill_dir, shape = job[:8]
    ring = job[8] if len(job) > 8 else None  # (point buffer, cell): see reduce_ring
    where = {name: key for key, name in wanted.items()}
    counts: dict[str, int] = {}
    handles: dict[str, object] = {}
    try:
        with laspy.open(path) as reader:
            for chunk in reader.chunk_iterator(CHUNK_POINTS):
                raw = chunk.array
                x, y = np.asarray(chunk.x), np.asarray(chunk.y)  # scaled once per chunk
                _check_inside(path, x, y, origin, size, shape)
                z = np.asarray(chunk.z) if ring is not None else None
                lowest = ChunkLowest(x, y, z, origin, size, buffer, ring) if ring is not None else None
                for name, sel in _chunk_tiles(x, y, origin, size, buffer, wanted):
                    if ring is not None:
                        sel = reduce_ring(x, y, z, sel, *where[name], origin, size, ring, lowest)
                    fh = handles.get(name)
                    if fh is None:
                        target = spill_path(spill_dir, name, file_index)
                        target.parent.mkdir(parents=True, exist_ok=True)
                        fh = handles[name] = open(target, "wb")
                    part = raw if sel is None else take_records(raw, sel)
                    fh.write(memoryview(np.ascontiguousarray(part)).cast("B"))  # the records' bytes, not a copy
                    counts[name] = counts.get(name, 0) + len(part)
    finally:
        for fh in handles.values():
            fh.close()
    return counts, time.process_time() - cpu0, process_usage()


def bucket_files(jobs) -> list:
    """:func:`bucket_file` on several files, one after the other: [(result, None) or (None, error)]
    per file, so one unreadable file is still named on its own.  A batch is one task: a small
    file's bucketing takes milliseconds, less than a Dask task's round trip."""
    settle_allocator()  # in a Dask worker: see there
    out = []
    for job in jobs:
        try:
            out.append((bucket_file(job), None))
        except Exception as exc:  # reported per file, as a job of its own would be
            out.append((None, exc))
    return out


def batches(jobs: list, weights: list, count: int) -> list[list]:
    """``jobs`` cut into at most ``count`` runs of consecutive jobs of about equal total weight."""
    count = max(1, min(count, len(jobs)))
    total = float(sum(weights)) or 1.0
    out, current, done = [], [], 0.0
    for job, weight in zip(jobs, weights):
        current.append(job)
        done += weight
        if done >= total * (len(out) + 1) / count and len(out) < count - 1:
            out.append(current)
            current = []
    if current:
        out.append(current)
    return out


def read_spilled(path, spill_file) -> Cloud:
    """The records one file spilled for one tile, as a Cloud with every column of the file."""
    import laspy

    from ..io.las import record_to_cloud

    with laspy.open(path) as reader:
        header = reader.header
    dtype = header.point_format.dtype()
    array = np.fromfile(spill_file, dtype=dtype) if Path(spill_file).exists() else np.zeros(0, dtype=dtype)
    record = laspy.ScaleAwarePointRecord(array, header.point_format, header.scales, header.offsets)
    return record_to_cloud(record, header, path, keep_empty=True)


def read_copc_box(path, box) -> Cloud:
    """The points of a COPC file in ``box`` (xmin, ymin, xmax, ymax), from its octree."""
    from ..io.copc import read_copc

    return read_copc(Path(path), bounds=box)
