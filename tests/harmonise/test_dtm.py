import numpy as np
import pytest

from curbside import Cloud
from curbside.errors import DataError, ParameterError
from curbside.harmonise.dtm import DTMBuilder, DTMParams, build_dtm, read_geotiff, write_geotiff


def _plane_points(n=20000, seed=0, hole=None):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, 20, (n, 2)) + [121000.0, 487000.0]
    if hole is not None:
        (x0, y0, x1, y1) = hole
        inside = (xy[:, 0] > x0) & (xy[:, 0] < x1) & (xy[:, 1] > y0) & (xy[:, 1] < y1)
        xy = xy[~inside]
    z = 3.0 + 0.1 * (xy[:, 0] - 121000) + 0.05 * (xy[:, 1] - 487000)
    return np.column_stack([xy, z])


def _height(x, y):
    return 3.0 + 0.1 * (x - 121000) + 0.05 * (y - 487000)


@pytest.mark.parametrize("n", [20000, 1500])  # dense pixels fitted alone; sparse ones (~1 point) with neighbours
def test_a_sloped_plane_comes_back_exactly(n):
    pts = _plane_points(n)
    builder = DTMBuilder(DTMParams(resolution=0.5))
    for part in np.array_split(pts, 3):  # streamed in chunks
        builder.add(part)
    r = builder.finish()
    assert r.resolution == 0.5 and r.x0 % 0.5 == 0 and r.y_top % 0.5 == 0
    rng = np.random.default_rng(1)
    q = rng.uniform(1, 19, (500, 2)) + [121000.0, 487000.0]
    z = r.sample(q[:, 0], q[:, 1])
    err = np.abs(z - _height(q[:, 0], q[:, 1]))
    assert np.nanmedian(err) < 1e-4  # a plane fit is exact on a plane (float32 heights)
    # a window too sparse or collinear for a plane falls back to its mean: off by at most slope x spread
    assert np.nanmax(err) < (1e-4 if n > 10000 else 0.08)
    assert np.isfinite(z).mean() > 0.99


def test_gaps_filled_near_data_nodata_far_from_it():
    pts = _plane_points(hole=(121005.0, 487005.0, 121012.0, 487012.0))
    r = DTMBuilder(DTMParams(resolution=0.5, max_gap=1.0))
    r.add(pts)
    raster = r.finish()
    z = raster.sample(np.array([121005.3, 121008.5]), np.array([487008.5, 487008.5]))
    assert np.isfinite(z[0]) and abs(z[0] - _height(121005.3, 487008.5)) < 0.05  # 0.3 m into the hole: filled
    assert np.isnan(z[1])  # 3.5 m into it: nodata
    assert (raster.heights == raster.nodata).any()


def test_geotiff_round_trip_keeps_crs_nodata_and_tiles(tmp_path):
    import rasterio

    cloud = Cloud(_plane_points(), classification=np.full(20000, 2, np.uint8), crs="EPSG:7415")
    r = build_dtm(cloud)
    path = write_geotiff(r, tmp_path / "dtm.tif")
    back = read_geotiff(path)
    assert back.crs.to_epsg() == 7415 and back.nodata == -9999.0 and back.resolution == 0.5
    assert np.array_equal(back.heights, r.heights)
    with rasterio.open(path) as ds:
        assert ds.profile["tiled"] and ds.profile["blockxsize"] == 256 and ds.dtypes[0] == "float32"
        assert ds.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG"


def test_bad_input():
    with pytest.raises(DataError, match="classify ground first"):
        build_dtm(Cloud(_plane_points(100), classification=np.full(100, 6, np.uint8)))
    with pytest.raises(ParameterError, match="ground-classes"):
        DTMParams(ground_classes="2,road")
    with pytest.raises(ParameterError, match="out of range"):
        DTMParams(resolution=0.0)


def _moments_by_bincount(xyz, res, z_ref):
    """Reference: each pixel's nine plane moments by np.bincount, keyed by (column, row)."""
    i, j = np.floor(xyz[:, 0] / res).astype(np.int64), np.floor(xyz[:, 1] / res).astype(np.int64)
    dx, dy, dz = xyz[:, 0] - (i + 0.5) * res, xyz[:, 1] - (j + 0.5) * res, xyz[:, 2] - z_ref
    pix, inv = np.unique(np.column_stack([i, j]), axis=0, return_inverse=True)
    inv = inv.ravel()
    weights = (None, dx, dy, dz, dx * dx, dx * dy, dy * dy, dx * dz, dy * dz)
    return pix, np.stack([np.bincount(inv, weights=w, minlength=len(pix)) for w in weights])


