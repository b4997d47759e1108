"""The tile engine: header-only index, the tile plan, tiled runs equal to untiled ones, bad input."""
from __future__ import annotations

import numpy as np
import pytest

import curbside
from curbside.crs import parse_crs
from curbside.errors import CRSError, InputFileError, ParameterError
from curbside.ground import apply_ground, classify_ground
from curbside.pipeline import index_inputs, make_stage, plan_tiles, run_tiled

from .conftest import by_key, terrain

SMRF = {"cell": 0.5, "window": 3.0, "slope": 0.15, "max_hole": 0.0}  # the buffer of the parameters alone


def test_index_reads_headers_only_and_expands_folders_and_globs(sheets, monkeypatch):
    folder, whole = sheets
    import laspy

    def no_points(*args, **kwargs):
        raise AssertionError("indexing read points")

    monkeypatch.setattr(laspy.LasReader, "read_points", no_points)
    catalog = index_inputs(folder)
    assert len(catalog.files) == 6 and catalog.point_count == len(whole)
    assert catalog.bounds[0] == pytest.approx(whole.xyz[:, 0].min(), abs=1e-3)
    assert catalog.crs.to_epsg() == 28992
    assert len(index_inputs(str(folder / "sheet_0_*.laz")).files) == 2


def test_every_point_is_in_exactly_one_core(sheets):
    folder, whole = sheets
    plan = plan_tiles(index_inputs(folder), 32.0, 5.0, align=32.0)
    owners = np.zeros(len(whole), int)
    for tile in plan.tiles:
        owners += tile.core_mask(whole.xyz)
        assert all(tile.buffered[k] == tile.core[k] - 32.0 for k in (0, 1))  # buffer rounded up to the grid
    assert (owners == 1).all()


def test_tiled_smrf_equals_untiled_point_for_point(sheets, tmp_path):
    folder, whole = sheets
    stage = make_stage("ground.smrf", SMRF)
    report = run_tiled(folder, stage, tmp_path / "ground.laz", tile_size=32.0)
    assert report.failed == [] and report.done == report.tiles > 6
    out = curbside.read(tmp_path / "ground.laz")
    assert len(out) == len(whole)  # every point once: no buffer point leaks into the output
    untiled = apply_ground(whole, classify_ground(whole, "smrf", stage.params))
    assert np.array_equal(by_key(out), by_key(untiled))
    assert np.array_equal(np.sort(out["gps_time"]), np.sort(whole["gps_time"]))


def test_tiled_csf_agrees_with_untiled(sheets, tmp_path):
    folder, whole = sheets
    stage = make_stage("ground.csf", {"cloth_resolution": 0.5})
    run_tiled(folder, stage, tmp_path / "csf", tile_size=64.0)
    out = curbside.Cloud.concat([curbside.read(p) for p in sorted((tmp_path / "csf").glob("tile_*.laz"))])
    untiled = apply_ground(whole, classify_ground(whole, "csf", stage.params))
    agreement = (by_key(out) == by_key(untiled)).mean()
    assert agreement > 0.995, agreement  # a cloth's stop is global: close, not exact


def test_a_buffer_smaller_than_the_stage_needs_is_refused_naming_the_file(sheets, tmp_path):
    folder, _ = sheets
    with pytest.raises(ParameterError, match=r"sheet_0_0\.laz: --buffer 2 m is smaller than ground.smrf needs \(7\.5 m"):
        run_tiled(folder, make_stage("ground.smrf", SMRF), tmp_path / "o.laz", tile_size=32.0, buffer=2.0)
    assert not (tmp_path / "o.laz").exists()


def test_inputs_in_different_crss_are_refused_naming_the_file(tmp_path):
    a = terrain(0.2, (40, 40))
    b = terrain(0.2, (40, 40), origin=(120_040.0, 485_000.0))
    b.crs = parse_crs("EPSG:25831")
    curbside.write(a, tmp_path / "a.laz")
    curbside.write(b, tmp_path / "b.laz")
    with pytest.raises(CRSError, match=r"b\.laz: its CRS .* differs from .*a\.laz"):
        index_inputs(tmp_path)


