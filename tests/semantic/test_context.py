"""Auto-context features on known layouts, and the two-stage model's folds, files and errors."""
import numpy as np
import pytest

from curbside.errors import DataError, ModelError, ParameterError
from curbside.semantic import labels as L
from curbside.semantic.context import ContextParams, context_features, context_names
from curbside.semantic.dataset import LabelledScan
from curbside.semantic.training import context_folds


def _one_hot(classes):
    p = np.zeros((len(classes), L.N_CLASSES))
    p[np.arange(len(classes)), classes] = 1.0
    return p


def _street():
    """Along +x: road voxels from 2 to 8 m, sidewalk from 8.5 to 12 m, a wall at 12.5 m; one
    pole voxel on the road at 5 m (its 0.5 m cell holds it alone)."""
    x = np.concatenate([np.arange(2.0, 8.01, 0.25), np.arange(8.5, 12.01, 0.25), [12.5] * 8, [5.1]])
    y = np.concatenate([np.zeros(len(x) - 9), np.zeros(8), [1.1]])
    cls = np.concatenate([np.full(25, L.ROAD), np.full(15, L.SIDEWALK), np.full(8, L.WALL), [L.POLE]])
    assert len(x) == len(cls)
    xyz = np.column_stack([x, y, np.where(cls == L.WALL, np.linspace(0, 3, len(x)), -1.7)])
    return xyz, _one_hot(cls), cls


def test_bev_and_ray_context_of_a_street():
    xyz, proba, cls = _street()
    params = ContextParams()
    names = context_names(params)
    F = context_features(xyz, proba, params)
    assert F.shape == (len(xyz), len(names))
    col = {n: k for k, n in enumerate(names)}
    pole = len(xyz) - 1
    # the pole's own 0.5 m cell holds it alone; 8.5 m around it is mostly road
    assert F[pole, col["bev0.5m_pole"]] == pytest.approx(1.0)
    assert F[pole, col["bev8.5m_road"]] > 0.5 and F[pole, col["bev8.5m_pole"]] < 0.1
    # a sidewalk voxel at 10 m: road nearer the sensor in its azimuth (within 8 m), sidewalk and wall beyond
    walk = int(np.flatnonzero((cls == L.SIDEWALK) & (np.abs(xyz[:, 0] - 10.0) < 0.01))[0])
    assert F[walk, col["ray_in8m_road"]] > 0.6 and F[walk, col["ray_in8m_wall"]] == 0
    assert F[walk, col["ray_out2m_sidewalk"]] > 0.6 and F[walk, col["ray_out8m_wall"]] > 0.2
    # a road voxel near the sensor sees no sidewalk nearer to it
    road = int(np.flatnonzero(cls == L.ROAD)[2])
    assert F[road, col["ray_in8m_sidewalk"]] == 0 and F[road, col["ray_out2m_road"]] == pytest.approx(1.0)
    np.testing.assert_allclose(F[:, :L.N_CLASSES], proba)


def test_context_rejects_bad_shapes_and_params():
    xyz, proba, _ = _street()
    with pytest.raises(ValueError, match="shape"):
        context_features(xyz, proba[:, :3])
    with pytest.raises(ParameterError, match="bev_windows"):
        ContextParams(bev_windows=())


def _scan(name, group):
    return LabelledScan(name, np.zeros((1, 1)), np.zeros(1, np.uint8), np.zeros(1, np.int32), np.zeros(1, np.uint8),
                        np.zeros((1, 3), np.float32), group)


def test_context_folds_keep_sequences_together():
    scans = [_scan(f"{k}", g) for k, g in enumerate("aabbbc")]
    folds = context_folds(scans)
    assert sorted(map(sorted, folds)) == [[0, 1], [2, 3, 4], [5]]
    # one sequence: consecutive runs of scans
    assert context_folds([_scan(str(k), "a") for k in range(4)]) == [[0], [1], [2], [3]]
    with pytest.raises(DataError, match="at least 2 training scans"):
        context_folds([_scan("0", "a")])


