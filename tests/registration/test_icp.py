"""ICP point-to-point and point-to-plane: a known rigid motion is recovered."""
import numpy as np
import pytest

from curbside.errors import DataError
from curbside.registration import apply_transform, estimate_normals, icp_point_to_plane, icp_point_to_point, rigid_fit


def _surface(n=4000, seed=0):
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(-5, 5, n), rng.uniform(-5, 5, n)
    return np.column_stack([x, y, 0.3 * np.sin(x) + 0.2 * np.cos(0.7 * y)])


def _motion(yaw=0.05, shift=(0.2, -0.1, 0.05)):
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = shift
    return T


def test_rigid_fit_recovers_transform_yaw_only_and_full():
    src = _surface(50)
    T = _motion()
    dst = apply_transform(T, src)
    assert np.allclose(rigid_fit(src, dst), T, atol=1e-9)
    assert np.allclose(rigid_fit(src, dst, yaw_only=True), T, atol=1e-9)


def test_point_to_point_recovers_motion():
    dst = _surface()
    T = _motion()
    src = apply_transform(np.linalg.inv(T), dst)
    est, stats = icp_point_to_point(src, dst, max_distance=1.0, max_iterations=60)
    assert np.allclose(est, T, atol=1e-3)
    assert stats.rmse < 1e-3 and stats.fitness > 0.99


def test_point_to_plane_recovers_motion_in_national_coordinates():
    dst = _surface() + [121000.0, 487000.0, 2.0]  # large coordinates: the linearisation must stay centred
    normals = estimate_normals(dst, k=12)
    T = _motion(0.02, (0.1, 0.05, -0.03))
    T[:3, 3] += dst.mean(axis=0) - T[:3, :3] @ dst.mean(axis=0)  # the same motion about the cloud's centre
    src = apply_transform(np.linalg.inv(T), dst)
    est, stats = icp_point_to_plane(src, dst, normals, max_distance=1.0, max_iterations=40)
    moved = apply_transform(est, src)
    assert np.sqrt(np.mean(np.sum((moved - dst) ** 2, axis=1))) < 2e-3
    assert stats.converged


def test_normals_of_a_plane_point_up():
    xyz = _surface(500) * [1, 1, 0]
    assert np.allclose(estimate_normals(xyz, k=8), [0, 0, 1], atol=1e-6)


def test_too_few_points_is_a_clear_error():
    with pytest.raises(DataError, match="at least 3"):
        icp_point_to_point(np.zeros((2, 3)), np.zeros((5, 3)))
