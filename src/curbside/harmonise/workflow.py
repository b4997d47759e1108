"""Files in, harmonised products out: the streamed pipeline behind ``curbside harmonise``.

:func:`harmonise` works on Clouds in memory; :func:`harmonise_files` streams a scan file chunk by
chunk (optionally through a registration), votes against national tiles, and writes the
harmonised COPC, the DTM and the statistics with memory bounded by the chunk size and the
national points over the scan's area.
"""
from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..cloud import Cloud
from ..errors import CRSError, DataError
from .engine import HarmoniseParams, Schema, VoxelHarmoniser
from .score import Weights
from .sources import Source, source_for
from .voxel import VoxelGrid

log = logging.getLogger(__name__)


@dataclass
class HarmoniseResult:
    """The harmonised cloud (in memory) or its file, with what the vote did."""

    cloud: Cloud | None
    sources: list[Source]
    counts: dict
    voxels: dict
    table3: list[dict]
    extra: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """The report's figures as a JSON-ready dict: sources, points per source, voxels, Table 3."""
        voxels = dict(self.voxels)
        for key in ("won", "mean_score"):
            if key in voxels:
                voxels[key] = {str(k): v for k, v in voxels[key].items()}
        return {"sources": [s.to_json() for s in self.sources], "points": {str(k): v for k, v in self.counts.items()},
                "voxels": voxels, "table3": self.table3, **self.extra}


def area_box(bounds: tuple[np.ndarray, np.ndarray], margin: float) -> np.ndarray:
    """(xmin, ymin, xmax, ymax) of plan bounds grown by ``margin``."""
    lo, hi = bounds
    return np.array([lo[0] - margin, lo[1] - margin, hi[0] + margin, hi[1] + margin], dtype=np.float64)


def in_box(xyz: np.ndarray, box: np.ndarray) -> np.ndarray:
    """(n,) bool: points of ``xyz`` whose plan position lies inside ``box`` (xmin, ymin, xmax, ymax)."""
    return (xyz[:, 0] >= box[0]) & (xyz[:, 1] >= box[1]) & (xyz[:, 0] <= box[2]) & (xyz[:, 1] <= box[3])


def check_overlap(scan_bounds, national_bounds: list, names: list[str], scan_name: str) -> None:
    """DataError when the scan's plan bounds meet none of the national tiles'.

    Parameters
    ----------
    scan_bounds : (lo, hi)
        The scan's bounds.
    national_bounds : list of (lo, hi)
        Each national tile's bounds.
    names : list of str
        The tiles' names, for the message.
    scan_name : str
        The scan's name, for the message.

    Returns
    -------
    None
    """
    lo, hi = scan_bounds
    for (nlo, nhi) in national_bounds:
        if lo[0] <= nhi[0] and nlo[0] <= hi[0] and lo[1] <= nhi[1] and nlo[1] <= hi[1]:
            return
    tiles = "; ".join(f"{n} x {b[0][0]:.1f}..{b[1][0]:.1f} y {b[0][1]:.1f}..{b[1][1]:.1f}" for n, b in zip(names, national_bounds))
    raise DataError(f"{scan_name} (x {lo[0]:.1f}..{hi[0]:.1f}, y {lo[1]:.1f}..{hi[1]:.1f}) does not overlap the national "
                    f"tile(s) ({tiles}); register the scan first (--control GCP.csv) or give the tile that covers it")


def common_crs(crs_list: list, names: list[str], default=None):
    """The one CRS every source is in (None-CRS sources take ``default``); CRSError otherwise."""
    from ..crs import parse_crs

    chosen = None
    for crs, name in zip(crs_list, names):
        crs = crs if crs is not None else default
        crs = None if crs is None else parse_crs(crs)
        if crs is None:
            continue
        if chosen is None:
            chosen = (crs, name)
        elif not crs.equals(chosen[0]) and crs.to_epsg() != chosen[0].to_epsg():
            raise CRSError(f"{name} is in {crs.name} but {chosen[1]} in {chosen[0].name}; reproject one "
                           "(curbside convert --crs) so every source is in one CRS")
    return None if chosen is None else chosen[0]


def _output_meta(sources: list[Source], gps_standard: bool) -> dict:
    latest = max(s.date for s in sources)
    meta = {"acquisition_date": latest.isoformat(), "las_scales": [0.001, 0.001, 0.001], "source": "harmonised"}
    if gps_standard:
        meta["gps_time_type"] = "standard"
    return meta


