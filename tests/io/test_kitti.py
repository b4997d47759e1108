"""KITTI velodyne scans, SemanticKITTI labels, object boxes and calibration."""
from __future__ import annotations

import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.errors import DataError, FormatError, InputFileError
from curbside.io import kitti
from tests.conftest import shared_file


def _scan(n=500, seed=0):
    rng = np.random.default_rng(seed)
    rows = np.column_stack([rng.normal(size=(n, 3)) * 10, rng.random(n)]).astype(np.float32)
    return rows


def test_bin_round_trip_is_byte_exact(tmp_path):
    rows = _scan()
    src = tmp_path / "a.bin"
    rows.tofile(src)
    cloud = curbside.read(src)
    assert cloud.xyz.dtype == np.float64 and len(cloud) == len(rows)
    np.testing.assert_array_equal(cloud.xyz, rows[:, :3].astype(np.float64))
    np.testing.assert_array_equal(cloud["reflectance"], rows[:, 3])
    assert cloud["intensity"].dtype == np.uint16
    np.testing.assert_array_equal(cloud["intensity"], np.round(rows[:, 3].astype(np.float64) * 65535).astype(np.uint16))
    out = tmp_path / "b.bin"
    curbside.write(cloud, out)
    assert out.read_bytes() == src.read_bytes()


def test_bin_from_intensity_only_and_nan_refused(tmp_path):
    cloud = Cloud([[1.0, 2.0, 3.0], [4.0, 0.0, 0.0]], intensity=[65535, 0])
    curbside.write(cloud, tmp_path / "c.bin")
    back = curbside.read(tmp_path / "c.bin")
    np.testing.assert_array_equal(back["reflectance"], [1.0, 0.0])
    np.testing.assert_array_equal(back["intensity"], [65535, 0])
    # NaN coordinates are bad input for every writer: refused, nothing written
    with pytest.raises(DataError, match="NaN"):
        curbside.write(Cloud([[1.0, 2.0, 3.0], [np.nan, 0.0, 0.0]]), tmp_path / "n.bin")
    assert not (tmp_path / "n.bin").exists()


def test_bin_size_not_multiple_of_16(tmp_path):
    bad = tmp_path / "bad.bin"
    bad.write_bytes(b"\0" * 40)
    with pytest.raises(FormatError, match=r"bad\.bin.*40 bytes"):
        curbside.read(bad)


def test_empty_and_missing_bin(tmp_path):
    (tmp_path / "e.bin").write_bytes(b"")
    with pytest.raises(InputFileError, match="empty"):
        curbside.read(tmp_path / "e.bin")
    with pytest.raises(InputFileError, match="no such file"):
        curbside.read(tmp_path / "missing.bin")


