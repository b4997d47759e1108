"""poses.csv: one reader and one writer (curbside.io.poses), round trips and clear errors."""
from __future__ import annotations

import json

import numpy as np
import pytest

from curbside.cloud import Cloud
from curbside.errors import DataError, InputFileError
from curbside.io.poses import (POSE_DTYPE, FramePoses, Poses, frame_id, pose_table, poses_crs, read_poses,
                               write_poses)
from curbside.transforms import rotation_rpy


def _table(n=5):
    t = np.arange(n) * 0.1
    xyz = np.column_stack([t * 30.0, np.sin(t), np.full(n, 1.4)])
    rpy = np.column_stack([np.full(n, 0.01), np.full(n, -0.02), np.linspace(0.0, 0.5, n)])
    return pose_table(t, xyz, rpy)


def test_written_poses_read_back_as_the_same_matrices(tmp_path):
    table = _table()
    path = write_poses(tmp_path / "poses.csv", table)
    assert path.read_text().splitlines()[0] == "frame,time,x,y,z,roll,pitch,yaw"
    poses = read_poses(path)
    assert list(poses.frame) == [0, 1, 2, 3, 4] and np.allclose(poses.time, table["time"])
    assert np.allclose(poses.matrices[:, :3, 3], np.column_stack([table["x"], table["y"], table["z"]]), atol=1e-4)
    expected = rotation_rpy(table["roll"], table["pitch"], table["yaw"])
    assert np.allclose(poses.matrices[:, :3, :3], expected, atol=1e-6)
    assert table.dtype == POSE_DTYPE


def test_shuffled_rows_give_the_sorted_ride(tmp_path):
    table = _table()
    write_poses(tmp_path / "a.csv", table)
    write_poses(tmp_path / "b.csv", table[[3, 0, 4, 1, 2]])
    a, b = read_poses(tmp_path / "a.csv"), read_poses(tmp_path / "b.csv")
    assert np.array_equal(a.matrices, b.matrices) and np.array_equal(a.frame, b.frame)


def test_bad_poses_files_are_refused_by_name(tmp_path):
    with pytest.raises(InputFileError, match="no such poses file"):
        read_poses(tmp_path / "missing.csv")
    (tmp_path / "p.csv").write_text("frame,time,x,y,z\n0,0,0,0,0\n")
    with pytest.raises(InputFileError, match="lacks column.*roll"):
        read_poses(tmp_path / "p.csv")
    (tmp_path / "p.csv").write_text("frame,time,x,y,z,roll,pitch,yaw\n0,0,0,0,0,0,0,0\n0,1,0,0,0,0,0,0\n")
    with pytest.raises(DataError, match="frame 0 has two poses"):
        read_poses(tmp_path / "p.csv")


def test_frames_match_their_poses_by_id_count_and_time():
    M = np.tile(np.eye(4), (3, 1, 1))
    M[:, 0, 3] = [0.0, 1.0, 2.0]
    by_id = FramePoses(Poses(M, np.array([0.0, 0.1, 0.2]), np.array([7, 8, 9])), names=["000009", "000007"])
    assert by_id.pose(0, "000009", None)[0, 3] == 2.0 and by_id.pose(1, "000007", None)[0, 3] == 0.0
    with pytest.raises(DataError, match="no pose for frame"):
        FramePoses(Poses(M, np.zeros(3), np.array([7, 8, 9])), names=["000001"])
    by_count = FramePoses(Poses(M, np.array([0.0, 0.1, 0.2])), n_frames=3)
    assert by_count.pose(2, "c", None)[0, 3] == 2.0
    by_time = FramePoses(Poses(M, np.array([0.0, 0.1, 0.2])))
    frame = Cloud(np.zeros((4, 3)), {"gps_time": np.full(4, 0.15)})
    assert by_time.pose(0, "x", frame)[0, 3] == pytest.approx(1.5)
    with pytest.raises(DataError, match="no time"):
        by_time.pose(0, "x", Cloud(np.zeros((4, 3))))
    assert frame_id("000042.bin", 3) == 42 and frame_id("scan", 3) == 3


def test_the_ride_crs_comes_from_the_scene_beside_the_poses(tmp_path):
    (tmp_path / "poses.csv").write_text("")
    (tmp_path / "scene.json").write_text(json.dumps({"crs": "EPSG:25832"}))
    assert poses_crs(tmp_path / "poses.csv").to_epsg() == 25832
    assert poses_crs(tmp_path / "poses.csv", "EPSG:28992").to_epsg() == 28992  # --crs wins
    (tmp_path / "scene.json").write_text(json.dumps({"seed": 1}))
    assert poses_crs(tmp_path / "poses.csv") is None  # no CRS made up
