"""A kerb rising from a crowned road's gutter (SemanticKITTI 00/000000, beside the sensor at a
junction corner), on a measured profile and on synthetic geometry.

The road's level is extrapolated outward from strips that read as level; a crown that steepens to
the gutter and a kerb that curves through a 4 m cell (its rise spread over several strips) leave
the foot of the face reading as road, so the step used to be found part-way up the face, too far
out and too low. The scan now walks back down the rise to the gutter.
"""
from __future__ import annotations

import numpy as np
import pytest

from curbside import Cloud
from curbside.roads.params import SplitParams
from curbside.roads.split import split_frame

from .synthetic import jittered_grid, scan_row

WIDTH = 0.25


def _scan(levels_cm, n_strips=40):
    K = n_strips
    level = np.full(K, np.nan)
    level[: len(levels_cm)] = np.asarray(levels_cm, float) / 100.0
    valid = np.isfinite(level)
    level = np.nan_to_num(level)
    centers = (np.arange(K) + 0.5) * WIDTH
    out = scan_row(level, centers, valid=valid, rough=np.full(K, 0.01))
    labels, curb_k, road_ref, walk_level = out[:4]
    return labels, curb_k, road_ref, walk_level, out[-1]


def test_kerb_beyond_a_falling_crown_is_found_at_its_foot():
    # Cell levels (cm, 0.25 m strips) measured on the right of SemanticKITTI 00/000000 at s -6..-2 m:
    # the road falls 9 cm from its crown to the gutter at 3.1 m, the kerb face rises over 1 m.
    levels = [1.9, 1.6, 1.3, 1.2, 1.2, 1.5, -1.2, -2.9, -4.0, -4.9, -5.6, -6.9, -7.7, -5.0, -2.5, 1.2, 2.7, 3.6, 4.5,
              5.8, 5.9, 6.4, 6.8, 7.1, 7.6, 9.3, 10.0]
    labels, curb_k, road_ref, walk_level, face_k = _scan(levels)
    assert curb_k > 13  # where the raised level is first confirmed
    assert face_k == 13  # the face starts just outside the gutter strip (3.0-3.25 m)
    assert road_ref == pytest.approx(-0.077, abs=0.005)  # the gutter's level, not the crown's
    assert walk_level - road_ref > 0.09  # the kerb's upstand is measured from the gutter
    assert (labels[:13] == 1).all() and (labels[13:curb_k + 1] == 2).all()


def test_sharp_kerb_on_a_level_road_is_unchanged():
    levels = [0.3, -0.2, 0.1, 0.0, -0.3, 0.2, 0.0, -0.1, 0.2, 0.1, 0.0, -0.2, 12.0, 12.1, 11.8, 12.2, 12.0]
    labels, curb_k, road_ref, walk_level, face_k = _scan(levels)
    assert curb_k == face_k == 12
    assert road_ref == pytest.approx(0.0, abs=0.01)
    assert walk_level == pytest.approx(0.12, abs=0.005)


def test_ramp_up_a_road_is_not_a_kerb_walked_back():
    # A road rising steadily (a driveway's apron, 2 % then 12 %): only the strips that rise sharply
    # form the face; the gutter is not searched further than the rise.
    levels = [0.0] * 10 + [1.0, 2.5, 4.0, 10.0, 16.0, 16.2, 16.1, 15.9, 16.0]
    labels, curb_k, road_ref, walk_level, face_k = _scan(levels)
    assert curb_k >= 0
    assert 10 <= face_k <= curb_k
    assert road_ref == pytest.approx(0.0, abs=0.015)


def _grid(x0=-30.0, x1=30.0, y0=-10.0, y1=10.0, step=0.12, seed=0):
    return jittered_grid(x0, x1, y0, y1, step, seed)


def test_crowned_road_with_channels_finds_both_kerbs():
    # Crossfall 2 % from the crown at the sensor, a 0.5 m channel falling 3 cm more, then a splayed
    # kerb rising 8 cm over 0.75 m to a flat sidewalk; kerb centres at 3.5 m left and 3.0 m right.
    x, y, rng = _grid()
    z = np.zeros(x.size)
    for sign, curb in ((1, 3.5), (-1, 3.0)):
        a = sign * y
        foot = curb - 0.375
        road = -0.02 * np.clip(a, 0, None) - np.clip((a - (foot - 0.5)) / 0.5, 0, 1) * 0.03
        gutter = -0.02 * foot - 0.03
        z = np.where(a > 0, np.where(a >= foot, gutter + np.clip((a - foot) / 0.75, 0, 1) * 0.08, road), z)
    z = z + rng.normal(0, 0.005, x.size)
    res = split_frame(Cloud(np.column_stack([x, y, z])), np.ones(x.size, bool), SplitParams(), axis=np.array([1.0, 0.0]))
    for side, centre in (("left", 3.5), ("right", 3.0)):
        r = res.sides[side]
        assert r.sidewalk, side
        # Between the foot of the face and its middle.
        assert centre - 0.4 < r.curb_offset < centre + 0.1, side
        assert r.curb_height == pytest.approx(0.08, abs=0.015), side