def test_label_round_trip_and_sequence_layout(tmp_path):
    seq = tmp_path / "sequences" / "00"
    (seq / "velodyne").mkdir(parents=True)
    rows = _scan(100)
    rows.tofile(seq / "velodyne" / "000007.bin")
    semantic = np.arange(100, dtype=np.uint16) % 30 + 40
    instance = (np.arange(100) // 10).astype(np.uint16)
    kitti.write_label(seq / "labels" / "000007.label", semantic, instance)
    raw = np.fromfile(seq / "labels" / "000007.label", dtype="<u4")
    np.testing.assert_array_equal(raw & 0xFFFF, semantic)
    np.testing.assert_array_equal(raw >> 16, instance)
    s, i = kitti.read_label(seq / "labels" / "000007.label")
    assert s.dtype == np.uint16 and i.dtype == np.uint16
    np.testing.assert_array_equal(s, semantic)
    np.testing.assert_array_equal(i, instance)
    cloud = curbside.read(seq / "velodyne" / "000007.bin")
    np.testing.assert_array_equal(cloud["semantic_label"], semantic)
    np.testing.assert_array_equal(cloud["instance"], instance)
    assert "semantic_label" not in kitti.read_bin(seq / "velodyne" / "000007.bin", labels=False)


def test_same_stem_label_and_mismatch(tmp_path):
    _scan(10).tofile(tmp_path / "s.bin")
    kitti.write_label(tmp_path / "s.label", np.ones(9, dtype=np.uint16))
    with pytest.raises(FormatError, match="9 labels for 10 points"):
        curbside.read(tmp_path / "s.bin")
    (tmp_path / "t.label").write_bytes(b"\0" * 7)
    with pytest.raises(FormatError, match="multiple of 4"):
        kitti.read_label(tmp_path / "t.label")


def test_real_semantickitti_scan():
    cloud = curbside.read(shared_file("semantickitti/sequences/00/velodyne/000000.bin"))
    assert len(cloud) == 124_668
    classes = set(np.unique(cloud["semantic_label"]).tolist())
    assert {40, 48, 50, 70, 80} <= classes  # road, sidewalk, building, vegetation, pole
    road = cloud["semantic_label"] == 40
    assert abs(np.median(cloud.z[road]) + 1.73) < 0.3  # road about 1.73 m below the sensor


def test_boxes_round_trip(tmp_path):
    boxes = [
        {"type": "Car", "truncated": 0.0, "occluded": 1, "alpha": -1.5, "bbox": np.array([1.0, 2.0, 30.0, 40.0]),
         "dimensions": np.array([1.5, 1.6, 3.9]), "location": np.array([2.0, 1.7, 15.0]), "rotation_y": 0.3},
        {"type": "Pedestrian", "truncated": 0.5, "occluded": 0, "alpha": 0.1, "bbox": np.array([5.0, 6.0, 7.0, 8.0]),
         "dimensions": np.array([1.8, 0.6, 0.8]), "location": np.array([-3.0, 1.6, 9.0]), "rotation_y": -2.0, "score": 0.875},
    ]
    kitti.write_kitti_boxes(boxes, tmp_path / "000001.txt")
    back = kitti.read_kitti_boxes(tmp_path / "000001.txt")
    assert [b["type"] for b in back] == ["Car", "Pedestrian"]
    assert "score" not in back[0] and back[1]["score"] == pytest.approx(0.875)
    for a, b in zip(boxes, back):
        for key in ("bbox", "dimensions", "location"):
            np.testing.assert_allclose(b[key], a[key], atol=0.005)
        assert b["rotation_y"] == pytest.approx(a["rotation_y"], abs=0.005)
        assert b["occluded"] == a["occluded"]


def test_bad_box_line(tmp_path):
    (tmp_path / "l.txt").write_text("Car 0 0 0 1 2 3\n")
    with pytest.raises(FormatError, match=r"l\.txt:1: 7 values"):
        kitti.read_kitti_boxes(tmp_path / "l.txt")


def test_calib_and_transforms_invert():
    calib = kitti.read_calib(shared_file("kitti_object/training/calib/000000.txt"))
    assert calib["P2"].shape == (3, 4) and calib["R0_rect"].shape == (3, 3)
    assert calib["Tr_velo_to_cam"].shape == (3, 4) and calib["Tr_imu_to_velo"].shape == (3, 4)
    pts = np.random.default_rng(1).normal(size=(20, 3)) * 10
    np.testing.assert_allclose(kitti.cam_to_velo(kitti.velo_to_cam(pts, calib), calib), pts, atol=1e-9)
    # velodyne x (forward) is camera z (forward); velodyne y (left) is camera -x
    fwd = kitti.velo_to_cam([[10.0, 0, 0]], calib) - kitti.velo_to_cam([[0.0, 0, 0]], calib)
    assert fwd[0, 2] > 9.9


def test_bad_calib(tmp_path):
    (tmp_path / "c.txt").write_text("P0: 1 2 3\n")
    with pytest.raises(FormatError, match="P0 has 3 values|Tr_velo_to_cam"):
        kitti.read_calib(tmp_path / "c.txt")


def _inside(xyz, box):
    x, y, z, length, width, height, yaw = box
    p = xyz - [x, y, z]
    c, s = np.cos(yaw), np.sin(yaw)
    u, v = p[:, 0] * c + p[:, 1] * s, -p[:, 0] * s + p[:, 1] * c
    return (np.abs(u) <= length / 2) & (np.abs(v) <= width / 2) & (np.abs(p[:, 2]) <= height / 2)


def test_label2_objects_hold_velodyne_points():
    """The frame's labelled objects (one pedestrian in 000000), moved to the velodyne frame, hold scan points."""
    cloud = curbside.read(shared_file("kitti_object/training/velodyne/000000.bin"))
    calib = kitti.read_calib(shared_file("kitti_object/training/calib/000000.txt"))
    boxes = [b for b in kitti.read_kitti_boxes(shared_file("kitti_object/training/label_2/000000.txt")) if b["type"] != "DontCare"]
    assert boxes
    velo = kitti.boxes_to_velo(boxes, calib)
    for box in velo:
        inside = _inside(cloud.xyz, box).sum()
        assert inside >= 50
        # the same box lifted by its own height floats in the air: far fewer points
        shifted = box.copy()
        shifted[2] += box[5]
        assert _inside(cloud.xyz, shifted).sum() < inside / 5


def test_kitti_bin_refuses_nan_and_lossy_coordinates(tmp_path):
    with pytest.raises(DataError, match="NaN"):
        curbside.write(Cloud([[np.nan, 0, 0], [1, 2, 3]]), tmp_path / "n.bin")
    with pytest.raises(DataError, match="float32 would lose more than 1 mm"):
        curbside.write(Cloud([[593905.277, 5761695.041, 12.345]]), tmp_path / "u.bin")
    assert not list(tmp_path.iterdir())
