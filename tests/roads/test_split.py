"""Per-frame split on analytic streets: known curb in, known curb out."""
from __future__ import annotations

import numpy as np
import pytest

from curbside import Cloud, classes
from curbside.errors import DataError, ParameterError
from curbside.roads import SplitParams, split_frame
from curbside.io.poses import Poses
from curbside.roads.track import trajectory_axis
from curbside.transforms import rotation_rpy

from .synthetic import vlp16_frame


def _iou(pred, truth, code):
    inter = np.sum((pred == code) & (truth == code))
    union = np.sum((pred == code) | (truth == code))
    return inter / union


@pytest.fixture(scope="module")
def step_frame():
    return vlp16_frame(seed=1, left=3.0, right=None, height=0.12)


def test_curb_step_known_offset_one_side(step_frame):
    cloud, truth, ground = step_frame
    res = split_frame(cloud, ground)
    assert res.status == "ok"
    left, right = res.sides["left"], res.sides["right"]
    assert left.sidewalk and not right.sidewalk
    assert abs(left.curb_offset - 3.0) < 0.05
    assert 0.07 < left.curb_height < 0.17
    assert len(res.classification) == len(cloud)
    # Road near the sensor is road, the raised plateau beyond the curb on the left is sidewalk.
    near = (np.abs(cloud.x) < 15) & ground
    # Left of the axis, up to the curb: road.
    assert np.mean(res.classification[near & (truth == classes.ROAD) & (cloud.y > 0)] == classes.ROAD) > 0.95
    walk = near & (truth == classes.SIDEWALK)
    assert np.mean(res.classification[walk] == classes.SIDEWALK) > 0.9
    assert np.all(res.classification[near & (cloud.y < -0.5)] != classes.SIDEWALK)


def test_non_ground_points_keep_their_class(step_frame):
    cloud, truth, ground = step_frame
    cloud = cloud.copy()
    cloud["classification"] = np.where(ground, classes.ROAD, classes.BUILDING).astype(np.uint8)
    res = split_frame(cloud, ground)
    assert np.all(res.classification[~ground] == classes.BUILDING)
    out = res.apply(cloud)
    assert len(out) == len(cloud) and np.array_equal(out.xyz, cloud.xyz)


def test_both_sides_and_point_iou():
    cloud, truth, ground = vlp16_frame(seed=3, left=3.0, right=4.0)
    res = split_frame(cloud, ground)
    assert res.sides["left"].sidewalk and res.sides["right"].sidewalk
    assert abs(res.sides["left"].curb_offset - 3.0) < 0.1
    assert abs(res.sides["right"].curb_offset - 4.0) < 0.1
    assert _iou(res.classification, truth, classes.ROAD) > 0.9


def test_no_sidewalk_frame():
    cloud, truth, ground = vlp16_frame(seed=2, left=None, right=None)
    res = split_frame(cloud, ground)
    assert not res.sides["left"].sidewalk and not res.sides["right"].sidewalk
    near = np.abs(cloud.y) < 15
    assert not np.any(res.classification[near] == classes.SIDEWALK)


def test_ramp_transition_is_found():
    # A smooth 0.8 m ramp: no sharp normal change, the paper's failure case.
    cloud, truth, ground = vlp16_frame(seed=4, left=3.5, right=2.5, ramp=0.8)
    res = split_frame(cloud, ground)
    assert res.sides["left"].sidewalk and res.sides["right"].sidewalk
    assert abs(res.sides["left"].curb_offset - 3.5) < 0.2
    assert abs(res.sides["right"].curb_offset - 2.5) < 0.2


def test_cones_left_on_the_ground_do_not_make_a_sidewalk():
    cloud, truth, ground = vlp16_frame(seed=5, left=None, right=4.0, cones=6)
    res = split_frame(cloud, ground)
    assert not res.sides["left"].sidewalk
    assert res.sides["right"].sidewalk and abs(res.sides["right"].curb_offset - 4.0) < 0.1


def test_curved_road_with_trajectory_axis():
    radius = 40.0
    cloud, truth, ground = vlp16_frame(seed=6, left=3.0, right=4.0, radius=radius)
    # Poses along the arc (sensor frame of the middle pose = this frame), heading along the tangent.
    theta = np.linspace(-1.5, 1.5, 61)
    M = np.tile(np.eye(4), (theta.size, 1, 1))
    M[:, 0, 3] = radius * np.sin(theta)
    M[:, 1, 3] = radius - radius * np.cos(theta)
    M[:, :3, :3] = rotation_rpy(np.zeros_like(theta), np.zeros_like(theta), theta)
    poses = Poses(M, np.arange(theta.size) * 0.1)
    axis = trajectory_axis(poses.matrices, M[30], 60.0)
    res = split_frame(cloud, ground, axis=axis)
    assert res.sides["left"].sidewalk and res.sides["right"].sidewalk
    assert abs(res.sides["left"].curb_offset - 3.0) < 0.1
    assert abs(res.sides["right"].curb_offset - 4.0) < 0.1
    assert _iou(res.classification, truth, classes.ROAD) > 0.85


