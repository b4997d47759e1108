"""A sidewalk's paving runs on behind what stands on it (a parked car, a hedge): its points are sidewalk."""
from __future__ import annotations

import numpy as np

from curbside import classes
from curbside.cloud import Cloud
from curbside.roads import strips
from curbside.roads.params import BranchParams, SplitParams
from curbside.roads.split import centers_of, split_frame
from curbside.roads.strips import StripLabel

from .synthetic import SCAN, label_points_of

_ROAD, _WALK, _OTHER = StripLabel.ROAD, StripLabel.WALK, StripLabel.OTHER

K = 40
W = 0.25
P = SplitParams()
CENTERS = centers_of(K, W)


def _profile(slope=0.04):
    """One side, one segment: road to 2 m, a 0.12 m kerb, paving rising ``slope`` per metre to 5 m,
    a car over 5-6.5 m (rough, raised cells), then the same paving again to 8 m, then a drop."""
    labels = np.zeros((1, 1, K), np.int8)
    labels[0, 0, :8] = _ROAD
    labels[0, 0, 8:20] = _WALK
    labels[0, 0, 20:] = _OTHER
    level = np.zeros((1, 1, K))
    level[0, 0, 8:] = 0.12 + slope * (CENTERS[8:] - 2.0)
    rough = np.full((1, 1, K), 0.005)
    rough[0, 0, 20:26] = 0.15
    level[0, 0, 20:26] += 0.2
    level[0, 0, 32:] -= 0.3  # the ground falls away behind the sidewalk
    valid = np.ones((1, 1, K), bool)
    inten = np.ones((1, 1, K))
    return labels, valid, level, rough, inten


def _cells(level, rough, lawn=()):
    """Ten heights a cell, sorted (``starts``, ``sorted_h``): a smooth cell's at its level; a rough
    one's half on the paving below it and half 0.3 m higher (a car's sills and wheels over the
    paving), or, in ``lawn``, scattered both ways about its level (rough ground)."""
    heights = []
    for k in range(K):
        lv, r = level[0, 0, k], rough[0, 0, k]
        if k in lawn:
            heights.append(lv + np.array([-2, -1.5, -1, -0.5, 0, 0, 0.5, 1, 1.5, 2]) * 0.04)
        elif r > P.roughness_threshold:
            heights.append(np.r_[np.full(5, lv - 0.2), np.full(5, lv + 0.1)])
        else:
            heights.append(np.full(10, lv))
    return np.arange(K + 1) * 10, np.sort(np.concatenate(heights).reshape(K, 10), axis=1).reshape(-1)


def _band(labels, valid, level, rough, inten, material_change=P.material_change, lawn=()):
    starts, sorted_h = _cells(level, rough, lawn)
    settings = SCAN._replace(min_step=P.min_step, rough_thr=P.roughness_threshold, max_slope=P.max_cross_slope,
                             window=8, max_gap=4, material_change=material_change, persist=P.persist_strips)
    return strips.walk_behind_obstacles(labels, valid, level, rough, inten, starts, sorted_h, CENTERS, settings)[0, 0]


def test_the_band_runs_from_the_sidewalk_past_the_obstacle_to_where_the_paving_ends():
    lo, hi, lvl, slope = _band(*_profile())
    assert lo == 5.0 and hi == 8.0  # strips 20-31: the car, then paving; strip 32 drops
    assert abs(slope - 0.04) < 1e-9
    assert abs(lvl - (0.12 + 0.04 * 3.0)) < 1e-9  # the paving's level at 5 m


def test_no_band_where_nothing_interrupted_the_sidewalk():
    labels, valid, level, rough, inten = _profile()
    rough[0, 0, 20:26] = 0.005
    level[0, 0, 20:32] -= 0.3  # the sidewalk ends at a drop right behind it
    assert np.isnan(_band(labels, valid, level, rough, inten)).all()


def test_no_band_into_rough_ground_at_the_paving_s_height():
    # A lawn or gravel behind the sidewalk: rough, but as much of it below the paving's level as
    # above; nothing stands on paving there.
    labels, valid, level, rough, inten = _profile()
    level[0, 0, 20:26] -= 0.2
    assert np.isnan(_band(labels, valid, level, rough, inten, lawn=range(20, 26))).all()


def test_no_band_behind_a_run_too_short_to_be_a_surface():
    labels, valid, level, rough, inten = _profile()
    labels[0, 0, 8:18] = _ROAD  # only two sidewalk strips (a kerb's face)
    assert np.isnan(_band(labels, valid, level, rough, inten)).all()


def test_the_band_stops_at_another_material_behind_the_obstacle():
    labels, valid, level, rough, inten = _profile()
    inten[0, 0, 26:] = 2.0  # grass at the paving's level behind the car
    lo, hi, _, _ = _band(labels, valid, level, rough, inten)
    assert hi == 6.5  # the car's strips only
    lo, hi, _, _ = _band(labels, valid, level, rough, inten, material_change=0.0)
    assert hi == 8.0  # intensity not used: the level decides


