"""The drift fit's faster pieces give the same answers as the plain ones: sparse normal equations
equal the dense product, the cell lookup finds every point near a corner, the NumPy correction
equals the numba kernel; the subsample favours the paint edges, and points on slopes pair with
slopes of other passes (the overlap's plan evidence)."""
import numpy as np
from scipy.spatial import cKDTree

from curbside.cloud import Cloud
from curbside.registration.core import fit_subsample, points_near
from curbside.registration.drift import (DriftModel, _OverlapSampler, apply_corrected, overlap_pairs,
                                         sparse_normal_equations)

from . import synthetic as S


def test_sparse_normal_equations_equal_the_dense_product_with_repeated_columns():
    rng = np.random.default_rng(0)
    P, R = 24, 300
    cols = rng.integers(0, P, (R, 16))
    cols[:, 1] = cols[:, 0]                          # a repeated column adds up
    vals, b = rng.normal(size=(R, 16)), rng.normal(size=R)
    A = np.zeros((R, P))
    for r in range(R):
        np.add.at(A[r], cols[r], vals[r])
    normal, rhs = sparse_normal_equations(cols, vals, b, P)
    assert np.allclose(normal, A.T @ A, atol=1e-10) and np.allclose(rhs, A.T @ b, atol=1e-10)


def test_cell_lookup_keeps_every_point_near_a_corner_and_drops_most_others():
    rng = np.random.default_rng(1)
    xyz = rng.uniform(-10, 10, (200_000, 3))
    centres = rng.uniform(-10, 10, (30, 3))
    found = points_near(xyz, centres, 0.1)
    d, _ = cKDTree(centres[:, :2]).query(xyz[:, :2], distance_upper_bound=0.1)
    within = np.flatnonzero(np.isfinite(d))
    assert np.isin(within, found).all()
    assert len(found) < 8 * len(within)


def test_numpy_correction_equals_the_numba_kernel_small_and_large_heading():
    rng = np.random.default_rng(2)
    xyz, t = rng.uniform(-20, 20, (5000, 3)), rng.uniform(-5, 105, 5000)
    for yaw in (0.003, 0.2):
        model = DriftModel(0.0, 2.0, rng.normal(0, [0.03, 0.03, 0.2, yaw], (51, 4)))
        assert np.allclose(apply_corrected(np.eye(4), model, xyz, t), model.correct(xyz, t), atol=1e-12)


def test_subsample_draws_its_edge_share_where_paint_meets_road():
    cloud, true = S.walk(points_per_frame=400)
    paint = S._paint(true[:, 0], true[:, 1]) > 0
    idx = fit_subsample(cloud, 4000, 0.5, seed=0)
    assert len(np.unique(idx)) == len(idx) and np.all(np.diff(idx) > 0) and len(idx) <= 4000
    uniform = fit_subsample(cloud, 4000, 0.0, seed=0)
    # paint is a few per cent of the road: the edge share draws several times more of it
    assert paint[idx].mean() > 2.5 * paint[uniform].mean()
    no_rgb = Cloud(cloud.xyz, {"gps_time": cloud["gps_time"]})
    assert len(fit_subsample(no_rgb, 4000, 0.5, seed=0)) == 4000


def test_slope_points_pair_with_slopes_of_other_passes():
    cloud, _ = S.walk(points_per_frame=200, xy_max=0.0, yaw_max=0.0, z_max=0.0)
    xyz, t = cloud.xyz, cloud["gps_time"]
    lift = 0.1 * cloud["rgb"][:, 0] / 65535.0
    plain = _OverlapSampler.build(xyz, t, lift, np.random.default_rng(0), 5.0, 0.1, 20_000, 0.05, 2000, 0.01)
    plain.edge_partners = False
    paired = _OverlapSampler.build(xyz, t, lift, np.random.default_rng(0), 5.0, 0.1, 20_000, 0.05, 2000, 0.01)
    n_plain = np.abs(plain.rows(xyz, t, 0.6)[2][:, 2]) < 0.9
    n_paired = np.abs(paired.rows(xyz, t, 0.6)[2][:, 2]) < 0.9
    assert n_paired.sum() > 1.2 * max(n_plain.sum(), 1)
    i, j = overlap_pairs(xyz, t, 5.0, 0.1, plan=True, query=paired.edge, targets=paired.edge)
    assert np.isin(j, paired.edge).all() and np.all(np.abs(t[i] - t[j]) >= 5.0)


def test_corner_frames_weight_along_the_dash_less_than_across():
    from curbside.registration.drift import corner_frames

    corners = S.dash_corners()                       # dashes along x, 0.15 m wide
    frames = corner_frames(corners, 0.015, 0.02, sigma_along=0.02)
    along, across = frames[:, 0, :2], frames[:, 1, :2]
    assert np.allclose(np.abs(along[:, 0]), 1 / np.hypot(0.015, 0.02)) and np.allclose(along[:, 1], 0, atol=1e-9)
    assert np.allclose(np.abs(across[:, 1]), 1 / 0.015) and np.allclose(frames[:, 2, 2], 1 / 0.02)
    lone = corner_frames(np.array([[0.0, 0, 0], [5.0, 0, 0]]), 0.015, 0.02, sigma_along=0.02)
    assert np.allclose(lone, np.diag([1 / 0.015, 1 / 0.015, 1 / 0.02]))   # no partner: isotropic
    assert np.allclose(corner_frames(corners, 0.015, 0.02, None)[0], np.diag([1 / 0.015, 1 / 0.015, 1 / 0.02]))


def test_coarse_score_equals_the_dense_distance_table():
    from scipy.spatial import cKDTree

    from curbside.registration.coarse import _score

    rng = np.random.default_rng(3)
    corners = rng.uniform(-20, 20, (60, 2))
    gcp = rng.uniform(-20, 20, (30, 2))
    gcp[:10] = corners[:10] @ np.array([[np.cos(0.3), np.sin(0.3)], [-np.sin(0.3), np.cos(0.3)]]) + [1.0, -2.0]
    th = np.concatenate([[0.3], rng.uniform(-np.pi, np.pi, 40)])
    t = np.vstack([[1.0, -2.0], rng.uniform(-5, 5, (40, 2))])
    c, s = np.cos(th)[:, None], np.sin(th)[:, None]
    x = c * corners[None, :, 0] - s * corners[None, :, 1] + t[:, None, 0]
    y = s * corners[None, :, 0] + c * corners[None, :, 1] + t[:, None, 1]
    d = np.hypot(x[:, None, :] - gcp[None, :, 0, None], y[:, None, :] - gcp[None, :, 1, None]).min(axis=2)
    n_in, cost = _score(th, t, cKDTree(corners), gcp, 0.15)
    assert n_in[0] >= 10
    np.testing.assert_array_equal(n_in, (d < 0.15).sum(axis=1))
    np.testing.assert_allclose(cost, np.minimum(d, 0.15).sum(axis=1), atol=1e-9)
