"""Object classifiers (scikit-learn estimators), persistence, and the whole-scene classification.

``ObjectClassifier(method="bpnn")`` is the paper's back-propagation network (Song et al., seed 001):
5 standardised inputs (after log10(x + 1e-4): volumes and eigenvalues span decades), 20 sigmoid hidden
neurons, one output per class, trained by stochastic gradient descent with momentum and
back-propagation for 10,000 iterations (epochs). scikit-learn's MLP minimises
cross-entropy rather than the paper's squared error E = 1/2 sum (Y - Y')^2; the network is otherwise
the paper's. ``"decision_tree"`` and ``"svm"`` are its baselines; ``"gradient_boosting"`` on the
extended features is curbside's best model (``"random_forest"`` is also available).

Persisted models carry the curbside and scikit-learn versions, the feature list and the classes;
:func:`load_model` refuses a file written by an incompatible version with a ModelError.
"""
from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin

from .._version import __version__
from .. import classes as C
from ..errors import DataError, ModelError, ParameterError
from .features import EXTENDED_FEATURES, ObjectFeatures, feature_names, object_features
from .segment import Segmentation, SegmentParams, segment_objects

log = logging.getLogger(__name__)

PAPER_CLASSES: tuple[int, ...] = (C.TREE, C.BUSH, C.PEDESTRIAN, C.POLE, C.WALL)
DEFAULT_CLASSES: tuple[int, ...] = PAPER_CLASSES + (C.VEHICLE, C.UNCLASSIFIED)  # UNCLASSIFIED = "other"
METHODS = ("bpnn", "decision_tree", "svm", "random_forest", "gradient_boosting")
MODEL_FORMAT = "curbside.objects.model"
MODEL_FORMAT_VERSION = 1
DEFAULT_MODEL_PATH = Path(__file__).with_name("models") / "default.joblib"


def class_name(code: int) -> str:
    """A curbside class code's name; "other" for unclassified (1)."""
    return "other" if int(code) == C.UNCLASSIFIED else C.name_of(code)


