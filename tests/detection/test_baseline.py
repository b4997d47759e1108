"""The training-free baseline on synthetic frames with known boxes."""
from __future__ import annotations

import numpy as np
import pytest

from curbside.detection import get_detector
from curbside.detection.baseline import BaselineParams, fit_rectangle, ground_height, grow_to_prior
from curbside.detection.boxes import iou_3d
from curbside.errors import DataError, ParameterError

from .scenes import frame


def test_finds_the_car_and_the_pedestrian():
    points, truth, labels = frame(0)
    dets = get_detector("baseline").predict(points)
    assert sorted(dets.labels.tolist()) == ["Car", "Pedestrian"]
    car = dets.boxes[dets.labels == "Car"]
    ped = dets.boxes[dets.labels == "Pedestrian"]
    assert iou_3d(car, truth[:1])[0, 0] > 0.7
    assert iou_3d(ped, truth[1:])[0, 0] > 0.55
    assert np.all((dets.scores > 0) & (dets.scores <= 1))


def test_ground_follows_a_slope_under_a_car():
    rng = np.random.default_rng(1)
    xy = rng.uniform(-20, 20, (20000, 2))
    z = -50 + 0.04 * xy[:, 0]  # a 4 % grade
    roof = (np.abs(xy[:, 0]) < 2.2) & (np.abs(xy[:, 1]) < 0.9)
    z = np.where(roof, z + 1.5, z)
    error = np.abs(ground_height(np.column_stack([xy, z]), 1.0, 9) - (-50 + 0.04 * xy[:, 0]))
    inner = np.abs(xy).max(axis=1) < 15  # half a window from the edge of the data the opening is biased
    assert error[~roof & inner].max() < 0.05  # the lowest point of a 1 m cell on a 4 % grade: <= 4 cm low
    assert error[roof].max() < 0.05


def test_rectangle_fit_recovers_heading_and_size():
    rng = np.random.default_rng(2)
    u = rng.uniform(-0.5, 0.5, (400, 2)) * (4.0, 1.6)
    yaw = 0.7
    xy = np.column_stack([3 + np.cos(yaw) * u[:, 0] - np.sin(yaw) * u[:, 1], 1 + np.sin(yaw) * u[:, 0] + np.cos(yaw) * u[:, 1]])
    cx, cy, length, width, fitted = fit_rectangle(xy, 180)
    assert (cx, cy) == pytest.approx((3, 1), abs=0.05)
    assert (length, width) == pytest.approx((4.0, 1.6), abs=0.08)
    assert np.cos(2 * (fitted - yaw)) > np.cos(2 * np.radians(1.5))


def test_empty_and_bad_frames_are_clear_errors():
    det = get_detector("baseline")
    with pytest.raises(DataError, match="empty frame"):
        det.predict(np.zeros((0, 4)))
    with pytest.raises(DataError, match="NaN"):
        det.predict(np.array([[np.nan, 0, 0, 0.5]]))
    assert len(det.predict(np.array([[0.0, 0.0, -50.0, 0.1]]))) == 0  # nothing there is not an error


def test_unknown_model_and_bad_parameters():
    with pytest.raises(ParameterError, match="unknown model name 'yolo'.*baseline, pvrcnn or pointrcnn"):
        get_detector("yolo")
    with pytest.raises(ParameterError, match="car_length"):
        BaselineParams(car_length=(5.0, 2.0))


def test_a_partial_car_grows_to_its_prior_away_from_the_sensor():
    # the half of a 4.4 x 1.8 roof nearer the sensor (origin) was hit: x in [10, 12.2], y in [-0.9, 0.9]
    rng = np.random.default_rng(3)
    xy = np.column_stack([rng.uniform(10, 12.2, 300), rng.uniform(-0.9, 0.9, 300)])
    xy[:4] = [[10, -0.9], [10, 0.9], [12.2, -0.9], [12.2, 0.9]]
    cx, cy, length, width = grow_to_prior(xy, 0.0, 0.0, (4.4, 1.8))
    assert (cx, cy, length, width) == pytest.approx((12.2, 0.0, 4.4, 1.8), abs=1e-9)  # kept the near edge x = 10
    # on the other side of the sensor the box grows towards -x; a side longer than the prior is left as seen
    cx, cy, length, width = grow_to_prior(-xy, 0.0, 0.2, (4.4, 1.0))
    assert (cx, cy, length, width) == pytest.approx((-12.1, 0.0, 4.4, 2.0), abs=1e-9)  # seen [-12.3, -9.9] -> [-14.3, -9.9]