def test_frames_that_cannot_be_split_are_reported():
    cloud, truth, ground = vlp16_frame(seed=1, left=3.0)
    res = split_frame(cloud, np.zeros(len(cloud), bool))
    assert res.status == "no_ground" and all(s.status == "no_ground" for s in res.sides.values())
    few = np.zeros(len(cloud), bool)
    few[:10] = True
    assert split_frame(cloud, few).status == "too_few_points"
    one_side = ground & (cloud.y > 0.5)
    res = split_frame(cloud, one_side, axis=np.array([1.0, 0.0]))
    assert res.sides["right"].status == "no_points" and not res.sides["right"].sidewalk
    assert res.sides["left"].status == "ok"
    # The PCA axis of a one-sided cloud tilts: the sliver it leaves on the other side is too few points,
    # not a sidewalk at the axis.
    raised = Cloud(cloud.xyz + np.array([0.0, 0.0, 2.5]))  # the street 2.5 m above the origin: not a sensor frame
    assert split_frame(raised, ground).status == "no_ground"
    tilted = split_frame(cloud, one_side, axis=np.array([np.cos(0.17), -np.sin(0.17)]))
    assert tilted.sides["right"].status == "too_few_points" and not tilted.sides["right"].sidewalk
    assert tilted.sides["left"].status == "ok"


def test_bad_input_is_a_clear_error():
    xyz = np.zeros((100, 3))
    xyz[5, 2] = np.nan
    with pytest.raises(DataError, match="NaN"):
        split_frame(Cloud(xyz), np.ones(100, bool))
    with pytest.raises(DataError, match="ground mask"):
        split_frame(Cloud(np.zeros((10, 3))), np.ones(9, bool))
    with pytest.raises(ParameterError):
        SplitParams(strip_width=-1.0)


def test_grass_at_sidewalk_level_ends_the_sidewalk_by_intensity():
    # Smooth grass beyond the sidewalk at its own height: only the material (NIR intensity:
    # asphalt dark, paving mid, grass bright) shows where the sidewalk ends.
    cloud, truth, ground = vlp16_frame(seed=4, left=3.0, right=None, height=0.12, walk_width=2.5, terrain_rough=0.003)
    reflect = {classes.ROAD: 0.09, classes.SIDEWALK: 0.28, classes.CURB: 0.33, classes.GROUND: 0.50}
    rng = np.random.default_rng(0)
    r = np.array([reflect.get(int(c), 0.2) for c in truth]) * rng.uniform(0.9, 1.1, len(truth))
    cloud["intensity"] = np.round(255 * r).astype(np.uint16)
    res = split_frame(cloud, ground)
    near = (np.abs(cloud.x) < 15) & ground & (cloud.y > 0)
    grass = near & (truth == classes.GROUND)
    walk = near & (truth == classes.SIDEWALK)
    assert grass.sum() > 100 and walk.sum() > 100
    assert np.mean(res.classification[grass] != classes.SIDEWALK) > 0.9
    assert np.mean(res.classification[walk] == classes.SIDEWALK) > 0.9
    assert res.sides["left"].sidewalk and abs(res.sides["left"].curb_offset - 3.0) < 0.05
    # The same frame with uninformative (random) intensity still finds the curb from geometry.
    cloud["intensity"] = rng.integers(0, 255, len(cloud)).astype(np.uint16)
    assert abs(split_frame(cloud, ground).sides["left"].curb_offset - 3.0) < 0.05


def test_road_surface_seen_on_one_side_only_is_not_bent():
    """A van right behind the bicycle hides the road there: the fit must not curve into a bowl."""
    from curbside.roads.split import fit_road_surface, surface_height

    rng = np.random.default_rng(3)
    s = rng.uniform(2.0, 30.0, 3000)  # road ahead of the sensor only
    d = rng.uniform(-3.0, 3.0, s.size)
    z = -1.5 + 0.03 * s - 0.02 * np.abs(d) + rng.normal(0, 0.01, s.size)  # 3 % grade, crossfall
    coef = fit_road_surface(s, d, z, seed_band=1.5)
    assert coef[2] == 0.0
    behind = surface_height(coef, np.array([-15.0]), np.array([0.0]))[0]
    assert abs(behind - (-1.5 - 0.45)) < 0.1  # the grade carried on, not a bowl
    # Seen both ways, a real change of grade is still followed.
    s2 = rng.uniform(-30.0, 30.0, 3000)
    z2 = -1.5 + 0.001 * s2 ** 2 + rng.normal(0, 0.01, s2.size)
    coef2 = fit_road_surface(s2, d, z2, seed_band=1.5)
    assert abs(coef2[2] - 0.001) < 2e-4