def _run(harm: VoxelHarmoniser, scan_chunks: Iterable[Cloud], outside: Callable[[], Iterator[Cloud]],
         sink: Callable[[Cloud], None] | None = None) -> Iterator[Cloud]:
    """The output stream: final scan points as they come, the vote's survivors, the national points
    beyond the scan's area (untouched, decision 0). ``sink`` sees every output chunk."""
    def emit(c):
        if sink is not None and len(c):
            sink(c)
        return c

    for chunk in scan_chunks:
        out = harm.push_scan(chunk)
        if len(out):
            yield emit(out)
    for out in harm.finish():
        if len(out):
            yield emit(out)
    for out in outside():
        if len(out):
            yield emit(out)


def harmonise(scan: Cloud, nationals: list[Cloud], params: HarmoniseParams | None = None,
              weights: Weights | None = None, national_dates: list | None = None, names: list[str] | None = None,
              scan_date=None) -> HarmoniseResult:
    """Harmonise a scan (already in the nationals' CRS) with national clouds, in memory.

    Parameters
    ----------
    scan : the scan, in the national CRS
    nationals : national clouds (one source each, ids 1.. in this order)
    params, weights : voxel size, density matching ...; the vote's weights
    national_dates : ISO dates for nationals whose files carry none (None entries: use the file's)
    names : source names for messages and the report (default scan, national_1 ...)
    scan_date : the scan's date when its metadata carries none

    Returns
    -------
    HarmoniseResult with ``cloud``: every kept point, with ``source_id``, ``harmonise_decision``
    and ``source_index`` columns.
    """
    params, weights = params or HarmoniseParams(), weights or Weights()
    names = names or ["scan"] + [f"national_{k + 1}" for k in range(len(nationals))]
    dates = list(national_dates or [None] * len(nationals))
    if len(scan) == 0:
        raise DataError(f"{names[0]} has no points")
    crs = common_crs([scan.crs] + [n.crs for n in nationals], names)
    scan_bounds = scan.bounds()
    check_overlap(scan_bounds, [n.bounds() for n in nationals], names[1:], names[0])
    box = area_box(scan_bounds, params.area_margin)
    scan_src = source_for(scan, 0, names[0], "scan", scan_date)
    srcs, inside, outside = [], [], []
    for k, cloud in enumerate(nationals):
        src = source_for(cloud, k + 1, names[k + 1], "national", dates[k])
        srcs.append(src)
        sel = in_box(cloud.xyz, box)
        part = cloud.subset(sel)
        part["_index"] = np.flatnonzero(sel)
        inside.append((src, part))
        outside.append((src.source_id, cloud.subset(~sel), np.flatnonzero(~sel)))
    schema = Schema([scan] + list(nationals))
    gps_std = any(s.gps_standard for s in srcs) and not scan_src.gps_standard and "gps_time" in scan
    grid = VoxelGrid(params.voxel_size, tuple(np.round(0.5 * (scan_bounds[0] + scan_bounds[1]) / params.voxel_size)
                                              * params.voxel_size))
    harm = VoxelHarmoniser(scan_src, inside, schema, params, weights, grid, gps_to_standard=gps_std)

    def outside_points():
        for sid, cloud, index in outside:
            yield harm.pass_through(schema.conform(cloud, sid, 0, index), sid)

    step = params.chunk_points
    chunks = (scan.subset(slice(a, a + step)) for a in range(0, len(scan), step))
    parts = list(_run(harm, chunks, outside_points))
    out = Cloud.concat(parts) if parts else schema.template(crs, {}).subset(slice(0, 0))
    out.crs = crs
    out.meta = _output_meta([scan_src] + srcs, gps_std)
    return HarmoniseResult(out, harm.sources, harm.counts, harm.voxels, table3_rows(harm))


def table3_rows(harm: VoxelHarmoniser) -> list[dict]:
    """Table 3: the scan over its own area, each national tile over the scan's footprint."""
    rows = [harm.stats[0].row(harm.scan.name)]
    footprint = harm.stats[0]
    for src, cloud in harm.nationals:
        from .stats import DensityStats

        clipped = DensityStats(footprint.cell)
        clipped.add(cloud.xyz[footprint.inside(cloud.xyz)])
        rows.append(clipped.row(src.name))
    return rows


# -- files ------------------------------------------------------------------------------------
@dataclass
class _Peek:
    """A file's first points (columns, metadata, CRS) and its header's bounds and count where it has them."""

    path: Path
    first: Cloud
    bounds: tuple | None
    count: int | None


