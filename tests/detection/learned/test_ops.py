"""Point-set operators of the learned detectors: FPS, ball query, rotated IoU, NMS, box frames."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from curbside.detection.learned import ops
from curbside.detection.learned.targets import decode_residuals, encode_residuals, nearest_equivalent


def brute_force_fps(xyz: np.ndarray, count: int) -> list[int]:
    chosen = [0]
    dist = np.full(len(xyz), np.inf)
    for _ in range(count - 1):
        dist = np.minimum(dist, ((xyz - xyz[chosen[-1]]) ** 2).sum(axis=1))
        chosen.append(int(np.argmax(dist)))
    return chosen


def test_fps_on_a_line_takes_the_far_end_then_the_middle():
    xyz = torch.tensor([[float(i), 0.0, 0.0] for i in range(11)])
    assert ops.farthest_point_sample(xyz, 3).tolist() == [0, 10, 5]


def test_fps_matches_brute_force_and_never_repeats():
    xyz = torch.rand(500, 3, generator=torch.Generator().manual_seed(1)) * 20
    idx = ops.farthest_point_sample(xyz, 64)
    assert idx.tolist() == brute_force_fps(xyz.double().numpy(), 64)
    assert len(set(idx.tolist())) == 64
    assert ops.farthest_point_sample(xyz[:5], 10).numel() == 5


def test_ball_query_keeps_only_points_within_the_radius():
    pts = torch.tensor([[0.0, 0, 0], [0.5, 0, 0], [0, 0.9, 0], [2.0, 0, 0]])
    idx, valid = ops.ball_query(torch.zeros(1, 3), pts, 1.0, 4)
    assert sorted(idx[0][valid[0]].tolist()) == [0, 1, 2]
    assert valid.shape == (1, 4) and not bool(valid[0, 3])


def clip_area(a: np.ndarray, b: np.ndarray) -> float:
    """Overlap area of two BEV rectangles by Sutherland-Hodgman clipping (an independent reference)."""
    def corners(r):
        c, s = np.cos(r[6]), np.sin(r[6])
        loc = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * [r[3] / 2, r[4] / 2]
        return loc @ np.array([[c, s], [-s, c]]) + r[:2]

    poly, clip = list(corners(a)), corners(b)
    for i in range(4):
        p, q = clip[i], clip[(i + 1) % 4]
        side = lambda v: (q[0] - p[0]) * (v[1] - p[1]) - (q[1] - p[1]) * (v[0] - p[0])  # noqa: E731
        out = []
        for j in range(len(poly)):
            u, v = poly[j], poly[(j + 1) % len(poly)]
            su, sv = side(u), side(v)
            if su >= 0:
                out.append(u)
            if su * sv < 0:
                out.append(u + (v - u) * su / (su - sv))
        poly = out
        if not poly:
            return 0.0
    x, y = np.array(poly).T
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def reference_iou3d(a: np.ndarray, b: np.ndarray) -> float:
    h = max(0.0, min(a[2] + a[5] / 2, b[2] + b[5] / 2) - max(a[2] - a[5] / 2, b[2] - b[5] / 2))
    inter = clip_area(a, b) * h
    return inter / (np.prod(a[3:6]) + np.prod(b[3:6]) - inter)


def test_rotated_iou_matches_polygon_clipping():
    rng = np.random.default_rng(4)
    a = np.column_stack([rng.uniform(-2, 2, (40, 3)), rng.uniform(0.3, 5, (40, 3)), rng.uniform(-np.pi, np.pi, 40)])
    b = a + np.column_stack([rng.normal(0, 0.6, (40, 3)), rng.normal(0, 0.3, (40, 3)), rng.normal(0, 0.5, 40)])
    b[:, 3:6] = np.abs(b[:, 3:6]) + 0.1
    mine = ops.paired_iou3d(torch.tensor(a, dtype=torch.float64), torch.tensor(b, dtype=torch.float64)).numpy()
    np.testing.assert_allclose(mine, [reference_iou3d(x, y) for x, y in zip(a, b)], atol=1e-9)
    assert (mine > 0.05).sum() > 20  # the pairs do overlap
    matrix = ops.iou3d_matrix(torch.tensor(a[:5]), torch.tensor(b[:6])).numpy()
    np.testing.assert_allclose(matrix, [[reference_iou3d(x, y) for y in b[:6]] for x in a[:5]], atol=1e-9)
    # a square turned 45 degrees: its overlap with itself is the regular octagon, 2 (sqrt 2 - 1) of it
    sq = torch.tensor([[0.0, 0, 0, 1, 1, 1, 0], [0.0, 0, 0, 1, 1, 1, math.pi / 4]], dtype=torch.float64)
    inter = ops.bev_intersection_area(sq[:1], sq[1:])
    assert float(inter) == pytest.approx(2 * (math.sqrt(2) - 1))


def test_nms_drops_the_weaker_overlapping_box():
    boxes = torch.tensor([[0.0, 0, 0, 4, 2, 1.5, 0], [0.2, 0, 0, 4, 2, 1.5, 0.05], [10.0, 0, 0, 4, 2, 1.5, 0]])
    keep = ops.nms_rotated(boxes, torch.tensor([0.6, 0.9, 0.5]), 0.3)
    assert keep.tolist() == [1, 2]


def test_points_in_boxes_and_box_frame():
    boxes = torch.tensor([[10.0, 5.0, 0.0, 4.0, 2.0, 1.0, math.pi / 2]])
    pts = torch.tensor([[10.0, 6.9, 0.0], [11.5, 5.0, 0.0], [10.0, 5.0, 0.6]])
    assert ops.points_in_boxes(pts, boxes).tolist() == [0, -1, -1]
    local = ops.to_box_frame(pts[:1], boxes)[0, 0]
    assert local.tolist() == pytest.approx([1.9, 0.0, 0.0], abs=1e-5)


def test_residuals_round_trip_and_equivalent_boxes():
    rois = torch.tensor([[1.0, 2.0, -49.0, 4.2, 1.8, 1.5, 0.3], [5.0, -1.0, -49.2, 0.4, 0.4, 1.7, -1.0]])
    gt = torch.tensor([[1.3, 1.8, -49.1, 4.5, 1.7, 1.4, 0.3 + math.pi], [5.1, -1.05, -49.1, 0.45, 0.42, 1.8, 0.6]])
    res = encode_residuals(rois, gt)
    assert res[:, 6].abs().max() <= math.pi / 4 + 1e-6
    back = decode_residuals(rois, res)
    np.testing.assert_allclose(ops.paired_iou3d(back.double(), gt.double()).numpy(), 1.0, atol=1e-5)
    eq = nearest_equivalent(gt, rois[:, 6])
    np.testing.assert_allclose(ops.paired_iou3d(eq.double(), gt.double()).numpy(), 1.0, atol=1e-6)
