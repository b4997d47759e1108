"""KITTI-style AP on hand-made cases."""
from __future__ import annotations

import numpy as np
import pytest

from curbside.evaluation.detection import (DetectionEvalParams, FrameResult, average_precision, detection_table,
                                           interpolated_ap)

CAR = np.array([[5.0, 0.0, -49.0, 4.0, 1.8, 1.5, 0.0]])
PED = np.array([[-3.0, 2.0, -49.1, 0.45, 0.45, 1.7, 0.0]])


def shifted(box, dx):
    b = box.copy()
    b[:, 0] += dx
    return b


def test_perfect_detections_score_100():
    f = FrameResult(np.vstack([CAR, PED]), ["Car", "Pedestrian"], np.vstack([CAR, PED]), ["Car", "Pedestrian"], [0.9, 0.8])
    table = detection_table([f, f])
    assert [r["ap11"] for r in table["rows"]] == [100.0, 100.0, 100.0]
    assert table["map_ap40"] == 100.0


def test_a_confident_false_positive_and_a_miss():
    # frame 1: a false car (score 0.9) then a hit (0.8); frame 2: a car nobody found
    f1 = FrameResult(CAR, ["Car"], np.vstack([shifted(CAR, 20), CAR]), ["Car", "Car"], [0.9, 0.8])
    f2 = FrameResult(CAR, ["Car"], np.zeros((0, 7)), [], [])
    row = average_precision([f1, f2], "Car", 0.7)
    # precision 0, 0.5 at recall 0, 0.5: 11-point AP = 6 points of 0.5 (r = 0 .. 0.5) / 11
    assert row["ap11"] == pytest.approx(100 * 6 * 0.5 / 11)
    assert row["ap40"] == pytest.approx(100 * 20 * 0.5 / 40)
    assert row["tp"] == 1 and row["truth"] == 2


def test_iou_threshold_decides():
    # a car 0.5 m off along its length: IoU 3.5/4.5 = 0.78 passes 0.7; 1.0 m off: 3/5 = 0.6 fails
    ok = FrameResult(CAR, ["Car"], shifted(CAR, 0.5), ["Car"], [0.5])
    off = FrameResult(CAR, ["Car"], shifted(CAR, 1.0), ["Car"], [0.5])
    assert average_precision([ok], "Car", 0.7)["ap11"] == 100.0
    assert average_precision([off], "Car", 0.7)["ap11"] == 0.0
    assert average_precision([off], "Car", 0.5)["ap11"] == 100.0


def test_dont_care_boxes_and_region():
    far = shifted(CAR, 80)
    # a truth box beyond the region and a detection on it count neither way
    f = FrameResult(np.vstack([CAR, far]), ["Car", "Car"], np.vstack([CAR, far]), ["Car", "Car"], [0.5, 0.9])
    row = average_precision([f], "Car", 0.7, DetectionEvalParams(max_range=50))
    assert row["truth"] == 1 and row["detections"] == 1 and row["ap11"] == 100.0
    # a box with too few points is DontCare under min_points
    g = FrameResult(np.vstack([CAR, PED]), ["Car", "Car"], CAR, ["Car"], [0.5], gt_points=np.array([40, 2]))
    assert average_precision([g], "Car", 0.7, DetectionEvalParams(min_points=5))["ap11"] == 100.0
    assert average_precision([g], "Car", 0.7, DetectionEvalParams(min_points=1))["max_recall"] == 0.5


def test_interpolation_takes_the_best_precision_to_the_right():
    assert interpolated_ap([1.0, 0.5, 0.67], [0.5, 0.5, 1.0], 11) == pytest.approx(100 * (6 * 1.0 + 5 * 0.67) / 11)
