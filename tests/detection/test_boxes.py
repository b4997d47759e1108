"""Box geometry: exact rotated IoU on known shapes, text formats round trip, NMS."""
from __future__ import annotations

import numpy as np
import pytest

from curbside.detection import boxes as B
from curbside.errors import DataError, FormatError
from curbside.io.kitti import read_calib
from tests.conftest import shared_file


def box(x=0.0, y=0.0, z=0.0, l=1.0, w=1.0, h=1.0, yaw=0.0):
    return np.array([[x, y, z, l, w, h, yaw]])


def test_identical_and_flipped_boxes_have_iou_one():
    a = box(3, -2, 1, 4.2, 1.8, 1.5, 0.3)
    flipped = a.copy()
    flipped[0, 6] += np.pi  # a box is the same box heading the other way
    assert B.iou_3d(a, a)[0, 0] == pytest.approx(1.0, abs=1e-12)
    assert B.iou_bev(a, flipped)[0, 0] == pytest.approx(1.0, abs=1e-12)


def test_offset_axis_aligned_boxes():
    # half-overlapping unit cubes: intersection 0.5, union 1.5
    assert B.iou_bev(box(), box(x=0.5))[0, 0] == pytest.approx(1 / 3)
    assert B.iou_3d(box(), box(x=0.5))[0, 0] == pytest.approx(1 / 3)
    # same footprint, half the height overlapping
    assert B.iou_bev(box(), box(z=0.5))[0, 0] == pytest.approx(1.0)
    assert B.iou_3d(box(), box(z=0.5))[0, 0] == pytest.approx(1 / 3)
    assert B.iou_3d(box(), box(z=1.5))[0, 0] == 0.0
    assert B.iou_bev(box(), box(x=1.01))[0, 0] == 0.0


def test_square_rotated_45_degrees_gives_the_regular_octagon():
    # unit square and itself turned 45 degrees: a regular octagon of area 2 (sqrt 2 - 1)
    octagon = 2 * (np.sqrt(2) - 1)
    assert B.intersection_bev(box(), box(yaw=np.pi / 4))[0, 0] == pytest.approx(octagon, rel=1e-12)
    assert B.iou_bev(box(), box(yaw=np.pi / 4))[0, 0] == pytest.approx(octagon / (2 - octagon), rel=1e-12)


def test_cross_of_two_long_boxes():
    # 4 x 1 box and the same turned 90 degrees: a 1 x 1 square in common
    a, b = box(l=4, w=1), box(l=4, w=1, yaw=np.pi / 2)
    assert B.intersection_bev(a, b)[0, 0] == pytest.approx(1.0)
    assert B.iou_3d(a, b)[0, 0] == pytest.approx(1 / 7)


def test_bev_intersection_matches_a_fine_grid_on_random_boxes():
    rng = np.random.default_rng(4)
    a = np.column_stack([rng.uniform(-1, 1, (12, 3)), rng.uniform(0.5, 3, (12, 3)), rng.uniform(-np.pi, np.pi, 12)])
    b = a + np.column_stack([rng.normal(0, 0.5, (12, 3)), rng.normal(0, 0.2, (12, 3)).clip(-0.4, 0.4), rng.normal(0, 0.5, 12)])
    inter = np.diag(B.intersection_bev(a, b))
    n = 500
    for i in range(len(a)):
        # count grid cells inside both footprints, over a's bounding square
        r = 0.5 * np.hypot(a[i, 3], a[i, 4])
        g = (np.arange(n) + 0.5) / n * 2 * r - r
        gx, gy = np.meshgrid(g + a[i, 0], g + a[i, 1])
        flat_b = b[i].copy()
        flat_b[2] = a[i, 2]
        pts = np.column_stack([gx.ravel(), gy.ravel(), np.full(n * n, a[i, 2])])
        both = B.points_in_boxes(pts, np.vstack([a[i], flat_b])).all(axis=1)
        assert inter[i] == pytest.approx(both.mean() * (2 * r) ** 2, abs=0.02 * r * r + 1e-9)
    # 3D = BEV area x height overlap; symmetric, bounded
    za = np.column_stack([a[:, 2] - a[:, 5] / 2, a[:, 2] + a[:, 5] / 2])
    zb = np.column_stack([b[:, 2] - b[:, 5] / 2, b[:, 2] + b[:, 5] / 2])
    dz = np.clip(np.minimum(za[:, 1], zb[:, 1]) - np.maximum(za[:, 0], zb[:, 0]), 0, None)
    assert np.allclose(np.diag(B.intersection_3d(a, b)), inter * dz)
    iou = B.iou_3d(a, b)
    assert np.allclose(iou, B.iou_3d(b, a).T)
    assert iou.min() >= 0 and iou.max() <= 1 + 1e-12


