"""COPC (.copc.laz): round trips, exact bounds queries, every point once, out-of-core writing, bad files."""
from __future__ import annotations

import laspy
import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.errors import DataError, FormatError, ParameterError
from curbside.io import _packer, copc
from tests.conftest import shared_file

# small budgets so the tests exercise spilling, re-splitting, leaves and thinning on small data
SPILLY = copc.CopcParams(points_in_memory=20_000, max_points_per_node=3_000)
NODES = copc.CopcParams(max_points_per_node=4_000)


def _street(n=60_000, seed=0, crs="EPSG:32632") -> Cloud:
    """A 300 m corridor on a millimetre grid (so quantisation is exact) with an id per point."""
    rng = np.random.default_rng(seed)
    xyz = np.column_stack([rng.uniform(0, 300, n), rng.normal(0, 6, n), rng.gamma(1.0, 1.5, n)])
    xyz = np.round(xyz, 3) + [431_000.0, 5_411_000.0, 40.0]
    return Cloud(xyz, {
        "intensity": rng.integers(0, 65535, n).astype(np.uint16),
        "classification": rng.choice([2, 6, 11, 64, 65, 66, 67, 71], n).astype(np.uint8),
        "gps_time": 1000.0 + np.arange(n) * 1e-4,
        "return_number": rng.integers(1, 4, n).astype(np.uint8),
        "number_of_returns": np.full(n, 3, np.uint8),
        "ident": np.arange(n, dtype=np.int32),
        "range_m": rng.uniform(0, 80, n).astype(np.float32),
    }, crs=crs, meta={"las_scales": [0.001, 0.001, 0.001], "las_offsets": [431_000.0, 5_411_000.0, 0.0]})


def _by_ident(cloud: Cloud) -> Cloud:
    return cloud.subset(np.argsort(cloud["ident"]))


def _box_mask(xyz, box) -> np.ndarray:
    d = len(box) // 2
    mins, maxs = np.asarray(box[:d]), np.asarray(box[d:])
    return ((xyz[:, :d] >= mins) & (xyz[:, :d] <= maxs)).all(axis=1)


@pytest.fixture(scope="module")
def street():
    return _street()


@pytest.fixture(scope="module")
def street_file(street, tmp_path_factory):
    path = tmp_path_factory.mktemp("copc") / "street.copc.laz"
    curbside.write(street, path, params=NODES)
    return path


def test_round_trip_values_scales_crs(street, street_file):
    back = curbside.read(street_file)
    assert len(back) == len(street)
    assert back.crs is not None and back.crs.to_epsg() == 32632
    assert back.meta["las_scales"] == [0.001, 0.001, 0.001]
    assert back.meta["las_offsets"] == [431_000.0, 5_411_000.0, 0.0]
    assert back.meta["las_point_format"] == 6 and back.meta["las_version"] == "1.4"
    back = _by_ident(back)
    np.testing.assert_array_equal(back["ident"], street["ident"])
    np.testing.assert_allclose(back.xyz, street.xyz, atol=1e-9)
    for name in ("intensity", "classification", "gps_time", "return_number", "number_of_returns", "range_m"):
        np.testing.assert_array_equal(back[name], street[name], err_msg=name)
    assert set(np.unique(back["classification"])) >= {64, 65, 71}  # curbside's own codes survive


def test_file_is_copc_1_0(street_file):
    with laspy.CopcReader.open(str(street_file)) as reader:
        header = reader.header
        assert header.version.minor == 4 and header.point_format.id == 6
        assert header.vlrs[0].user_id == "copc" and header.global_encoding.wkt
        info = reader.copc_info
        entries = list(reader.root_page.entries.values())
    raw = street_file.read_bytes()
    assert raw[375 + 2:375 + 6] == b"copc"  # info VLR user id, data at byte 429
    assert raw[104] & 0x80  # compressed point format
    assert info.hierarchy_root_offset + info.hierarchy_root_size <= len(raw)
    assert sum(e.point_count for e in entries) == header.point_count
    assert max(e.point_count for e in entries) <= NODES.max_points_per_node
    assert len(entries) > 9
    assert info.gps_min == pytest.approx(1000.0) and info.gps_max > info.gps_min
    # every node's points inside the node's cube, as laspy computes it
    root = laspy.copc.Bounds(info.center - info.halfsize, info.center + info.halfsize)
    with laspy.CopcReader.open(str(street_file)) as reader:
        for entry in entries[:40]:
            node = laspy.copc.OctreeNode()
            node.key, node.offset, node.byte_size, node.point_count = entry.key, entry.offset, entry.byte_size, entry.point_count
            pts = reader._fetch_and_decompress_points_of_nodes([node])
            box = entry.key.bounds(root)
            xyz = np.column_stack([pts.x, pts.y, pts.z])
            assert ((xyz >= box.mins) & (xyz <= box.maxs)).all(), entry
    # also readable as plain LAZ (variable-size chunks) by laspy
    las = laspy.read(street_file)
    assert len(las.points) == header.point_count


