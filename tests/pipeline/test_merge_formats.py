"""A merged file from tiles of several point formats (a LAS 1.4 pf6 sheet beside a LAS 1.2 pf3
sheet with RGB): the merged header holds every tile's dimensions, so every point keeps its fields."""
from __future__ import annotations

import laspy
import numpy as np
import pyproj
import pytest

import curbside
from curbside.errors import CurbsideError
from curbside.pipeline import make_stage, run_tiled
from curbside.pipeline.run import merge_tiles

SMRF = {"cell": 0.5, "window": 3.0, "max_hole": 0.0}
X0, Y0 = 120_000.0, 480_000.0


def _sheet(path, x0, pf, version, seed, n=4000, extra=None):
    """A 100 x 100 m sloped sheet; gps_time numbers the points across sheets, RGB encodes it too."""
    rng = np.random.default_rng(seed)
    header = laspy.LasHeader(point_format=pf, version=version)
    header.scales, header.offsets = np.full(3, 0.001), np.array([x0, Y0, 0.0])
    header.add_crs(pyproj.CRS("EPSG:28992"))
    for name, values in (extra or {}).items():
        header.add_extra_dim(laspy.ExtraBytesParams(name=name, type=values.dtype))
    las = laspy.LasData(header)
    x, y = x0 + rng.uniform(0, 100, n), Y0 + rng.uniform(0, 100, n)
    las.x, las.y, las.z = x, y, 0.02 * (x - x0) + rng.normal(0, 0.02, n)
    if "gps_time" in las.point_format.dimension_names:
        las.gps_time = np.arange(n, dtype=float) + seed * 1e6
    las.intensity = rng.integers(0, 65535, n).astype(np.uint16)
    if "red" in las.point_format.dimension_names:
        las.red = np.arange(n, dtype=np.uint16) + 1
        las.green, las.blue = las.red, las.red
    for name, values in (extra or {}).items():
        las[name] = values
    las.write(str(path))
    return path


def test_a_pf6_and_a_pf3_rgb_sheet_merge_into_pf7_with_every_point(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    _sheet(folder / "a.laz", X0, 6, "1.4", seed=1)
    _sheet(folder / "b.laz", X0 + 100, 3, "1.2", seed=2)
    out = tmp_path / "out.laz"
    report = run_tiled(folder, make_stage("ground.smrf", SMRF), out, tile_size=64.0)
    assert not report.failed and report.tiles > 2
    formats = {laspy.open(p).header.point_format.id for p in (tmp_path / "out.laz.tiles").glob("*.laz")}
    assert len(formats) > 1  # the tiles differ in format: the re-encode path, not the chunk copy
    las = laspy.read(str(out))
    assert las.header.point_format.id == 7 and str(las.header.version) == "1.4"
    assert len(las.points) == 8000
    assert las.header.parse_crs().to_epsg() == 28992
    gps = np.asarray(las.gps_time)
    from_b = gps >= 2e6
    assert np.array_equal(np.sort(gps), np.sort(np.r_[np.arange(4000) + 1e6, np.arange(4000) + 2e6]))
    assert np.array_equal(np.asarray(las.red)[from_b], (gps[from_b] - 2e6).astype(np.uint16) + 1)  # b's colours kept
    assert not np.asarray(las.red)[~from_b].any()  # a had none
    assert set(np.unique(las.classification)) <= {1, 2}


def _tile(path, x0, pf, version, seed, extra=None):
    return _sheet(path, x0, pf, version, seed, n=300, extra=extra)


def test_merge_unions_the_tiles_extra_dimensions(tmp_path):
    a = _tile(tmp_path / "a.laz", X0, 6, "1.4", 1, extra={"height": np.linspace(0, 1, 300).astype(np.float32)})
    b = _tile(tmp_path / "b.laz", X0 + 100, 7, "1.4", 2, extra={"amplitude": np.arange(300, dtype=np.uint16)})
    merged = curbside.read(merge_tiles([a, b], tmp_path / "m.laz"))
    assert merged.meta["las_point_format"] == 7 and len(merged) == 600
    first = merged["gps_time"] < 2e6
    assert np.allclose(merged["height"][first], np.linspace(0, 1, 300)) and not merged["height"][~first].any()
    assert np.array_equal(merged["amplitude"][~first], np.arange(300)) and not merged["amplitude"][first].any()


@pytest.mark.parametrize("pfs", [((1, "1.2"), (2, "1.2"), 3), ((3, "1.2"), (6, "1.4"), 7), ((8, "1.4"), (9, "1.4"), 10)])
def test_merged_format_is_the_smallest_holding_both(tmp_path, pfs):
    (pf_a, v_a), (pf_b, v_b), want = pfs
    a = _tile(tmp_path / "a.las", X0, pf_a, v_a, 1)
    b = _tile(tmp_path / "b.las", X0 + 100, pf_b, v_b, 2)
    merged = laspy.read(str(merge_tiles([a, b], tmp_path / "m.las")))
    assert merged.header.point_format.id == want and len(merged.points) == 600


def test_mixed_tiles_merge_into_a_copc(tmp_path):
    a = _tile(tmp_path / "a.laz", X0, 6, "1.4", 1)
    b = _tile(tmp_path / "b.laz", X0 + 100, 3, "1.2", 2)
    merged = curbside.read(merge_tiles([a, b], tmp_path / "m.copc.laz"))
    assert merged.meta["las_point_format"] == 7 and len(merged) == 600
    order = np.argsort(merged["gps_time"])
    assert np.array_equal(merged["rgb"][order][300:, 0], np.arange(300) + 1)


def test_one_extra_dimension_of_two_shapes_is_a_one_line_error(tmp_path):
    a = _tile(tmp_path / "a.laz", X0, 6, "1.4", 1, extra={"n": np.zeros(300, np.float64)})
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales, header.offsets = np.full(3, 0.001), np.array([X0, Y0, 0.0])
    header.add_extra_dim(laspy.ExtraBytesParams(name="n", type="3f8"))
    las = laspy.LasData(header)
    las.x, las.y, las.z = np.full(5, X0 + 150), np.full(5, Y0 + 1), np.zeros(5)
    las.write(str(tmp_path / "b.laz"))
    with pytest.raises(CurbsideError, match=r"a\.laz and .*b\.laz: the extra dimension 'n'.*folder of tiles") as err:
        merge_tiles([a, tmp_path / "b.laz"], tmp_path / "m.laz")
    assert "\n" not in str(err.value)
    assert not (tmp_path / "m.laz").exists()
