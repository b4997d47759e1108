"""``--method auto`` on an airborne tile: the airborne SMRF labels terrain under buildings and
trees as ground, and low outliers (multipath points below the terrain) as not ground."""
from __future__ import annotations

import numpy as np
import pytest

from curbside.cli.demo_ground import synthetic_terrain
from curbside.datakind import AIRBORNE_TILE, describe
from curbside.ground import choose_method, classify_ground

# a UTM-like corner: an airborne tile has no sensor at (0, 0, 0)
CORNER = np.array([497000.0, 5421000.0, 300.0])


def _terrain_height(x, y):
    return 2.0 * np.sin(x / 15.0) + 1.5 * np.cos(y / 11.0) + 0.03 * x  # synthetic_terrain's surface


def _tile_with_low_outliers(seed=4, outliers=25):
    xyz, truth = synthetic_terrain(seed, size=80.0, density=1.0)  # ISPRS-like density
    rng = np.random.default_rng(seed)
    pick = rng.choice(np.flatnonzero(truth), outliers, replace=False)
    xyz[pick, 2] = _terrain_height(xyz[pick, 0], xyz[pick, 1]) - rng.uniform(3.0, 8.0, outliers)
    low = np.zeros(len(xyz), dtype=bool)
    low[pick] = True
    truth = truth & ~low
    return xyz + CORNER, truth, low


def test_auto_method_on_an_airborne_tile_labels_terrain_and_rejects_buildings_trees_and_low_outliers():
    xyz, truth, low = _tile_with_low_outliers()
    kind = describe(xyz)
    assert kind.kind == AIRBORNE_TILE, kind.summary()
    method, params, why = choose_method(kind)
    assert method == "smrf" and "airborne" in why
    result = classify_ground(xyz, method, params)
    assert 100.0 * np.mean(result.mask != truth) < 1.0  # measured 0.0 %; 21 % without the low-outlier test
    assert result.mask[truth].mean() > 0.97  # type I
    assert result.mask[~truth & ~low].mean() < 0.05  # type II: roofs and crowns
    assert not result.mask[low].any()  # nothing below the terrain is ground
    local = xyz - CORNER
    roof = ~truth & ~low & (local[:, 2] - _terrain_height(local[:, 0], local[:, 1]) > 3.0)
    assert not result.mask[roof].any()
    # under the building at (15, 15) the DTM follows the terrain, not the outliers or the roof
    x, y = 15.0, 15.0
    assert result.surface.sample(x + CORNER[0], y + CORNER[1]) - CORNER[2] == pytest.approx(
        _terrain_height(x, y), abs=0.6)