def test_copclib_agrees(street_file, street):
    copclib = pytest.importorskip("copclib")
    reader = copclib.FileReader(str(street_file))
    assert reader.ValidateSpatialBounds(False)
    nodes = reader.GetAllNodes()
    assert sum(n.point_count for n in nodes) == len(street)


@pytest.mark.parametrize("box", [
    (431_050.0, 5_410_995.0, 431_120.0, 5_411_004.0),  # 2-D: all heights
    (431_010.5, 5_410_990.0, 41.0, 431_200.25, 5_411_010.0, 43.5),  # 3-D
    (430_000.0, 5_410_000.0, 432_000.0, 5_412_000.0),  # everything
    (431_100.0, 5_411_100.0, 431_101.0, 5_411_101.0),  # nothing
])
def test_bounds_query_is_exact(street, street_file, box):
    got = curbside.read(street_file, bounds=box)
    expected = np.flatnonzero(_box_mask(street.xyz, box))
    np.testing.assert_array_equal(np.sort(got["ident"]), expected)


def test_box_edges_are_inclusive(tmp_path):
    # points exactly on the faces, edges and corners of the query box are returned
    g = np.arange(0, 11, dtype=np.float64)
    xyz = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T
    cloud = Cloud(xyz, ident=np.arange(len(xyz), dtype=np.int32))
    path = tmp_path / "grid.copc.laz"
    curbside.write(cloud, path, params=copc.CopcParams(max_points_per_node=50))
    box = (2.0, 3.0, 4.0, 5.0, 7.0, 9.0)
    got = curbside.read(path, bounds=box)
    assert len(got) == 4 * 5 * 6
    np.testing.assert_array_equal(np.sort(got["ident"]), np.flatnonzero(_box_mask(xyz, box)))
    # a box just inside the faces drops them
    inner = (2.0005, 3.0005, 4.0005, 4.9995, 6.9995, 8.9995)
    assert len(curbside.read(path, bounds=inner)) == 2 * 3 * 4


def test_resolution_reads_a_uniform_subset(street, street_file):
    coarse = curbside.read(street_file, resolution=2.0)
    assert 0 < len(coarse) < len(street)
    ids = coarse["ident"]
    assert len(np.unique(ids)) == len(ids)
    # uniform: the coarse points cover the whole corridor
    assert np.ptp(coarse.x) > 0.95 * np.ptp(street.x)


def test_streaming_writer_spills_and_keeps_every_point_once(street, tmp_path):
    chunks = (street.subset(slice(a, a + 7_000)) for a in range(0, len(street), 7_000))
    path = tmp_path / "spilled.copc.laz"
    written = copc.write_copc_streaming(chunks, path, bounds=street.bounds(), point_count=len(street), params=SPILLY)
    assert written == len(street)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # spill folder and temp file gone
    back = curbside.read(path)
    np.testing.assert_array_equal(np.sort(back["ident"]), street["ident"])
    back = _by_ident(back)
    np.testing.assert_allclose(back.xyz, street.xyz, atol=1e-9)
    np.testing.assert_array_equal(back["classification"], street["classification"])
    box = (431_030.0, 5_410_990.0, 431_031.5, 5_411_010.0)
    got = curbside.read(path, bounds=box)
    np.testing.assert_array_equal(np.sort(got["ident"]), np.flatnonzero(_box_mask(street.xyz, box)))
    with laspy.CopcReader.open(str(path)) as reader:
        entries = list(reader.root_page.entries.values())
    assert len(entries) > 8 and len({e.key.level for e in entries}) >= 3


def test_streaming_bounds_rounded_inside_the_stored_points(street, tmp_path):
    # bounds taken before quantisation can sit up to half a unit inside the stored extremes
    lo, hi = street.bounds()
    chunks = (street.subset(slice(a, a + 9_000)) for a in range(0, len(street), 9_000))
    path = tmp_path / "inside.copc.laz"
    copc.write_copc_streaming(chunks, path, bounds=(lo + 0.0004, hi - 0.0004), params=SPILLY)
    np.testing.assert_array_equal(np.sort(curbside.read(path)["ident"]), street["ident"])


