"""Train on tiny simulated data, classify a held-out frame, model files and their errors."""
import joblib
import numpy as np
import pytest

from curbside import classes as C
from curbside.errors import DataError, InputFileError, ModelError, ParameterError
from curbside.io.kitti import read_bin
from curbside.semantic import OBJECTS_CLASSES, ModelParams, classify, classify_labels, load_model, save_model, train
from curbside.semantic import labels as L
from curbside.semantic.dataset import labelled_scan


def test_held_out_simulated_frame(sim_rides, tiny_model):
    """Trained on ride 11, a frame of another street (ride 12) is mostly right."""
    frame = sim_rides / "ride12" / "velodyne" / "000000.bin"
    cloud = read_bin(frame)
    truth = labelled_scan(frame).point_labels
    pred = classify_labels(cloud, tiny_model)
    scored = truth != L.IGNORE
    # three frames of one street teach little; a per-point guess of the most common class scores 0.3
    assert (pred[scored] == truth[scored]).mean() > 0.7
    road_t, road_p = truth == L.ROAD, pred == L.ROAD
    assert (road_t & road_p).sum() / (road_t | road_p).sum() > 0.6
    wall = truth == L.WALL
    assert np.mean(pred[wall] == L.WALL) > 0.75
    codes = classify(cloud, tiny_model)
    assert codes.dtype == np.uint8 and len(codes) == len(cloud)
    assert set(np.unique(codes)) <= set(C.BY_CODE)
    assert np.mean(codes[road_t] == C.ROAD) > 0.6


def test_model_round_trip(tmp_path, sim_rides, tiny_model):
    path = save_model(tiny_model, tmp_path / "m.joblib")
    loaded = load_model(path)
    cloud = read_bin(sim_rides / "ride12" / "velodyne" / "000000.bin")
    # one thread: with two, gradient boosting's predictions of a reloaded copy differ in the last bits,
    # which the second stage's context can carry across a split (14 of 18,481 points seen)
    np.testing.assert_array_equal(classify_labels(cloud, loaded, workers=1), classify_labels(cloud, tiny_model, workers=1))
    assert loaded.feature_params == tiny_model.feature_params and loaded.training["scans"]


def test_model_of_another_feature_set_is_refused(tmp_path, tiny_model):
    path = save_model(tiny_model, tmp_path / "m.joblib")
    payload = joblib.load(path)
    payload["feature_set_version"] = 0
    joblib.dump(payload, tmp_path / "old.joblib")
    with pytest.raises(ModelError, match="feature set 0.*retrain"):
        load_model(tmp_path / "old.joblib")
    payload["feature_set_version"] = joblib.load(path)["feature_set_version"]
    payload["curbside_version"] = "0.0.1"
    joblib.dump(payload, tmp_path / "other_version.joblib")
    with pytest.raises(ModelError, match="curbside 0.0.1"):
        load_model(tmp_path / "other_version.joblib")
    joblib.dump({"not": "a model"}, tmp_path / "junk.joblib")
    with pytest.raises(ModelError, match="not a curbside semantic model"):
        load_model(tmp_path / "junk.joblib")
    (tmp_path / "corrupt.joblib").write_bytes(b"\x00garbage")
    with pytest.raises(ModelError, match="not a loadable"):
        load_model(tmp_path / "corrupt.joblib")
    with pytest.raises(ModelError, match="no such model file"):
        load_model(tmp_path / "missing.joblib")


def test_training_set_without_the_classes_is_refused(sim_rides, tmp_path):
    from curbside import write

    # a LAS training scan classified into road and other ground only: no objects to learn
    frame = sim_rides / "ride12" / "velodyne" / "000000.bin"
    cloud = read_bin(frame)
    road = labelled_scan(frame).point_labels == L.ROAD
    for name in ("semantic_label", "instance"):
        cloud.columns.pop(name, None)
    cloud["classification"] = np.where(road, C.ROAD, C.GROUND).astype(np.uint8)
    write(cloud, tmp_path / "roads_only.laz")
    with pytest.raises(DataError, match="pole, wall, trunk, vehicle"):
        train([tmp_path / "roads_only.laz"], params=ModelParams(max_iter=2), required=OBJECTS_CLASSES)
    # labels that are all 'unlabelled' hold nothing at all
    empty = tmp_path / "empty"
    (empty / "velodyne").mkdir(parents=True)
    (empty / "labels").mkdir()
    (empty / "velodyne" / "000000.bin").write_bytes(frame.read_bytes())
    np.zeros(len(cloud), dtype=np.uint32).tofile(empty / "labels" / "000000.label")
    with pytest.raises(DataError, match="road, sidewalk.*nothing labelled"):
        train([empty], params=ModelParams(max_iter=2))
    with pytest.raises(InputFileError, match="no .label file"):
        (tmp_path / "nolabel").mkdir()
        (tmp_path / "nolabel" / "000000.bin").write_bytes(frame.read_bytes())
        train([tmp_path / "nolabel" / "000000.bin"])


def test_bad_parameters_are_refused():
    with pytest.raises(ParameterError, match="method"):
        ModelParams(method="svm")
    with pytest.raises(ParameterError, match="max_iter"):
        ModelParams(max_iter=0)


