"""Post feet from geometry: a thin vertical column standing alone is found, its axis and foot
height within a centimetre; a wall, a kerb and a second pass's drifted ground are not posts."""
import numpy as np

from curbside.registration.poles import _fit_circle, find_pole_feet


def _street(rng, with_wall=True):
    """Two passes over a flat 8 x 8 m patch (the second 0.3 m higher: vertical drift), a post of
    radius 0.04 m at (2, 1) seen from one side over its lowest 0.35 m in the first pass, a kerb
    0.12 m high along y = -2, and a wall 3 m long."""
    parts = []
    for t0, dz in ((0.0, 0.0), (30.0, 0.3)):
        xy = rng.uniform(-4, 4, (60_000, 2))
        z = np.where(xy[:, 1] < -2, 0.0, 0.12) + dz + rng.normal(0, 0.003, len(xy))
        t = t0 + (xy[:, 0] + 4) / 8 * 10.0
        parts.append((np.column_stack([xy, z]), t))
    a = rng.uniform(-np.pi / 2, np.pi / 2, 400)          # the side facing the walker
    h = rng.uniform(0.12, 0.47, 400)
    post = np.column_stack([2 + 0.04 * np.cos(a), 1 + 0.04 * np.sin(a), h]) + rng.normal(0, 0.002, (400, 3))
    parts.append((post, np.full(400, 7.5)))
    if with_wall:
        u, h = rng.uniform(0, 3, 3000), rng.uniform(0.12, 1.5, 3000)
        parts.append((np.column_stack([-3 + u, np.full(3000, 3.0), h]), 0.5 + u))
    xyz = np.vstack([p for p, _ in parts])
    t = np.concatenate([t for _, t in parts])
    return xyz, t


def test_a_post_is_found_with_its_axis_and_foot():
    xyz, t = _street(np.random.default_rng(1))
    feet = find_pole_feet(xyz, t)
    assert len(feet) == 1
    assert np.hypot(feet.xyz[0, 0] - 2, feet.xyz[0, 1] - 1) < 0.01
    assert abs(feet.xyz[0, 2] - 0.12) < 0.01
    assert abs(feet.radius[0] - 0.04) < 0.01
    assert abs(feet.times[0] - 7.5) < 1e-9


def test_the_thresholds_are_registration_params():
    import dataclasses

    import pytest

    from curbside.errors import ParameterError
    from curbside.registration import RegistrationParams

    xyz, t = _street(np.random.default_rng(1))
    p = RegistrationParams()
    assert len(find_pole_feet(xyz, t, dataclasses.replace(p, pole_radius_max=0.03))) == 0  # the post is 0.04
    assert len(find_pole_feet(xyz, t, dataclasses.replace(p, pole_min_points=1000))) == 0  # it has 400 points
    assert len(find_pole_feet(xyz, t, dataclasses.replace(p, pole_ground_points=10 ** 6))) == 0  # ground too thin
    with pytest.raises(ParameterError, match="pole_radius_min"):
        RegistrationParams(pole_radius_min=0.3)
    # the one pair that fails, named as the options typed
    with pytest.raises(ParameterError, match=r"^--pole-band-low 3\.0 must be below --pole-band-high 2\.0 "):
        RegistrationParams(pole_band_low=3.0)


def test_no_post_no_foot():
    xyz, t = _street(np.random.default_rng(2))
    keep = np.hypot(xyz[:, 0] - 2, xyz[:, 1] - 1) > 0.1
    assert len(find_pole_feet(xyz[keep], t[keep])) == 0


def test_circle_fit_recovers_an_arc():
    a = np.linspace(-1.0, 1.0, 50)
    c, r = _fit_circle(np.column_stack([3 + 0.05 * np.cos(a), -1 + 0.05 * np.sin(a)]))
    np.testing.assert_allclose(c, [3, -1], atol=1e-9)
    assert abs(r - 0.05) < 1e-9


def test_register_scan_pairs_a_control_point_on_a_post_foot():
    import dataclasses

    from curbside.cloud import Cloud
    from curbside.registration import ControlPoints, RegistrationParams, register_scan

    from . import synthetic as syn

    cloud, true = syn.walk(seed=0)
    rng = np.random.default_rng(5)
    foot = np.array([12.0, 0.3, syn._height(np.array([12.0]), np.array([0.3]))[0]])
    a = rng.uniform(0, np.pi, 300)                     # the side facing the first pass (y = 0.75)
    post = np.column_stack([foot[0] + 0.04 * np.cos(a), foot[1] + 0.04 * np.sin(a), foot[2] + rng.uniform(0.05, 0.4, 300)])
    t_post = np.full(300, 15.0)                        # the first pass walks past x = 12 at 15 s
    xyz = np.vstack([cloud.xyz, syn.apply_drift(post, t_post)])
    columns = {"rgb": np.vstack([cloud["rgb"], np.full((300, 3), 30000, np.uint16)]),
               "gps_time": np.concatenate([cloud["gps_time"], t_post])}
    scan = Cloud(xyz, columns)
    dashes = syn.dash_corners()
    corners = syn.observed_corners(cloud, true, dashes, best_pass=True)
    gcp = syn.to_national(np.vstack([dashes, foot]))
    control = ControlPoints([str(i) for i in range(len(gcp))], gcp, "EPSG:7415")
    fast = RegistrationParams(fit_points=40_000, drift_iterations=5)
    with_feet = register_scan(scan, control, fast, corners=corners)
    without = register_scan(scan, control, dataclasses.replace(fast, pole_feet=False), corners=corners)
    assert with_feet.stats["pole_feet"] == 1
    assert np.isfinite(with_feet.residuals[-1]).all() and np.linalg.norm(with_feet.residuals[-1]) < 0.03
    assert np.isnan(without.residuals[-1]).all()


def test_the_dense_and_the_sorted_vertical_test_find_the_same_cells():
    from curbside.registration.poles import _vertical_keys

    rng = np.random.default_rng(5)
    key = rng.integers(0, 3000, 20_000)
    z = rng.normal(0, 0.1, len(key))
    dense, by_sort = _vertical_keys(key, z, 0.2, 5), _vertical_keys(key, z, 0.2, 5, dense_factor=0)
    assert len(dense) > 100 and np.array_equal(dense, by_sort)
    assert np.all(np.diff(dense) > 0)
