"""A junction: one PCA axis leaves a side road as other ground; the side-road search finds it."""
from __future__ import annotations

import numpy as np
import pytest

from curbside import Cloud, classes
from curbside.roads import BranchParams, split_frame

SIDE_ANGLE = np.deg2rad(215.0)  # side road leaving behind the sensor, to the right


def _is_road(x, y):
    """Main road |y| < 4 m along x; a side road 8 m wide from the sensor towards SIDE_ANGLE; sidewalk
    plateau (0.12 m higher) everywhere else."""
    t = np.array([np.cos(SIDE_ANGLE), np.sin(SIDE_ANGLE)])
    along = x * t[0] + y * t[1]
    across = np.abs(t[0] * y - t[1] * x)
    return (np.abs(y) < 4.0) | ((along > 0) & (across < 4.0))


def junction_frame(seed=0, sensor_height=1.73, walk=0.12, noise=0.01):
    """(Cloud, truth) of a 40-ring spinning scan over the junction (rays cast on the two flat levels)."""
    rng = np.random.default_rng(seed)
    elev = np.deg2rad(np.linspace(-24.0, -2.0, 40))
    az = np.linspace(-np.pi, np.pi, 1500, endpoint=False)
    E, A = np.meshgrid(elev, az, indexing="ij")
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    t_low = sensor_height / -d[:, 2]
    low = t_low[:, None] * d
    t_high = (sensor_height - walk) / -d[:, 2]
    high = t_high[:, None] * d
    high_ok = ~_is_road(high[:, 0], high[:, 1])
    pts = np.where(high_ok[:, None], high, low)
    pts[:, 2] = np.where(high_ok, walk, 0.0) - sensor_height
    keep = np.hypot(pts[:, 0], pts[:, 1]) < 40.0
    pts = pts[keep]
    truth = np.where(_is_road(pts[:, 0], pts[:, 1]), classes.ROAD, classes.SIDEWALK).astype(np.uint8)
    truth[high_ok[keep] == _is_road(pts[:, 0], pts[:, 1])] = classes.CURB  # rays that struck a curb face
    pts += rng.normal(0, noise, pts.shape)
    return Cloud(pts), truth


@pytest.fixture(scope="module")
def junction():
    return junction_frame()


def _side_road(cloud):
    t = np.array([np.cos(SIDE_ANGLE), np.sin(SIDE_ANGLE)])
    along = cloud.x * t[0] + cloud.y * t[1]
    return (along > 8.0) & (np.abs(t[0] * cloud.y - t[1] * cloud.x) < 3.5) & (np.abs(cloud.y) > 5.0)


def test_side_road_is_found(junction):
    cloud, truth = junction
    ground = np.ones(len(cloud), bool)
    res = split_frame(cloud, ground)
    assert len(res.branches) >= 1
    assert min(abs(np.angle(np.exp(1j * (b - SIDE_ANGLE)))) for b in res.branches) < np.deg2rad(15)
    side = _side_road(cloud) & (truth == classes.ROAD)
    assert side.sum() > 500
    assert np.mean(res.classification[side] == classes.ROAD) > 0.8
    # One axis (the paper's) labels less of that side road as road (asphalt-dark points at road level
    # help it; the side-road search must not do worse).
    one = split_frame(cloud, ground, branch=BranchParams(branch_step_deg=0.0))
    assert one.branches == ()
    assert np.mean(one.classification[side] == classes.ROAD) <= np.mean(res.classification[side] == classes.ROAD)


def test_side_road_search_keeps_the_main_street(junction):
    cloud, truth = junction
    ground = np.ones(len(cloud), bool)
    res = split_frame(cloud, ground)
    one = split_frame(cloud, ground, branch=BranchParams(branch_step_deg=0.0))
    axis = np.arctan2(res.axis_direction[1], res.axis_direction[0])
    ahead = (np.abs(np.angle(np.exp(1j * (np.arctan2(cloud.y, cloud.x) - axis)))) < np.deg2rad(45)) & (cloud.x < 20)
    # In the main axis's own directions the labels are the one-axis split's; elsewhere they get better.
    assert np.mean(res.classification[ahead] == one.classification[ahead]) > 0.98
    ok = truth != classes.CURB
    assert np.mean(res.classification[ok] == truth[ok]) > np.mean(one.classification[ok] == truth[ok]) + 0.05
    assert np.mean(res.classification[ahead & (truth == classes.ROAD)] == classes.ROAD) > 0.95
    assert res.sides == one.sides
