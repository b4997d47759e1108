"""The training-free baseline on synthetic frames with known boxes."""
from __future__ import annotations

import numpy as np
import pytest

from curbside.detection import get_detector
from curbside.detection.baseline import BaselineParams, fit_rectangle, ground_height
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
