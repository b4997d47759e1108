"""Ground connectivity from the sensor (semantic.reach) on known geometry."""
import numpy as np
import pytest
from scipy import sparse
from scipy.sparse.csgraph import dijkstra

from curbside.semantic import reach
from curbside.semantic._kernels import grid_reach
from curbside.semantic.features import FeatureParams, compute_features, feature_names

COST, STEPS, DETOUR, RISE, HEIGHT = range(5)


def _street(kerb=0.15, ramp=False, seed=0):
    """A road at z = -1.7 (the sensor 1.7 m above it) for |y| < 5, a sidewalk ``kerb`` higher for
    5 < y < 9; with ``ramp``, a driveway for 10 < x < 14 rises from the road to the sidewalk over
    y 4..5.5 (1 cm per 5 cm: no neighbouring cells differ by more than the tolerance)."""
    rng = np.random.default_rng(seed)
    xy = np.column_stack([rng.uniform(-20, 20, 60000), rng.uniform(-5, 9, 60000)])
    z = np.where(xy[:, 1] > 5, -1.7 + kerb, -1.7)
    if ramp:
        on = (xy[:, 0] > 10) & (xy[:, 0] < 14) & (xy[:, 1] > 4) & (xy[:, 1] < 5.5)
        z[on] = -1.7 + kerb * (xy[on, 1] - 4) / 1.5
    return np.column_stack([xy, z])


def _at(xyz, columns, x, y):
    return columns[np.argmin(np.hypot(xyz[:, 0] - x, xyz[:, 1] - y))]


def test_a_kerb_costs_its_height_and_counts_one_step():
    xyz = _street()
    F = reach.reach_features(xyz, xyz, FeatureParams())
    road, walk = _at(xyz, F, 0, -3), _at(xyz, F, 0, 7)
    assert road[COST] == pytest.approx(0, abs=1e-9) and road[STEPS] == 0
    assert walk[COST] == pytest.approx(0.15 - 0.02, abs=1e-6) and walk[STEPS] == 1
    assert walk[HEIGHT] == pytest.approx(0.15, abs=1e-6) and road[HEIGHT] == pytest.approx(0, abs=1e-6)
    assert walk[RISE] == pytest.approx(0, abs=1e-6)  # one straight climb: no more than the height it bridges
    assert 0.9 < road[DETOUR] < 1.2 and 0.9 < walk[DETOUR] < 1.2


def test_a_driveway_lets_the_sidewalk_be_reached_free_round_about():
    xyz = _street(ramp=True)
    F = reach.reach_features(xyz, xyz, FeatureParams())
    walk = _at(xyz, F, -12, 7)  # 24 m from the driveway: reached along the sidewalk, no step
    assert walk[COST] == pytest.approx(0, abs=1e-9) and walk[STEPS] == 0
    assert walk[DETOUR] > 1.5  # the path goes to the driveway and back


def test_unreached_ground_and_far_queries_take_the_fill_value():
    xyz = _street(kerb=0.0)
    island = np.column_stack([np.random.default_rng(1).uniform(30, 32, 2000), np.random.default_rng(2).uniform(-1, 1, 2000),
                              np.full(2000, -1.7)])  # 10 m of empty ground between: never joined
    cloud = np.concatenate([xyz, island])
    F = reach.reach_features(cloud, np.array([[31.0, 0.0, -1.7], [60.0, 0.0, -1.7], [0.0, -3.0, -1.7]]), FeatureParams())
    assert (F[0] == reach.UNREACHED).all() and (F[1] == reach.UNREACHED).all()
    assert F[2, COST] == 0


