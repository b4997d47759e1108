"""Why a lateral profile's road ended: the difference between "no sidewalk" and "not seen"."""
from __future__ import annotations

import numpy as np

from curbside.roads.strips import RoadEnd

from .synthetic import scan_row

K = 40
W = 0.25
CENTERS = (np.arange(K) + 0.5) * W


def _scan(level, rough=None, valid=None, bright=None, vegetation=None):
    level = np.asarray(level, float)
    vegetation = np.zeros(K, bool) if vegetation is None else np.asarray(vegetation, bool)
    rough = np.zeros(K) if rough is None else np.asarray(rough, float)
    valid = np.ones(K, bool) if valid is None else np.asarray(valid, bool)
    bright = np.zeros(K, bool) if bright is None else np.asarray(bright, bool)
    out = scan_row(level, CENTERS, valid=valid, rough=rough, bright=bright, vegetation=vegetation)
    return out[:-1]  # all but face_k


def test_road_ending_at_a_car_is_an_obstacle():
    level = np.zeros(K)
    level[16:24] = 0.9  # a car's flank 4-6 m out
    labels, curb_k, *_rest = _scan(level)
    end_kind, road_end = _rest[4], _rest[5]
    assert curb_k == -1
    assert end_kind == RoadEnd.OBSTACLE
    assert abs(road_end - 4.0) < 1e-9


def test_road_ending_at_rough_terrain_is_terrain():
    rough = np.zeros(K)
    rough[20:] = 0.08
    *_head, end_kind, road_end, by_step = _scan(np.zeros(K), rough=rough)
    assert end_kind == RoadEnd.TERRAIN
    assert abs(road_end - 5.0) < 1e-9
    assert not by_step


def test_road_running_out_of_data_did_not_end():
    valid = np.zeros(K, bool)
    valid[:18] = True
    *_head, end_kind, road_end, _by_step = _scan(np.zeros(K), valid=valid)
    assert end_kind == RoadEnd.NONE
    assert abs(road_end - 4.5) < 1e-9


def test_a_kerb_step_is_found_by_its_step():
    level = np.zeros(K)
    level[12:] = 0.12
    labels, curb_k, *_rest = _scan(level)
    assert curb_k == 12
    assert _rest[-1]  # by_step
    assert (labels[12:] == 2).all() and (labels[:12] == 1).all()
    assert abs(_rest[-2] - 3.0) < 1e-9  # the road ran to the kerb


def test_intensity_per_asphalt_removes_the_range_fall_off():
    from curbside.roads.materials import intensity_per_asphalt

    rng = np.random.default_rng(0)
    r = rng.uniform(3.0, 30.0, 4000)
    fall = 1.0 / (1.0 + 0.1 * r)  # the sensor's fall-off with range and incidence
    road = np.arange(r.size) % 2 == 0
    material = np.where(road, 0.1, 0.3)  # asphalt, concrete three times brighter
    out = intensity_per_asphalt(material * fall, r, road)
    assert np.allclose(np.median(out[road]), 1.0, atol=0.03)
    assert np.allclose(out[~road], 3.0, rtol=0.1)
    # Too little road to draw the curve: unchanged.
    few = np.zeros(r.size, bool)
    few[:10] = True
    assert np.array_equal(intensity_per_asphalt(material * fall, r, few), material * fall)


def test_level_ground_beyond_a_rough_patch_is_road_again_unless_vegetation():
    rough = np.zeros(K)
    rough[12:16] = 0.08  # a rough strip (a drain, a kerb corner) 3-4 m out
    labels, *_ = _scan(np.zeros(K), rough=rough)
    assert (labels[16:] == 1).all()  # asphalt at road level behind it: the road goes on
    grass = np.zeros(K, bool)
    grass[16:] = True
    labels, *_ = _scan(np.zeros(K), rough=rough, bright=grass, vegetation=grass)
    assert (labels[16:] == 3).all()  # a grass verge at road level is other ground


def test_a_run_as_bright_as_grass_kerb_strip_too_is_a_verge():
    from curbside.roads.strips import end_walks_at_grass

    labels = np.zeros((2, 1, K), np.int8)
    labels[..., :10] = 1
    labels[..., 10:20] = 2
    valid = np.ones((2, 1, K), bool)
    grass = np.zeros((2, 1, K), bool)
    grass[0, 0, 10:20] = True  # left: kerb strip and everything behind it grass-bright
    grass[1, 0, 14:20] = True  # right: paving 10-13, then grass
    curb_k = np.full((2, 1), 10)
    out, curb = end_walks_at_grass(labels, grass, valid, curb_k)
    assert (out[0, 0, 10:20] == 3).all() and curb[0, 0] == -1
    assert (out[1, 0, 10:14] == 2).all() and (out[1, 0, 14:20] == 3).all() and curb[1, 0] == 10


def test_a_sidewalk_as_dark_as_the_asphalt_is_road():
    from curbside.roads.strips import dark_walks_to_road

    labels = np.zeros((2, 1, K), np.int8)
    labels[..., :8] = 1
    labels[..., 8:20] = 2
    intensity = np.full((2, 1, K), 1.0)  # per asphalt: the road is 1
    intensity[1, 0, 8:20] = 2.8  # right: real paving
    out, curb = dark_walks_to_road(labels, np.ones((2, 1, K), bool), intensity, np.full((2, 1), 8), 2.0)
    assert (out[0, 0, 8:20] == 1).all() and curb[0, 0] == -1  # left: asphalt raised only by the fit
    assert (out[1, 0, 8:20] == 2).all() and curb[1, 0] == 8
