"""A tile's points as LAS records: read from the spill files into one array, written back as LAZ.

The general path (:func:`curbside.pipeline.worker.read_tile`) turns each source file's spilled
records into a Cloud, concatenates the Clouds, cuts the core out and writes it through
``curbside.write``, which scales every coordinate back to integers and copies every column into a
fresh laspy record.  On a city that was about a third of a tile's time outside the LAZ codec.
Here, when every source is a LAS/LAZ spill in one point format and scale whose offsets differ by
whole multiples of the scale (AHN's sheets, a mosaic cut by one tool), the records are:

* read straight into one preallocated array (one copy, no per-file Cloud);
* given one frame: X, Y, Z of each file are moved by the integer difference of its offsets from
  the first file's, so that every record is valid under the first file's header, the header a
  tile's output has always had (``Cloud.concat`` keeps the first part's metadata);
* scaled to float64 coordinates file by file with each file's own scale and offset, so the stage
  sees bit for bit the coordinates the general path gave it (and the untiled run);
* written by copying the core's records, only their classification replaced, in slices: no
  float round trip and no second record.

Where a condition fails, :func:`read_tile_records` returns None and the worker takes the general path.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

# Core records written per slice: whole LAZ chunks (laspy's default chunk is 50,000 points), so the
# compressed chunks are those one write of the whole core makes.
WRITE_SLICE = 1_000_000


@dataclass
class TileRecords:
    """A buffered tile's points: the records in the first file's frame and their coordinates."""

    records: np.ndarray     # structured array, the first file's point record layout
    xyz: np.ndarray         # (N, 3) float64, each file's part scaled with its own header
    header: object          # laspy.LasHeader of the first source that holds points
    path: str               # that source's path


def take_records(records: np.ndarray, index) -> np.ndarray:
    """``records[index]`` copied as whole rows: numpy copies a structured array field by field, a
    void view of the same bytes row by row (about 3x faster on a 28-byte record)."""
    rows = np.ascontiguousarray(records).view(np.dtype((np.void, records.dtype.itemsize)))
    return rows[index].view(records.dtype)


@dataclass(frozen=True)
class _Layout:
    """What reading one file's spilled records needs: its record dtype, scales and offsets."""

    dtype: np.dtype
    scales: np.ndarray
    offsets: np.ndarray


def _layout_of(header) -> _Layout:
    return _Layout(header.point_format.dtype(), np.asarray(header.scales, dtype=np.float64),
                   np.asarray(header.offsets, dtype=np.float64))


def _sources(sources):
    """(path, layout, spill file, bytes) of every source with spilled points, and the laspy header of
    the first of them; None when a source is a COPC query.  Headers are opened only where the
    catalogue did not record the layout (a job built by hand)."""
    import laspy

    found, first = [], None
    for path, is_copc, spill, *known in sources:
        if is_copc or spill is None:
            return None
        size = Path(spill).stat().st_size if Path(spill).exists() else 0
        if size == 0:
            continue
        layout = _Layout(known[0][0], np.asarray(known[0][1], dtype=np.float64), np.asarray(known[0][2], dtype=np.float64)) \
            if known and known[0][0] is not None else None
        if first is None or layout is None:
            with laspy.open(path) as reader:
                header = reader.header
            first = first or header
            layout = _layout_of(header)
        found.append((path, layout, spill, size))
    return (found, first) if found else None


def _frame_shifts(found) -> list | None:
    """Per source, the integer (dX, dY, dZ) that moves its records into the first source's frame;
    None when the sources differ in record layout or scale, or an offset difference is no whole
    number of scale steps."""
    first = found[0][1]
    shifts = []
    for _, layout, _, size in found:
        if layout.dtype != first.dtype or not np.array_equal(layout.scales, first.scales) or size % first.dtype.itemsize:
            return None
        steps = (layout.offsets - first.offsets) / first.scales
        whole = np.round(steps)
        if not np.all(np.abs(steps - whole) < 1e-6) or np.any(np.abs(whole) > 2 ** 31):
            return None
        shifts.append(whole.astype(np.int64))
    return shifts


def _read_into(records: np.ndarray, spill) -> None:
    with open(spill, "rb") as fh:
        view = memoryview(records).cast("B")
        done = 0
        while done < len(view):
            got = fh.readinto(view[done:])
            if not got:
                raise OSError(f"{spill}: ended after {done} of {len(view)} bytes")
            done += got


def _scale_and_move(part: np.ndarray, layout: _Layout, shift, out: np.ndarray) -> bool:
    """Coordinates of one file's records into ``out``, and its X, Y, Z moved by ``shift`` (whole steps
    into the first file's frame), in one pass per axis; False when a value would leave int32."""
    from ._kernels import scale_and_shift as kernel  # numba: compiled (and cached) on first use

    for k, raw in enumerate(("X", "Y", "Z")):
        if not kernel(part[raw], float(layout.scales[k]), float(layout.offsets[k]), int(shift[k]), out[:, k]):
            return False
    return True


