"""Junctions through ``split_frame`` and ``curbside roads``: what a user sees of the side-road search.

Each frame is a spinning scan (40 rings, 1,500 azimuths) over two flat levels whose plan is known
exactly: road at z = 0, sidewalk 0.12 m up everywhere else, so the curb lies on the road's edge. A
side road must come out as road with a sidewalk on each side and its edges where the plan puts
them; a driveway (road level, but short) and a curve must not become side roads.
"""
from __future__ import annotations

import numpy as np
import pytest

import curbside
from curbside import Cloud, classes
from curbside.cli.main import main
from curbside.roads import BranchParams, split_frame

SEARCH = BranchParams()  # the default junction search (branch_step_deg=0 switches it off)
HALF = 4.0  # half-width of every road below, m
WALK = 0.12  # sidewalk height above the road, m


def two_level_scan(is_road, seed=0, sensor_height=1.73, noise=0.01):
    """(Cloud, truth) of a spinning scan over road (``is_road(x, y)``) at z = 0 and sidewalk elsewhere.

    Each ray is cast on both levels and keeps the hit whose level the plan puts there; a ray that
    crosses the curb line between the two hits struck the curb face and is CURB in the truth.
    """
    rng = np.random.default_rng(seed)
    E, A = np.meshgrid(np.deg2rad(np.linspace(-24.0, -2.0, 40)), np.linspace(-np.pi, np.pi, 1500, endpoint=False),
                       indexing="ij")
    ray = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    low = (sensor_height / -ray[:, 2])[:, None] * ray
    high = ((sensor_height - WALK) / -ray[:, 2])[:, None] * ray
    on_walk = ~is_road(high[:, 0], high[:, 1])
    pts = np.where(on_walk[:, None], high, low)
    pts[:, 2] = np.where(on_walk, WALK, 0.0) - sensor_height
    keep = np.hypot(pts[:, 0], pts[:, 1]) < 40.0
    pts, on_walk = pts[keep], on_walk[keep]
    road = is_road(pts[:, 0], pts[:, 1])
    truth = np.where(road, classes.ROAD, classes.SIDEWALK).astype(np.uint8)
    truth[on_walk == road] = classes.CURB
    return Cloud(pts + rng.normal(0, noise, pts.shape)), truth


def along_across(x, y, angle):
    """Coordinates along a ray from the sensor at ``angle`` and across it (+ left)."""
    c, s = np.cos(angle), np.sin(angle)
    return x * c + y * s, c * y - s * x


def arm(angle, half=HALF):
    """Plan of a road arm leaving the sensor's crossing towards ``angle``."""
    def inside(x, y):
        a, c = along_across(x, y, angle)
        return (a > 0) & (np.abs(c) < half)
    return inside


def main_road(x, y):
    return np.abs(y) < HALF


def t_junction(x, y):
    return main_road(x, y) | arm(np.pi / 2)(x, y)


def cross_junction(x, y):
    # The main road is the wider one, so the frame's principal axis follows it.
    return (np.abs(y) < HALF + 1.0) | (np.abs(x) < HALF)


def driveway(x, y):
    # 4 m wide, 8 m deep into the left sidewalk: road level, but it ends well short of branch_reach.
    return main_road(x, y) | ((x > 6.0) & (x < 10.0) & (y > 0.0) & (y < HALF + 8.0))


CURVE_RADIUS = 25.0


def curve(x, y):
    # Straight behind the sensor, then bending left round (0, CURVE_RADIUS).
    ahead = (x > 0) & (np.abs(np.hypot(x, y - CURVE_RADIUS) - CURVE_RADIUS) < HALF) & (y < CURVE_RADIUS)
    return ahead | ((x <= 0) & main_road(x, y))


@pytest.fixture(scope="module")
def scenes():
    return {name: two_level_scan(plan, seed=i) for i, (name, plan) in
            enumerate((("t", t_junction), ("cross", cross_junction), ("driveway", driveway), ("curve", curve)))}


def _split(scene):
    cloud, _ = scene
    return split_frame(cloud, np.ones(len(cloud), bool), branch=SEARCH)


def _angle_gap(a, b):
    return abs(np.angle(np.exp(1j * (a - b))))


def _side_road_seen(xyz, cls, angle, half=HALF):
    """What a user checks on a side road towards ``angle`` beyond the main road's sidewalks (8-30 m
    along): the share of its road labelled road, the share of the sidewalk labelled sidewalk on its
    left and right, and the road's edge on each side (the middle of the outermost 5 % of points
    labelled road and the innermost 5 % labelled sidewalk), in metres across."""
    a, c = along_across(xyz[:, 0], xyz[:, 1], angle)
    beyond = (a > 8.0) & (a < 30.0)
    road = cls == classes.ROAD
    walk = cls == classes.SIDEWALK
    road_share = np.mean(road[beyond & (np.abs(c) < half - 0.5)])
    walk_share, edge = [], []
    for sign in (1, -1):
        out = sign * c
        walk_share.append(np.mean(walk[beyond & (out > half + 0.5) & (out < half + 5.0)]))
        edge.append(0.5 * (np.quantile(out[beyond & road & (out > 0)], 0.95)
                           + np.quantile(out[beyond & walk & (out > 0) & (out < half + 5.0)], 0.05)))
    return road_share, walk_share, edge


