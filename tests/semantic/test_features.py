"""Eigenvalue and scan features on known geometry."""
import numpy as np
import pytest

from curbside.errors import DataError
from curbside.semantic.features import FeatureParams, compute_features, eigen_features, feature_names, voxelise


def _plane(n=4000, seed=0):
    """A sloped plane sampled as voxel centroids are: a regular 0.15 m grid, slightly jittered."""
    rng = np.random.default_rng(seed)
    g = np.arange(-5, 5, 0.15)
    xy = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2) + rng.normal(0, 0.005, (len(g) ** 2, 2))
    return np.column_stack([xy, 0.1 * xy[:, 0] + rng.normal(0, 0.002, len(xy))])


def test_plane_is_planar_and_horizontal():
    # 9 neighbours on a grid: the point, its 4 axis and 4 diagonal neighbours, a symmetric patch
    f = eigen_features(_plane(), knn=9)
    lin, plan, scat, vert = f[:, 0], f[:, 1], f[:, 2], f[:, 3]
    assert np.median(plan) > 0.9 and np.median(scat) < 0.02 and np.median(lin) < 0.1
    # a 0.1 slope: normal z = 1/sqrt(1.01), verticality 1 - 0.995
    assert np.median(vert) == pytest.approx(1 - 1 / np.sqrt(1.01), abs=2e-3)


def test_vertical_pole_is_linear_and_vertical():
    rng = np.random.default_rng(1)
    # a 0.1 m thick lamp post seen by the scanner, as its 0.15 m voxels' centroids: a vertical line
    z = np.arange(0, 6, 0.15)
    pole = np.column_stack([rng.normal(0, 0.01, len(z)), rng.normal(0, 0.01, len(z)), z])
    f = eigen_features(pole, knn=12)
    assert np.median(f[:, 0]) > 0.9  # linearity
    assert np.median(f[:, 4]) > 0.99 and np.median(f[:, 3]) > 0.5  # principal direction vertical


def test_wall_is_planar_and_vertical():
    rng = np.random.default_rng(2)
    g = np.stack(np.meshgrid(np.arange(0, 10, 0.15), np.arange(0, 4, 0.15)), axis=-1).reshape(-1, 2)
    wall = np.column_stack([g[:, 0], np.full(len(g), 5.0) + rng.normal(0, 0.002, len(g)), g[:, 1]])
    f = eigen_features(wall, knn=9)
    assert np.median(f[:, 1]) > 0.9 and np.median(f[:, 3]) > 0.99  # planar, normal horizontal


def test_voxelise_centroids_and_inverse():
    xyz = np.array([[0.01, 0.01, 0.01], [0.05, 0.05, 0.05], [1.01, 0.0, 0.0]])
    centroids, inverse = voxelise(xyz, 0.1)
    assert len(centroids) == 2 and inverse[0] == inverse[1] != inverse[2]
    np.testing.assert_allclose(centroids[inverse[0]], [0.03, 0.03, 0.03])


