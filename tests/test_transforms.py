import numpy as np

from curbside.transforms import pose_matrices, rotation_rpy, rpy_from_rotation


def test_yaw_turns_x_to_y_and_angles_round_trip():
    assert np.allclose(rotation_rpy(0, 0, np.pi / 2) @ [1, 0, 0], [0, 1, 0])
    rpy = np.array([[0.1, -0.2, 2.5], [0.0, 0.3, -1.0]])
    assert np.allclose(rpy_from_rotation(rotation_rpy(*rpy.T)), rpy)
    R = rotation_rpy(*rpy.T)
    assert np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3))


def test_pose_matrices():
    m = pose_matrices([1.0], [2.0], [3.0], [0.0], [0.0], [np.pi])
    assert np.allclose(m[0] @ [1, 0, 0, 1], [0, 2, 3, 1])