def test_two_stage_model_round_trip_and_stamp(tmp_path, tiny_model, sim_rides):
    import joblib

    from curbside.io.kitti import read_bin
    from curbside.semantic import classify_labels, load_model, save_model

    assert tiny_model.context_estimator is not None and tiny_model.model_params.stages == 2
    path = save_model(tiny_model, tmp_path / "two.joblib")
    loaded = load_model(path)
    cloud = read_bin(sim_rides / "ride12" / "velodyne" / "000000.bin")
    np.testing.assert_array_equal(classify_labels(cloud, loaded, workers=1), classify_labels(cloud, tiny_model, workers=1))
    payload = joblib.load(path)
    payload["context_set_version"] = 0
    joblib.dump(payload, tmp_path / "old.joblib")
    with pytest.raises(ModelError, match="context set 0.*retrain"):
        load_model(tmp_path / "old.joblib")


def test_window_mean_kernels_match_their_numpy_definition():
    """The numba readers of the context windows give the numpy formula's float32 values exactly."""
    from curbside.semantic._kernels import cell_means, window_means

    rng = np.random.default_rng(5)
    grids = rng.random((4, 50)) * 3
    grids[0, :6] = 0.0  # empty cells: divided by 1e-9, not 0
    flat = rng.integers(0, 50, 300)
    out = np.zeros((300, 5), dtype=np.float32)
    cell_means(grids, flat, out, 1)
    expect = (grids[1:, flat] / np.maximum(grids[0, flat], 1e-9)).T.astype(np.float32)
    np.testing.assert_array_equal(out[:, 1:4], expect)
    assert not out[:, [0, 4]].any()
    cum = np.cumsum(rng.random((60, 4)), axis=0)
    lo = rng.integers(0, 30, 300)
    hi = lo + rng.integers(0, 30, 300)
    window_means(cum, lo, hi, out, 2)
    s = cum[hi] - cum[lo]
    np.testing.assert_array_equal(out[:, 2:5], (s[:, 1:] / np.maximum(s[:, :1], 1e-9)).astype(np.float32))


def test_road_relative_context_of_a_kerb():
    """Road at z = -1.7 m for y < 4 m, a sidewalk a 0.15 m kerb above it beyond: the sidewalk
    voxels sit 0.15 m above the road around them, the road 0 m; the signed distance to the road
    area is negative on it and grows beyond the kerb. Off by default: no columns, names unchanged."""
    x, y = np.meshgrid(np.arange(-6, 6, 0.25), np.arange(0.1, 8, 0.25), indexing="ij")
    x, y = x.ravel(), y.ravel()
    cls = np.where(y < 4.0, L.ROAD, L.SIDEWALK)
    xyz = np.column_stack([x, y, np.where(cls == L.SIDEWALK, -1.55, -1.7)])
    params = ContextParams(relative_windows=(5, 9))
    names = context_names(params)
    assert context_names() == names[:len(context_names())] and len(names) == len(context_names()) + 6
    f = context_features(xyz, _one_hot(cls), params)
    col = {n: f[:, k] for k, n in enumerate(names)}
    near = np.abs(y - 4.0) < 1.0  # both sides within the 2.5 m window of the kerb
    side, road = near & (cls == L.SIDEWALK), near & (cls == L.ROAD)
    np.testing.assert_allclose(col["above_road2.5m"][side], 0.15, atol=1e-5)
    np.testing.assert_allclose(col["above_road2.5m"][road], 0.0, atol=1e-5)
    np.testing.assert_allclose(col["above_sidewalk4.5m"][road], -0.15, atol=1e-5)
    far = y > 7.0  # no road within 2.5 m: the fill value
    assert (col["above_road2.5m"][far] == 5.0).all()
    clear = np.abs(y - 4.0) > 0.6  # voxels whose 0.5 m cell holds one class only
    assert (col["signed_distance_road"][clear & (cls == L.ROAD)] < 0).all()
    assert (col["signed_distance_road"][clear & (cls == L.SIDEWALK)] > 0).all()
    assert col["signed_distance_road"][y > 7.5].min() > col["signed_distance_road"][(y > 4) & (y < 4.5)].max()
    with pytest.raises(ParameterError):
        ContextParams(relative_windows=(0,))