def test_streaming_without_bounds_finds_them(street, tmp_path):
    chunks = (street.subset(slice(a, a + 9_000)) for a in range(0, len(street), 9_000))
    path = tmp_path / "nobounds.copc.laz"
    copc.write_copc_streaming(chunks, path, params=SPILLY)
    with laspy.CopcReader.open(str(path)) as reader:
        np.testing.assert_allclose(reader.header.mins, street.xyz.min(axis=0))
        np.testing.assert_allclose(reader.header.maxs, street.xyz.max(axis=0))
        assert reader.header.point_count == len(street)
    np.testing.assert_array_equal(np.sort(curbside.read(path)["ident"]), street["ident"])


def test_streaming_rejects_points_outside_given_bounds(street, tmp_path):
    lo, hi = street.bounds()
    with pytest.raises(DataError, match="outside the bounds"):
        copc.write_copc_streaming(iter([street]), tmp_path / "x.copc.laz", bounds=(lo, hi - 10), params=SPILLY)
    assert list(tmp_path.iterdir()) == []


def test_duplicates_rgb_nir_and_tiny_clouds(tmp_path):
    rng = np.random.default_rng(3)
    n = 6_000
    xyz = np.vstack([np.tile([[5.0, 5.0, 1.0]], (n // 2, 1)), np.round(rng.uniform(0, 10, (n // 2, 3)), 3)])
    rgb = rng.integers(0, 65535, (n, 3)).astype(np.uint16)
    cloud = Cloud(xyz, rgb=rgb, nir=rng.integers(0, 65535, n).astype(np.uint16), ident=np.arange(n, dtype=np.int32))
    path = tmp_path / "dup.copc.laz"
    curbside.write(cloud, path, params=copc.CopcParams(max_points_per_node=200))
    back = _by_ident(curbside.read(path))
    assert back.meta["las_point_format"] == 8
    np.testing.assert_array_equal(back["rgb"], rgb)
    np.testing.assert_array_equal(back["ident"], np.arange(n))
    assert len(curbside.read(path, bounds=(5, 5, 1, 5, 5, 1))) == n // 2 + int(_box_mask(xyz[n // 2:], (5, 5, 1, 5, 5, 1)).sum())

    one = Cloud([[1.0, 2.0, 3.0]], classification=[65])
    curbside.write(one, tmp_path / "one.copc.laz")
    assert curbside.read(tmp_path / "one.copc.laz")["classification"].tolist() == [65]
    curbside.write(Cloud(np.empty((0, 3))), tmp_path / "empty.copc.laz")
    assert len(curbside.read(tmp_path / "empty.copc.laz")) == 0


def test_iter_chunks_streams_all_points(street, street_file):
    chunks = list(curbside.iter_chunks(street_file, 25_000))
    assert [len(c) for c in chunks] == [25_000, 25_000, 10_000]
    ids = np.concatenate([c["ident"] for c in chunks])
    np.testing.assert_array_equal(np.sort(ids), street["ident"])


def test_autzen_to_copc_and_query(tmp_path):
    src = shared_file("pdal/autzen_trim.laz")
    original = curbside.read(src)
    path = tmp_path / "autzen.copc.laz"
    written = copc.write_copc_streaming(curbside.iter_chunks(src, 30_000), path,
                                        bounds=(laspy.open(src).header.mins, laspy.open(src).header.maxs),
                                        point_count=len(original), params=SPILLY)
    assert written == len(original) == 110_000
    copclib = pytest.importorskip("copclib")
    assert copclib.FileReader(str(path)).ValidateSpatialBounds(False)  # same cube from header and info VLR
    back = curbside.read(path)
    assert back.meta["las_point_format"] == 7 and back.crs is not None and back.crs.equals(original.crs)

    def canon(c):
        order = np.lexsort((c["gps_time"], c.z, c.y, c.x))
        return c.subset(order)

    a, b = canon(original), canon(back)
    np.testing.assert_array_equal(a.xyz, b.xyz)
    for name in ("intensity", "classification", "rgb", "gps_time", "return_number"):
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    lo, hi = original.bounds()
    mid = (lo + hi) / 2
    box = (mid[0] - 60, mid[1] - 40, mid[0] + 35.37, mid[1] + 20.01)
    got = canon(curbside.read(path, bounds=box))
    np.testing.assert_array_equal(got.xyz, canon(original.subset(_box_mask(original.xyz, box))).xyz)
    assert 0 < len(got) < len(original)


def test_plain_laz_named_copc_is_refused(street, tmp_path):
    plain = tmp_path / "plain.laz"
    curbside.write(street.subset(slice(0, 500)), plain)
    fake = tmp_path / "fake.copc.laz"
    fake.write_bytes(plain.read_bytes())
    with pytest.raises(FormatError, match=r"fake\.copc\.laz: not a COPC file.*name it \.laz"):
        curbside.read(fake)
    with pytest.raises(FormatError, match="not a COPC file"):
        list(curbside.iter_chunks(fake))


@pytest.mark.parametrize("keep", [0.5, 0.98, 200])
def test_truncated_file(street_file, tmp_path, keep):
    raw = street_file.read_bytes()
    cut = tmp_path / "cut.copc.laz"
    cut.write_bytes(raw[: int(len(raw) * keep) if keep < 1 else keep])
    with pytest.raises(FormatError, match="truncated"):
        curbside.read(cut)


def test_bad_arguments(street_file):
    with pytest.raises(ParameterError, match="bounds"):
        curbside.read(street_file, bounds=(1, 2, 3))
    with pytest.raises(ParameterError, match="mins <= maxs"):
        curbside.read(street_file, bounds=(10, 0, 0, 10))
    with pytest.raises(ParameterError, match="resolution"):
        curbside.read(street_file, resolution=0)
    with pytest.raises(ParameterError, match="power of two"):
        copc.CopcParams(grid_cells=100)
    with pytest.raises(ParameterError, match="point format 6, 7 or 8"):
        curbside.write(Cloud([[0.0, 0, 0]]), street_file.parent / "x.copc.laz", point_format=3)


def test_compound_crs_and_crs_argument(tmp_path):
    cloud = Cloud(np.round(np.random.default_rng(5).uniform(0, 50, (2_000, 3)), 3) + [121_000.0, 487_000.0, 0.0])
    path = tmp_path / "rd.copc.laz"
    copc.write_copc_streaming(iter([cloud]), path, crs="EPSG:7415")
    back = curbside.read(path)
    assert back.crs is not None and back.crs.is_compound and back.crs.to_epsg() == 7415
    with pytest.raises(ParameterError, match="3-D bounds"):
        copc.write_copc_streaming(iter([cloud] * 3), tmp_path / "b.copc.laz", bounds=(0, 0, 1, 1),
                                  params=copc.CopcParams(points_in_memory=1_000))


def test_packer_fills_records_as_laspy_does(street):
    """The writer's own record packing is byte for byte laspy's (fill_record), bit fields and extras included."""
    from curbside.io.las import fill_record

    cloud = street.subset(slice(0, 5000))
    cloud["rgb"] = np.random.default_rng(1).integers(0, 65535, (len(cloud), 3)).astype(np.uint16)
    cloud["synthetic"] = (cloud["ident"] % 2).astype(np.uint8)
    cloud["scanner_channel"] = (cloud["ident"] % 4).astype(np.uint8)
    cloud["scan_angle"] = np.linspace(-3000, 3000, len(cloud)).astype(np.int16)
    header = copc._prepare_header(cloud, None, None, None, None)
    array, lo, hi = _packer._Packer(header).pack(cloud)
    record = laspy.ScaleAwarePointRecord.zeros(len(cloud), header=header)
    fill_record(record, cloud)
    assert array.dtype == record.array.dtype and array.tobytes() == record.array.tobytes()
    np.testing.assert_array_equal(lo, [np.min(record.x), np.min(record.y), np.min(record.z)])
    np.testing.assert_array_equal(hi, [np.max(record.x), np.max(record.y), np.max(record.z)])
    # values a field cannot hold go through laspy, which refuses them as before
    bad = cloud.subset(slice(0, 10))
    bad["scanner_channel"] = np.full(10, 7, np.uint8)  # 2 bits
    with pytest.raises(OverflowError):
        _packer._Packer(header).pack(bad)


def test_big_hierarchy_is_paged_and_queries_read_only_their_pages(street, tmp_path):
    """More nodes than ``hierarchy_page_nodes``: the root page links child pages (point count -1), each
    headed by its subtree's root; laspy reads every point through them and a box query loads only some."""
    path = tmp_path / "paged.copc.laz"
    curbside.write(street, path, params=copc.CopcParams(max_points_per_node=1_000, hierarchy_page_nodes=16))
    with laspy.CopcReader.open(str(path)) as reader:
        root = reader.root_page.entries
        children = [e for e in root.values() if e.point_count == -1]
        assert children and len(root) <= 16
        assert len(reader.query()) == len(street)
        all_entries = len(reader.root_page.entries)  # the query above loaded every page
    with laspy.CopcReader.open(str(path)) as reader:
        box = laspy.Bounds(np.array([431_010.0, 5_410_990.0]), np.array([431_030.0, 5_411_010.0]))
        got = reader.query(bounds=box)
        assert len(reader.root_page.entries) < all_entries  # pages away from the box stay unread
    want = _box_mask(street.xyz, (431_010.0, 5_410_990.0, 431_030.0, 5_411_010.0)).sum()
    assert len(got) == want
    back = _by_ident(curbside.read(path))
    np.testing.assert_array_equal(back["ident"], street["ident"])
