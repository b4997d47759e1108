"""curbside's COPC as readers outside curbside take it: PDAL's rules checked from the bytes
(:mod:`tests.io.copc_rules`), one page and paged, in memory and spilled, with a CRS and extra bytes."""
from __future__ import annotations

import laspy
import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.io import copc

from .copc_rules import check_copc_file, walk_hierarchy


def _corridor(n=30_000, seed=2) -> Cloud:
    rng = np.random.default_rng(seed)
    xyz = np.round(np.column_stack([rng.uniform(0, 200, n), rng.normal(0, 5, n), rng.gamma(1.0, 1.5, n)]), 3)
    return Cloud(xyz + [121_000.0, 487_000.0, 1.0], {
        "classification": rng.choice([2, 11, 66], n).astype(np.uint8),
        "gps_time": np.arange(n) * 1e-3,
        "rgb": rng.integers(0, 65535, (n, 3)).astype(np.uint16),
        "source_index": np.arange(n, dtype=np.uint32),
        "range_m": rng.uniform(0, 40, n).astype(np.float32),
    }, crs="EPSG:7415", meta={"las_scales": [0.001, 0.001, 0.001]})


@pytest.fixture(scope="module")
def corridor():
    return _corridor()


@pytest.mark.parametrize("params", [
    copc.CopcParams(max_points_per_node=2_000),  # in memory, one hierarchy page
    copc.CopcParams(max_points_per_node=500, hierarchy_page_nodes=8),  # paged hierarchy
    copc.CopcParams(points_in_memory=4_000, max_points_per_node=1_500),  # spilled and re-split
], ids=["one_page", "paged", "spilled"])
def test_pdal_rules_hold_and_the_walk_reaches_every_point(corridor, tmp_path, params):
    path = tmp_path / "c.copc.laz"
    chunks = (corridor.subset(slice(a, a + 5_000)) for a in range(0, len(corridor), 5_000))
    copc.write_copc_streaming(chunks, path, bounds=corridor.bounds(), point_count=len(corridor), params=params)
    facts = check_copc_file(path, epsg=7415)
    assert facts["point_format"] == 7 and facts["count"] == len(corridor)  # RGB, no NIR
    assert facts["legacy_count"] == 0  # LAS 1.4: zero for point formats 6-10
    assert facts["nodes"] > 8
    # the points PDAL's walk decodes are every point once: decode the nodes it reached, as PDAL does
    raw = path.read_bytes()
    with laspy.CopcReader.open(str(path)) as reader:
        info = reader.copc_info
        nodes = walk_hierarchy(raw, info.hierarchy_root_offset, info.hierarchy_root_size)
        got = []
        for key, (offset, nbytes, count) in nodes.items():
            node = laspy.copc.OctreeNode()
            node.key, node.offset, node.byte_size, node.point_count = laspy.copc.VoxelKey(), offset, nbytes, count
            node.key.level, node.key.x, node.key.y, node.key.z = key
            got.append(np.asarray(reader._fetch_and_decompress_points_of_nodes([node])["source_index"]))
    np.testing.assert_array_equal(np.sort(np.concatenate(got)), corridor["source_index"])


def test_a_node_without_its_parent_is_caught(tmp_path):
    """The checker's walk is PDAL's: a data node whose parent has no entry is never reached."""
    import struct

    entry = struct.Struct("<iiiiQii")
    root = entry.pack(0, 0, 0, 0, 1000, 10, 5) + entry.pack(2, 1, 1, 1, 2000, 10, 7)  # level 1 missing
    found = walk_hierarchy(root, 0, len(root))
    assert list(found) == [(0, 0, 0, 0)]


def test_file_without_crs_states_none(tmp_path):
    cloud = Cloud(np.round(np.random.default_rng(1).uniform(0, 20, (3_000, 3)), 3))
    path = tmp_path / "nocrs.copc.laz"
    curbside.write(cloud, path)
    facts = check_copc_file(path)
    assert ("LASF_Projection", 2112) not in facts["records"]
    assert curbside.read(path).crs is None