def test_the_kernel_is_dijkstra():
    # random heights with holes: the kernel's costs equal scipy's csgraph Dijkstra on the same 8-neighbour graph
    rng = np.random.default_rng(4)
    h, w = 23, 31
    z = rng.normal(0, 0.05, (h, w))
    z[rng.random((h, w)) < 0.15] = np.nan
    start = np.flatnonzero(~np.isnan(z.ravel()))[:3]
    tol, tie = 0.02, 1e-4
    rows, cols, weights = [], [], []
    for i in range(h):
        for j in range(w):
            for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
                a, b = (i, j), (i + di, j + dj)
                if b[0] < h and 0 <= b[1] < w and not np.isnan(z[a]) and not np.isnan(z[b]):
                    wt = max(0.0, abs(z[a] - z[b]) - tol) + tie * np.hypot(di, dj) * 0.25
                    rows += [i * w + j, b[0] * w + b[1]]
                    cols += [b[0] * w + b[1], i * w + j]
                    weights += [wt, wt]
    graph = sparse.csr_matrix((weights, (rows, cols)), shape=(h * w, h * w))
    expected = dijkstra(graph, indices=start, min_only=True)
    cost, steps, length, rise, origin = grid_reach(np.ascontiguousarray(z.ravel()), w, start, 0.25, tol, 0.06, tie)
    reached = origin >= 0
    np.testing.assert_array_equal(reached, np.isfinite(expected))
    np.testing.assert_allclose(cost[reached] + tie * length[reached], expected[reached], atol=1e-12)
    assert (cost[reached] >= 0).all() and np.isinf(cost[~reached]).all()


def test_feature_columns_on_and_off():
    xyz = _street()
    off, on = FeatureParams(), FeatureParams(reach=True)
    assert feature_names(on) == feature_names(off) + reach.REACH_FEATURES
    feats = compute_features(xyz, None, on)
    assert feats.X.shape[1] == len(feature_names(on))
    walk = feats.point_voxel[np.argmin(np.hypot(xyz[:, 0], xyz[:, 1] - 7))]
    assert feats.X[walk, feats.names.index("reach_steps")] == 1
    np.testing.assert_array_equal(feats.X[:, :len(feature_names(off))], compute_features(xyz, None, off).X)


def test_step_range_and_fill_are_feature_params():
    xyz = _street()
    far = np.array([[15.0, -3.0, -1.7], [0.0, 7.0, -1.55]])
    base = reach.reach_features(xyz, far, FeatureParams())
    assert base[0, COST] == pytest.approx(0, abs=1e-9) and base[1, STEPS] == 1
    # a 0.15 m kerb is no step where steps start at 0.2 m (its height beyond the tolerance still costs)
    high = reach.reach_features(xyz, far, FeatureParams(reach_step=0.2))
    assert high[1, STEPS] == 0 and high[1, COST] == pytest.approx(base[1, COST])
    # a query 15 m out lies beyond a 10 m range: unreached
    near = reach.reach_features(xyz, far, FeatureParams(reach_max_range=10.0))
    assert (near[0] == reach.UNREACHED).all() and near[1, STEPS] == 1


def test_fill_bridges_a_ring_gap_no_wider_than_it():
    # a road with an empty 1.5 m band across x = 10..11.5: filled (2 m) it is crossed, unfilled (0.5 m) not
    xyz = _street(kerb=0.0)
    xyz = xyz[(xyz[:, 0] < 10) | (xyz[:, 0] > 11.5)]
    q = np.array([[15.0, 0.0, -1.7]])
    assert reach.reach_features(xyz, q, FeatureParams(reach_fill=2.0))[0, COST] == pytest.approx(0, abs=1e-9)
    assert (reach.reach_features(xyz, q, FeatureParams(reach_fill=0.5))[0] == reach.UNREACHED).all()


def test_the_sensors_strip_is_feature_params():
    # a strip 6 m either side reaches over the kerb (5 m out): its sidewalk cells start paths only
    # where the tolerance round the strip's (road) median takes the 0.15 m kerb in
    xyz = _street()
    walk = np.array([[0.0, 7.0, -1.55]])
    wide = reach.reach_features(xyz, walk, FeatureParams(reach_source_half_width=6.0))
    assert wide[0, COST] == pytest.approx(0.13, abs=1e-6) and wide[0, STEPS] == 1
    loose = reach.reach_features(xyz, walk, FeatureParams(reach_source_half_width=6.0, reach_source_tolerance=0.2))
    assert loose[0, COST] == pytest.approx(0, abs=1e-6) and loose[0, STEPS] == 0
    # a strip reaching 0.1 m holds no cell centre (they lie 0.125 m either side of x = 0): the path
    # starts at the occupied cell nearest the sensor
    start, height = reach.source_cells(*reach.lowest_grid(xyz, 0.25, 40.0), 0.25, FeatureParams(reach_source_reach=0.1))
    assert len(start) == 1 and height == pytest.approx(-1.7)
