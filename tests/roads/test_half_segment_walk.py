"""A 4 m cell holding the paving in one half and a lower parking bay in the other (along the road) is
rough as a whole; scanned again in half-segments, the paving's half is sidewalk (SemanticKITTI 00/0,
the corner beyond the parked cars)."""
from __future__ import annotations

import numpy as np
import pytest

from curbside import Cloud, classes
from curbside.roads import SplitParams, split_frame
from curbside.roads import split as split_module

from tests.spying import record_returns

from .synthetic import vlp16_frame

BAY = (4.0, 6.0)  # along the road: the second half of the segment [2, 6) m
BAY_FROM = 4.0  # lateral start of the bay, m (the paving runs on from the kerb at 3 m to 4 m)


def _street(seed=0, bay=True):
    """Dense ground: road to 3 m on the left, a 0.12 m kerb, paving rising 2 % to 8 m; over BAY and
    beyond BAY_FROM a parking bay 0.08 m lower than the paving, where a third of the ground mask's
    points are a parked car's sills and wheels (up to 0.4 m above the bay). Road to 8 m on the right."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.arange(-20.0, 20.0, 0.1), np.arange(-8.0, 8.0, 0.1), indexing="ij")
    x = x.ravel() + rng.uniform(-0.04, 0.04, x.size)
    y = y.ravel() + rng.uniform(-0.04, 0.04, y.size)
    keep = np.hypot(x, y) > 2.5  # the sensor's blind circle
    x, y = x[keep], y[keep]
    z = np.where(y >= 3.0, 0.12 + 0.02 * (y - 3.0), 0.0)
    truth = np.where(y >= 3.0, classes.SIDEWALK, classes.ROAD)
    in_bay = bay & (x >= BAY[0]) & (x < BAY[1]) & (y >= BAY_FROM)
    car = in_bay & (rng.random(x.size) < 0.33)
    z = np.where(in_bay, z - 0.08, z) + np.where(car, rng.uniform(0.05, 0.4, x.size), 0.0)
    truth = np.where(in_bay, classes.GROUND, truth)
    xyz = np.column_stack([x, y, z - 1.8 + rng.normal(0, 0.004, x.size)])
    return Cloud(xyz), truth, in_bay


def test_paving_half_of_a_cell_shared_with_a_parking_bay_is_sidewalk(monkeypatch):
    cloud, truth, in_bay = _street()
    ground = np.ones(len(cloud), bool)
    x, y = cloud.xyz[:, 0], cloud.xyz[:, 1]
    paving_half = (x >= 2.2) & (x < 3.8) & (y > BAY_FROM + 0.3) & (y < 7.7)
    out = split_frame(cloud, ground, SplitParams(), axis=np.array([1.0, 0.0])).classification
    assert (out[paving_half] == classes.SIDEWALK).mean() > 0.95
    assert (out[in_bay] == classes.SIDEWALK).mean() < 0.05  # the bay itself is not taken
    # Without the half-segment scan the whole shared cell row behind the kerb strips is other ground.
    monkeypatch.setattr(split_module, "half_segment_walk", lambda *a, **k: None)
    before = split_frame(cloud, ground, SplitParams(), axis=np.array([1.0, 0.0])).classification
    assert (before[paving_half] == classes.SIDEWALK).mean() < 0.5


def test_half_segment_walk_leaves_rough_terrain_alone(monkeypatch):
    calls = record_returns(monkeypatch, split_module, "half_segment_walk")
    for seed in range(10, 14):
        cloud, truth, ground = vlp16_frame(seed=seed, left=3.0, right=None, n_azimuth=900)
        split_frame(cloud, ground, SplitParams(), axis=np.array([1.0, 0.0]))
    assert calls and all(c is None for c in calls)
