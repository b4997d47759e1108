"""The tile engine's fast paths give what the general paths give, bit for bit.

* SMRF's numba kernels (cell minimum, fused bilinear threshold test) against the numpy arithmetic
  they replace, and the ``origin`` grid against the pinned copies the engine used before;
* bucketing a chunk whole, or with one mask per tile, against the per-point tile keys;
* a tile read as one record array and written by copying its core's records against the Cloud path
  (``curbside.write``), on sheets whose offsets differ (as the replicated AHN sheets' do).
"""
from __future__ import annotations

import numpy as np
import pytest

import curbside
from curbside.cloud import Cloud
from curbside.ground.base import DTMGrid
from curbside.ground.params import SMRFParams
from curbside.ground.smrf import _cell_minimum, _grid_frame, points_near_dtm, simple_morphological_filter
from curbside.pipeline import make_stage, plan_run
from curbside.pipeline.spill import _chunk_tiles, _tile_keys, bucket_file, spill_path
from curbside.pipeline.tileio import read_tile_records
from curbside.pipeline.worker import TileJob, _label_clouds, _label_records

from .conftest import ORIGIN, terrain


def test_cell_minimum_equals_numpy_minimum_at():
    rng = np.random.default_rng(1)
    xyz = np.column_stack([rng.uniform(0, 40, 5000) + 1e5, rng.uniform(0, 30, 5000) + 4e5, rng.normal(0, 3, 5000)])
    nx, ny, lo = _grid_frame(xyz, 0.7)
    ix = np.floor((xyz[:, 0] - lo[0]) / 0.7).astype(np.int64)
    iy = np.floor((xyz[:, 1] - lo[1]) / 0.7).astype(np.int64)
    expected = np.full(nx * ny, np.inf)
    np.minimum.at(expected, iy * nx + ix, xyz[:, 2])
    assert np.array_equal(_cell_minimum(xyz, lo[0], lo[1], 0.7, nx, ny), expected.reshape(ny, nx))


def test_fused_threshold_test_equals_two_bilinear_samples():
    rng = np.random.default_rng(2)
    heights, slopes = rng.normal(0, 2, (23, 31)), rng.uniform(0, 1, (23, 31))
    grid, slope_grid = DTMGrid((10.5, 20.5), 1.0, heights), DTMGrid((10.5, 20.5), 1.0, slopes)
    # points inside, on nodes and outside the grid (clamped to its edge)
    xy = np.column_stack([rng.uniform(5, 45, 20000), rng.uniform(15, 48, 20000)])
    xy[:50] = np.column_stack([10.5 + np.arange(50) % 31, 20.5 + np.arange(50) % 23])
    xyz = np.column_stack([xy, grid.sample(xy[:, 0], xy[:, 1]) + rng.normal(0, 0.8, len(xy))])
    expected = np.abs(xyz[:, 2] - grid.sample(xyz[:, 0], xyz[:, 1])) <= 0.5 + 1.25 * slope_grid.sample(xyz[:, 0], xyz[:, 1])
    got = points_near_dtm(xyz, grid, slope_grid, 0.5, 1.25)
    assert 0 < got.sum() < len(got) and np.array_equal(got, expected)


@pytest.mark.parametrize("refine", [0, 12])
def test_smrf_origin_grid_equals_the_pinned_copies(refine):
    """The grid ``origin=`` lays is the one two pinned copies of the extreme points gave (stages._pin_grid)."""
    cloud = terrain(n_per_m2=2.0, size=(150.0, 110.0), seed=3)
    tile = cloud.subset((cloud.xyz[:, 0] > ORIGIN[0] + 17.3) & (cloud.xyz[:, 1] > ORIGIN[1] + 9.6))
    params = SMRFParams(slope=0.1, refine_neighbours=refine)
    xyz = tile.xyz
    p, q = int(np.argmin(xyz[:, 0])), int(np.argmin(xyz[:, 1]))
    extra = xyz[[p, q]].copy()
    extra[0, 0] = ORIGIN[0] + np.floor((xyz[p, 0] - ORIGIN[0]) / params.cell + 1e-12) * params.cell
    extra[1, 1] = ORIGIN[1] + np.floor((xyz[q, 1] - ORIGIN[1]) / params.cell + 1e-12) * params.cell
    pinned = simple_morphological_filter(Cloud(np.concatenate([xyz, extra]), crs=tile.crs), params)
    direct = simple_morphological_filter(tile, params, origin=ORIGIN)
    assert direct.surface.origin == pinned.surface.origin
    assert np.array_equal(direct.surface.heights, pinned.surface.heights)
    if refine:  # the pinned copies are extra plane neighbours: at most the points next to them may differ
        assert (direct.mask != pinned.mask[:len(tile)]).sum() <= 2 * refine
    else:
        assert np.array_equal(direct.mask, pinned.mask[:len(tile)])


