"""A merged LAZ made from the tiles' compressed chunks: no point decoded, none encoded again.

LASzip compresses points in chunks that are each coded on their own (the arithmetic coder and
its models start afresh), and the chunk table at the end of the file lists each chunk's size in
bytes, and, in the "variable-size chunks" mode of the LAZ 1.4 specification (section 7.1, the
mode COPC files use), its point count too.  The tiles of a run are LAZ files of one point format,
scale and offset (tileio writes every tile in the first input's frame), so their chunks can be
copied byte for byte, in tile order, behind one header, with one chunk table listing them all:
the merged file then holds the tiles' points in tile order, as a decode and re-encode of every
tile (the old merge: 54-57 % of a run's CPU went to the LAZ codec, and the merge ran it a second
time, serially, in the driver) would write them.

Why variable-size chunks: a tile's last chunk holds fewer points than the chunk size, so the
chunks of several tiles can only be listed with their own point counts.  PDAL, LASzip, laz-perf
and lazrs read such files (every COPC is one).  One caveat, of lazrs 0.8 (laspy's LAZ backend):
``LasReader.seek`` to a point past a file's first chunk is wrong in this mode (laz-rs takes the
point's place in its chunk as ``index % chunk point count``, right only for equal chunks);
reading in order (``laspy.read``, ``chunk_iterator``, curbside) is not affected.

Where the tiles differ in layout (point format, extra bytes, scale, offset or LASzip items) or
one is not a finished LAZ, :func:`merge_laz_chunks` returns False and the caller decodes and
re-encodes as before.
"""
from __future__ import annotations

import copy
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# Bytes of the LASzip VLR record that hold the chunk size (compressor u16, coder u16, version
# u8 u8 u16, options u32, then chunk size u32): the one field a fixed-size tile's VLR and the
# merged file's variable-size VLR may differ in.
CHUNK_SIZE_BYTES = slice(12, 16)
COPY_BLOCK = 1 << 22  # bytes copied per read


@dataclass(frozen=True)
class TileChunks:
    """One tile's compressed chunks: where they lie in its file and how many points each holds."""

    path: Path
    header: object          # laspy.LasHeader of the tile
    start: int              # first byte of the first chunk (after the 8-byte chunk table offset)
    end: int                # first byte after the last chunk (the chunk table's offset)
    chunks: list            # [(points, bytes)] per chunk


def read_chunks(path) -> TileChunks | None:
    """The chunk layout of the LAZ file at ``path``; None where it has none to copy (not LAZ, no
    chunk table, or a table that does not add up to the header's points and the file's bytes)."""
    import laspy
    import lazrs

    path = Path(path)
    with open(path, "rb") as fh:
        with laspy.open(fh, closefd=False) as reader:
            header = reader.header
        zipped = header.vlrs.get("LasZipVlr")
        if not header.are_points_compressed or not zipped:
            return None
        vlr = lazrs.LazVlr(zipped[0].record_data)
        fh.seek(header.offset_to_point_data)
        (table_at,) = struct.unpack("<q", fh.read(8))
        start = header.offset_to_point_data + 8
        if not start <= table_at <= path.stat().st_size:
            return None  # a writer that never wrote its chunk table (killed): nothing to trust
        fh.seek(table_at)
        table = lazrs.read_chunk_table_only(fh, vlr)
    sizes = [int(b) for _, b in table]
    n, size = int(header.point_count), int(vlr.chunk_size())
    if vlr.uses_variable_size_chunks():
        counts = [int(p) for p, _ in table]
    else:  # fixed-size chunks list bytes only: every chunk is full but the last
        counts = [size] * (len(sizes) - 1) + [n - size * (len(sizes) - 1)] if sizes else []
    if sum(counts) != n or any(c <= 0 for c in counts) or start + sum(sizes) != table_at:
        return None
    return TileChunks(path, header, start, table_at, list(zip(counts, sizes)))


def _same_layout(header, tile: TileChunks, vlr_record: bytes) -> bool:
    """Whether ``tile``'s records and LASzip items are those of the merged ``header``."""
    h = tile.header
    own = bytes(h.vlrs.get("LasZipVlr")[0].record_data)
    strip = lambda record: record[:CHUNK_SIZE_BYTES.start] + record[CHUNK_SIZE_BYTES.stop:]  # noqa: E731
    return (h.point_format == header.point_format and np.array_equal(h.scales, header.scales)
            and np.array_equal(h.offsets, header.offsets) and strip(own) == strip(vlr_record))


def merged_header(header, tiles: list):
    """A copy of ``header`` stating the tiles' points: their count, bounds and counts by return."""
    merged = copy.deepcopy(header)
    merged.point_count = sum(int(t.header.point_count) for t in tiles)
    merged.mins = np.min([t.header.mins for t in tiles], axis=0)
    merged.maxs = np.max([t.header.maxs for t in tiles], axis=0)
    by_return = [np.asarray(t.header.number_of_points_by_return, dtype=np.int64) for t in tiles]
    merged.number_of_points_by_return = np.sum(by_return, axis=0)
    return merged


def merge_laz_chunks(parts, path, header) -> bool:
    """Write ``path`` (a LAZ, atomically) from the compressed chunks of the tile LAZ files ``parts``,
    in their order, behind ``header`` (the merged file's header: its VLRs, CRS and provenance).

    Parameters
    ----------
    parts : list of pathlib.Path
        The tiles' LAZ files, in merge order.
    path : str or pathlib.Path
        The merged LAZ to write.
    header : laspy.LasHeader
        What the merged file's header says beside the points (point format, scale, offset, VLRs);
        its point count, bounds and counts by return are the tiles'.

    Returns
    -------
    bool
        True when written; False (nothing written) where a tile's layout is not the header's or a
        tile has no chunk table to copy.
    """
    import laspy
    import lazrs

    from ..io.registry import atomic_output

    vlr = lazrs.LazVlr.new_for_compression(header.point_format.id, header.point_format.num_extra_bytes, True)
    tiles = [read_chunks(p) for p in parts]
    if not tiles or any(t is None or not _same_layout(header, t, bytes(vlr.record_data())) for t in tiles):
        return False
    merged = merged_header(header, tiles)
    for old in merged.vlrs.get("LasZipVlr"):  # a header read from a LAZ carries its own
        merged.vlrs.remove(old)
    merged.vlrs.append(laspy.vlrs.known.LasZipVlr(vlr.record_data()))
    merged.are_points_compressed = True
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as out:
            merged.write_to(out)
            table_offset_at = out.tell()
            out.write(struct.pack("<q", -1))  # the chunk table's offset, written once the chunks are
            for tile in tiles:
                _copy_range(tile.path, tile.start, tile.end, out)
            table_at = out.tell()
            lazrs.write_chunk_table(out, [c for t in tiles for c in t.chunks], vlr)
            out.seek(table_offset_at)
            out.write(struct.pack("<q", table_at))
    return True


def _copy_range(path: Path, start: int, end: int, out) -> None:
    """Append bytes ``start`` to ``end`` of the file at ``path`` to the open file ``out``."""
    with open(path, "rb") as src:
        src.seek(start)
        left = end - start
        while left > 0:
            block = src.read(min(COPY_BLOCK, left))
            if not block:
                raise OSError(f"{path}: ended {left} bytes before its chunk table")
            out.write(block)
            left -= len(block)