def test_scan_features_height_above_ground_and_step():
    # flat road at z = -1.7 (sensor height), a 0.15 m kerb step at y = 5, a 3 m wall at y = 8
    rng = np.random.default_rng(3)
    road = np.column_stack([rng.uniform(-15, 15, 20000), rng.uniform(-5, 5, 20000), np.full(20000, -1.7)])
    walk = np.column_stack([rng.uniform(-15, 15, 8000), rng.uniform(5, 8, 8000), np.full(8000, -1.55)])
    wall = np.column_stack([rng.uniform(-15, 15, 8000), np.full(8000, 8.0), rng.uniform(-1.55, 1.45, 8000)])
    xyz = np.concatenate([road, walk, wall])
    feats = compute_features(xyz, None, FeatureParams())
    X = feats.X[feats.point_voxel]
    names = feats.names
    hs = X[:, names.index("height_above_sensor_ground")]
    assert np.median(hs[:20000]) == pytest.approx(0.0, abs=0.03)
    assert np.median(hs[20000:28000]) == pytest.approx(0.15, abs=0.03)
    assert np.median(X[28000:, names.index("column_range")]) > 2.5
    step = X[:, names.index("step_3")]
    near_kerb = (np.abs(xyz[:, 1] - 5) < 0.2) & (xyz[:, 2] < -1.5)
    assert np.median(step[near_kerb]) == pytest.approx(0.15, abs=0.03)
    assert np.all(np.isnan(X[:, names.index("intensity_rank")]))
    # the kerb is the first step out from the sensor: the road on the sensor's side, the sidewalk beyond
    beyond = X[:, names.index("beyond_first_step")]
    left_road = (np.abs(xyz[:, 0]) < 3) & (xyz[:, 1] > 1) & (xyz[:, 1] < 4) & (xyz[:, 2] < -1.6)
    assert np.all(beyond[left_road] < 0) and np.all(beyond[20000:28000][(xyz[20000:28000, 1] > 5.5) & (np.abs(xyz[20000:28000, 0]) < 3)] > 0)
    assert np.median(X[left_road, names.index("distance_to_step")]) > 1.0
    assert X.shape[1] == len(feature_names(FeatureParams()))


def test_too_few_or_bad_points_are_refused():
    with pytest.raises(DataError, match="at least"):
        compute_features(np.zeros((3, 3)))
    xyz = _plane(100)
    xyz[0, 0] = np.nan
    with pytest.raises(DataError, match="NaN"):
        compute_features(xyz)


def test_scan_outside_its_sensor_frame_is_refused():
    """A scan moved by its pose (UTM coordinates) or one that does not surround the sensor is refused
    in one line naming the fix; the same scan in its sensor frame is not."""
    xyz = _plane(400) * 4.0  # 40 m x 40 m around the sensor
    compute_features(xyz)
    for shift in ((500_000.0, 5_700_000.0, 40.0), (60.0, 0.0, 0.0)):
        with pytest.raises(DataError, match=r"sensor origin \(0, 0, 0\) is not inside the scan.*sensor's frame"):
            compute_features(xyz + np.array(shift))


def test_step_window_matches_scipys_filters():
    """The kerb step read at the voxels' cells equals scipy's maximum - minimum filters (edges repeated)."""
    from scipy import ndimage

    from curbside.semantic._kernels import window_range

    rng = np.random.default_rng(3)
    grid = rng.random((30, 20))
    grid[rng.random(grid.shape) < 0.3] = np.inf  # empty cells
    flat = np.flatnonzero(np.isfinite(grid))
    for size in (3, 5):
        hi = ndimage.maximum_filter(np.where(np.isfinite(grid), grid, -np.inf), size=size, mode="nearest")
        lo = ndimage.minimum_filter(grid, size=size, mode="nearest")
        np.testing.assert_array_equal(window_range(grid, flat, size), (hi - lo).ravel()[flat])


def test_eigen_features_alike_on_one_or_two_threads():
    from curbside.semantic._kernels import PARALLEL_MIN_POINTS

    rng = np.random.default_rng(4)
    pts = np.column_stack([rng.uniform(0, 30, 2 * PARALLEL_MIN_POINTS + 100), rng.uniform(0, 30, 2 * PARALLEL_MIN_POINTS + 100),
                           rng.normal(0, 0.05, 2 * PARALLEL_MIN_POINTS + 100)])
    np.testing.assert_array_equal(eigen_features(pts, 9, workers=1), eigen_features(pts, 9, workers=2))