class ObjectClassifier(ClassifierMixin, BaseEstimator):
    """Classify objects from a feature matrix whose columns are ``feature_names(feature_set)``.

    Parameters
    ----------
    method : one of ``METHODS``.
    feature_set : ``"paper"`` (volume, density, 3 eigenvalues) or ``"extended"``.
    max_iter : training iterations of the BPNN (paper: 10,000) or boosting rounds.
    random_state : seed of every random choice in training.
    """

    def __init__(self, method: str = "gradient_boosting", feature_set: str = "extended",
                 max_iter: int | None = None, random_state: int = 0):
        self.method = method
        self.feature_set = feature_set
        self.max_iter = max_iter
        self.random_state = random_state

    def _build(self):
        from sklearn.ensemble import HistGradientBoostingClassifier, RandomForestClassifier
        from sklearn.neural_network import MLPClassifier
        from sklearn.pipeline import Pipeline
        from sklearn.preprocessing import FunctionTransformer, StandardScaler
        from sklearn.svm import SVC
        from sklearn.tree import DecisionTreeClassifier

        rs = self.random_state
        if self.method == "bpnn":
            iters = 10_000 if self.max_iter is None else self.max_iter
            # Volumes and eigenvalues span decades: a log keeps standardisation meaningful. log10(x + 1e-4)
            # rather than log1p: a pole's second eigenvalue (~1e-3 m^2) and a bush's (~1e-1) differ by two
            # decades that log1p squeezes to nearly 0 (89.5 % -> 93.5 % on the paper's experiment).
            return Pipeline([
                ("log", FunctionTransformer(_log_inputs)),
                ("scale", StandardScaler()),
                ("bpnn", MLPClassifier(hidden_layer_sizes=(20,), activation="logistic", solver="sgd",
                                       learning_rate_init=0.1, momentum=0.9, alpha=1e-4,
                                       max_iter=iters, n_iter_no_change=iters, tol=0.0, random_state=rs)),
            ])
        if self.method == "decision_tree":
            return DecisionTreeClassifier(random_state=rs)
        if self.method == "svm":
            # The same log as the BPNN's inputs: an RBF kernel on raw volumes and eigenvalues that span
            # decades sees only the largest (a fair peer: 52.0 % -> 81.5 % overall with `curbside evaluate objects
            # --sim-scenes 20 --sweeps --repeats 1`).
            # Probabilities come from a softmax of the one-vs-rest decision values (see predict_proba).
            return Pipeline([("log", FunctionTransformer(_log_inputs)), ("scale", StandardScaler()),
                             ("svm", SVC(random_state=rs))])
        if self.method == "random_forest":
            return RandomForestClassifier(n_estimators=150, min_samples_leaf=2, class_weight="balanced",
                                          random_state=rs, n_jobs=1)
        if self.method == "gradient_boosting":
            return HistGradientBoostingClassifier(max_iter=self.max_iter or 150, learning_rate=0.1, max_leaf_nodes=15,
                                                  l2_regularization=1.0, class_weight="balanced", random_state=rs)
        raise ParameterError(f"unknown classifier method {self.method!r}; known: {', '.join(METHODS)}")

    def _check_X(self, X, fitting: bool = False) -> np.ndarray:
        # A fitted model keeps the features it was trained on (the extended set may grow later).
        names = feature_names(self.feature_set) if fitting or not hasattr(self, "feature_names_") else self.feature_names_
        if isinstance(X, ObjectFeatures):
            X = X.matrix(names)
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != len(names):
            raise DataError(f"feature matrix must have {len(names)} columns ({', '.join(names)}); got shape {X.shape}")
        bad = ~np.isfinite(X).all(axis=1)
        if bad.any():
            cols = [names[k] for k in np.flatnonzero(~np.isfinite(X).all(axis=0))]
            raise DataError(f"{int(bad.sum())} of {len(X)} objects have NaN or infinite features ({', '.join(cols)}); "
                            "drop them or recompute the features")
        return X

    def fit(self, X, y):
        """Fit on ``X`` (objects x the feature set's columns, or :class:`ObjectFeatures`) and class
        codes ``y`` (at least two classes); returns self."""
        estimator = self._build()  # an unknown method fails before any data is looked at
        X = self._check_X(X, fitting=True)
        y = np.asarray(y).astype(np.int64)
        if len(y) != len(X):
            raise DataError(f"{len(X)} feature rows but {len(y)} labels")
        if len(np.unique(y)) < 2:
            raise DataError(f"training needs at least two classes; got only {np.unique(y).tolist()}")
        with warnings.catch_warnings(), _one_thread():
            warnings.simplefilter("ignore", category=UserWarning)
            from sklearn.exceptions import ConvergenceWarning

            warnings.simplefilter("ignore", category=ConvergenceWarning)
            estimator.fit(X, y)
        self.estimator_ = estimator
        self.classes_ = np.asarray(estimator.classes_)
        self.feature_names_ = tuple(feature_names(self.feature_set))
        self.n_features_in_ = X.shape[1]
        return self

    def _check_fitted(self):
        if not hasattr(self, "estimator_"):
            from sklearn.exceptions import NotFittedError

            raise NotFittedError("this ObjectClassifier is not fitted yet; call fit(X, y) first")

    def predict(self, X) -> np.ndarray:
        """Class codes of the objects ``X`` (the features the model was fitted on)."""
        self._check_fitted()
        X = self._check_X(X)
        if len(X) == 0:
            return np.zeros(0, dtype=self.classes_.dtype)
        with _one_thread():
            return self.estimator_.predict(X)

    def predict_proba(self, X) -> np.ndarray:
        """(objects, classes) probabilities in the order of ``classes_``; a model without
        ``predict_proba`` (an SVM) gives the softmax of its decision function."""
        self._check_fitted()
        X = self._check_X(X)
        if len(X) == 0:
            return np.zeros((0, len(self.classes_)))
        if hasattr(self.estimator_, "predict_proba"):
            with _one_thread():
                return self.estimator_.predict_proba(X)
        score = np.asarray(self.estimator_.decision_function(X), dtype=np.float64)
        if score.ndim == 1:  # two classes: the score of the second
            score = np.column_stack([-score, score])
        score = np.exp(score - score.max(axis=1, keepdims=True))
        return score / score.sum(axis=1, keepdims=True)


