"""Classifiers: scikit-learn discipline, the paper's BPNN shape, persistence, bad input."""
import joblib
import numpy as np
import pytest
from sklearn.base import clone

from curbside import classes as C
from curbside.errors import DataError, ModelError, ParameterError
from curbside.objects import classify as K
from curbside.objects.classify import ObjectClassifier, classify_cloud, load_model, save_model

from . import shapes as S
from .conftest import synthetic_street


def test_estimator_discipline(synthetic_objects):
    d = synthetic_objects
    model = ObjectClassifier("decision_tree", "paper", random_state=3)
    assert not hasattr(model, "estimator_")  # nothing learned in __init__
    assert model.get_params() == {"method": "decision_tree", "feature_set": "paper", "max_iter": None, "random_state": 3}
    assert model.fit(d.matrix("paper"), d.y) is model
    assert set(model.classes_) == set(np.unique(d.y))
    assert model.feature_names_ == ("volume", "density", "eigenvalue_1", "eigenvalue_2", "eigenvalue_3")
    twin = clone(model)
    assert not hasattr(twin, "estimator_") and twin.get_params() == model.get_params()


def test_paper_bpnn_architecture(synthetic_objects):
    d = synthetic_objects
    keep = np.isin(d.y, K.PAPER_CLASSES)
    model = ObjectClassifier("bpnn", "paper", max_iter=200).fit(d.matrix("paper")[keep], d.y[keep])
    mlp = model.estimator_[-1]
    assert mlp.hidden_layer_sizes == (20,) and mlp.activation == "logistic" and mlp.solver == "sgd"
    assert [w.shape for w in mlp.coefs_] == [(5, 20), (20, 5)]  # 5 inputs, 20 hidden, 5 outputs
    assert mlp.n_iter_ == 200
    assert ObjectClassifier("bpnn", "paper")._build()[-1].max_iter == 10_000  # the paper's default


@pytest.mark.parametrize("method, fset", [("bpnn", "paper"), ("decision_tree", "paper"), ("svm", "paper"),
                                          ("random_forest", "extended"), ("gradient_boosting", "extended")])
def test_methods_learn_synthetic_objects(synthetic_objects, method, fset):
    d = synthetic_objects
    train = np.isin(d.source, [f"syn{k}" for k in range(16)])
    model = ObjectClassifier(method, fset, max_iter=(400 if method == "bpnn" else 40 if method == "gradient_boosting" else None))
    model.fit(d.matrix(fset)[train], d.y[train])
    pred = model.predict(d.matrix(fset)[~train])
    accuracy = (pred == d.y[~train]).mean()
    assert accuracy >= (0.75 if fset == "paper" else 0.9), (method, accuracy)
    proba = model.predict_proba(d.matrix(fset)[~train])
    assert proba.shape == (int((~train).sum()), len(model.classes_))
    assert np.allclose(proba.sum(axis=1), 1)


def test_persistence_round_trip(trained_model, synthetic_objects, tmp_path):
    path = save_model(trained_model, tmp_path / "m.joblib", "round trip")
    back = load_model(path)
    X = synthetic_objects.matrix("extended")
    assert np.array_equal(back.predict(X), trained_model.predict(X))
    payload = joblib.load(path)
    assert payload["curbside_version"] and payload["feature_names"] == list(trained_model.feature_names_)
    assert payload["classes"] == [int(c) for c in trained_model.classes_]


@pytest.mark.parametrize("field, value, message", [
    ("curbside_version", "0.0.9", "curbside 0.0.9"),
    ("curbside_version", "1.4.0", "curbside 1.4.0"),
    ("sklearn_version", "0.24.2", "scikit-learn 0.24.2"),
    ("format_version", 99, "format 99"),
    ("feature_names", ["volume", "colour_histogram"], "colour_histogram"),
])
def test_refuses_incompatible_model(trained_model, tmp_path, field, value, message):
    path = save_model(trained_model, tmp_path / "m.joblib")
    payload = joblib.load(path)
    payload[field] = value
    joblib.dump(payload, path)
    with pytest.raises(ModelError, match=message):
        load_model(path)


