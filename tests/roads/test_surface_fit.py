"""The road reference beyond a crown: a rider in one lane sees the far lane fall the other way.

The surface fit's lateral term comes from the ground within ``seed_band`` of the axis, which is the
rider's own lane; past the crown the far lane falls at twice the crossfall relative to that plane
(here 2.5 % each way: 5 % per metre), and the strip scan, which follows at most ``max_cross_slope`` and lags at
the crown's fold, used to end the road there as a drop and never reach the far kerb. Each side's
cross-fall beyond the crown is now taken out of the heights (``crown_fall``).
"""
from __future__ import annotations

import numpy as np
import pytest

from curbside import Cloud, classes
from curbside.roads.params import SplitParams
from curbside.roads.split import split_frame
from curbside.roads.surface import crown_fall

from .synthetic import jittered_grid

CROWN, LEFT_KERB, RIGHT_KERB, KERB = 1.8, 7.0, -1.7, 0.10


def _crowned_street(seed=0, crossfall=0.025, roll=0.02):
    x, y, rng = jittered_grid(-30.0, 30.0, -6.0, 11.0, 0.12, seed)
    lat = np.clip(y, RIGHT_KERB, LEFT_KERB)
    z = -crossfall * np.abs(lat - CROWN) + roll * y  # the sensor rolls: its plane tilts across the road
    walk = (y > LEFT_KERB) | (y < RIGHT_KERB)
    z = np.where(walk, z + KERB + 0.015 * np.abs(y - lat), z)
    z = z + rng.normal(0, 0.005, x.size)
    truth = np.where(walk, classes.SIDEWALK, classes.ROAD)
    return Cloud(np.column_stack([x, y, z])), truth


def test_far_kerb_beyond_the_crown_is_found():
    cloud, truth = _crowned_street()
    res = split_frame(cloud, np.ones(len(cloud), bool), SplitParams(), axis=np.array([1.0, 0.0]))
    left = res.sides["left"]
    assert left.sidewalk
    assert left.curb_offset == pytest.approx(LEFT_KERB, abs=0.3)
    assert left.curb_height == pytest.approx(KERB, abs=0.03)
    y = cloud.xyz[:, 1]
    near = np.abs(cloud.xyz[:, 0]) < 15.0
    far_road = near & (y > CROWN + 0.5) & (y < LEFT_KERB - 0.3)
    far_walk = near & (y > LEFT_KERB + 0.3) & (y < LEFT_KERB + 3.5)
    assert np.mean(res.classification[far_road] == classes.ROAD) > 0.95
    assert np.mean(res.classification[far_walk] == classes.SIDEWALK) > 0.9
    # the near side, the rider's own lane, is unchanged
    assert res.sides["right"].sidewalk
    assert res.sides["right"].curb_offset == pytest.approx(-RIGHT_KERB, abs=0.3)


CENTERS = (np.arange(40) + 0.5) * 0.25


def _profile(levels_cm):
    level = np.zeros(40)
    level[: len(levels_cm)] = np.asarray(levels_cm, float) / 100.0
    valid = np.zeros(40, bool)
    valid[: len(levels_cm)] = True
    return level, valid


def test_crown_fall_stops_at_the_kerb_and_ignores_one_odd_strip():
    # level to 2 m, then falling 4 cm/m (one strip 2 cm low: a lane line), a 12 cm kerb at 6 m
    road = [0.0] * 8 + [-4.0 * (c - 2.0) for c in CENTERS[8:24]]
    road[12] -= 2.0
    walk = [road[-1] + 12.0] * 8
    level, valid = _profile(road + walk)
    d0, d1, slope = crown_fall(level, valid, CENTERS, 1.5, 0.05, 0.06, 4)
    assert d0 == pytest.approx(2.0, abs=0.3)
    assert d1 == pytest.approx(6.0)  # the outer edge of the last road strip
    assert slope == pytest.approx(-0.04, abs=0.005)


def test_crown_fall_is_none_on_a_level_road_and_on_a_steep_bank():
    level, valid = _profile([0.3, -0.2, 0.1, 0.0, -0.3, 0.2] * 4 + [12.0] * 6)
    assert crown_fall(level, valid, CENTERS, 1.5, 0.05, 0.06, 4) is None
    # falling 15 cm/m beyond 2 m: not a road's crossfall (an embankment), left to the scan
    level, valid = _profile([0.0] * 8 + [-15.0 * (c - 2.0) for c in CENTERS[8:30]])
    assert crown_fall(level, valid, CENTERS, 1.5, 0.05, 0.06, 4) is None
