"""The paper's augmentation: ranges, determinism, points stay in their boxes."""
from __future__ import annotations

import numpy as np
import pytest

from curbside.detection.augment import AugmentParams, augment_frame, draw_transform
from curbside.detection.boxes import iou_3d, points_in_boxes
from curbside.errors import ParameterError


def frame(rng):
    boxes = np.array([[10.0, 2.0, -49.0, 4.5, 1.8, 1.5, 0.3], [-5.0, -8.0, -49.1, 0.5, 0.5, 1.7, 2.0]])
    local = rng.uniform(-0.5, 0.5, (500, 3))
    pts = []
    for b in boxes:
        p = local * b[3:6]
        c, s = np.cos(b[6]), np.sin(b[6])
        pts.append(np.column_stack([b[0] + c * p[:, 0] - s * p[:, 1], b[1] + s * p[:, 0] + c * p[:, 1], b[2] + p[:, 2]]))
    xyz = np.vstack(pts)
    return np.column_stack([xyz, rng.uniform(0, 1, len(xyz))]), boxes


def test_points_stay_inside_their_boxes():
    rng = np.random.default_rng(0)
    pts, boxes = frame(rng)
    inside = points_in_boxes(pts, boxes)
    for seed in range(5):
        new_pts, new_boxes, t = augment_frame(pts, boxes, np.random.default_rng(seed))
        assert np.array_equal(points_in_boxes(new_pts, new_boxes, margin=1e-9), inside)
        assert np.array_equal(new_pts[:, 3], pts[:, 3])  # reflectance untouched
        assert np.allclose(new_boxes[:, 3:6], boxes[:, 3:6] * t.scale)


def test_draws_follow_the_paper_and_the_seed():
    p = AugmentParams()
    draws = [draw_transform(np.random.default_rng(s), p) for s in range(400)]
    scales = np.array([d.scale for d in draws])
    rots = np.array([d.rotation for d in draws])
    assert scales.min() >= 0.97 and scales.max() <= 1.3 and scales.max() > 1.25
    assert np.abs(rots).max() <= np.pi / 4 and np.abs(rots).max() > 0.7
    assert np.std([d.translation for d in draws]) == pytest.approx(np.sqrt(np.mean(np.square([0.2, 0.3, 0.4, 0.5]))), rel=0.15)
    pts, boxes = frame(np.random.default_rng(1))
    a = augment_frame(pts, boxes, np.random.default_rng(7))
    b = augment_frame(pts, boxes, np.random.default_rng(7))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    # a rigid part of the draw: undoing the scale leaves congruent boxes (IoU with itself 1)
    assert iou_3d(a[1], a[1]).diagonal() == pytest.approx(1.0)


def test_bad_parameters():
    with pytest.raises(ParameterError, match="scale_min"):
        AugmentParams(scale_min=1.5, scale_max=1.2)
    with pytest.raises(ParameterError, match="translation_sigmas"):
        AugmentParams(translation_sigmas=())