def _reference_split(x, y, origin, size, buffer, wanted):
    out = {}
    for idx, cols, rows in _tile_keys(x, y, origin, size, buffer):
        for k, c, r in zip(idx, cols, rows):
            if (int(c), int(r)) in wanted:
                out.setdefault(wanted[(int(c), int(r))], []).append(int(k))
    return {name: sorted(v) for name, v in out.items()}


@pytest.mark.parametrize("box", [(10.0, 10.0, 30.0, 30.0), (40.0, 5.0, 70.0, 45.0), (0.0, 0.0, 250.0, 250.0),
                                 (63.999, 0.0, 64.001, 10.0)])
def test_chunk_split_equals_the_per_point_tile_keys(box):
    """Whole chunks, per-tile masks and the sort all spill exactly the points the tile keys name."""
    rng = np.random.default_rng(4)
    origin, size, buffer = (1000.0, 2000.0), 64.0, 8.0
    x = origin[0] + rng.uniform(box[0], box[2], 3000)
    y = origin[1] + rng.uniform(box[1], box[3], 3000)
    wanted = {(c, r): f"t{c}_{r}" for c in range(5) for r in range(5)}
    got = {name: (list(range(len(x))) if sel is None else sel.tolist())
           for name, sel in _chunk_tiles(x, y, origin, size, buffer, wanted)}
    assert got == _reference_split(x, y, origin, size, buffer, wanted)


@pytest.fixture(scope="module")
def shifted_sheets(tmp_path_factory):
    """Six LAZ sheets, each with its own header offsets (1 mm steps apart, as replicated AHN sheets)."""
    folder = tmp_path_factory.mktemp("shifted")
    cloud = terrain(n_per_m2=1.5, size=(192.0, 128.0), seed=7)
    col = np.floor((cloud.xyz[:, 0] - ORIGIN[0]) / 64).astype(int)
    row = np.floor((cloud.xyz[:, 1] - ORIGIN[1]) / 64).astype(int)
    for c in range(3):
        for r in range(2):
            part = cloud.subset((col == c) & (row == r))
            offsets = [ORIGIN[0] + 64 * c + 0.123, ORIGIN[1] + 64 * r - 7.5, -1.0]
            curbside.write(part, folder / f"sheet_{c}_{r}.laz", offsets=offsets)
    return folder


def _one_tile_job(folder, tmp_path):
    stage = make_stage("ground.smrf", {"slope": 0.1, "window": 8.0})
    catalog, plan, _, _ = plan_run(folder, stage, tmp_path / "out", tile_size=64.0)
    tile = max(plan.tiles, key=lambda t: len(t.files))  # an inner tile: its buffer reaches into every neighbour
    spill = tmp_path / "spill"
    for k in tile.files:
        f = catalog.files[k]
        bucket_file((k, f.path, plan.origin, plan.tile_size, plan.buffer, {(tile.col, tile.row): tile.name}, str(spill),
                     plan.shape))
    sources = tuple((catalog.files[k].path, False, str(spill_path(spill, tile.name, k)),
                     (catalog.files[k].record_dtype, catalog.files[k].scales, catalog.files[k].offsets)) for k in tile.files)
    return TileJob(tile, stage, sources, "", plan.origin), sources


def test_record_path_writes_what_the_cloud_path_writes(shifted_sheets, tmp_path):
    job, sources = _one_tile_job(shifted_sheets, tmp_path)
    records = read_tile_records(sources)
    assert records is not None and len(sources) >= 4
    fast, slow = tmp_path / "fast.laz", tmp_path / "slow.laz"
    n_fast = _label_records(TileJob(job.tile, job.stage, sources, str(fast), job.origin), records)
    n_slow = _label_clouds(TileJob(job.tile, job.stage, sources, str(slow), job.origin))
    assert n_fast == n_slow and n_fast[0] > 1000 and n_fast[1] > n_fast[0]
    a, b = curbside.read(fast), curbside.read(slow)
    assert np.array_equal(a.xyz, b.xyz)
    assert set(a.columns) == set(b.columns)
    for name in a.columns:
        assert np.array_equal(a[name], b[name]), name
    import laspy

    with laspy.open(fast) as fa, laspy.open(slow) as fb:
        ha, hb = fa.header, fb.header
        assert (ha.point_format.id, ha.version, ha.point_count) == (hb.point_format.id, hb.version, hb.point_count)
        assert np.array_equal(ha.offsets, hb.offsets) and np.array_equal(ha.mins, hb.mins) and np.array_equal(ha.maxs, hb.maxs)
        assert ha.parse_crs() == hb.parse_crs()
        assert [v.record_id for v in ha.vlrs] == [v.record_id for v in hb.vlrs]
        assert fa.read_points(-1).array.tobytes() == fb.read_points(-1).array.tobytes()