def test_rotated_partial_car_keeps_its_near_edge():
    yaw = 0.6
    c, s = np.cos(yaw), np.sin(yaw)
    u, v = np.meshgrid(np.linspace(20, 21.5, 16), np.linspace(-0.4, 0.4, 9))  # 1.5 x 0.8 of the roof seen
    xy = np.column_stack([u.ravel() * c - v.ravel() * s, u.ravel() * s + v.ravel() * c])
    cx, cy, length, width = grow_to_prior(xy, yaw, 0.0, (4.0, 1.8))
    assert (length, width) == pytest.approx((4.0, 1.8))
    cu, cv = cx * c + cy * s, -cx * s + cy * c
    assert cu == pytest.approx(22.0)            # near edge u = 20 kept, grown to u = 24
    assert abs(cv) == pytest.approx(0.5)        # v: sensor at v = 0 on neither side; grown one way by 1.0


def test_car_box_bottom_is_the_local_ground_and_taller_points_are_cut():
    # a 4.4 x 1.8 x 1.5 car on ground at z = -50 under a 6 m tree crown overhanging one end
    rng = np.random.default_rng(4)
    ground = np.column_stack([rng.uniform(-15, 15, (20000, 2)), np.full(20000, -50.0)])
    ground[:, 2] += rng.normal(0, 0.01, len(ground))
    gx, gy = np.meshgrid(np.linspace(-2.2, 2.2, 23), np.linspace(-0.9, 0.9, 10))
    roof = np.column_stack([gx.ravel() + 8, gy.ravel(), np.full(gx.size, -48.5)])
    tree = np.column_stack([rng.uniform(9.5, 12, 300), rng.uniform(-1.5, 1.5, 300), rng.uniform(-46, -44, 300)])
    pts = np.column_stack([np.vstack([ground, roof, tree]), np.zeros(len(ground) + len(roof) + len(tree))])
    dets = get_detector("baseline").predict(pts)
    car = dets.boxes[dets.labels == "Car"]
    assert len(car) == 1
    truth = np.array([[8, 0, -49.25, 4.4, 1.8, 1.5, 0.0]])
    assert car[0, 2] - car[0, 5] / 2 == pytest.approx(-50.0, abs=0.05)
    assert iou_3d(car, truth)[0, 0] > 0.8
    with pytest.raises(ParameterError, match="car_prior_width"):
        BaselineParams(car_prior_width=-1.0)


def test_a_pedestrian_on_a_pavement_stands_on_the_curb_top():
    # road at z = -50, a 4 m pavement 0.15 m higher (narrower than the 9 m ground window), a person on it
    rng = np.random.default_rng(5)
    xy = rng.uniform(-15, 15, (30000, 2))
    pavement = (xy[:, 1] > 4.0) & (xy[:, 1] < 8.0)
    z = np.where(pavement, -49.85, -50.0)
    person = np.array([[6.0, 6.2, -49.85 + 1.70], [6.05, 6.25, -49.85 + 1.55], [5.95, 6.15, -49.85 + 1.52]])
    far = np.hypot(xy[:, 0] - 6.0, xy[:, 1] - 6.2) > 0.3
    pts = np.column_stack([np.vstack([np.column_stack([xy, z])[far], person]), np.zeros(far.sum() + 3)])
    dets = get_detector("baseline").predict(pts)
    ped = dets.boxes[dets.labels == "Pedestrian"]
    assert len(ped) == 1
    assert ped[0, 2] - ped[0, 5] / 2 == pytest.approx(-49.85, abs=0.03)
    assert ped[0, :2] == pytest.approx((6.0, 6.2), abs=0.1)