def _assert_one_street_with_curbs_at_plan(res):
    """No side road found, and a sidewalk behind a curb HALF from the sensor on both sides."""
    assert res.branches == ()
    for side in ("left", "right"):
        assert res.sides[side].sidewalk and abs(res.sides[side].curb_offset - HALF) < 0.2


def test_t_junction_side_road_is_road_between_two_sidewalks(scenes):
    cloud, _ = scenes["t"]
    res = _split(scenes["t"])
    assert len(res.branches) == 1 and _angle_gap(res.branches[0], np.pi / 2) < np.deg2rad(10)
    road_share, walk_share, edge = _side_road_seen(cloud.xyz, res.classification, np.pi / 2)
    assert road_share > 0.97
    assert min(walk_share) > 0.9
    assert np.allclose(edge, HALF, atol=0.3)
    # The main road's curb on the far side of the junction stays where the plan puts it.
    assert res.sides["right"].sidewalk and abs(res.sides["right"].curb_offset - HALF) < 0.2


def test_cross_junction_both_arms_of_the_side_road_are_road(scenes):
    cloud, _ = scenes["cross"]
    res = _split(scenes["cross"])
    axis = np.arctan2(res.axis_direction[1], res.axis_direction[0])
    assert min(_angle_gap(axis, 0.0), _angle_gap(axis, np.pi)) < np.deg2rad(10)
    for angle in (np.pi / 2, -np.pi / 2):
        assert min(_angle_gap(b, angle) for b in res.branches) < np.deg2rad(10)
        road_share, walk_share, edge = _side_road_seen(cloud.xyz, res.classification, angle)
        assert road_share > 0.97
        assert min(walk_share) > 0.9
        assert np.allclose(edge, HALF, atol=0.3)


def test_a_driveway_does_not_become_a_side_road(scenes):
    cloud, truth = scenes["driveway"]
    res = _split(scenes["driveway"])
    _assert_one_street_with_curbs_at_plan(res)
    # The yard behind the driveway is not taken for road, and past the driveway's segments the
    # sidewalk is sidewalk again (the driveway itself comes out other ground, not road).
    behind = (cloud.x > 5.0) & (cloud.x < 11.0) & (cloud.y > HALF + 8.5) & (cloud.y < HALF + 14.0)
    beside = (cloud.x > 14.0) & (cloud.x < 30.0) & (cloud.y > HALF + 0.5) & (cloud.y < HALF + 5.0)
    assert np.mean(res.classification[behind] == classes.ROAD) < 0.05
    assert np.mean(res.classification[beside] == classes.SIDEWALK) > 0.9


def test_a_curve_is_followed_without_a_side_road(scenes):
    cloud, truth = scenes["curve"]
    res = _split(scenes["curve"])
    _assert_one_street_with_curbs_at_plan(res)
    # Within 20 m of the sensor the curving road is road.
    near = np.hypot(cloud.x, cloud.y) < 20.0
    assert np.mean(res.classification[near & (truth == classes.ROAD)] == classes.ROAD) > 0.95


def test_side_road_is_found_where_intensity_falls_with_range(scenes):
    # Returns fall with range, so asphalt near the sensor is several times brighter than asphalt far
    # out; the side road must still be found and labelled road.
    cloud, _ = scenes["t"]
    lit = Cloud(cloud.xyz, intensity=(4000.0 / np.maximum(np.hypot(cloud.x, cloud.y), 1.0)).astype(np.uint16))
    res = split_frame(lit, np.ones(len(lit), bool), branch=SEARCH)
    assert any(_angle_gap(b, np.pi / 2) < np.deg2rad(10) for b in res.branches)
    road_share, walk_share, _ = _side_road_seen(lit.xyz, res.classification, np.pi / 2)
    assert road_share > 0.9 and min(walk_share) > 0.85


@pytest.mark.parametrize("seed", [1, 2])
def test_thinning_the_ground_keeps_the_side_road(scenes, seed):
    # 0.4 % of the ground removed at random (a ground filter's misses): the same side road, as road.
    cloud, _ = scenes["t"]
    thin = np.ones(len(cloud), bool)
    rng = np.random.default_rng(seed)
    thin[rng.choice(len(cloud), int(0.004 * len(cloud)), replace=False)] = False
    res = split_frame(cloud, thin, branch=SEARCH)
    assert len(res.branches) == 1 and _angle_gap(res.branches[0], np.pi / 2) < np.deg2rad(10)
    road_share, walk_share, _ = _side_road_seen(cloud.xyz[thin], res.classification[thin], np.pi / 2)
    assert road_share > 0.97 and min(walk_share) > 0.9


def test_cli_labels_the_side_road_of_a_t_junction(scenes, tmp_path):
    cloud, _ = scenes["t"]
    frame = Cloud(cloud.xyz, classification=np.full(len(cloud), classes.GROUND, np.uint8))
    curbside.write(frame, tmp_path / "t.laz")
    assert main(["roads", str(tmp_path / "t.laz"), str(tmp_path / "out.laz"), "--ground", "column", "-q"]) == 0
    out = curbside.read(tmp_path / "out.laz")
    road_share, walk_share, edge = _side_road_seen(out.xyz, np.asarray(out["classification"]), np.pi / 2)
    assert road_share > 0.97 and min(walk_share) > 0.9
    assert np.allclose(edge, HALF, atol=0.3)