def peek(path) -> _Peek:
    """Read a few points and, for LAS/LAZ/COPC, the header's bounds and point count."""
    import laspy

    from ..io.registry import check_readable, detect_format, iter_chunks

    path = check_readable(path)
    first = next(iter_chunks(path, 1000), None)
    if first is None or len(first) == 0:
        raise DataError(f"{path} has no points")
    bounds = count = None
    if detect_format(path) in ("las", "copc"):
        with laspy.open(str(path)) as reader:
            h = reader.header
            bounds, count = (np.asarray(h.mins, float), np.asarray(h.maxs, float)), int(h.point_count)
    return _Peek(Path(path), first, bounds, count)


def national_in_area(path, box: np.ndarray, chunk_points: int) -> Cloud:
    """The points of a national file inside plan box ``box``, with their file index as ``_index``."""
    from ..io.registry import iter_chunks

    parts, seen = [], 0
    for chunk in iter_chunks(path, chunk_points):
        sel = in_box(chunk.xyz, box)
        if sel.any():
            part = chunk.subset(sel)
            part["_index"] = np.flatnonzero(sel) + seen
            parts.append(part)
        seen += len(chunk)
    if not parts:
        return Cloud(np.zeros((0, 3)))
    out = Cloud.concat(parts)
    out.meta = parts[0].meta
    return out


def national_outside(path, box: np.ndarray, chunk_points: int, schema: Schema, source_id: int) -> Iterator[Cloud]:
    """The points of a national file outside ``box``, untouched (decision 0), streamed.

    Parameters
    ----------
    path : path-like
        National file.
    box : (4,) array
        xmin, ymin, xmax, ymax of the harmonised area.
    chunk_points : int
        Points per chunk read.
    schema : Schema
        The output's columns.
    source_id : int
        The file's source id.

    Returns
    -------
    Iterator of Cloud
        Conformed chunks, each point's index in the file kept.
    """
    from ..io.registry import iter_chunks

    seen = 0
    for chunk in iter_chunks(path, chunk_points):
        sel = ~in_box(chunk.xyz, box)
        if sel.any():
            yield schema.conform(chunk.subset(sel), source_id, 0, np.flatnonzero(sel) + seen)
        seen += len(chunk)


def registered_chunks(path, chunk_points: int, registration, crs, chunks=None) -> Iterator[Cloud]:
    """The scan's chunks in the national CRS (through ``registration`` where one is given).

    Parameters
    ----------
    path : path-like
        The scan.
    chunk_points : int
        Points per chunk read.
    registration : optional
        Fitted registration (``apply(xyz, t)``; with drift, by GPS time); None leaves the points.
    crs
        The national CRS, assigned to each chunk.
    chunks : iterator of Cloud, optional
        The scan's chunks, already opened (:func:`scan_chunks`); None opens ``path``.

    Returns
    -------
    Iterator of Cloud
    """
    for chunk in scan_chunks(path, chunk_points) if chunks is None else chunks:
        if registration is not None:
            t = chunk.get("gps_time") if getattr(registration, "drift", None) is not None else None
            chunk = Cloud(registration.apply(chunk.xyz, t), chunk.columns, crs=crs, meta=chunk.meta)
        elif crs is not None:
            chunk.crs = crs
        yield chunk


def scan_chunks(path, chunk_points: int) -> Iterator[Cloud]:
    """The scan's chunks, the first one read now, in the calling thread.

    A LAS/LAZ scan is decoded one chunk ahead in a forked child (a second core decodes while this
    one votes and writes: ``curbside.io.las.iter_las_chunks(prefetch=True)``). The child is forked
    when the first chunk is asked for, and only while no other thread runs (a fork beside running
    threads can deadlock): reading the first chunk here, before the harmonisation starts its
    threads, keeps the forked decoder, and a bad scan is refused before any output is written.

    Parameters
    ----------
    path : path-like
        The scan.
    chunk_points : int
        Points per chunk.

    Returns
    -------
    Iterator of Cloud
        With a ``close()`` that stops the decoder.
    """
    from ..io.las import iter_las_chunks
    from ..io.registry import check_readable, detect_format, iter_chunks

    path = check_readable(path)
    if detect_format(path) == "las":
        return _Started(iter_las_chunks(path, chunk_points, prefetch=True))
    return _Started(iter_chunks(path, chunk_points))


class _Started:
    """An iterator whose first item was taken when it was made (see :func:`scan_chunks`)."""

    def __init__(self, items):
        self._items = iter(items)
        self._first = [next(self._items, _END)]

    def __iter__(self):
        return self

    def __next__(self):
        item = self._first.pop() if self._first else next(self._items)
        if item is _END:
            raise StopIteration
        return item

    def close(self) -> None:
        """Close the underlying iterator (a LAZ decoder child stops)."""
        close = getattr(self._items, "close", None)
        if close is not None:
            close()


_END = object()