def test_a_bush_is_not_grown_into_a_car():
    # a dense 1.4 x 1.0 x 1.3 blob: the car prior must not turn it into a 4 x 1.8 car
    rng = np.random.default_rng(6)
    ground = np.column_stack([rng.uniform(-15, 15, (20000, 2)), np.full(20000, -50.0)])
    bush = np.column_stack([rng.uniform(4.3, 5.7, 200), rng.uniform(2.5, 3.5, 200), rng.uniform(-49.4, -48.7, 200)])
    pts = np.column_stack([np.vstack([ground, bush]), np.zeros(20200)])
    dets = get_detector("baseline").predict(pts)
    assert "Car" not in dets.labels.tolist()


def test_outcome_breakdown_sorts_truth_boxes_by_what_became_of_them():
    from curbside.evaluation.detection import FrameResult, outcome_table, truth_outcomes

    truth = np.array([[10, 0, -49.2, 4.4, 1.8, 1.6, 0.0],     # found well
                      [20, 0, -49.2, 4.4, 1.8, 1.6, 0.0],     # found 0.8 m off: IoU ~0.69
                      [30, 0, -49.2, 4.4, 1.8, 1.6, 0.0],     # found as a pedestrian
                      [40, 5, -49.2, 4.4, 1.8, 1.6, 0.0]])    # not found
    dets = np.array([[10, 0, -49.2, 4.4, 1.8, 1.6, 0.0], [20.8, 0, -49.2, 4.4, 1.8, 1.6, 0.0],
                     [30, 0, -49.2, 0.5, 0.5, 1.7, 0.0]])
    frame = FrameResult(truth, ["Car"] * 4, dets, ["Car", "Car", "Pedestrian"], [0.9, 0.8, 0.5])
    outcome, best = truth_outcomes(frame, "Car", 0.7)
    assert outcome.tolist() == [0, 1, 2, 3]
    assert best[1] == pytest.approx(3.6 / 5.2)
    assert outcome_table([frame, frame])["Car"] == {"hit": 2, "low_iou": 2, "wrong_class": 2, "missed": 2}


def test_a_pedestrian_beside_a_car_is_kept_at_a_lower_score():
    rng = np.random.default_rng(7)
    ground = np.column_stack([rng.uniform(-15, 15, (20000, 2)), np.full(20000, -50.0)])
    gx, gy = np.meshgrid(np.linspace(-2.2, 2.2, 23), np.linspace(-0.9, 0.9, 10))
    roof = np.column_stack([gx.ravel() + 8, gy.ravel(), np.full(gx.size, -48.5)])
    beside = np.array([[8.0, 2.0, -48.3], [8.05, 2.05, -48.45]])     # 1.1 m from the car's side: not isolated at 1.2 m
    alone = np.array([[-8.0, -6.0, -48.3], [-8.05, -6.05, -48.45]])
    keep = (np.hypot(ground[:, 0] - 8, ground[:, 1] - 2) > 0.3) & (np.hypot(ground[:, 0] + 8, ground[:, 1] + 6) > 0.3)
    xyz = np.vstack([ground[keep], roof, beside, alone])
    dets = get_detector("baseline").predict(np.column_stack([xyz, np.zeros(len(xyz))]))
    ped = dets.labels == "Pedestrian"
    assert ped.sum() == 2
    near = np.argmin(np.hypot(dets.boxes[ped, 0] - 8, dets.boxes[ped, 1] - 2))
    assert dets.scores[ped][near] == pytest.approx(0.2 * dets.scores[ped][1 - near], rel=0.2)
    dropped = get_detector("baseline", ped_crowded_isolation=0.0).predict(np.column_stack([xyz, np.zeros(len(xyz))]))
    assert (dropped.labels == "Pedestrian").sum() == 1
