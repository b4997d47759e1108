"""What a COPC reader outside curbside needs of a file, checked from its bytes.

The rules are those of the COPC 1.0 specification (copc.io) and of PDAL's ``readers.copc``
(io/CopcReader.cpp), which untwine's and PDAL's own files pass: the 549 bytes a reader fetches
first (header, the info VLR at byte 375 with record id 1), point format 6-8, the VLRs *and* EVLRs
searched for the WKT (``LASF_Projection`` 2112) and the extra-bytes description (``LASF_Spec`` 4),
and the hierarchy walked from the root key: a data entry leads to its eight children in the same
page, a page pointer (point count -1) to a page that must hold its own head entry. A node that
walk never reaches is a node PDAL never reads, so the points reached must be all of them.
"""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

BASE_RECORD = {6: 30, 7: 36, 8: 38}
_VLR = struct.Struct("<H16sHH32s")  # 54 bytes
_EVLR = struct.Struct("<H16sHQ32s")  # 60 bytes
_ENTRY = struct.Struct("<iiiiQii")  # 32 bytes


def _records(raw: bytes, at: int, count: int, kind: struct.Struct) -> list[tuple[str, int, bytes]]:
    out = []
    for _ in range(count):
        _, user, rid, length, _ = kind.unpack_from(raw, at)
        at += kind.size
        out.append((user.rstrip(b"\0").decode(), rid, raw[at:at + length]))
        at += length
    return out


def _pages(raw: bytes, offset: int, size: int) -> dict:
    page = {}
    for k in range(size // _ENTRY.size):
        lv, x, y, z, off, nbytes, count = _ENTRY.unpack_from(raw, offset + k * _ENTRY.size)
        page[(lv, x, y, z)] = (off, nbytes, count)
    return page


def walk_hierarchy(raw: bytes, root_offset: int, root_size: int) -> dict:
    """Every data entry PDAL's reader reaches, {key: (offset, byte size, point count)}."""
    found: dict = {}

    def visit(page: dict, key) -> None:
        off, nbytes, count = page[key]
        if count == -1:  # a pointer: the child page must hold its head
            child = _pages(raw, off, nbytes)
            assert key in child, f"hierarchy page of {key} lacks its own head entry"
            visit(child, key)
            return
        if count > 0:
            found[key] = (off, nbytes, count)
        lv, x, y, z = key
        for i in range(8):
            kid = (lv + 1, 2 * x + (i >> 2 & 1), 2 * y + (i >> 1 & 1), 2 * z + (i & 1))
            if kid in page:
                visit(page, kid)

    root = _pages(raw, root_offset, root_size)
    assert (0, 0, 0, 0) in root, "root hierarchy page lacks the root entry"
    visit(root, (0, 0, 0, 0))
    return found


def check_copc_file(path, epsg: int | None = None) -> dict:
    """Assert the rules above on ``path``; return the parsed facts (point format, counts, VLR names)."""
    from pyproj import CRS

    raw = Path(path).read_bytes()
    assert raw[:4] == b"LASF" and raw[24:26] == bytes([1, 4]), "not a LAS 1.4 file"
    header_size, point_offset, n_vlrs = struct.unpack_from("<HII", raw, 94)
    assert header_size == 375
    pdrf, record_len = raw[104] & 0x3F, struct.unpack_from("<H", raw, 105)[0]
    assert raw[104] & 0x80, "points not flagged compressed"
    assert pdrf in BASE_RECORD, f"point format {pdrf}: COPC needs 6, 7 or 8"
    legacy_count = struct.unpack_from("<I", raw, 107)[0]
    evlr_start, n_evlrs, count = struct.unpack_from("<QIQ", raw, 235)
    wkt_bit = struct.unpack_from("<H", raw, 6)[0] & 0x10
    assert wkt_bit, "WKT bit of the global encoding not set (formats 6-10 must use WKT)"
    # the first 549 bytes: the info VLR at 375, record id 1 (bytes 393, 394), 160 bytes of data
    assert raw[377:381] == b"copc" and raw[393:395] == bytes([1, 0])
    vlrs = _records(raw, 375, n_vlrs, _VLR)
    evlrs = _records(raw, evlr_start, n_evlrs, _EVLR) if n_evlrs else []
    assert vlrs[0][:2] == ("copc", 1) and len(vlrs[0][2]) == 160
    info = struct.unpack("<4dd2Q2d11Q", vlrs[0][2])
    center, halfsize, spacing, root_offset, root_size = info[:3], info[3], info[4], info[5], info[6]
    assert halfsize > 0 and spacing > 0 and not any(info[9:]), "info VLR: bad sizes or reserved words not 0"
    every = vlrs + evlrs
    names = [(u, r) for u, r, _ in every]
    laz = [d for u, r, d in vlrs if (u, r) == ("laszip encoded", 22204)]
    assert len(laz) == 1 and struct.unpack_from("<I", laz[0], 12)[0] == 0xFFFFFFFF, "LASzip VLR with variable chunks"
    assert ("LASF_Projection", 34735) not in names, "GeoTIFF keys in a format 6-8 file"
    extra = [d for u, r, d in every if (u, r) == ("LASF_Spec", 4)]
    extra_bytes = record_len - BASE_RECORD[pdrf]
    if extra_bytes:
        assert len(extra) == 1 and len(extra[0]) % 192 == 0, "extra bytes without a valid description"
        sizes = []
        for k in range(len(extra[0]) // 192):
            data_type, options = extra[0][192 * k + 2], extra[0][192 * k + 3]
            sizes.append(options if data_type == 0 else [0, 1, 1, 2, 2, 4, 4, 8, 8, 4, 8][data_type])
        assert sum(sizes) == extra_bytes, f"extra-bytes VLR describes {sum(sizes)} of {extra_bytes} bytes"
    wkts = [d for u, r, d in every if (u, r) == ("LASF_Projection", 2112)]
    crs = None
    if epsg is not None:
        assert len(wkts) == 1, f"{len(wkts)} WKT records (VLRs and EVLRs)"
        crs = CRS.from_wkt(wkts[0].rstrip(b"\0").decode())
        assert crs.to_epsg() == epsg, crs
    hierarchy = [(u, r) for u, r, _ in evlrs].index(("copc", 1000))
    at = evlr_start + sum(_EVLR.size + len(d) for _, _, d in evlrs[:hierarchy]) + _EVLR.size
    assert at <= root_offset and root_offset + root_size <= at + len(evlrs[hierarchy][2])
    nodes = walk_hierarchy(raw, root_offset, root_size)
    assert sum(c for _, _, c in nodes.values()) == count, "the hierarchy walk misses points"
    spans = sorted((off, off + n) for off, n, _ in nodes.values())
    assert spans[0][0] >= point_offset + 8 and spans[-1][1] <= evlr_start  # after the chunk-table offset
    assert all(a[1] <= b[0] for a, b in zip(spans, spans[1:])), "node chunks overlap"
    mins = np.array(struct.unpack_from("<6d", raw, 179)[1::2])
    maxs = np.array(struct.unpack_from("<6d", raw, 179)[0::2])
    assert (np.asarray(center) - halfsize <= mins).all() and (maxs <= np.asarray(center) + halfsize).all()
    return {"point_format": pdrf, "count": count, "legacy_count": legacy_count, "nodes": len(nodes), "records": names,
            "crs": crs}