def test_empty_inputs_and_bad_shapes():
    assert B.iou_3d(np.zeros((0, 7)), box()).shape == (0, 1)
    with pytest.raises(DataError, match="N, 7"):
        B.iou_3d(np.zeros((2, 6)), box())
    with pytest.raises(DataError, match="NaN"):
        B.iou_bev(box(x=np.nan), box())


def test_nms_keeps_the_best_of_overlapping_boxes():
    b = np.vstack([box(), box(x=0.1), box(x=5), box(x=5.05, yaw=0.05)])
    keep = B.nms_bev(b, [0.9, 0.95, 0.3, 0.2], 0.5)
    assert keep.tolist() == [1, 2]


def test_seed_format_round_trip(tmp_path):
    b = np.vstack([box(1.5, -2.25, -48.9, 4.4, 1.8, 1.5, 0.75), box(-3, 7, -49.1, 0.45, 0.45, 1.7, -2.5)])
    path = B.write_seed_boxes(tmp_path / "000000.txt", b, ["Car", "Pedestrian"], [0.9, 0.5])
    first = path.read_text().splitlines()[0].split()
    assert first[:3] == ["Car", "1.800", "4.400"]  # <class> <w> <l> ...
    back, labels, scores = B.read_seed_boxes(path)
    assert labels == ["Car", "Pedestrian"] and np.allclose(scores, [0.9, 0.5])
    assert np.allclose(back, b, atol=1e-3)
    assert B.parse_seed_lines("")[0].shape == (0, 7)
    with pytest.raises(FormatError, match="4 values"):
        B.parse_seed_lines("Car 1 2 3")


def test_kitti_round_trip_matches_the_simulator(tmp_path):
    from curbside.simulate import platforms_common as pc

    calib_path = tmp_path / "calib.txt"
    calib_path.write_text(pc.kitti_calib_text())
    calib = read_calib(calib_path)
    b = np.vstack([box(1.5, -2.25, -48.9, 4.4, 1.8, 1.5, 0.75), box(-3, 7, -49.1, 0.45, 0.45, 1.7, -2.5)])
    mine = B.kitti_dicts(b, ["Car", "Pedestrian"], calib)
    for k in range(2):
        theirs = pc.kitti_box("Car", b[k])
        assert np.allclose(mine[k]["location"], theirs["location"])
        assert np.allclose(mine[k]["dimensions"], theirs["dimensions"])
        assert B.wrap_angle(mine[k]["rotation_y"] - theirs["rotation_y"]) == pytest.approx(0.0, abs=1e-12)
    B.write_kitti_label(tmp_path / "000000.txt", b, ["Car", "Pedestrian"], calib, scores=[0.8, 0.7])
    back, labels, scores = B.read_kitti_label(tmp_path / "000000.txt", calib)
    assert labels == ["Car", "Pedestrian"] and np.allclose(scores, [0.8, 0.7])
    assert np.allclose(back[:, :6], b[:, :6], atol=0.01)
    assert np.allclose(B.wrap_angle(back[:, 6] - b[:, 6]), 0, atol=0.01)


def test_kitti_round_trip_with_real_calibration(tmp_path):
    calib = read_calib(shared_file("kitti_object/training/calib/000000.txt"))
    real, real_labels, _ = B.read_kitti_label(shared_file("kitti_object/training/label_2/000000.txt"), calib)
    assert len(real) == len(real_labels) > 0 and np.all(real[:, 3:6] > 0)
    b = np.vstack([box(12.0, 3.0, -0.8, 4.0, 1.7, 1.5, 0.4), box(8.0, -2.0, -0.9, 0.8, 0.6, 1.75, -1.2)])
    B.write_kitti_label(tmp_path / "x.txt", b, ["Car", "Pedestrian"], calib)
    back, _, _ = B.read_kitti_label(tmp_path / "x.txt", calib)
    assert np.allclose(back[:, :6], b[:, :6], atol=0.01)
    assert np.allclose(B.wrap_angle(back[:, 6] - b[:, 6]), 0, atol=0.01)