@pytest.mark.parametrize("apart", [0.0, 5e6])  # a few blocks (table path); two clusters far apart (sorted path)
def test_streamed_moments_equal_a_bincount_per_pixel(apart):
    rng = np.random.default_rng(3)
    n = 30000
    # around the origin: negative pixel and block indices, points across block edges (256 px = 128 m)
    xyz = np.column_stack([rng.uniform(-300, 300, n), rng.uniform(-200, 200, n), rng.normal(5, 0.2, n)])
    xyz[::2, :2] += apart
    builder = DTMBuilder(DTMParams(resolution=0.5))
    for part in np.array_split(xyz, 4):
        builder.add(part)
    assert builder.points == n
    pix, want = _moments_by_bincount(xyz, 0.5, builder.z_ref)
    got = np.empty_like(want)
    for k, (i, j) in enumerate(pix):
        block = builder.blocks[(int(i // 256), int(j // 256))]
        got[:, k] = block[:, (j % 256) * 256 + (i % 256)]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9)  # chunked sums: same values up to rounding
    assert sum(int(b[0].sum()) for b in builder.blocks.values()) == n  # no point in a block it does not fall in


def _holed_moments(seed, size=160, res=0.5):
    """Plane moments of a raster with small holes, a notch from one side, a few unfitted pixels and
    an empty rim (fill pixels beyond the data's hull): what the TIN fill sees."""
    rng = np.random.default_rng(seed)
    n = rng.integers(1, 6, size=(size, size)).astype(float)
    yy, xx = np.mgrid[0:size, 0:size]
    for _ in range(6):
        cy, cx, r = rng.integers(0, size), rng.integers(0, size), rng.uniform(1, 4)
        n[(yy - cy) ** 2 + (xx - cx) ** 2 <= r * r] = 0
    n[: size // 3, size // 2: size // 2 + 8] = 0
    n[:3], n[-3:], n[:, :3], n[:, -3:] = 0, 0, 0, 0
    mom = np.zeros((9, size, size))
    mom[0] = n
    mom[1:3] = n * rng.uniform(-0.25, 0.25, (2, size, size)) * res  # centroids off the pixel centres
    mom[3] = n * (0.01 * xx + 0.02 * yy + rng.normal(0, 0.05, (size, size)))
    fitted = (n > 0) & (rng.random((size, size)) > 0.001)
    return np.where(fitted, 1.0, np.nan), fitted, mom, res, 3.0


@pytest.mark.parametrize("seed", [0, 1])
def test_local_tin_fill_equals_the_triangulation_of_every_centroid(seed, monkeypatch):
    from curbside.harmonise import dtm

    args = _holed_moments(seed)
    whole = dtm._tin_all
    asked = []
    monkeypatch.setattr(dtm, "_tin_all", lambda pts, cz, q, planar: asked.append(len(q)) or whole(pts, cz, q, planar))
    got = dtm._tin_fill(*args)
    left_to_whole = sum(asked)
    monkeypatch.setattr(dtm, "_TIN_MARGIN", 10 ** 6)  # no local round: every fill pixel from the whole TIN
    want = dtm._tin_fill(*args)
    filled = np.isfinite(want) & ~args[1]
    assert filled.sum() > 500 and np.array_equal(np.isfinite(got), np.isfinite(want))
    np.testing.assert_allclose(got[filled], want[filled], rtol=0, atol=1e-12)  # the same triangles, rounding aside
    assert sum(asked) - left_to_whole == filled.sum()  # the reference: all of them through the whole TIN
    assert left_to_whole < 0.02 * filled.sum()  # the local rounds answered (nearly) every fill pixel


def test_a_big_dtm_has_overviews_that_respect_nodata(tmp_path):
    """rasterio (and QGIS, GDAL) open a DTM larger than one block with its overviews: tiled 256 x 256,
    the CRS and nodata kept, each overview pixel the mean of the heights below it, nodata only where
    every pixel below it is nodata."""
    import rasterio

    from curbside.harmonise.dtm import Raster

    rows, cols = np.mgrid[0:600, 0:700].astype(np.float32)
    heights = 2.0 + 0.01 * cols + 0.02 * rows
    heights[:, :300] = -9999.0  # the left part is empty
    heights[100, 301] = -9999.0  # one hole in the data
    path = write_geotiff(Raster(heights, 121000.0, 487300.0, 0.5, "EPSG:7415"), tmp_path / "big.tif")
    with rasterio.open(path) as ds:
        assert ds.crs.to_epsg() == 7415 and ds.nodata == -9999.0 and ds.res == (0.5, 0.5)
        assert ds.profile["tiled"] and (ds.profile["blockxsize"], ds.profile["blockysize"]) == (256, 256)
        assert ds.overviews(1)[:2] == [2, 4]
        half = ds.read(1, out_shape=(300, 350))  # read from the first overview
    full = heights.reshape(300, 2, 350, 2)
    right = full[:, :, 150:, :].mean(axis=(1, 3))
    right[50, 0] = np.mean([v for v in full[50, :, 150, :].ravel() if v != -9999.0])  # the hole: the other 3
    np.testing.assert_allclose(half[:, 150:], right, rtol=1e-6)
    assert (half[:, :150] == -9999.0).all()
