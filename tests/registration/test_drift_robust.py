"""The drift fit's overlap rows: the pool of level points that seek partners stays the whole
scan when pairs are thinned (it once shrank to the first points of the walk), Huber's IRLS
weights keep a bounded pull on far residuals, and passes without control points are drawn in
by their overlap with passes that have them (the seed-15 failure)."""
import numpy as np
import pytest

from curbside.registration.core import corner_observations
from curbside.registration.drift import PlanPrior, RobustLoss, _OverlapSampler, fit_drift, robust_scale, robust_weights

from . import synthetic as S

HEIGHT_ONLY = dict(xy_max=0.0, yaw_max=0.0)


@pytest.fixture(scope="module")
def height_walk():
    cloud, true = S.walk(points_per_frame=100, **HEIGHT_ONLY)
    return cloud, true


def test_level_pool_stays_the_whole_walk_when_pairs_are_thinned(height_walk):
    cloud, _ = height_walk
    xyz, t = cloud.xyz, cloud["gps_time"]
    sampler = _OverlapSampler.build(xyz, t, None, np.random.default_rng(0), 5.0, 0.1, 20_000, 0.05, 500, 0.01)
    pool = sampler.level.copy()
    for _ in range(3):                 # every step draws from the same pool, over the whole walk
        i, j, n, r, w = sampler.rows(xyz, t, 0.6)
        assert np.array_equal(sampler.level, pool)
        level = np.abs(n[:, 2]) >= 0.9
        assert 0 < level.sum() <= 500
        assert t[i[level]].max() > 0.9 * t.max()           # late passes still seek partners
        assert np.mean(t[i[level]] > 0.5 * t.max()) > 0.25


def test_huber_weights_bound_the_pull_and_tukey_drops_beyond_its_cut():
    rng = np.random.default_rng(0)
    r = np.concatenate([rng.normal(0, 0.004, 200), [0.3, -1.5]])
    scale = robust_scale(r, floor=0.001)
    assert 0.003 < scale < 0.005                            # the MAD scale ignores the two outliers
    w = robust_weights(r, "huber", cut=0.04, huber_k=1.345, floor=0.001)
    c = 1.345 * scale
    inside = np.abs(r) <= c
    assert np.all(w[inside] == 1.0)
    assert np.allclose(w[~inside] ** 2 * np.abs(r[~inside]), c)   # influence (weight x residual) capped at c
    assert np.all(w > 0)
    tukey = robust_weights(r, "tukey", cut=0.04, huber_k=1.345, floor=0.001)
    assert np.all(tukey[-2:] == 0.0) and np.all(tukey[:-2] > 0)
    with pytest.raises(ValueError, match="huber or tukey"):
        robust_weights(r, "cauchy", 0.04, 1.345, 0.001)


def _late_height_error(loss, cloud, true):
    """Height RMSE of the last two of four passes, fitted with control points seen in the first
    two only (on the first dashed line): the late passes hang on the overlap."""
    corners = S.dash_corners()
    line = corners[np.abs(corners[:, 1] - 1.5) < 0.1]
    observed = S.observed_corners(cloud, true, line, best_pass=True, **HEIGHT_ONLY)
    obs, corner_t, _ = corner_observations(cloud, observed, 0.1, 5.0)
    xyz, t = cloud.xyz, cloud["gps_time"]
    early = corner_t < t.max() / 2
    obs, corner_t, line = obs[early], corner_t[early], line[early]
    late = t > t.max() / 2 + 1
    assert len(obs) >= 6 and corner_t.max() < t[late].min()   # no control point in the late passes
    fit = fit_drift(xyz, t, obs, corner_t, line, 0.015, 0.02, 2.0, 0.003, smoothness_xy=0.0005, max_pairs=20_000,
                    max_rows=3000, prior=PlanPrior(1e-5, 1e-7), robust=RobustLoss(loss))
    dz = fit.model.correct(xyz[late], t[late])[:, 2] - true[late, 2]
    return float(np.sqrt(np.mean(dz ** 2))), float(np.sqrt(np.mean((xyz[late, 2] - true[late, 2]) ** 2)))


def test_passes_without_control_points_are_drawn_in_by_the_overlap(height_walk):
    cloud, true = height_walk
    fitted, raw = _late_height_error("huber", cloud, true)
    assert raw > 0.15                                       # the late passes drifted by decimetres
    assert fitted < 0.015, (fitted, raw)