def test_object_segments_of_a_car_and_a_pole():
    # a 4 x 1.8 x 1.5 m box of voxels (a car) and a 5 m pole 6 m from it, on road voxels
    g = np.arange(0.1, 4.0, 0.2)
    car = np.array([(x, y, z) for x in g for y in np.arange(0.1, 1.8, 0.2) for z in np.arange(-1.5, 0.0, 0.2)])
    pole = np.column_stack([np.full(25, 10.0), np.full(25, 5.0), np.arange(-1.6, 3.4, 0.2)])
    road = np.array([(x, y, -1.7) for x in np.arange(-2, 12, 0.2) for y in np.arange(-2, 6, 0.2)])
    xyz = np.concatenate([car, pole, road])
    cls = np.concatenate([np.full(len(car), L.OTHER), np.full(len(pole), L.OTHER), np.full(len(road), L.ROAD)])
    params = ContextParams(segment_cell=0.5)
    names = context_names(params)
    assert names[:len(context_names(ContextParams()))] == context_names(ContextParams())
    F = context_features(xyz, _one_hot(cls), params)
    col = {n: k for k, n in enumerate(names)}
    c, p, r = 0, len(car), len(car) + len(pole)
    # a box's side is sqrt(12 variance) of its voxels' spread: 20 and 9 voxels of 0.2 m
    assert F[c, col["segment_length"]] == pytest.approx(4.0, abs=0.05)
    assert F[c, col["segment_width"]] == pytest.approx(1.8, abs=0.05)
    assert F[c, col["segment_height"]] == pytest.approx(1.4, abs=1e-5)
    assert F[c, col["segment_log_voxels"]] == pytest.approx(np.log(len(car)))
    assert F[p + 3, col["segment_above_bottom"]] == pytest.approx(0.6, abs=1e-5)
    assert F[p, col["segment_height"]] == pytest.approx(4.8, abs=1e-5) and F[p, col["segment_width"]] < 0.01
    assert F[c, col["segment_p_other"]] == pytest.approx(1.0)
    # ground voxels are in no segment: zeros, and their own probabilities
    assert (F[r:, col["segment_length"]] == 0).all() and (F[r:, col["segment_p_road"]] == 1).all()


def test_touching_cells_joins_the_26_neighbours_only():
    from curbside.semantic.context import touching_cells

    # a diagonal run (corners touch), a cell two apart from it, and a far pair; repeats share a segment
    ijk = np.array([[0, 0, 0], [1, 1, 1], [2, 2, 2], [2, 2, 2], [4, 2, 2], [9, 9, 9], [9, 9, 8]])
    seg, n = touching_cells(ijk)
    assert n == 3
    assert len(set(seg[:4])) == 1 and seg[4] not in seg[:4] and seg[5] == seg[6] and seg[5] not in seg[:5]


def test_fine_segment_cells_over_a_wide_scan_need_no_dense_grid():
    # two off-ground voxels 200 m apart with 0.01 m cells: a dense grid would be 20000 x 20000 x 300
    # cells (120 GB); labelled over the occupied cells, each voxel is its own segment
    xyz = np.array([[-100.0, -100.0, 0.0], [100.0, 100.0, 3.0]])
    params = ContextParams(segment_cell=0.01)
    F = context_features(xyz, _one_hot([L.OTHER, L.POLE]), params)
    col = {n: k for k, n in enumerate(context_names(params))}
    assert F[0, col["segment_log_voxels"]] == 0.0 and F[1, col["segment_p_pole"]] == 1.0
