"""A merged LAZ is the tiles' compressed chunks copied (pipeline.lazmerge): no point decoded again,
the same points as the tiles in tile order, the same bytes from one or two workers."""
from __future__ import annotations

import hashlib

import laspy
import lazrs
import numpy as np
import pytest
from laspy._compression import lazrsbackend

import curbside
from curbside.pipeline import make_stage, run_tiled
from curbside.pipeline.lazmerge import read_chunks
from curbside.pipeline.run import merge_tiles

from .conftest import terrain

SMRF = {"cell": 0.5, "window": 3.0, "slope": 0.15, "max_hole": 0.0}  # a 32 m buffer: six 64 m tiles


def _tiles_in_order(work):
    import json

    manifest = json.loads((work / "manifest.json").read_text())
    return [work / f"{name}.laz" for name, entry in manifest["tiles"].items() if entry["points"]]


def _records(path) -> np.ndarray:
    with laspy.open(path) as reader:  # read in order, in pieces that straddle the chunks
        return np.concatenate([chunk.array for chunk in reader.chunk_iterator(7_777)])


@pytest.fixture(scope="module")
def merged_runs(sheets, tmp_path_factory):
    """The same run into one merged LAZ in this process and on a pool of two workers."""
    from curbside import provenance

    folder, _ = sheets
    root = tmp_path_factory.mktemp("merged")
    stage = make_stage("ground.smrf", SMRF)
    record = provenance.record(["pipeline", "run", "p.json"], stage.params)  # its time is in the bytes
    one = run_tiled(folder, stage, root / "one.laz", tile_size=64.0, provenance=record)
    two = run_tiled(folder, stage, root / "two.laz", tile_size=64.0, workers=2, provenance=record)
    assert not one.failed and not two.failed and one.tiles == 6
    return root


def test_the_merged_laz_holds_the_tiles_records_in_tile_order(merged_runs, sheets):
    out = merged_runs / "one.laz"
    tiles = sorted(_tiles_in_order(merged_runs / "one.laz.tiles"), key=lambda p: (p.stem[10:], p.stem[5:9]))  # row-major
    assert np.array_equal(_records(out), np.concatenate([_records(p) for p in tiles]))
    frames = set()
    for path in tiles + [out]:
        with laspy.open(path) as reader:
            frames.add(tuple(reader.header.offsets))
            vlr = lazrs.LazVlr(reader.header.vlrs.get("LasZipVlr")[0].record_data)
    assert len(frames) == 1  # the sheets' offsets differ; every tile is written in the first sheet's frame
    assert vlr.uses_variable_size_chunks()  # the merged file's: one chunk list for all tiles
    _, whole = sheets
    assert len(curbside.read(out)) == len(whole)


def test_one_and_two_workers_merge_into_the_same_bytes(merged_runs):
    digest = lambda p: hashlib.sha256(p.read_bytes()).hexdigest()  # noqa: E731
    assert digest(merged_runs / "one.laz") == digest(merged_runs / "two.laz")


def test_the_merge_decodes_no_tile(merged_runs, tmp_path, monkeypatch):
    """The old merge decompressed every tile and compressed it again; now one point is read (the header's
    template) and the chunks are copied."""
    decoded = []
    inner = lazrsbackend.LazrsPointReader.read_n_points

    def counting(self, n):
        decoded.append(n)
        return inner(self, n)

    monkeypatch.setattr(lazrsbackend.LazrsPointReader, "read_n_points", counting)
    parts = sorted(_tiles_in_order(merged_runs / "one.laz.tiles"), key=lambda p: (p.stem[10:], p.stem[5:9]))
    again = merge_tiles(parts, tmp_path / "again.laz")
    assert sum(decoded) <= 1
    monkeypatch.undo()
    assert again.read_bytes() == (merged_runs / "one.laz").read_bytes()


def test_tiles_of_another_scale_are_merged_by_decoding_them(tmp_path):
    """Chunks cannot be copied across scales: the merge falls back to decoding, and keeps every point."""
    cloud = terrain(size=(64.0, 32.0))
    west, east = cloud.subset(cloud.xyz[:, 0] < cloud.xyz[:, 0].mean()), cloud.subset(cloud.xyz[:, 0] >= cloud.xyz[:, 0].mean())
    a = curbside.write(west, tmp_path / "a.laz")
    b = curbside.write(east, tmp_path / "b.laz", scales=[0.01, 0.01, 0.01])
    assert read_chunks(a) is not None and read_chunks(b) is not None
    out = merge_tiles([a, b], tmp_path / "m.laz")
    merged = curbside.read(out)
    assert len(merged) == len(cloud)
    assert np.allclose(merged.xyz[:len(west)], west.xyz, atol=6e-4)  # the first tile's 1 mm frame for all
    with laspy.open(out) as reader:
        assert not lazrs.LazVlr(reader.header.vlrs.get("LasZipVlr")[0].record_data).uses_variable_size_chunks()


def test_las_1_2_point_format_3_tiles_are_merged_by_their_chunks(tmp_path):
    """The point-wise LASzip coder of formats 0-5 (not only 1.4's layered one) is copied chunk by chunk."""
    rng = np.random.default_rng(4)
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales, header.offsets = np.array([0.001] * 3), np.array([120_000.0, 485_000.0, 0.0])
    parts = []
    for k, n in enumerate((70_001, 3)):  # a second chunk in the first tile, a tile of three points
        las = laspy.LasData(header)
        las.x, las.y = 120_000.0 + rng.uniform(0, 64, n) + 64 * k, 485_000.0 + rng.uniform(0, 64, n)
        las.z, las.classification = rng.uniform(0, 9, n), np.full(n, 2, np.uint8)
        las.gps_time = np.arange(n, dtype=np.float64) + 1e6 * k
        parts.append(tmp_path / f"tile_{k:04d}_0000.laz")
        las.write(parts[-1])
    out = merge_tiles(parts, tmp_path / "m.laz")
    assert np.array_equal(_records(out), np.concatenate([_records(p) for p in parts]))
    with laspy.open(out) as reader:
        assert reader.header.point_format.id == 3 and str(reader.header.version) == "1.2"
        assert lazrs.LazVlr(reader.header.vlrs.get("LasZipVlr")[0].record_data).uses_variable_size_chunks()
        assert reader.header.point_count == 70_004
