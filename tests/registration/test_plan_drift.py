"""Plan drift on coarse knots: the knots follow the control points' times, the basis is exactly
piecewise linear, too few control points leave the plan rigid, and on a walk with known plan
drift the coarse plan fit beats the rigid plan."""
import numpy as np
import pytest

from curbside.registration import ControlPoints, RegistrationParams, register_scan
from curbside.registration.drift import DriftModel, PlanBasis

from . import synthetic as S


def test_basis_knots_hold_enough_control_points_and_interpolate_linearly():
    model = DriftModel.zero(0.0, 100.0, 2.0)
    times = np.array([5, 10, 15, 20, 60, 65, 70, 75, 90.0])
    basis = PlanBasis.build(model, times, per_span=3, min_span_s=10.0, prior_xy=0.1, prior_yaw=0.005)
    assert basis.knot_times[0] == 5.0 and basis.knot_times[-1] == 90.0   # held beyond the first and last
    assert len(basis.knot_times) == 4            # 9 points, 3 per span
    counts = np.histogram(times, basis.knot_times)[0]
    assert counts.min() >= 2 and counts.sum() == len(times)
    C, K = len(basis.knot_times), len(model.coeffs)
    g = np.zeros(basis.S.shape[1])
    g[:K] = np.arange(K)                          # heights: every fine knot its own
    g[K:K + C] = [0.0, 0.01, -0.02, 0.03]         # dx on the coarse knots
    fine = (basis.S @ g).reshape(-1, 4)
    assert np.allclose(fine[:, 2], np.arange(K))
    assert np.allclose(fine[:, 0], np.interp(model.times, basis.knot_times, g[K:K + C]))
    assert np.allclose(fine[:, [1, 3]], 0.0)


def test_too_few_control_points_or_too_short_spans_leave_the_plan_rigid_or_coarser():
    model = DriftModel.zero(0.0, 100.0, 2.0)
    assert PlanBasis.build(model, np.array([10.0, 50.0]), per_span=3, min_span_s=10.0, prior_xy=0.1, prior_yaw=0.005) is None
    bunched = np.array([49, 50, 51, 52, 53, 54.0])
    assert PlanBasis.build(model, bunched, per_span=3, min_span_s=30.0, prior_xy=0.1, prior_yaw=0.005) is None
    spread = np.array([10, 11, 12, 13, 14, 50.0])   # 2 spans by count, but a 3 s span: one linear span
    assert len(PlanBasis.build(model, spread, per_span=3, min_span_s=30.0, prior_xy=0.1, prior_yaw=0.005).knot_times) == 2


def _plan_rmse(reg, cloud, true):
    e = reg.apply(cloud.xyz, cloud["gps_time"]) - S.to_national(true)
    return float(np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1))))


@pytest.fixture(scope="module")
def plan_walk():
    drift = dict(xy_max=0.05, yaw_max=0.002)
    cloud, true = S.walk(points_per_frame=100, **drift)
    corners = S.dash_corners()
    rng = np.random.default_rng(2)
    gnss = S.to_national(corners) + rng.normal(0, 0.003, (len(corners), 3))
    control = ControlPoints([f"g{i}" for i in range(len(corners))], gnss, "EPSG:7415")
    return cloud, true, control, S.observed_corners(cloud, true, corners, best_pass=True, **drift)


def test_coarse_plan_drift_beats_the_rigid_plan_on_known_drift(plan_walk):
    cloud, true, control, observed = plan_walk
    base = RegistrationParams(fit_points=30_000, drift_iterations=4, plan_drift=False)
    rigid_plan = register_scan(cloud, control, base, corners=observed)
    fitted = register_scan(cloud, control, RegistrationParams(fit_points=30_000, drift_iterations=4, plan_span_points=4,
                                                              plan_min_span=20.0, plan_drift=False, smoothness_xy=0.0005),
                           corners=observed)
    assert fitted.stats["drift_fit"]["plan_knot_times"] is not None
    before, after = _plan_rmse(rigid_plan, cloud, true), _plan_rmse(fitted, cloud, true)
    assert after < 0.6 * before, (before, after)
    s = fitted.summary()
    assert np.isfinite(s["loo_rmse_3d_m"]) and s["loo_rmse_3d_m"] >= 0.9 * s["rmse_3d_m"]   # re-solved in the plan basis


def test_fewer_control_points_than_a_span_keep_the_rigid_plan(plan_walk):
    cloud, true, control, observed = plan_walk
    params = RegistrationParams(fit_points=20_000, drift_iterations=3, plan_span_points=len(control) + 1,
                                plan_min_span=20.0, plan_drift=False)   # one span would need more points than there are
    reg = register_scan(cloud, control, params, corners=observed)
    assert reg.stats["drift_fit"]["plan_knot_times"] is None
    assert np.abs(reg.drift.coeffs[:, [0, 1]]).max() < 1e-3 and np.abs(reg.drift.coeffs[:, 3]).max() < 1e-5


def test_default_plan_drift_on_every_knot_beats_the_rigid_plan_and_its_loo_stays_honest(plan_walk):
    cloud, true, control, observed = plan_walk
    rigid_plan = register_scan(cloud, control, RegistrationParams(fit_points=30_000, drift_iterations=4, plan_drift=False),
                               corners=observed)
    fitted = register_scan(cloud, control, RegistrationParams(fit_points=30_000, drift_iterations=4), corners=observed)
    before, after = _plan_rmse(rigid_plan, cloud, true), _plan_rmse(fitted, cloud, true)
    assert after < 0.92 * before, (before, after)
    s = fitted.summary()
    # each control point is predicted without its own rows: never better than the fit that saw it
    assert s["loo_rmse_3d_m"] >= s["rmse_3d_m"]
    assert np.all(np.linalg.norm(fitted.loo_residuals, axis=1) + 1e-9 >= 0.5 * np.linalg.norm(fitted.residuals, axis=1))


def test_leave_one_out_agrees_with_a_refit_made_without_the_point(plan_walk):
    """The LOO residual (the final linear system re-solved without a point's rows) predicts the
    point as a whole new fit without it does: it is not a residual the point itself pulled down."""
    from curbside.registration.core import corner_observations
    from curbside.registration.drift import corrected_corners

    cloud, _, control, observed = plan_walk
    params = RegistrationParams(fit_points=30_000, drift_iterations=4)
    full = register_scan(cloud, control, params, corners=observed)
    obs, times, _ = corner_observations(cloud, observed, params.corner_radius, params.min_pass_gap)
    matched = [k for k, m in enumerate(full.matches) if m is not None]
    for k in (matched[0], matched[len(matched) // 2]):
        keep = np.arange(len(control)) != k
        others = ControlPoints([control.ids[i] for i in np.flatnonzero(keep)], control.xyz[keep], control.crs)
        refit = register_scan(cloud, others, params, corners=observed)
        m = full.matches[k]
        predicted = corrected_corners(refit.transform, refit.drift, obs[m:m + 1], times[m:m + 1])[0] - control.xyz[k]
        assert np.linalg.norm(predicted - full.loo_residuals[k]) < 0.004, (k, predicted, full.loo_residuals[k])
        assert np.linalg.norm(full.loo_residuals[k]) >= np.linalg.norm(full.residuals[k]) - 0.002
