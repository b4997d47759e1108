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


# -- KITTI odometry / SemanticKITTI poses.txt (left camera's frame; velodyne = Tr from calib.txt) --

# A velodyne -> camera transform of KITTI's kind: the axis swap (x_cam = -y, y_cam = -z, z_cam = x),
# slightly rotated and shifted.
_TR = np.array([[0.0, -1.0, 0.0, -0.012], [0.0, 0.0, -1.0, -0.054], [1.0, 0.0, 0.0, -0.292], [0, 0, 0, 1.0]])
_TR[:3, :3] = _TR[:3, :3] @ rotation_rpy(0.004, -0.007, 0.0005)


def _velo_poses(n=6):
    t = np.arange(n) * 0.1
    M = np.tile(np.eye(4), (n, 1, 1))
    M[:, :3, :3] = rotation_rpy(np.full(n, 0.003), np.full(n, -0.01), np.linspace(0.0, 0.3, n))
    M[:, :3, 3] = np.column_stack([t * 7.0, t ** 2, 0.08 * t])
    return M


def _write_kitti(folder, velo, tr_key="Tr", times=True):
    cam = _TR @ velo @ np.linalg.inv(_TR)  # what KITTI stores: the left camera's pose in the first camera's frame
    folder.mkdir(parents=True, exist_ok=True)
    np.savetxt(folder / "poses.txt", cam[:, :3, :].reshape(len(velo), 12), fmt="%.12e")
    lines = [f"P{k}: " + " ".join(["7.0e+02"] + ["0.0"] * 11) for k in range(4)]
    if tr_key:
        lines.append(f"{tr_key}: " + " ".join(f"{v:.12e}" for v in _TR[:3, :].ravel()))
    (folder / "calib.txt").write_text("\n".join(lines) + "\n")
    if times:
        np.savetxt(folder / "times.txt", 0.1037 * np.arange(len(velo)), fmt="%.6e")
    return folder / "poses.txt"


def test_kitti_poses_with_calib_give_the_velodyne_poses_back(tmp_path):
    velo = _velo_poses()
    poses = read_poses(_write_kitti(tmp_path / "seq", velo))
    assert np.allclose(poses.matrices, velo, atol=1e-9)
    assert list(poses.frame) == list(range(6)) and np.allclose(poses.time, 0.1037 * np.arange(6))
    # a scan's point placed by its velodyne pose lands where the camera pose puts it, in velodyne axes
    p_velo = np.array([10.0, 2.0, -1.7, 1.0])
    cam = np.loadtxt(tmp_path / "seq" / "poses.txt")[3].reshape(3, 4)
    in_cam0 = cam @ np.append((_TR @ p_velo)[:3], 1.0)
    assert np.allclose(poses.matrices[3] @ p_velo, np.linalg.inv(_TR) @ np.append(in_cam0, 1.0))


def test_kitti_poses_take_tr_velo_to_cam_an_explicit_calib_and_default_times(tmp_path):
    velo = _velo_poses(4)
    path = _write_kitti(tmp_path / "a", velo, tr_key="Tr_velo_to_cam", times=False)
    poses = read_poses(path)
    assert np.allclose(poses.matrices, velo, atol=1e-9) and np.allclose(poses.time, 0.1 * np.arange(4))
    other = _write_kitti(tmp_path / "b", velo, tr_key=None)  # its own calib has no Tr: give one
    assert np.allclose(read_poses(other, calib=tmp_path / "a" / "calib.txt").matrices, velo, atol=1e-9)


def test_kitti_poses_without_calib_or_tr_are_refused_in_one_line(tmp_path):
    path = _write_kitti(tmp_path / "seq", _velo_poses(3), tr_key=None)
    with pytest.raises(DataError, match=r"no Tr \(velodyne -> camera\) line") as err:
        read_poses(path)
    assert "\n" not in str(err.value)
    (tmp_path / "seq" / "calib.txt").unlink()
    with pytest.raises(DataError, match="no such calib.txt.*Tr"):
        read_poses(path)
    with pytest.raises(DataError, match="no such calib.txt"):
        read_poses(_write_kitti(tmp_path / "ok", _velo_poses(3)), calib=tmp_path / "missing.txt")


def test_a_poses_csv_is_not_taken_for_kitti_and_short_kitti_rows_are_refused(tmp_path):
    from curbside.io.poses import is_kitti_poses

    csv_path = write_poses(tmp_path / "poses.csv", _table())
    assert not is_kitti_poses(csv_path)
    assert is_kitti_poses(_write_kitti(tmp_path / "k", _velo_poses(2)))
    bad = tmp_path / "k" / "poses.txt"
    bad.write_text(bad.read_text() + "1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(InputFileError, match="poses.txt: .*the same 12 numbers") as err:
        read_poses(bad)
    assert "usecols" not in str(err.value)  # numpy's advice is not the user's fix


def test_kitti_poses_are_a_local_frame_without_advice_to_pass_a_crs(tmp_path, caplog):
    path = _write_kitti(tmp_path / "seq", _velo_poses(2))
    with caplog.at_level("WARNING"):
        assert poses_crs(path) is None
    assert "--crs" not in caplog.text
