"""The free-space fit of refined car boxes (detection.learned.free_space)."""
from __future__ import annotations

import numpy as np
import pytest

from curbside.detection.learned.free_space import fit_cars, offset_costs
from curbside.detection.refine_params import RefineInferenceParams

GROUND = -50.0


def _scene(yaw: float):
    """A 4 x 2 m car centred at (10, 5) with heading ``yaw``: one scan line of roof hits along its length at
    v = +0.6 m, and ground hits on a 0.2 m grid everywhere its footprint is not. Returns (points, ground, truth)."""
    truth = np.array([10.0, 5.0, GROUND + 0.75, 4.0, 2.0, 1.5, yaw])
    c, s = np.cos(yaw), np.sin(yaw)
    g = np.arange(-4.0, 4.01, 0.2)
    u, v = [a.ravel() for a in np.meshgrid(g, g, indexing="ij")]
    off = (np.abs(u) > 2.0) | (np.abs(v) > 1.0)
    ground = np.column_stack([u[off], v[off], np.full(off.sum(), GROUND)])
    ru = np.arange(-1.9, 1.91, 0.2)
    roof = np.column_stack([ru, np.full(len(ru), 0.6), np.full(len(ru), GROUND + 1.5)])
    local = np.vstack([ground, roof])
    xy = truth[:2] + np.column_stack([local[:, 0] * c - local[:, 1] * s, local[:, 0] * s + local[:, 1] * c])
    points = np.column_stack([xy, local[:, 2], np.full(len(local), 0.5)])
    return points, np.full(len(points), GROUND), truth


def _ground_inside(points, box, inset):
    c, s = np.cos(box[6]), np.sin(box[6])
    d = points[:, :2] - box[:2]
    u, v = d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c
    low = points[:, 2] < GROUND + 0.3
    return int((low & (np.abs(u) <= box[3] / 2 - inset) & (np.abs(v) <= box[4] / 2 - inset)).sum())


@pytest.mark.parametrize("yaw", [0.0, 0.9])
def test_a_car_box_shifted_onto_the_ground_hits_moves_back_over_its_footprint(yaw):
    points, ground, truth = _scene(yaw)
    c, s = np.cos(yaw), np.sin(yaw)
    shifted = truth.copy()
    shifted[:2] += 0.6 * np.array([-s, c]) + 0.3 * np.array([c, s])  # 0.6 m across, 0.3 m along the heading
    assert _ground_inside(points, shifted, 0.1) > 0
    ped = np.array([12.0, 9.0, GROUND + 0.85, 0.45, 0.45, 1.7, 0.0])
    out = fit_cars(np.vstack([shifted, ped]), np.array([0, 1]), points, ground,
                   RefineInferenceParams(car_fit=1.0, car_fit_inset=0.1, car_fit_spread=0.1))
    # off the ground hits, to the free space's edge nearest the refined centre: across, the first ground row is
    # 1.2 m from the truth's axis (0.2 m grid), so within 0.3 m of it; along, the roof line (+-1.9 m) with the
    # 0.1 m margin leaves +-0.2 m
    assert _ground_inside(points, out[0], 0.1) == 0
    d = out[0, :2] - truth[:2]
    assert abs(d[0] * c + d[1] * s) <= 0.2 + 1e-9 and abs(-d[0] * s + d[1] * c) < 0.3
    np.testing.assert_array_equal(out[0, 2:], shifted[2:])  # size, height and heading kept
    np.testing.assert_array_equal(out[1], ped)               # a pedestrian is not moved


def test_a_car_box_that_costs_nothing_stays_near_and_reach_0_is_off():
    points, ground, truth = _scene(0.3)
    # among the cheapest already: it moves toward the middle of the cheap offsets around it, by millimetres here (the
    # grid's edges are not quite symmetric about it)
    np.testing.assert_allclose(fit_cars(truth[None], np.array([0]), points, ground, RefineInferenceParams())[0], truth, atol=0.01)
    moved = truth + np.array([0.0, 0.6, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(fit_cars(moved[None], np.array([0]), points, ground, RefineInferenceParams(car_fit=0.0))[0], moved)


def test_offset_costs_count_ground_inside_and_object_points_outside():
    # a 2 x 1 m footprint; one ground hit at u = 0.5 and one object point at u = -1.5
    offsets = np.array([-1.0, 0.0, 1.0])
    cost = offset_costs((np.array([0.5]), np.array([0.0])), (np.array([-1.5]), np.array([0.0])), (1.0, 0.5), offsets, 0.1, 0.1)
    # centred: the hit is inside (0.5 from the centre, 0.5 from the edge), the point 0.5 outside: 2
    # moved -1 along u: the hit is outside, the point inside: 0; moved +1: the hit inside, the point outside: 2
    np.testing.assert_array_equal(cost[:, 1], [0, 2, 2])
    # moved across by 1 m: both off the footprint's width: the hit costs nothing, the point one
    np.testing.assert_array_equal(cost[:, 0], [1, 1, 1])
    # with a 0.6 m margin the object point 0.5 m outside the centred footprint is no longer left out
    wide = offset_costs((np.array([0.5]), np.array([0.0])), (np.array([-1.5]), np.array([0.0])), (1.0, 0.5), offsets, 0.1, 0.6)
    np.testing.assert_array_equal(wide[:, 1], [0, 1, 2])


def test_a_fit_setting_out_of_range_is_refused_by_name():
    from curbside.errors import ParameterError

    with pytest.raises(ParameterError, match="car_fit_step"):
        RefineInferenceParams(car_fit_step=0.0)
