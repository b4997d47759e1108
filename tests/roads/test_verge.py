"""A grass verge rising from the road edge: "no sidewalk" (seen), not "unknown"."""
from __future__ import annotations

import numpy as np

from curbside import classes
from curbside.cloud import Cloud
from curbside.roads.split import split_frame

from .synthetic import jittered_grid


def _verge_street(seed=0):
    """Left: road to 3 m, a 12 cm kerb, paving to 6 m. Right: road to 2.5 m, then turf rising 15 cm
    over 1.5 m and flat beyond. Intensity: asphalt 20, paving 60, grass 100 (near-infrared order)."""
    x, y, rng = jittered_grid(-15.0, 15.0, -8.0, 6.0, 0.1, seed)
    z = np.zeros_like(x)
    truth = np.full(x.size, classes.ROAD, np.uint8)
    walk = y >= 3.0
    z[walk] = 0.12
    truth[walk] = classes.SIDEWALK
    verge = y <= -2.5
    z[verge] = 0.15 * np.clip((-y[verge] - 2.5) / 1.5, 0.0, 1.0)
    truth[verge] = classes.GROUND
    z += rng.normal(0.0, 0.005, z.size)
    inten = np.where(walk, 60.0, np.where(verge, 100.0, 20.0)) * rng.uniform(0.95, 1.05, x.size)
    xyz = np.column_stack([x, y, z - 1.8])
    return Cloud(xyz, intensity=np.round(inten).astype(np.uint16)), truth


def test_a_grass_verge_is_seen_as_no_sidewalk():
    cloud, truth = _verge_street()
    res = split_frame(cloud, np.ones(len(cloud), bool), axis=np.array([1.0, 0.0]))
    near = np.abs(res.segment_centers) < 12.0
    # The verge looks like a ramp up to a sidewalk, but it is as bright as grass: the segments saw
    # the road end at terrain and say "no sidewalk" (observed, absent); unknown would let a single
    # stray frame decide the whole stretch in the ride's fusion.
    assert res.segment_observed["right"][near].all()
    assert (res.segment_present["right"][near] == 0).all()
    assert not res.sides["right"].sidewalk
    assert res.sides["left"].sidewalk and abs(res.sides["left"].curb_offset - 3.0) < 0.1
    grass = truth == classes.GROUND
    assert np.mean(res.classification[grass] == classes.SIDEWALK) < 0.02
