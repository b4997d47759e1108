"""COPC inputs to the tile engine: indexed from their hierarchy pages, read tile by tile by bounds
queries that decompress only the octree nodes meeting the tile and its buffer."""
from __future__ import annotations

import numpy as np
import pytest

import curbside
from curbside.errors import InputFileError
from curbside.io.copc import CopcParams, write_copc
from curbside.pipeline import index_inputs, make_stage, plan_tiles, run_tiled

from .conftest import by_key, terrain

SMRF = {"cell": 0.5, "window": 3.0, "slope": 0.15, "max_hole": 0.0}
# small nodes and pages, so that a 128 x 96 m test file has a real octree and child pages
PAGED = CopcParams(max_points_per_node=1_000, hierarchy_page_nodes=16)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """The same points as one LAZ and one paged COPC."""
    folder = tmp_path_factory.mktemp("copc_input")
    cloud = terrain(2.0, (128.0, 96.0), seed=5)
    curbside.write(cloud, folder / "in.laz")
    write_copc(cloud, folder / "in.copc.laz", params=PAGED)
    return folder, cloud


def test_index_reads_every_hierarchy_page_and_no_point(inputs, monkeypatch):
    import laspy
    import lazrs

    folder, cloud = inputs

    def no_points(*args, **kwargs):
        raise AssertionError("indexing decompressed points")

    monkeypatch.setattr(lazrs, "decompress_points_with_chunk_table", no_points)
    monkeypatch.setattr(laspy.LasReader, "read_points", no_points)
    f = index_inputs(folder / "in.copc.laz").files[0]
    assert f.is_copc and f.copc.pages > 1  # root and child pages
    assert int(f.copc.counts.sum()) == f.point_count == len(cloud)
    assert index_inputs(folder / "in.laz").files[0].copc is None


def test_a_tile_read_decompresses_only_the_nodes_meeting_it(inputs, monkeypatch):
    import laspy

    from curbside.pipeline.spill import read_copc_box

    folder, cloud = inputs
    catalog = index_inputs(folder / "in.copc.laz")
    f = catalog.files[0]
    plan = plan_tiles(catalog, 32.0, 5.0, align=1.0)
    decompressed = []
    fetch = laspy.CopcReader._fetch_and_decompress_points_of_nodes

    def counting(self, nodes):
        decompressed.append(sum(n.point_count for n in nodes))
        return fetch(self, nodes)

    monkeypatch.setattr(laspy.CopcReader, "_fetch_and_decompress_points_of_nodes", counting)
    tile = plan.tiles[0]  # a corner tile: 37 x 37 m with its buffer, of a 128 x 96 m file
    got = read_copc_box(f.path, tile.buffered)
    x, y = cloud.xyz[:, 0], cloud.xyz[:, 1]
    b = tile.buffered
    assert len(got) == int(((x >= b[0]) & (x <= b[2]) & (y >= b[1]) & (y <= b[3])).sum())
    assert decompressed == [f.copc.points_read(tile.buffered)]  # the index knows what a tile will read
    assert len(got) <= decompressed[0] < f.point_count / 3


def test_copc_input_labels_equal_laz_input_point_for_point(inputs, tmp_path):
    folder, cloud = inputs
    stage = make_stage("ground.smrf", SMRF)
    runs = {}
    for name in ("in.laz", "in.copc.laz"):
        report = run_tiled(folder / name, stage, tmp_path / f"{name}.out.laz", tile_size=32.0)
        assert report.done == report.tiles > 4 and not report.failed
        runs[name] = curbside.read(tmp_path / f"{name}.out.laz")
    assert len(runs["in.laz"]) == len(runs["in.copc.laz"]) == len(cloud)
    laz, copc = by_key(runs["in.laz"]), by_key(runs["in.copc.laz"])
    assert np.array_equal(laz, copc)
    assert set(np.unique(laz)) >= {1, 2}  # a real ground split, not all one class


def test_a_damaged_hierarchy_is_named_when_indexed(inputs, tmp_path):
    import laspy

    folder, _ = inputs
    raw = bytearray((folder / "in.copc.laz").read_bytes())
    with laspy.open(folder / "in.copc.laz") as r:
        info = r.header.vlrs[0]
    first = int(info.hierarchy_root_offset)
    raw[first + 28:first + 32] = (12345).to_bytes(4, "little", signed=True)  # the root node's point count
    (tmp_path / "bad.copc.laz").write_bytes(bytes(raw))
    with pytest.raises(InputFileError, match=r"bad\.copc\.laz.*hierarchy holds"):
        index_inputs(tmp_path / "bad.copc.laz")
    cut = tmp_path / "cut.copc.laz"
    cut.write_bytes(bytes(raw[: first + 40]))
    with pytest.raises(InputFileError, match=r"cut\.copc\.laz"):
        index_inputs(cut)


@pytest.mark.parametrize("links", [1, 2])
def test_a_hierarchy_page_that_links_back_is_refused_at_once(inputs, tmp_path, links):
    """A root page whose entries point at itself was walked up to a million times (one link) or
    without end (two links: each visit queued two more)."""
    import struct

    import laspy

    folder, _ = inputs
    raw = bytearray((folder / "in.copc.laz").read_bytes())
    with laspy.open(folder / "in.copc.laz") as r:
        info = r.header.vlrs[0]
    first, size = int(info.hierarchy_root_offset), int(info.hierarchy_root_size)
    for k in range(links):  # entry k: a child page (point count -1) at the root page itself
        raw[first + 32 * k:first + 32 * (k + 1)] = struct.pack("<4iQii", 0, 0, 0, 0, first, size, -1)
    (tmp_path / "loop.copc.laz").write_bytes(bytes(raw))
    with pytest.raises(InputFileError, match=r"loop\.copc\.laz.*links the page .* twice"):
        index_inputs(tmp_path / "loop.copc.laz")