def test_overlapping_inputs_are_refused_naming_both_files(tmp_path):
    cloud = terrain(0.2, (60, 60))
    curbside.write(cloud, tmp_path / "a.laz")
    curbside.write(cloud.subset(cloud.xyz[:, 0] > cloud.xyz[:, 0].min() + 20), tmp_path / "b.laz")
    with pytest.raises(InputFileError, match=r"b\.laz: overlaps .*a\.laz by \d+\.\d x \d+\.\d m"):
        index_inputs(tmp_path)


def test_unreadable_and_missing_inputs_are_named(tmp_path):
    (tmp_path / "bad.laz").write_bytes(b"LASF" + b"\0" * 10)
    with pytest.raises(InputFileError, match="bad.laz"):
        index_inputs(tmp_path / "bad.laz")
    with pytest.raises(InputFileError, match="nothing_here"):
        index_inputs(tmp_path / "nothing_here" / "*.laz")


def test_copc_input_is_read_by_bounds_queries_and_copc_output_is_streamed(tmp_path):
    cloud = terrain(2.0, (96, 64), seed=3)
    curbside.write(cloud, tmp_path / "in.copc.laz")
    stage = make_stage("ground.smrf", SMRF)
    report = run_tiled(tmp_path / "in.copc.laz", stage, tmp_path / "out.copc.laz", tile_size=32.0)
    assert report.done == report.tiles > 1
    whole = curbside.read(tmp_path / "in.copc.laz")
    untiled = apply_ground(whole, classify_ground(whole, "smrf", stage.params))
    out = curbside.read(tmp_path / "out.copc.laz")
    assert "copc" in out.meta and len(out) == len(whole)  # a real COPC (its octree read back)
    assert np.array_equal(by_key(out), by_key(untiled))


def test_a_tile_too_big_for_memory_is_refused_before_reading(sheets, tmp_path):
    from curbside import params
    from curbside.errors import RunBudgetError

    # 49,152 points x 250 B = 12.3 MB in all: a 1024 m tile holds them all and does not fit 10 MB, a 32 m
    # buffer alone (64 m of the 192 x 128 m at 2 points/m2: 2 MB) does
    params.set_memory_limit("10M")
    try:
        with pytest.raises(RunBudgetError, match=r"a 1024 m tile with its 32 m buffer .* use a smaller --tile-size"):
            run_tiled(sheets[0], make_stage("ground.smrf", SMRF), tmp_path / "o", tile_size=1000.0)
    finally:
        params.set_memory_limit(None)
    assert not (tmp_path / "o").exists()


def test_a_tile_larger_than_the_data_is_budgeted_as_the_data(sheets, tmp_path):
    """A 100 km tile over 192 x 128 m holds the 49,152 points, not 2e10 (it was refused as 4.6 TiB)."""
    from curbside.pipeline import plan_run

    _, plan, _, _ = plan_run(sheets[0], make_stage("ground.smrf", {"slope": 0.1}), tmp_path / "o", tile_size=1e5)
    assert len(plan) == 1 and plan.tile_size >= 1e5


def test_points_outside_their_header_bounds_are_an_error_not_a_loss(tmp_path):
    import struct

    cloud = terrain(0.5, (64, 64))
    path = curbside.write(cloud, tmp_path / "a.las")
    data = bytearray(path.read_bytes())
    mx, nx_, my, ny_, mz, nz = struct.unpack_from("<6d", data, 179)
    struct.pack_into("<6d", data, 179, mx - 40.0, nx_, my, ny_, mz, nz)  # the header claims a smaller area
    path.write_bytes(bytes(data))
    with pytest.raises(InputFileError, match=r"a\.las: point .* lies outside the bounds its header states"):
        run_tiled(path, make_stage("ground.smrf", SMRF), tmp_path / "o", tile_size=32.0)
