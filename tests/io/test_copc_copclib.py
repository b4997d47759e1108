"""Every COPC curbside writes opens in copclib, in laspy's CopcReader, and meets the COPC 1.0 spec's
structure (what PDAL's readers.copc checks): with and without a CRS, legacy inputs, out of core."""
from __future__ import annotations

import struct

import laspy
import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.cli.main import main
from curbside.io import copc
from tests.conftest import shared_file

copclib = pytest.importorskip("copclib")

SPILLY = copc.CopcParams(points_in_memory=4_000, max_points_per_node=1_500)


def _spec_check(path) -> dict:
    """The COPC 1.0 structure, read byte by byte; returns what it found."""
    raw = path.read_bytes()
    assert raw[:4] == b"LASF" and raw[24:26] == bytes([1, 4])  # LAS 1.4
    header_size, offset, n_vlrs = struct.unpack_from("<HII", raw, 94)
    assert header_size == 375
    point_format = raw[104]
    assert point_format & 0x80 and (point_format & 0x3F) in (6, 7, 8)  # LAZ-compressed format 6, 7 or 8
    encoding = struct.unpack_from("<H", raw, 6)[0]
    assert encoding & 0x10, "WKT bit must be set"
    vlrs, at = [], header_size
    for _ in range(n_vlrs):
        user = raw[at + 2:at + 18].split(b"\0")[0].decode()
        record_id, length = struct.unpack_from("<HH", raw, at + 18)
        vlrs.append((user, record_id, at, length))
        at += 54 + length
    assert at == offset
    assert vlrs[0][:2] == ("copc", 1) and vlrs[0][2] == 375 and vlrs[0][3] == 160  # info VLR first, data at 429
    assert ("laszip encoded", 22204) in [v[:2] for v in vlrs]
    root_offset, root_size = struct.unpack_from("<QQ", raw, 429 + 40)
    evlr_user = raw[root_offset - 60 + 2:root_offset - 60 + 18].split(b"\0")[0]
    assert evlr_user == b"copc" and struct.unpack_from("<H", raw, root_offset - 60 + 18)[0] == 1000
    assert root_offset + root_size <= len(raw) and root_size % 32 == 0
    first_evlr, n_evlrs = struct.unpack_from("<QI", raw, 235)
    evlrs, at = [], first_evlr
    for _ in range(n_evlrs):
        user = raw[at + 2:at + 18].split(b"\0")[0].decode()
        record_id, length = struct.unpack_from("<HQ", raw, at + 18)
        evlrs.append((user, record_id))
        at += 60 + length
    assert at == len(raw) and ("copc", 1000) in evlrs
    assert ("LASF_Projection", 2112) not in [v[:2] for v in vlrs]  # copclib reads the WKT from EVLRs only
    return {"wkt_record": ("LASF_Projection", 2112) in evlrs, "point_format": point_format & 0x3F}


def _open_all(path, n_points: int) -> dict:
    """Open ``path`` with copclib and laspy's CopcReader, check the point counts; returns the spec findings."""
    reader = copclib.FileReader(str(path))
    assert reader.copc_config.las_header.point_count == n_points
    assert reader.ValidateSpatialBounds(False)
    assert sum(node.point_count for node in reader.GetAllNodes()) == n_points
    assert len(reader.GetAllPoints()) == n_points
    with laspy.CopcReader.open(str(path)) as r:
        assert len(r.query()) == n_points
    found = _spec_check(path)
    found["copclib_wkt"] = reader.copc_config.wkt
    reader.Close()
    return found


def test_convert_of_a_file_without_crs_opens_in_copclib(tmp_path):
    src = shared_file("ahn/ahn_2386_9702.laz")  # LAS 1.2, point format 1, no CRS record
    out = tmp_path / "a.copc.laz"
    assert main(["convert", str(src), str(out)]) == 0
    with laspy.open(src) as r:
        n = r.header.point_count
    found = _open_all(out, n)
    assert not found["wkt_record"] and found["copclib_wkt"] == ""  # no CRS to state, and no made-up one
    assert found["point_format"] == 6


def _cloud(n=6_000, crs=None, rgb=False) -> Cloud:
    rng = np.random.default_rng(3)
    cols = {"classification": rng.choice([2, 11, 64, 65], n).astype(np.uint8),
            "gps_time": np.arange(n) * 1e-3, "ring": rng.integers(0, 16, n).astype(np.uint8)}
    if rgb:
        cols["rgb"] = rng.integers(0, 65535, (n, 3)).astype(np.uint16)
    xyz = np.round(rng.uniform(0, [80, 20, 5], (n, 3)), 3) + [121_000.0, 487_000.0, 0.0]
    return Cloud(xyz, cols, crs=crs)


@pytest.mark.parametrize("crs", [None, "EPSG:7415"])
def test_in_memory_and_out_of_core_writes(tmp_path, crs):
    cloud = _cloud(crs=crs, rgb=True)
    small = curbside.write(cloud, tmp_path / "small.copc.laz")
    spilled = tmp_path / "spilled.copc.laz"
    copc.write_copc(cloud, spilled, params=SPILLY)
    for path in (small, spilled):
        found = _open_all(path, len(cloud))
        assert found["point_format"] == 7
        assert found["wkt_record"] == (crs is not None)
        if crs is not None:
            from pyproj import CRS

            assert CRS.from_wkt(found["copclib_wkt"]).to_epsg() == 7415
            with laspy.open(path) as r:
                assert r.header.parse_crs().to_epsg() == 7415
            assert curbside.read(path).crs.to_epsg() == 7415


def test_legacy_input_with_geotiff_keys(tmp_path):
    src = shared_file("pdal/autzen_trim.laz")  # LAS 1.2 format 3, GeoTIFF keys + WKT
    out = tmp_path / "autzen.copc.laz"
    assert main(["convert", str(src), str(out)]) == 0
    with laspy.open(src) as r:
        n = r.header.point_count
    found = _open_all(out, n)
    assert found["wkt_record"] and found["point_format"] == 7
    assert curbside.read(out).crs.equals(curbside.read(src).crs)


def test_paged_hierarchy_opens_in_copclib(tmp_path):
    cloud = _cloud(n=8_000, crs="EPSG:7415")
    path = tmp_path / "paged.copc.laz"
    copc.write_copc(cloud, path, params=copc.CopcParams(max_points_per_node=300, hierarchy_page_nodes=8))
    with laspy.CopcReader.open(str(path)) as r:
        assert any(e.point_count == -1 for e in r.root_page.entries.values())  # child pages there
    _open_all(path, len(cloud))