def test_an_empty_scan_and_stray_far_returns_are_refused_in_one_line():
    """An empty scan, and returns kilometres out (the grids span the scan: 5 km ran out of memory),
    are DataErrors naming the problem; a frame within the sensors' reach passes."""
    import pytest

    from curbside.errors import DataError
    from curbside.semantic.features import MAX_SENSOR_RANGE, check_sensor_origin

    with pytest.raises(DataError, match="no points"):
        check_sensor_origin(np.zeros((0, 3)))
    rng = np.random.default_rng(0)
    frame = rng.uniform(-60, 60, (2000, 3))
    frame[0] = (1.0, 1.0, -1.7)
    check_sensor_origin(frame)
    far = frame.copy()
    far[5] = (2000.0, 3.0, 0.0)
    with pytest.raises(DataError, match=f"2000 m from the sensor.*within {MAX_SENSOR_RANGE:.0f} m"):
        check_sensor_origin(far)
    far[5] = (np.nan, 3.0, 0.0)
    with pytest.raises(DataError, match="NaN"):
        check_sensor_origin(far)


def _graded_street(grade=0.03, seed=0):
    """A road rising ``grade`` along x for |y| < 5 (the sensor 1.7 m above it at x = 0) and a
    sidewalk 0.15 m above the road for 5 < y < 8, from x = -10 to 50 m."""
    rng = np.random.default_rng(seed)
    xy = np.column_stack([rng.uniform(-10, 50, 80000), rng.uniform(-5, 8, 80000)])
    z = -1.7 + grade * xy[:, 0] + np.where(xy[:, 1] > 5, 0.15, 0.0)
    return np.column_stack([xy, z])


def test_height_above_the_track_follows_the_grade():
    xyz = _graded_street()
    on = FeatureParams(track=True)
    assert feature_names(on) == feature_names(FeatureParams(track=False)) + ("height_above_track",)
    feats = compute_features(xyz, None, on)
    col = {n: k for k, n in enumerate(feats.names)}
    x, y = feats.centroids[:, 0], feats.centroids[:, 1]
    far_road, far_walk = (x > 35) & (np.abs(y) < 4), (x > 35) & (y > 5.5)
    # the height above the sensor's ground grows with the grade (3 % over 35-50 m: about 1.3 m) ...
    assert np.median(feats.X[far_road, col["height_above_sensor_ground"]]) > 1.0
    # ... the height above the strip's profile stays the road's and the kerb's (the local ground, a
    # lowest point over 3 x 3 one-metre cells, lies about 1.5 m downhill: 3 % of it, 0.045 m, lower)
    road = np.median(feats.X[far_road, col["height_above_track"]])
    assert road == pytest.approx(0.045, abs=0.03)
    assert np.median(feats.X[far_walk, col["height_above_track"]]) - road == pytest.approx(0.15, abs=0.03)
    # the other columns are those of the features without it
    off = compute_features(xyz, None, FeatureParams(track=False))
    np.testing.assert_array_equal(feats.X[:, :len(off.names)], off.X)


def test_the_track_falls_back_to_the_strips_median_without_bins():
    from curbside.semantic.features import track_features

    xyz = np.array([[10.0, 0.5, -1.5], [20.0, 0.5, -1.0], [5.0, 9.0, -1.2]])
    ground = np.array([-1.6, -1.4, -1.3])
    out = track_features(xyz, ground, FeatureParams(track=True))  # 1 voxel a bin: no bin is kept
    np.testing.assert_allclose(out[:, 0], xyz[:, 2] - (-1.5))  # median local ground of the two strip voxels


def test_the_tracks_bin_count_is_a_feature_parameter():
    from curbside.semantic.features import track_features

    xyz = np.array([[10.0, 0.5, -1.5], [20.0, 0.5, -1.0], [5.0, 9.0, -1.2]])
    ground = np.array([-1.6, -1.4, -1.3])
    # one voxel a bin is enough: the profile is -1.6 at x = 11 and -1.4 at x = 21, interpolated
    out = track_features(xyz, ground, FeatureParams(track=True, track_min_voxels=1))
    np.testing.assert_allclose(out[:, 0], xyz[:, 2] - np.interp(xyz[:, 0], [11.0, 21.0], [-1.6, -1.4]))
    with pytest.raises(Exception, match="track_min_voxels"):
        FeatureParams(track_min_voxels=0)