def _log_inputs(X):
    """The BPNN's input scaling before standardisation (a module function so models pickle)."""
    return np.log10(np.maximum(X, 0.0) + 1e-4)


def _one_thread():
    """Object sets are small: OpenMP threads only cost here (spin-waits on a busy 2-core machine
    made gradient boosting 30x slower), so the estimators run on one thread."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="openmp")


# -- persistence -----------------------------------------------------------------------------------
def _minor(version: str) -> tuple[int, ...]:
    parts = []
    for p in str(version).split(".")[:2]:
        digits = "".join(ch for ch in p if ch.isdigit())
        parts.append(int(digits) if digits else 0)
    return tuple(parts)


def save_model(model: ObjectClassifier, path, description: str = "") -> Path:
    """Write a fitted classifier with the versions, feature list and classes (joblib, compressed)."""
    import joblib
    import sklearn

    from ..io import atomic_output

    model._check_fitted()
    payload = {
        "format": MODEL_FORMAT,
        "format_version": MODEL_FORMAT_VERSION,
        "curbside_version": __version__,
        "sklearn_version": sklearn.__version__,
        "feature_names": list(model.feature_names_),
        "classes": [int(c) for c in model.classes_],
        "description": description,
        "model": model,
    }
    path = Path(path)
    with atomic_output(path) as tmp:
        joblib.dump(payload, tmp, compress=("zlib", 6))
    return path


def load_model(path=None) -> ObjectClassifier:
    """Load a classifier written by :func:`save_model`; ``None`` loads the model shipped with curbside."""
    import joblib
    import sklearn

    path = DEFAULT_MODEL_PATH if path is None else Path(path)
    if not path.is_file():
        hint = " (the packaged default model is missing: run `curbside objects train`)" if path == DEFAULT_MODEL_PATH else ""
        raise ModelError(f"{path}: no such model file{hint}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", category=getattr(sklearn.exceptions, "InconsistentVersionWarning", UserWarning))
            payload = joblib.load(path)
    except ModelError:
        raise
    except Exception as exc:  # unpickling across versions or a corrupt file
        raise ModelError(f"{path}: not a loadable curbside object model ({type(exc).__name__}: {exc}); "
                         "retrain it with `curbside objects train`") from None
    if not isinstance(payload, dict) or payload.get("format") != MODEL_FORMAT:
        raise ModelError(f"{path}: not a curbside object model (no {MODEL_FORMAT!r} header)")
    check_compatible(payload, path)
    model = payload["model"]
    if list(model.feature_names_) != list(payload["feature_names"]):
        raise ModelError(f"{path}: feature list in the header does not match the model; the file is inconsistent")
    return model


def check_compatible(payload: dict, path="model") -> None:
    """Refuse models from another model format, curbside minor version or scikit-learn minor version."""
    import sklearn

    fv = payload.get("format_version")
    if fv != MODEL_FORMAT_VERSION:
        raise ModelError(f"{path}: model format {fv} but this curbside reads format {MODEL_FORMAT_VERSION}; "
                         "retrain with `curbside objects train`")
    cv = str(payload.get("curbside_version"))
    if _minor(cv) != _minor(__version__):
        raise ModelError(f"{path}: model written by curbside {cv}, incompatible with curbside {__version__}; "
                         "retrain with `curbside objects train DATASET MODEL`")
    sv = str(payload.get("sklearn_version"))
    if _minor(sv) != _minor(sklearn.__version__):
        raise ModelError(f"{path}: model trained with scikit-learn {sv}, this is scikit-learn {sklearn.__version__}; "
                         "retrain with `curbside objects train DATASET MODEL`")
    unknown = [n for n in payload.get("feature_names", []) if n not in EXTENDED_FEATURES]
    if unknown:
        raise ModelError(f"{path}: model uses features this curbside does not compute: {', '.join(unknown)}")


# -- the whole scene -------------------------------------------------------------------------------
@dataclass
class ObjectResult:
    """Per point: ``classification`` (curbside codes) and ``instance``; per object: features, class, probability."""

    classification: np.ndarray
    instance: np.ndarray
    segmentation: Segmentation
    features: ObjectFeatures
    object_class: np.ndarray
    probability: np.ndarray

    @property
    def n_objects(self) -> int:
        """Objects classified (rows of ``features``)."""
        return len(self.features)


def classify_cloud(cloud, model: ObjectClassifier | str | Path | None = None,
                   params: SegmentParams | None = None, ground_mask=None, anchor=None) -> ObjectResult:
    """Segment, describe and classify every object of a cloud; every point gets a class code.

    ``anchor`` (x, y): the corner the segmentation's rasters are laid from (see
    :func:`~curbside.objects.segment.segment_objects`); a tile given its scene's anchor classifies
    like the scene.

    Ground points get 2, object points their object's class, everything else (points of objects
    below ``min_points``, points above ``max_height``, objects of class "other") 1.

    Parameters
    ----------
    cloud : Cloud or array (N, 3)
        The scene; a cloud with a CRS must be in a projected one (metres).
    model : ObjectClassifier, str or Path, optional
        A fitted model or a model file (:func:`load_model`; None: the packaged model).
    params : SegmentParams, optional
        The segmentation's parameters.
    ground_mask : array of bool (N,), optional
        Ground points, replacing the segmentation's own ground filter.
    anchor : (x, y), optional
        The rasters' corner (see above).

    Returns
    -------
    ObjectResult
        Codes and instance ids per point, the segmentation, the objects' features, class and
        probability.
    """
    if not isinstance(model, ObjectClassifier):
        model = load_model(model)
    params = params or SegmentParams()
    if getattr(cloud, "crs", None) is not None:
        from ..crs import require_projected

        require_projected(cloud, "object classification")  # cells, heights and features are in metres
    xyz = getattr(cloud, "xyz", cloud)
    seg = segment_objects(xyz, params, ground_mask=ground_mask, anchor=anchor)
    feats = object_features(xyz, seg.instance, seg.n_objects, params.cell_size, seg.height_above_ground)
    n = len(seg.instance)
    codes = np.full(n, C.UNCLASSIFIED, dtype=np.uint8)
    codes[seg.ground] = C.GROUND
    if len(feats) == 0:
        log.info("scene has no objects (%d points, %d ground)", n, int(seg.ground.sum()))
        return ObjectResult(codes, seg.instance, seg, feats, np.zeros(0, np.int64), np.zeros(0))
    X = feats.matrix(model.feature_names_)
    proba = model.predict_proba(X)
    best = proba.argmax(axis=1)
    object_class = model.classes_[best].astype(np.int64)
    probability = proba[np.arange(len(best)), best]
    lut = np.full(int(seg.instance.max()) + 1, C.UNCLASSIFIED, dtype=np.uint8)
    lut[feats.ids] = object_class.astype(np.uint8)
    on = seg.instance > 0
    codes[on] = lut[seg.instance[on]]
    return ObjectResult(codes, seg.instance, seg, feats, object_class, probability)


def keep_buildings(result: ObjectResult, buildings: np.ndarray) -> ObjectResult:
    """``result`` (of the non-building points) spread over the whole cloud: buildings class 6, instance 0.

    On an airborne tile the producer's buildings keep their class and are left out of the
    segmentation (the classifier learnt street objects seen from the side)."""
    n, rest = len(buildings), ~buildings

    def spread(values, fill):
        out = np.full(n, fill, dtype=values.dtype)
        out[rest] = values
        return out

    seg = result.segmentation
    full = Segmentation(spread(seg.instance, 0), spread(seg.ground, False),
                        spread(seg.height_above_ground.astype(np.float64), np.nan), seg.n_objects, seg.params)
    return ObjectResult(spread(result.classification, C.BUILDING), full.instance, full, result.features,
                        result.object_class, result.probability)
