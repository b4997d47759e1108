"""poses.csv for tracking: frames a data set dropped get interpolated poses, none outside the range."""
import numpy as np
import pytest

from curbside.errors import FormatError
from curbside.tracking.products import read_poses


def _write(path, rows):
    lines = ["frame,time,x,y,z,roll,pitch,yaw"] + [",".join(str(v) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_dropped_frames_get_interpolated_poses(tmp_path):
    # frames 2 and 3 dropped; yaw crosses +-pi between frames 1 and 4, so it must be unwrapped
    p = _write(tmp_path / "poses.csv", [(0, 0.0, 10, 20, 50, 0, 0, 3.0), (1, 1.0, 11, 20, 50, 0, 0, 3.1),
                                        (4, 4.0, 14, 26, 50, 0, 0, 3.1 + 0.3 - 2 * np.pi)])
    poses = read_poses(p)
    assert poses.frames.tolist() == [0, 1, 2, 3, 4]
    np.testing.assert_allclose(poses.position[2], [12, 22, 50])
    yaw2 = np.arctan2(poses.rotation[2, 1, 0], poses.rotation[2, 0, 0])
    # a third of the way along the short arc (3.2 rad), not the long way round the circle
    assert (yaw2 - 3.2 + np.pi) % (2 * np.pi) - np.pi == pytest.approx(0.0, abs=1e-9)
    box = np.array([[1.0, 2.0, -50.0, 0.2, 4.0, 2.0, 1.5]])  # x y z theta l w h, the tracker's order
    back = poses.to_sensor(np.array([3]), poses.to_world(np.array([3]), box, np.zeros(3)), np.zeros(3))
    np.testing.assert_allclose(back, box, atol=1e-9)


def test_no_pose_is_made_up_outside_the_recorded_frames(tmp_path):
    poses = read_poses(_write(tmp_path / "poses.csv", [(2, 0.0, 0, 0, 50, 0, 0, 0), (3, 1.0, 1, 0, 50, 0, 0, 0)]))
    with pytest.raises(FormatError, match="no pose for frame 5"):
        poses.index(np.array([5]))