def test_height_above_the_tilted_ground_holds_across_a_tilted_road():
    """A road tilted 3 % across (y) with a sidewalk 0.12 m above it on each side: above the flat
    sensor ground the low side's sidewalk sits below the road's far edge on the high side (0.12 -
    0.2 against +0.15), above the fitted plane both sidewalks sit 0.12 m above the road."""
    rng = np.random.default_rng(1)
    xy = np.column_stack([rng.uniform(-20, 20, 60000), rng.uniform(-8, 8, 60000)])
    z = -1.7 + 0.03 * xy[:, 1] + np.where(np.abs(xy[:, 1]) > 5, 0.12, 0.0)
    on = FeatureParams(tilt=True)
    assert feature_names(on)[-1] == "height_above_tilted_ground"
    feats = compute_features(np.column_stack([xy, z]), None, on)
    col = {n: k for k, n in enumerate(feats.names)}
    y = feats.centroids[:, 1]
    road, low_walk, high_walk = np.abs(y) < 3, y < -5.5, y > 5.5
    flat = feats.X[:, col["height_above_sensor_ground"]]
    assert np.median(flat[low_walk]) < np.median(flat[road]) < np.median(flat[high_walk]) - 0.2
    tilted = feats.X[:, col["height_above_tilted_ground"]]
    for walk in (low_walk, high_walk):
        assert np.median(tilted[walk]) - np.median(tilted[road]) == pytest.approx(0.12, abs=0.03)
    off = compute_features(np.column_stack([xy, z]), None, FeatureParams())
    np.testing.assert_array_equal(feats.X[:, :len(off.names)], off.X)


def test_the_tilted_plane_is_a_least_squares_fit_of_the_near_ground():
    from curbside.semantic.features import tilt_features

    rng = np.random.default_rng(2)
    xyz = np.column_stack([rng.uniform(-15, 15, (400, 2)), rng.normal(-1.7, 0.05, 400)])
    ground = xyz[:, 2] - rng.uniform(0.0, 0.3, 400)
    near = np.hypot(xyz[:, 0], xyz[:, 1]) < 10.0
    A = np.column_stack([np.ones(near.sum()), xyz[near, :2]])
    coef = np.linalg.lstsq(A, ground[near], rcond=None)[0]
    # a tolerance that keeps every near voxel and one fit: the plain least-squares plane of them
    out = tilt_features(xyz, ground, FeatureParams(tilt=True, tilt_tolerance=1.0, tilt_fits=1))[:, 0]
    np.testing.assert_allclose(out, xyz[:, 2] - (coef[0] + xyz[:, :2] @ coef[1:]), atol=1e-9)
    with pytest.raises(Exception, match="tilt_fits"):
        FeatureParams(tilt_fits=0)


def test_the_tilted_planes_fewest_voxels_is_a_feature_parameter():
    from curbside.semantic.features import tilt_features

    # 5 near voxels on a plane tilted 5 % across: too few for the default 10, so the plane stays
    # flat at their median ground; with tilt_min_voxels 5 it is their plane
    xyz = np.array([[1.0, -2.0, -1.0], [2.0, 0.0, -1.0], [3.0, 2.0, -1.0], [-1.0, 1.0, -1.0], [0.0, -1.0, -1.0],
                    [30.0, 0.0, -1.0]])
    ground = -1.7 + 0.05 * xyz[:, 1]
    flat = tilt_features(xyz, ground, FeatureParams(tilt=True))[:, 0]
    np.testing.assert_allclose(flat, xyz[:, 2] - np.median(ground[:5]))
    fitted = tilt_features(xyz, ground, FeatureParams(tilt=True, tilt_min_voxels=5, tilt_tolerance=0.5))[:, 0]
    np.testing.assert_allclose(fitted, xyz[:, 2] - ground, atol=1e-9)
    with pytest.raises(Exception, match="tilt_min_voxels"):
        FeatureParams(tilt_min_voxels=2)
