"""road_surface: local RANSAC planes keep the carriageway, drop raised sidewalks, cars and walls."""
from __future__ import annotations

import numpy as np
import pytest

from curbside.cloud import Cloud
from curbside.clean import RoadSurfaceParams, road_surface
from curbside.errors import DataError


def _street(seed=0):
    """Road (y < 3) sloping 2 %, a 0.12 m curb up to a sidewalk (y 3..5), a car box and a wall."""
    rng = np.random.default_rng(seed)
    n = 60_000
    x, y = rng.uniform(0, 12, n), rng.uniform(-3, 5, n)
    side = y >= 3.0
    z = 0.02 * x + np.where(side, 0.12, 0.0) + rng.normal(0, 0.003, n)
    car = np.column_stack([rng.uniform(4, 8, 4000), rng.uniform(-2, 0, 4000), rng.uniform(0.3, 1.5, 4000)])
    car[:, 2] += 0.02 * car[:, 0]
    wall = np.column_stack([rng.uniform(0, 12, 3000), np.full(3000, 5.0), rng.uniform(0.2, 3.0, 3000)])
    xyz = np.vstack([np.column_stack([x, y, z]), car, wall])
    label = np.concatenate([np.where(side, 1, 0), np.full(4000, 2), np.full(3000, 3)])  # 0 road 1 walk 2 car 3 wall
    return xyz, label


def test_carriageway_kept_raised_sidewalk_cars_walls_left_out():
    xyz, label = _street()
    mask = road_surface(Cloud(xyz))
    assert mask.dtype == bool and mask.shape == (len(xyz),)
    assert mask[label == 0].mean() > 0.97
    assert mask[label == 2].mean() < 0.02 and mask[label == 3].mean() < 0.02
    # the sidewalk cells that border the road are seen as raised
    near_curb = (label == 1) & (xyz[:, 1] < 4.0)
    assert mask[near_curb].mean() < 0.2


def test_time_slices_keep_two_passes_that_drift_set_apart():
    rng = np.random.default_rng(2)
    n = 40_000
    x, y = rng.uniform(0, 8, n), rng.uniform(0, 4, n)
    second = np.arange(n) >= n // 2
    z = np.where(second, 0.25, 0.0) + rng.normal(0, 0.003, n)  # the IMU put the second pass 0.25 m higher
    t = np.where(second, 100.0, 0.0) + rng.uniform(0, 10, n)
    cloud = Cloud(np.column_stack([x, y, z]), {"gps_time": t})
    assert road_surface(cloud).mean() > 0.97
    # without time, one plane per cell keeps one of the two layers only
    assert road_surface(cloud, RoadSurfaceParams(time_slice=0)).mean() < 0.7


def test_bad_input_is_a_clear_error():
    with pytest.raises(DataError, match="at least 3"):
        road_surface(np.zeros((2, 3)))
    with pytest.raises(DataError, match="NaN"):
        road_surface(np.full((10, 3), np.nan))