def test_points_on_the_extrapolated_paving_are_sidewalk_those_above_it_are_not():
    labels, valid, level, rough, inten = _profile()
    band = _band(labels, valid, level, rough, inten)[None, None]
    behind = np.full((2, 1, 4), np.nan)
    behind[0, 0] = band
    labels2 = np.zeros((2, 1, K), np.int8)
    labels2[0] = labels[0]
    curb = np.full((2, 1), 2.0)
    present = np.zeros((2, 1), bool)
    present[0] = True
    road_ref = np.zeros((2, 1))
    walk_level = np.full((2, 1), 0.12)
    d = np.array([5.5, 6.0, 7.0, 7.5, 5.8, 6.2, 9.0])
    paving = 0.12 + 0.04 * (d - 2.0)
    h = paving + np.array([0.0, 0.01, -0.01, 0.0, 0.35, 0.06, 0.0])  # a car's sill, a wheel's side
    h[-1] -= 0.3  # beyond the band: fallen away
    def label(behind_arg):
        return label_points_of(d, h, labels2, curb, present, road_ref, walk_level, p=P, behind=behind_arg)

    out = label(behind)
    assert (out[:4] == classes.SIDEWALK).all()
    # The sill and the wheel stand above the paving (and, measured from the road, above a kerb).
    assert out[4] == classes.UNCLASSIFIED and out[5] == classes.UNCLASSIFIED and out[6] == classes.GROUND
    # Without the band (the old rule), the paving behind the car was other ground or, as high above
    # the road as this, an obstacle.
    assert not (label(None)[:4] == classes.SIDEWALK).any()


def _street_with_a_car_on_the_sidewalk(seed=0):
    """Ground points of a straight street (x along it, sensor at 1.7 m): road to |y| = 3 m, a 0.12 m
    kerb, on the left paving rising 4 % to a wall at 9 m; a car parked on it over 5 < y < 6.5,
    -4 < x < 4 whose low points (sills, wheels) the ground filter kept, on the right a sidewalk of
    its own."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-20, 20, 60000)
    y = rng.uniform(-8, 9, x.size)
    z = np.where(np.abs(y) < 3.0, 0.0, 0.12 + np.where(y > 0, 0.04 * (np.abs(y) - 3.0), 0.0))
    car = (y > 5.0) & (y < 6.5) & (np.abs(x) < 4.0)
    lift = car & (rng.random(x.size) < 0.45)
    z = z + np.where(lift, rng.uniform(0.15, 0.45, x.size), 0.0) + rng.normal(0, 0.005, x.size)
    xyz = np.column_stack([x, y, z - 1.7])
    return Cloud(xyz), car & ~lift, (y > 6.5) & (y < 9.0) & (np.abs(x) < 4.0)


def test_a_split_keeps_the_paving_under_and_behind_a_parked_car():
    cloud, under, behind = _street_with_a_car_on_the_sidewalk()
    res = split_frame(cloud, np.ones(len(cloud), bool), SplitParams(), branch=BranchParams(branch_step_deg=0.0))
    cls = res.classification
    assert (cls[under] == classes.SIDEWALK).mean() > 0.9
    assert (cls[behind] == classes.SIDEWALK).mean() > 0.9
    # The road stays road.
    y = cloud.xyz[:, 1]
    assert (cls[np.abs(y) < 2.5] == classes.ROAD).mean() > 0.98


def test_the_curb_line_is_read_between_segment_centres_along_an_oblique_kerb():
    # Two sides of three segments; on the left the kerb drifts out 0.3 m a segment, then a mouth.
    curb = np.array([2.0, 2.3, 3.5, 2.0, 2.0, np.nan])
    present = np.array([True, True, True, True, True, False])
    tol = 0.4
    assert strips.curb_at(curb, present, 0, 3, 0.0, tol) == 2.0
    assert abs(strips.curb_at(curb, present, 0, 3, 0.25, tol) - 2.075) < 1e-12
    assert abs(strips.curb_at(curb, present, 1, 3, -0.5, tol) - 2.15) < 1e-12
    # A step wider than the tolerance is a change of the edge: each segment keeps its own.
    assert strips.curb_at(curb, present, 1, 3, 0.4, tol) == 2.3
    assert strips.curb_at(curb, present, 2, 3, -0.4, tol) == 3.5
    # Never across to the other side's segments, nor to a neighbour without a curb.
    assert strips.curb_at(curb, present, 2, 3, 0.4, tol) == 3.5
    assert strips.curb_at(curb, present, 3, 3, -0.4, tol) == 2.0
    assert strips.curb_at(curb, present, 4, 3, 0.4, tol) == 2.0


def test_an_oblique_kerb_splits_its_segment_where_the_kerb_is():
    # One segment on the left whose kerb is at 2.0 m; its neighbour ahead has it at 2.3 m. A road point
    # at 2.1 m near that neighbour is inside the kerb there; at its own segment's centre, outside it.
    labels = np.zeros((2, 2, K), np.int8)
    labels[0, :, :8] = _ROAD
    labels[0, :, 8:] = _WALK
    labels[0, :, 8] = _ROAD  # the strip holding the kerb (2.0-2.25 m) is mostly road
    curb = np.array([[2.0, 2.3], [np.nan, np.nan]])
    present = np.array([[True, True], [False, False]])
    road_ref = np.zeros((2, 2))
    walk_level = np.full((2, 2), 0.12)
    d = np.array([2.1, 2.1])
    h = np.array([0.0, 0.0])
    s = np.array([-50.0 + 2.0, -50.0 + 3.8])  # segment 0's centre, and near its end toward segment 1
    seg = np.zeros(2, np.int64)
    frac = (s + P.max_along) / P.segment_length - seg - 0.5
    out = label_points_of(d, h, labels, curb, present, road_ref, walk_level, seg=seg, frac=frac, p=P)
    assert out[0] != classes.ROAD and out[1] == classes.ROAD
