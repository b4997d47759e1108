"""Histogram threshold, local plane, SMRF, and the shared entry points."""
from __future__ import annotations

import numpy as np
import pytest

from curbside import Cloud
from curbside.cli.demo_ground import synthetic_street_frame, synthetic_terrain
from curbside.errors import DataError, ParameterError
from curbside.ground import (CSFParams, HistogramParams, PlaneParams, SMRFParams, apply_ground,
                             classify_ground)
from curbside.ground.histogram import histogram_peak

from .scenes import plane_with_boxes


def _total_error(mask, truth):
    return 100.0 * np.mean(mask != truth)


def test_histogram_peak_is_the_ground_level():
    rng = np.random.default_rng(0)
    z = np.concatenate([rng.normal(1.30, 0.02, 5000), rng.uniform(1.5, 10.0, 2000)])
    assert histogram_peak(z, 0.1) == pytest.approx(1.30, abs=0.03)


def test_histogram_threshold_on_a_street_frame():
    xyz, truth, _ = synthetic_street_frame(1, grade=0.0)
    result = classify_ground(xyz, "histogram", HistogramParams())
    assert result.mask[truth].mean() > 0.97
    assert not result.mask[~truth & (xyz[:, 2] > 0.5)].any()


def test_histogram_cells_follow_a_grade():
    xyz, truth, _ = synthetic_street_frame(2, grade=0.04)
    one = classify_ground(xyz, "histogram", HistogramParams())
    local = classify_ground(xyz, "histogram", HistogramParams(cell_size=10.0))
    assert _total_error(local.mask, truth) < _total_error(one.mask, truth)


def test_local_plane_on_plane_with_boxes_and_seeded():
    xyz, truth = plane_with_boxes(slope=0.05)
    a = classify_ground(xyz, "plane", PlaneParams(seed=3))
    b = classify_ground(xyz, "plane", PlaneParams(seed=3))
    assert np.array_equal(a.mask, b.mask)
    assert a.mask[truth].mean() > 0.97
    assert not a.mask[~truth & (xyz[:, 2] - 0.05 * xyz[:, 0] > 0.3)].any()
    assert a.surface.sample(12.5, 32.5) == pytest.approx(0.05 * 12.5, abs=0.05)


def test_smrf_on_terrain_with_buildings_and_trees():
    xyz, truth = synthetic_terrain(0)
    result = classify_ground(xyz, "smrf")
    assert _total_error(result.mask, truth) < 1.0
    x, y = 15.0, 15.0  # a building's centre: the DTM runs under it
    expected = 2.0 * np.sin(x / 15.0) + 1.5 * np.cos(y / 11.0) + 0.03 * x
    assert result.surface.sample(x, y) == pytest.approx(expected, abs=0.6)


def test_smrf_disk_opening_is_exact():
    from scipy import ndimage

    from curbside.ground.smrf import _disk, _disk_opening

    grid = np.random.default_rng(0).normal(size=(40, 53))
    for radius in (1, 2, 5, 9):
        expected = ndimage.grey_opening(grid, footprint=_disk(radius), mode="nearest")
        assert np.array_equal(_disk_opening(grid, radius), expected)


@pytest.mark.parametrize("cls, kwargs", [
    (SMRFParams, {"window": 0}), (SMRFParams, {"cell": -1}), (PlaneParams, {"max_slope_deg": 95}),
    (PlaneParams, {"min_points": 2}), (HistogramParams, {"bin_size": 0}),
])
def test_bad_parameters(cls, kwargs):
    with pytest.raises(ParameterError):
        cls(**kwargs)


def test_unknown_method_and_wrong_params_type():
    xyz, _ = plane_with_boxes(boxes=())
    with pytest.raises(ParameterError, match="unknown ground method"):
        classify_ground(xyz, "magic")
    with pytest.raises(ParameterError, match="CSFParams"):
        classify_ground(xyz, "csf", SMRFParams())


def test_no_ground_is_a_clear_error():
    # Points on a vertical wall only, tilted planes everywhere: no plane is flat enough.
    rng = np.random.default_rng(0)
    xyz = np.column_stack([rng.uniform(0, 20, 500), np.zeros(500), rng.uniform(0, 10, 500)])
    with pytest.raises(DataError, match="no ground"):
        classify_ground(xyz, "plane")
    assert classify_ground(xyz, "plane", require_ground=False).n_ground == 0


def test_apply_ground_keeps_points_order_and_other_classes():
    xyz, truth = plane_with_boxes()
    cls = np.zeros(len(xyz), dtype=np.uint8)
    cls[:10] = 2            # wrongly ground before
    cls[-5:] = 6            # a building the user labelled
    cls[10:20] = 1
    cloud = Cloud(xyz, classification=cls, intensity=np.arange(len(xyz)) % 65535)
    result = classify_ground(cloud, "csf", CSFParams(cloth_resolution=0.5))
    out = apply_ground(cloud, result)
    assert len(out) == len(cloud) and np.array_equal(out.xyz, cloud.xyz)
    assert np.array_equal(out["intensity"], cloud["intensity"])
    labels = out["classification"]
    assert np.all(labels[result.mask] == 2)
    off = ~result.mask
    assert np.all(labels[off & (cls == 6)] == 6)
    assert np.all(labels[off & np.isin(cls, (0, 1, 2))] == 1)
    assert np.array_equal(cloud["classification"], cls)  # input untouched
    with pytest.raises(DataError):
        apply_ground(cloud.subset(np.arange(10)), result)


def test_dtm_round_trip(tmp_path):
    from curbside.ground import DTMGrid

    xyz, _ = plane_with_boxes(slope=0.1, boxes=())
    surface = classify_ground(Cloud(xyz, crs="EPSG:28992"), "csf").surface
    for name in ("dtm.asc", "dtm.npz", "dtm.tif"):
        back = DTMGrid.read(surface.write(tmp_path / name))
        assert back.origin == pytest.approx(surface.origin) and back.resolution == surface.resolution
        assert np.allclose(back.heights, surface.heights, atol=1e-3)
        assert back.crs is not None and back.crs.to_epsg() == 28992
    with pytest.raises(ParameterError, match=r"\.tif \(GeoTIFF\), \.asc"):
        surface.write(tmp_path / "dtm.png")


def test_smrf_refinement_drops_low_vegetation_on_a_hillside_and_keeps_the_slope():
    from curbside.ground.smrf import refine_ground

    rng = np.random.default_rng(3)
    x, y = rng.uniform(0, 40, 6000), rng.uniform(0, 40, 6000)
    z = 0.5 * x + rng.normal(0, 0.02, x.size)  # a 27-degree hillside
    bush = (np.hypot(x - 20, y - 20) < 3.0) & (rng.uniform(size=x.size) < 0.3)
    z[bush] += rng.uniform(0.8, 1.2, bush.sum())  # low vegetation on the slope
    xyz = np.column_stack([x, y, z])
    # 0.3 m + 0.2 x the plane's slope of 0.5: 0.4 m above the neighbours' plane
    kept = refine_ground(xyz, np.ones(len(xyz), bool), 12, 0.3, 0.2)
    assert kept[~bush].mean() > 0.99  # the slope itself stays ground
    assert kept[bush].mean() < 0.1
    assert not refine_ground(xyz, np.zeros(len(xyz), bool), 12, 0.3, 0.2).any()  # only removes
    default = classify_ground(xyz, "smrf", SMRFParams(refine_neighbours=0)).mask
    refined = classify_ground(xyz, "smrf", SMRFParams(refine_neighbours=12)).mask
    assert not (refined & ~default).any()
