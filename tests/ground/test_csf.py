"""Cloth Simulation Filter: known geometry in, known answer out."""
from __future__ import annotations

import numpy as np
import pytest

from curbside import Cloud
from curbside.errors import DataError, ParameterError
from curbside.ground import CSFParams, classify_ground
from curbside.ground.csf import cloth_simulation_filter

from .scenes import plane_with_boxes


def test_flat_plane_is_ground_and_boxes_are_not():
    xyz, truth = plane_with_boxes()
    result = classify_ground(xyz, "csf", CSFParams(cloth_resolution=0.5))
    assert result.mask[truth].mean() > 0.99
    # Wall points within class_threshold of the ground are ground by definition; the rest is not.
    high_object = ~truth & (xyz[:, 2] > 0.6)
    assert not result.mask[high_object].any()
    assert result.method == "csf" and result.info["steps"] >= 1


def test_sloped_terrain_is_followed():
    xyz, truth = plane_with_boxes(slope=0.15, boxes=((20.0, 20.0, 3.0, 4.0),))
    result = classify_ground(xyz, "csf", CSFParams(cloth_resolution=0.5, rigidness=2))
    assert result.mask[truth].mean() > 0.98
    assert not result.mask[~truth & (xyz[:, 2] - 0.15 * xyz[:, 0] > 0.6)].any()


def test_cloth_surface_height_at_known_locations():
    xyz, _ = plane_with_boxes(slope=0.1, boxes=())
    surface = classify_ground(xyz, "csf", CSFParams(cloth_resolution=1.0)).surface
    assert surface.resolution == 1.0
    for x, y in [(10.0, 10.0), (20.3, 31.7), (35.0, 5.0)]:
        assert surface.sample(x, y) == pytest.approx(0.1 * x, abs=0.1)
    # The grid covers the bounding box plus the paper's two-cell margin, no more.
    ny, nx = surface.shape
    assert surface.origin[0] == pytest.approx(xyz[:, 0].min() - 2.0)
    assert nx == int(np.floor(np.ptp(xyz[:, 0]))) + 4 and ny == int(np.floor(np.ptp(xyz[:, 1]))) + 4


def test_cloth_bridges_a_building_and_stays_under_its_roof():
    xyz, truth = plane_with_boxes(boxes=((20.0, 20.0, 6.0, 10.0),))
    surface = classify_ground(xyz, "csf").surface
    assert surface.sample(20.0, 20.0) < 2.0  # rigid cloth spans the roof's inverted pit


def test_tiles_agree_with_one_cloth():
    xyz, truth = plane_with_boxes(size=60.0, boxes=((15.0, 15.0, 3.0, 3.0), (45.0, 40.0, 4.0, 5.0)))
    one = classify_ground(xyz, "csf")
    tiled = classify_ground(xyz, "csf", CSFParams(tile_size=25.0, tile_overlap=8.0))
    assert tiled.info["tiles"] > 1
    assert np.mean(one.mask == tiled.mask) > 0.99
    assert np.isfinite(tiled.surface.heights).mean() > 0.9


def test_same_input_same_output():
    xyz, _ = plane_with_boxes()
    a = cloth_simulation_filter(xyz)
    b = cloth_simulation_filter(xyz)
    assert np.array_equal(a.mask, b.mask) and np.array_equal(a.surface.heights, b.surface.heights)


def test_slope_smooth_changes_only_free_particles():
    xyz, truth = plane_with_boxes(slope=0.3, boxes=((20.0, 20.0, 3.0, 3.0),))
    smooth = cloth_simulation_filter(xyz, CSFParams(slope_smooth=True, rigidness=3))
    raw = cloth_simulation_filter(xyz, CSFParams(slope_smooth=False, rigidness=3))
    assert smooth.mask[truth].mean() >= raw.mask[truth].mean()


@pytest.mark.parametrize("kwargs, word", [
    ({"cloth_resolution": -0.5}, "cloth_resolution"),
    ({"cloth_resolution": 0.0}, "cloth_resolution"),
    ({"rigidness": 4}, "rigidness"),
    ({"rigidness": 0}, "rigidness"),
    ({"time_step": 0.0}, "time_step"),
    ({"iterations": 0}, "iterations"),
    ({"class_threshold": -1.0}, "class_threshold"),
])
def test_bad_parameters_are_refused(kwargs, word):
    with pytest.raises(ParameterError, match=word):
        CSFParams(**kwargs)


def test_nan_coordinates_are_refused():
    xyz, _ = plane_with_boxes(boxes=())
    xyz[5, 2] = np.nan
    with pytest.raises(DataError, match="NaN"):
        classify_ground(Cloud(xyz), "csf")


def test_too_few_points_are_refused():
    with pytest.raises(DataError, match="at least"):
        classify_ground(np.zeros((2, 3)), "csf")


def test_geographic_crs_is_refused():
    from curbside.errors import CRSError

    xyz, _ = plane_with_boxes(boxes=())
    with pytest.raises(CRSError, match="projected"):
        classify_ground(Cloud(xyz, crs="EPSG:4326"), "csf")


def test_lowest_collision_height_and_bad_choice():
    xyz, truth = plane_with_boxes()
    result = classify_ground(xyz, "csf", CSFParams(collision_height="lowest"))
    assert result.mask[truth].mean() > 0.99 and not result.mask[~truth & (xyz[:, 2] > 0.6)].any()
    with pytest.raises(ParameterError, match="collision_height"):
        CSFParams(collision_height="highest")


def test_slope_scalar_widens_the_threshold_only_on_slopes():
    xyz, truth = plane_with_boxes(slope=0.4, boxes=((20.0, 20.0, 3.0, 4.0),))
    plain = cloth_simulation_filter(xyz, CSFParams(rigidness=3, slope_smooth=False))
    scaled = cloth_simulation_filter(xyz, CSFParams(rigidness=3, slope_smooth=False, slope_scalar=1.0))
    assert scaled.mask[truth].mean() >= plain.mask[truth].mean()
    assert np.all(scaled.mask[plain.mask])  # a wider threshold only adds points
    flat, _ = plane_with_boxes(boxes=())
    a = cloth_simulation_filter(flat, CSFParams(slope_scalar=1.0))
    b = cloth_simulation_filter(flat)
    assert np.mean(a.mask == b.mask) > 0.999


def test_cloth_does_not_sag_at_the_foot_of_a_wall():
    # Flat ground and a 3 m wall at x = 7.5 m: the particles next to the wall take the wall's points
    # as their surface and never pin; they must not hang below their pinned neighbours, or wall
    # points just above class_threshold (0.5 m) are taken for ground.
    rng = np.random.default_rng(0)
    x, y = np.meshgrid(np.arange(-10, 7.5, 0.1), np.arange(-10, 10, 0.1))
    ground = np.column_stack([x.ravel(), y.ravel(), rng.normal(0, 0.005, x.size)])
    wy, wz = np.meshgrid(np.arange(-10, 10, 0.05), np.arange(0.0, 3.0, 0.02))
    wall = np.column_stack([7.5 + rng.normal(0, 0.005, wy.size), wy.ravel(), wz.ravel()])
    res = cloth_simulation_filter(np.vstack([ground, wall]), CSFParams())
    foot = res.surface.sample(np.full(9, 7.4), np.linspace(-8, 8, 9))
    assert np.mean(foot) < 0.005, foot
    assert res.mask[: len(ground)].all()
    just_above = (wall[:, 2] > 0.51) & (wall[:, 2] < 0.55)
    assert np.mean(res.mask[len(ground):][just_above]) < 0.1