def test_refuses_missing_corrupt_and_foreign_files(tmp_path):
    with pytest.raises(ModelError, match="no such model"):
        load_model(tmp_path / "nope.joblib")
    bad = tmp_path / "bad.joblib"
    bad.write_bytes(b"not a pickle at all")
    with pytest.raises(ModelError, match="not a loadable"):
        load_model(bad)
    foreign = tmp_path / "foreign.joblib"
    joblib.dump({"weights": [1, 2, 3]}, foreign)
    with pytest.raises(ModelError, match="not a curbside object model"):
        load_model(foreign)


def test_shipped_default_model_loads():
    model = load_model()
    assert set(model.classes_) == set(K.DEFAULT_CLASSES)
    assert model.feature_set == "extended"


def test_bad_features_and_parameters(trained_model):
    X = np.ones((3, len(trained_model.feature_names_)))
    X[1, 4] = np.nan
    with pytest.raises(DataError, match="NaN"):
        trained_model.predict(X)
    with pytest.raises(DataError, match="columns"):
        trained_model.predict(np.ones((3, 4)))
    with pytest.raises(ParameterError, match="unknown classifier"):
        ObjectClassifier("deep_magic").fit(np.ones((4, 5)), [1, 1, 2, 2])
    with pytest.raises(ParameterError, match="feature set"):
        ObjectClassifier("svm", "colour").fit(np.ones((4, 5)), [1, 1, 2, 2])
    with pytest.raises(DataError, match="two classes"):
        ObjectClassifier("decision_tree", "paper").fit(np.ones((4, 5)), [1, 1, 1, 1])


def test_classify_cloud_labels_every_point(model_file):
    xyz, cls, inst = synthetic_street(99)
    result = classify_cloud(xyz, model_file)
    assert len(result.classification) == len(xyz) and result.classification.dtype == np.uint8
    assert (result.classification[cls == C.GROUND] == C.GROUND).mean() > 0.99
    for code in (C.TREE, C.POLE, C.WALL, C.VEHICLE):
        assert (result.classification[cls == code] == code).mean() > 0.6, code
    assert set(np.unique(result.classification)) <= {1, 2, 4, 5, 67, 68, 69, 70}
    assert np.array_equal(result.instance > 0, np.isin(result.classification, [4, 5, 67, 68, 69, 70, 1]) & (result.instance > 0))


def test_classify_scene_without_objects(trained_model):
    g = S.ground(np.random.default_rng(0))
    result = classify_cloud(g, trained_model)
    assert result.n_objects == 0
    assert set(np.unique(result.classification)) <= {C.GROUND, C.UNCLASSIFIED}
    result = classify_cloud(np.vstack([g, [[0, 0, 1.0], [0.1, 0, 1.1]]]), trained_model)  # 2 stray points
    assert result.n_objects == 0 and result.classification[-1] == C.UNCLASSIFIED


def test_bpnn_input_scaling_keeps_small_eigenvalues_apart():
    # A pole's e2 (1e-3 m^2) and a bush's (1e-1): log1p would map both to about 0; the BPNN's log does not.
    scaled = K._log_inputs(np.array([[1e-3, 1e-1, 0.0, 100.0]]))
    assert scaled[0, 1] - scaled[0, 0] == pytest.approx(np.log10(0.1001 / 0.0011), rel=1e-9)
    assert np.isfinite(scaled).all() and scaled[0, 2] == pytest.approx(-4.0)


def test_fitted_model_keeps_its_feature_list(synthetic_objects):
    d = synthetic_objects
    model = ObjectClassifier("decision_tree", "extended").fit(d.matrix("extended"), d.y)
    model.feature_names_ = model.feature_names_[:-1]  # as if trained before a feature was added
    model.estimator_.fit(d.matrix(model.feature_names_), d.y)
    assert len(model.predict(d.matrix(model.feature_names_))) == len(d.y)
    with pytest.raises(DataError, match="columns"):
        model.predict(d.matrix("extended"))
