"""Exact rotated IoU: known overlaps of rectangles and boxes."""
import numpy as np
import pytest

from curbside.tracking.iou import bev_corners, iou_3d, iou_bev

BOX = np.array([[0.0, 0.0, 0.0, 0.0, 4.0, 2.0, 1.5]])


def test_shifted_rotated_disjoint_identical():
    others = np.array([
        [1.0, 0.0, 0.0, 0.0, 4.0, 2.0, 1.5],        # overlap 3 x 2 = 6 of union 10
        [0.0, 0.0, 0.0, np.pi / 2, 4.0, 2.0, 1.5],  # a cross: 2 x 2 = 4 of union 12
        [10.0, 0.0, 0.0, 0.0, 4.0, 2.0, 1.5],       # apart
        [0.0, 0.0, 0.0, np.pi, 4.0, 2.0, 1.5],      # the same box turned round
    ])
    np.testing.assert_allclose(iou_bev(BOX, others), [[0.6, 1 / 3, 0.0, 1.0]], atol=1e-12)


def test_45_degree_square_in_square():
    # a square of side 2 turned 45 degrees inside a square of side 2 * sqrt(2) -> area 4 of 8 ... and
    # the small square's corners touch the big one's sides: the intersection is the whole small square
    big = np.array([[0, 0, 0, 0, 2 * np.sqrt(2), 2 * np.sqrt(2), 1.0]])
    small = np.array([[0, 0, 0, np.pi / 4, 2.0, 2.0, 1.0]])
    assert iou_bev(big, small)[0, 0] == pytest.approx(4.0 / 8.0, abs=1e-9)


def test_3d_height_overlap_and_symmetry():
    lifted = BOX + [0, 0, 0.75, 0, 0, 0, 0]  # half the height overlaps
    assert iou_3d(BOX, lifted)[0, 0] == pytest.approx(6.0 / (24.0 - 6.0), abs=1e-12)
    rng = np.random.default_rng(3)
    a = np.column_stack([rng.uniform(-3, 3, (6, 3)), rng.uniform(-np.pi, np.pi, 6), rng.uniform(0.5, 4, (6, 3))])
    b = np.column_stack([rng.uniform(-3, 3, (5, 3)), rng.uniform(-np.pi, np.pi, 5), rng.uniform(0.5, 4, (5, 3))])
    np.testing.assert_allclose(iou_3d(a, b), iou_3d(b, a).T, atol=1e-12)
    assert np.all((iou_3d(a, b) >= 0) & (iou_3d(a, b) <= 1))


def test_corners_counter_clockwise():
    c = bev_corners(BOX)[0]
    area = 0.5 * np.sum(c[:, 0] * np.roll(c[:, 1], -1) - np.roll(c[:, 0], -1) * c[:, 1])
    assert area == pytest.approx(8.0)