def test_label_mappings():
    kitti = np.array([40, 60, 48, 44, 72, 50, 51, 80, 81, 71, 70, 10, 30, 0], dtype=np.uint32) | (7 << 16)
    np.testing.assert_array_equal(L.from_semantickitti(kitti),
                                  [L.ROAD, L.ROAD, L.SIDEWALK, L.OTHER_GROUND, L.OTHER_GROUND, L.WALL, L.WALL,
                                   L.POLE, L.POLE, L.TRUNK, L.VEGETATION, L.VEHICLE, L.OTHER, L.IGNORE])
    codes = np.array([C.ROAD, C.CURB, C.TREE, C.TREE, C.BUILDING])
    np.testing.assert_array_equal(L.from_curbside_codes(codes, np.array([0, 0, 1.0, 4.0, 2.0])),
                                  [L.ROAD, L.SIDEWALK, L.TRUNK, L.VEGETATION, L.WALL])
    np.testing.assert_array_equal(L.to_curbside_codes(np.array([L.VEGETATION, L.VEGETATION, L.TRUNK]), np.array([1.0, 3.0, 1.0])),
                                  [C.BUSH, C.TREE, C.TREE])


def test_compiled_forest_gives_scikit_learns_probabilities_exactly():
    """The numba forest evaluator sums the same leaf fractions as predict_proba, bit for bit: rows
    with NaN, rows exactly on a split's threshold and one float32 step above it, one or two threads."""
    from sklearn.ensemble import HistGradientBoostingClassifier, RandomForestClassifier

    from curbside.semantic.model import CompiledForest, compiled_forest

    rng = np.random.default_rng(0)
    X = rng.normal(size=(2000, 5)).astype(np.float32)
    y = (X[:, 0] + X[:, 1] ** 2 > 0.5).astype(int) + (X[:, 2] > 1.0)
    X[rng.random(X.shape) < 0.05] = np.nan  # the forest learns a side for NaN at each split
    forest = RandomForestClassifier(n_estimators=6, min_samples_leaf=2, random_state=0).fit(X, y)
    rows = rng.normal(size=(4500, 5)).astype(np.float32)
    rows[rng.random(rows.shape) < 0.05] = np.nan
    tree = forest.estimators_[0].tree_
    split = np.flatnonzero((tree.children_left >= 0) & np.isfinite(tree.threshold))[:200]  # inf: NaN against the rest
    at = np.float32(tree.threshold[split])  # nearest float32: on or beside the float64 threshold
    for k, (f, t) in enumerate(zip(tree.feature[split], at)):
        rows[2 * k, f], rows[2 * k + 1, f] = t, np.nextafter(t, np.float32(np.inf))
    compiled = CompiledForest.from_sklearn(forest)
    forest.n_jobs = 1
    for threads in (1, 2):
        np.testing.assert_array_equal(compiled.predict_proba(rows, threads), forest.predict_proba(rows))
    assert compiled_forest(forest) is compiled_forest(forest)  # packed once
    forest.fit(X, (y > 0).astype(int))  # refitted: packed again, two classes now
    assert compiled_forest(forest).leaf_values.shape[1] == 2
    np.testing.assert_array_equal(compiled_forest(forest).predict_proba(rows, 2), forest.predict_proba(rows))
    hgb = HistGradientBoostingClassifier(max_iter=3).fit(X, y)
    assert compiled_forest(hgb) is None  # boosting keeps its own predict_proba


def test_compiled_forest_threads_work_in_a_forked_child():
    """The kernels' thread pool is made again in a forked child (which inherits it without its threads)."""
    import multiprocessing

    from sklearn.ensemble import RandomForestClassifier

    from curbside.semantic.model import CompiledForest

    rng = np.random.default_rng(1)
    X = rng.normal(size=(3000, 3)).astype(np.float32)
    compiled = CompiledForest.from_sklearn(RandomForestClassifier(n_estimators=3, random_state=0).fit(X, X[:, 0] > 0))
    expect = compiled.predict_proba(X, 2)  # the parent's pool exists now
    with multiprocessing.get_context("fork").Pool(1) as pool:
        got = pool.apply_async(compiled.predict_proba, (X, 2)).get(timeout=60)
    np.testing.assert_array_equal(got, expect)


def test_a_bagging_ensemble_is_left_to_scikit_learn():
    """Bagged trees fitted on feature subsets are not packed (the walk would read the wrong
    columns): estimator_proba gives the ensemble's own probabilities."""
    from sklearn.ensemble import BaggingClassifier
    from sklearn.tree import DecisionTreeClassifier

    from curbside.semantic.model import compiled_forest, estimator_proba

    rng = np.random.default_rng(3)
    X = rng.normal(size=(600, 6)).astype(np.float32)
    y = (X[:, 4] + 0.3 * X[:, 5] > 0).astype(int)
    bag = BaggingClassifier(DecisionTreeClassifier(), n_estimators=8, max_features=3, random_state=0).fit(X, y)
    assert compiled_forest(bag) is None
    proba = estimator_proba(bag, X, "rf")
    assert np.allclose(proba[:, bag.classes_], bag.predict_proba(X)) and np.allclose(proba.sum(axis=1), 1)


def test_nan_as_minus_one_is_nan_to_num():
    from curbside.semantic.model import nan_as_minus_one

    rng = np.random.default_rng(5)
    for dtype in (np.float32, np.float64):
        X = rng.normal(size=(500, 20)).astype(dtype)
        assert nan_as_minus_one(X) is X  # all finite: no copy
        X[rng.random(X.shape) < 0.05] = np.nan
        X[0, :3] = [np.inf, -np.inf, np.nan]
        out = nan_as_minus_one(X)
        assert out.dtype == dtype and np.array_equal(out, np.nan_to_num(X, nan=-1.0))
        assert np.isnan(X[0, 2])  # the input is left as it was