def test_mixed_scales_take_the_cloud_path(shifted_sheets, tmp_path):
    job, sources = _one_tile_job(shifted_sheets, tmp_path)
    dtype, scales, offsets = sources[1][3]
    mixed = list(sources)
    mixed[1] = (*sources[1][:3], (dtype, (0.01, 0.01, 0.01), offsets))
    assert read_tile_records(tuple(mixed)) is None
    half = list(sources)
    half[1] = (*sources[1][:3], (dtype, scales, (offsets[0] + 0.0005, offsets[1], offsets[2])))
    assert read_tile_records(tuple(half)) is None  # half a millimetre: no whole number of steps


@pytest.mark.parametrize("shape", [(61, 47), (5, 90), (3, 3)])
def test_disk_opening_kernel_equals_the_numpy_filter(shape):
    from curbside.ground.smrf import _disk_filter, _disk_opening

    grid = np.random.default_rng(5).normal(0, 3, shape).cumsum(axis=0)
    for radius in (1, 2, 4, 9, 18):
        expected = _disk_filter(_disk_filter(grid, radius, np.minimum), radius, np.maximum)
        assert np.array_equal(_disk_opening(grid, radius), expected)


def test_bucket_batches_keep_order_and_balance():
    from curbside.pipeline.spill import batches

    jobs = list(range(100))
    groups = batches(jobs, [1] * 100, 8)
    assert len(groups) == 8 and [j for g in groups for j in g] == jobs and max(map(len, groups)) <= 13
    assert batches([0, 1, 2], [5, 5, 5], 8) == [[0], [1], [2]]
    assert batches([], [], 4) == []


def test_a_bad_file_in_a_bucket_batch_is_named_alone(shifted_sheets, tmp_path):
    from curbside.pipeline.spill import bucket_files

    good = sorted(shifted_sheets.glob("*.laz"))[0]
    bad = tmp_path / "bad.laz"
    bad.write_bytes(good.read_bytes()[:3000])  # cut inside the points
    job = (0, str(good), (ORIGIN[0], ORIGIN[1]), 64.0, 64.0, {(0, 0): "t"}, str(tmp_path / "s"), (3, 2))
    out = bucket_files([job, (1, str(bad), *job[2:])])
    assert out[0][1] is None and out[0][0][0]["t"] > 0
    assert out[1][0] is None and out[1][1] is not None


def test_csf_fused_threshold_test_equals_two_bilinear_samples():
    from curbside.ground.csf import _near_cloth

    rng = np.random.default_rng(6)
    cloth, slope = rng.normal(0, 2, (19, 27)), rng.uniform(0, 1, (19, 27))
    x, y = rng.uniform(-3, 30, 20000), rng.uniform(-3, 22, 20000)
    inverted = DTMGrid((0.0, 0.0), 1.0, cloth).sample(x, y) + rng.normal(0, 0.6, len(x))
    expected = np.abs(DTMGrid((0.0, 0.0), 1.0, cloth).sample(x, y) - inverted) < 0.5 + 1.0 * DTMGrid((0.0, 0.0), 1.0, slope).sample(x, y)
    got = _near_cloth(x, y, inverted, cloth, slope, 0.0, 0.0, 1.0, 0.5, 1.0)
    assert 0 < got.sum() < len(got) and np.array_equal(got, expected)


def test_scale_and_move_equals_numpy_scaling_then_the_shift():
    from curbside.pipeline.tileio import _Layout, _scale_and_move

    rng = np.random.default_rng(7)
    dtype = np.dtype([("X", "<i4"), ("Y", "<i4"), ("Z", "<i4"), ("intensity", "<u2")])
    part = np.zeros(4000, dtype=dtype)
    for raw in ("X", "Y", "Z"):
        part[raw] = rng.integers(-2 ** 31, 2 ** 31 - 10 ** 6, len(part))
    layout = _Layout(dtype, np.array([0.001, 0.0025, 0.01]), np.array([123456.789, 4.5e5, -7.25]))
    expected = np.column_stack([part[raw] * layout.scales[k] + layout.offsets[k] for k, raw in enumerate("XYZ")])
    moved = {raw: part[raw].astype(np.int64) + s for raw, s in zip("XYZ", (5, 0, -3))}
    out = np.empty((len(part), 3))
    assert _scale_and_move(part, layout, np.array([5, 0, -3]), out)
    assert np.array_equal(out, expected)  # bit for bit: no fused multiply-add
    for raw in "XYZ":
        assert np.array_equal(part[raw], moved[raw])
    part["X"][17] = 2 ** 31 - 2
    assert not _scale_and_move(part, layout, np.array([5, 0, 0]), out)  # would leave int32: the caller drops the tile