def read_tile_records(sources) -> TileRecords | None:
    """The spilled points of one tile (``TileJob.sources``) as one record array, or None when the
    fast path does not apply (a COPC source, mixed layouts or scales, offsets off the scale's steps)."""
    listed = _sources(sources)
    if listed is None:
        return None
    found, header = listed
    shifts = _frame_shifts(found)
    own = _layout_of(header)  # the catalogue's record of the first file must still be its header's
    if shifts is None or own.dtype != found[0][1].dtype or not np.array_equal(own.offsets, found[0][1].offsets):
        return None
    dtype = found[0][1].dtype
    counts = [size // dtype.itemsize for *_, size in found]
    records = np.empty(sum(counts), dtype=dtype)
    xyz = np.empty((len(records), 3), dtype=np.float64)
    start = 0
    for (path, layout, spill, _), n, shift in zip(found, counts, shifts):
        part = records[start:start + n]
        _read_into(part, spill)
        if not _scale_and_move(part, layout, shift, xyz[start:start + n]):
            return None
        start += n
    return TileRecords(records, xyz, header, found[0][0])


def as_cloud(tile: TileRecords, columns=None):
    """The tile as a Cloud for the stage: every column (views of the records where laspy gives
    views), or only ``columns`` (names as Cloud columns) with the same metadata and CRS."""
    import laspy

    from ..cloud import Cloud
    from ..io.las import record_to_cloud

    h = tile.header
    record = laspy.ScaleAwarePointRecord(tile.records, h.point_format, h.scales, h.offsets)
    if columns is None:
        return record_to_cloud(record, h, tile.path, keep_empty=True, xyz=tile.xyz)
    meta_only = record_to_cloud(record[:0], h, tile.path, keep_empty=True)
    picked = {name: np.asarray(record[name]) for name in columns if name in meta_only.columns}
    if "classification" in picked:
        picked["classification"] = picked["classification"].astype(np.uint8, copy=False)
    return Cloud(tile.xyz, picked, crs=meta_only.crs, meta=meta_only.meta)


def write_core(tile: TileRecords, core: np.ndarray, labels: np.ndarray, out, meta: dict) -> dict:
    """Write the core's records with ``labels`` as their classification to ``out`` (LAS/LAZ, atomic).

    The header is the one ``curbside.write`` makes for the core's Cloud (format, version, CRS,
    classification lookup, provenance); when its record layout, scale and offsets are the tile's,
    the records are copied and only their classification set, else the core goes through
    ``curbside.write``.

    Parameters
    ----------
    tile : TileRecords
        The buffered tile's records, coordinates and source header.
    core : np.ndarray
        Boolean mask over the tile's points: True for those in its core.
    labels : np.ndarray
        Class code of every point of the tile (buffer included); only the core's are written.
    out : str or Path
        The LAS/LAZ file to write.
    meta : dict
        Metadata (provenance) added to the written cloud's.

    Returns
    -------
    dict
        {class code: number of core points with it}.
    """
    import laspy

    from ..io.las import make_header, record_to_cloud
    from ..io.registry import atomic_output

    index = np.flatnonzero(core)
    labels = np.asarray(labels)
    core_labels = labels[index].astype(np.uint8)
    h = tile.header
    probe_record = laspy.ScaleAwarePointRecord(take_records(tile.records, index[:1]), h.point_format, h.scales, h.offsets)
    probe = record_to_cloud(probe_record, h, tile.path, keep_empty=True)
    probe["classification"] = core_labels[[int(core_labels.argmax())]]  # the largest class decides the point format
    probe.meta.update(meta)
    header = make_header(probe)
    same = (header.point_format.dtype() == tile.records.dtype and np.array_equal(header.scales, h.scales)
            and np.array_equal(header.offsets, h.offsets))
    if not same:
        from .. import write

        kept = as_cloud(tile).subset(index)
        kept["classification"] = core_labels
        kept.meta.update(meta)
        write(kept, out)
    else:
        with atomic_output(out) as tmp:
            with laspy.open(str(tmp), mode="w", header=header, do_compress=str(out).lower().endswith(".laz")) as writer:
                for s in range(0, len(index), WRITE_SLICE):
                    part = laspy.ScaleAwarePointRecord(take_records(tile.records, index[s:s + WRITE_SLICE]), header.point_format,
                                                       header.scales, header.offsets)
                    part["classification"] = core_labels[s:s + WRITE_SLICE]
                    writer.write_points(part)
    counts = np.bincount(core_labels, minlength=1)
    return {int(c): int(n) for c, n in enumerate(counts) if n}
