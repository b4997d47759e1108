"""The learned per-point classifier: estimator, parameters, persistence with a feature-set stamp.

A model has one or two stages. The first classes each voxel from its features; the second
(auto-context, :mod:`curbside.semantic.context`) reads those features plus the first stage's
class probabilities around the voxel. A model file (joblib, compressed) holds the estimators and
a header: file format and version, the feature-set version
(:data:`curbside.semantic.features.FEATURE_SET_VERSION`) and the feature parameters it was trained
with, the feature names, the context-set version and parameters of a second stage, the classes,
and the curbside and scikit-learn versions. :func:`load_model` refuses a file whose header does not match what this curbside
computes, naming the problem and the fix (retrain with ``curbside roads train``).
"""
from __future__ import annotations

import dataclasses
import warnings
import weakref
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import ModelError
from ..params import validate
from .context import CONTEXT_SET_VERSION, ContextParams, context_names, stage_two_inputs
from .features import FEATURE_SET_VERSION, FeatureParams, compute_features, feature_names
from .labels import CLASS_NAMES, N_CLASSES

MODEL_FORMAT = "curbside-semantic"
MODEL_FORMAT_VERSION = 2  # 2: a second (context) stage; files of version 1 (one stage) still load
MODELS_DIR = Path(__file__).resolve().parent / "models"
DEFAULT_MODEL_PATH = MODELS_DIR / "default.joblib"
METHODS = ("hgb", "rf")
RETRAIN = "retrain it with `curbside roads train SCANS... --out MODEL` (or use the packaged default model)"


@dataclass(frozen=True)
class ModelParams:
    """Learned per-point classifier (estimator and training sample)."""

    # rf by the leave-one-sequence-out table of benchmarks/real_scans.py (issue 14): the forest beat
    # boosting on 8 of 10 columns (road IoU 0.727 against 0.709, pole precision 0.58 against 0.39).
    method: str = field(default="rf", metadata={"help": "estimator: rf (random forest) or hgb (gradient boosting)"})
    max_iter: int = field(default=80, metadata={"help": "boosting iterations (hgb) or trees (rf: max_iter / 2)", "range": (1, 2000)})
    learning_rate: float = field(default=0.1, metadata={"help": "boosting learning rate (hgb)", "range": (0, 1.0)})
    max_leaf_nodes: int = field(default=31, metadata={"help": "leaves per tree (hgb)", "range": (2, 1024)})
    samples_per_class: int = field(default=1000, metadata={"help": "training voxels drawn per class and scan at most", "range": (10, 10 ** 7)})
    prior_power: float = field(default=0.5, metadata={"help": "sample weight (class voxels / drawn) ** this: 0 even classes, 1 the scans' frequencies", "range": (0.0, 1.0), "strict_lower": False})
    min_samples_leaf: int = field(default=50, metadata={"help": "fewest samples in a leaf (a few scans' quirks make no leaf)", "range": (1, 10 ** 6)})
    seed: int = field(default=0, metadata={"help": "random seed of the sample and the estimator", "range": (0, None), "strict_lower": False})
    stages: int = field(default=2, metadata={"help": "1: one estimator on the voxel features; 2: a second on them plus the "
                                                      "first's class probabilities around each voxel (auto-context)", "range": (1, 2)})

    def __post_init__(self):
        validate(self)
        if self.method not in METHODS:
            from ..errors import ParameterError

            raise ParameterError(f"ModelParams.method = {self.method!r}: use one of {', '.join(METHODS)}")


def thread_limit(threads: int):
    """Context limiting scikit-learn's OpenMP/BLAS threads: on a busy machine, boosting with one
    OpenMP thread per core spin-waits for the others (fit measured 20x slower at a load of 10 on
    2 cores than with one thread).

    Parameters
    ----------
    threads : int
        Threads allowed (at least 1).

    Returns
    -------
    threadpoolctl.threadpool_limits
        A context manager.
    """
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=max(1, int(threads)))


def make_estimator(params: ModelParams):
    """A scikit-learn classifier for ``params`` (not fitted).

    Parameters
    ----------
    params : ModelParams
        Method and its settings.

    Returns
    -------
    HistGradientBoostingClassifier or RandomForestClassifier
    """
    if params.method == "hgb":
        from sklearn.ensemble import HistGradientBoostingClassifier

        return HistGradientBoostingClassifier(max_iter=params.max_iter, learning_rate=params.learning_rate,
                                              max_leaf_nodes=params.max_leaf_nodes, early_stopping=False,
                                              min_samples_leaf=params.min_samples_leaf, max_features=0.5,
                                              l2_regularization=1.0, random_state=params.seed)
    from sklearn.ensemble import RandomForestClassifier

    return RandomForestClassifier(n_estimators=max(1, params.max_iter // 2), min_samples_leaf=max(1, params.min_samples_leaf // 10), max_features="sqrt",
                                  n_jobs=1, random_state=params.seed)


@dataclass
class SemanticModel:
    """Fitted estimators with the feature (and context) parameters they were trained on;
    ``context_estimator`` is the second stage, None for a one-stage model."""

    estimator: object
    feature_params: FeatureParams = field(default_factory=FeatureParams)
    model_params: ModelParams = field(default_factory=ModelParams)
    description: str = ""
    training: dict = field(default_factory=dict)
    context_estimator: object = None
    context_params: ContextParams = field(default_factory=ContextParams)

    @property
    def feature_names(self) -> tuple[str, ...]:
        """Names of the first stage's feature columns, in order, for ``feature_params``."""
        return feature_names(self.feature_params)

    def predict_proba(self, X: np.ndarray, centroids=None, threads: int = 1) -> np.ndarray:
        """(n, N_CLASSES) class probabilities of each voxel's feature row; a two-stage model needs the
        voxels' ``centroids`` (n, 3) as well.

        Parameters
        ----------
        X : (n, F) array
            First-stage feature rows (``feature_names``).
        centroids : (n, 3) array, optional
            The voxels' centroids (a two-stage model's context reads them).
        threads : int, optional
            Threads of the forests.

        Returns
        -------
        (n, N_CLASSES) float64 array
        """
        proba = estimator_proba(self.estimator, X, self.model_params.method, threads)
        if self.context_estimator is None:
            return proba
        if centroids is None:
            raise ValueError("a two-stage model needs the voxels' centroids")
        X2 = stage_two_inputs(X, centroids, proba, self.context_params)
        return estimator_proba(self.context_estimator, X2, self.model_params.method, threads)

    def predict_voxels(self, X: np.ndarray, centroids=None, threads: int = 1) -> np.ndarray:
        """Class index (0..8) of each voxel (see :meth:`predict_proba`).

        Parameters
        ----------
        X, centroids, threads
            As in :meth:`predict_proba`.

        Returns
        -------
        (n,) uint8 array
        """
        return np.argmax(self.predict_proba(X, centroids, threads), axis=1).astype(np.uint8)

    def predict_points(self, xyz, intensity=None, workers: int = 2) -> tuple[np.ndarray, np.ndarray]:
        """(class index per point, height above ground per point) of a scan, sensor at the origin.

        Parameters
        ----------
        xyz : (n, 3) array
            The scan.
        intensity : (n,) array, optional
            Intensity or reflectance, any scale.
        workers : int, optional
            Threads of the features and the forests.

        Returns
        -------
        labels : (n,) uint8 array
        height_above_ground : (n,) float array
        """
        feats = compute_features(xyz, intensity, self.feature_params, workers)
        labels = self.predict_voxels(feats.X, feats.centroids, threads=workers)
        return labels[feats.point_voxel], feats.height_above_ground[feats.point_voxel]


def estimator_proba(estimator, X: np.ndarray, method: str, threads: int = 1) -> np.ndarray:
    """(n, N_CLASSES) probabilities of a fitted scikit-learn classifier (0 for classes it never saw).

    A random forest is evaluated by :class:`CompiledForest` (the same numbers as its
    ``predict_proba``, several times faster); any other estimator by its own ``predict_proba``.

    Parameters
    ----------
    estimator
        A fitted scikit-learn classifier with ``predict_proba`` and ``classes_``.
    X : (n, F) array
        Feature rows; cast to float32.
    method : str
        The model's method; ``"rf"`` replaces NaN by -1 first, as the forest takes no NaN.
    threads : int
        Threads to predict on (a forest's ``n_jobs`` is set to it).

    Returns
    -------
    (n, N_CLASSES) float array
        Each row's class probabilities, columns in class-code order.
    """
    X = np.asarray(X, dtype=np.float32)
    if method == "rf":
        X = nan_as_minus_one(X)  # the forest takes no NaN (no intensity)
    compiled = compiled_forest(estimator)
    if compiled is not None:
        proba = compiled.predict_proba(X, threads)
    else:
        if hasattr(estimator, "n_jobs"):  # a forest predicts its trees on ``threads`` threads (fitted with 1)
            estimator.n_jobs = max(1, int(threads))
        with thread_limit(threads):
            proba = estimator.predict_proba(X)
    full = np.zeros((len(X), N_CLASSES))
    full[:, np.asarray(estimator.classes_, dtype=np.int64)] = proba
    return full


def nan_as_minus_one(X: np.ndarray) -> np.ndarray:
    """``np.nan_to_num(X, nan=-1.0)``: NaN -1, +inf and -inf the largest and smallest finite value
    of ``X``'s dtype; the same array where every value is finite (no copy). A single finiteness
    pass: nan_to_num's isnan, isposinf and isneginf passes over a scan's rows took about 20 ms each.

    Parameters
    ----------
    X : float array
        Feature rows.

    Returns
    -------
    float array
        Of ``X``'s dtype and shape.
    """
    bad = ~np.isfinite(X)
    if not bad.any():
        return X
    X = X.copy()
    values = X[bad]
    big = np.finfo(X.dtype).max
    X[bad] = np.where(np.isnan(values), -1.0, np.where(values > 0, big, -big))
    return X


@dataclass(frozen=True)
class CompiledForest:
    """A fitted scikit-learn forest classifier packed for the numba evaluator of
    :mod:`curbside.semantic._kernels` (``forest_proba_rows``): every tree's split nodes in one
    (m, 4) int32 table (feature, left, right, NaN-goes-left; a child below 0 is leaf ``-child - 1``),
    their thresholds as float32 rounded down (exact for float32 inputs), and the leaves' class
    fractions (float64, as the trees store them)."""

    roots: np.ndarray
    nodes: np.ndarray
    thresholds: np.ndarray
    leaf_values: np.ndarray

    #: fewest rows a thread takes (40 trees: about 3 ms of work, more than the hand-over)
    MIN_ROWS = 1000

    @classmethod
    def from_sklearn(cls, forest) -> "CompiledForest | None":
        """The packed forest, or None where ``forest`` is not a single-output forest of decision
        trees whose leaves hold class fractions (then its own ``predict_proba`` is used).

        Parameters
        ----------
        forest : scikit-learn forest classifier
            Fitted.

        Returns
        -------
        CompiledForest or None
        """
        trees = [getattr(e, "tree_", None) for e in getattr(forest, "estimators_", [])]
        if not trees or any(t is None or t.n_outputs != 1 for t in trees) or getattr(forest, "n_outputs_", 1) != 1:
            return None
        n_classes = len(forest.classes_)
        roots, nodes, thresholds, leaves = [], [], [], []
        n_nodes = n_leaves = 0
        for tree in trees:
            value = tree.value[:, 0, :]
            if value.shape[1] != n_classes:
                return None
            left, right = tree.children_left, tree.children_right
            leaf = left == -1
            if not np.allclose(value[leaf].sum(axis=1), 1.0):  # counts (older scikit-learn), not fractions
                return None
            code = np.empty(tree.node_count, dtype=np.int64)  # each node's index in the packed tables
            code[~leaf] = n_nodes + np.arange(int((~leaf).sum()))
            code[leaf] = -(n_leaves + np.arange(int(leaf.sum()))) - 1
            split = ~leaf
            missing = getattr(tree, "missing_go_to_left", np.zeros(tree.node_count, dtype=np.uint8))
            nodes.append(np.stack([tree.feature[split], code[left[split]], code[right[split]],
                                   np.asarray(missing)[split]], axis=1))
            thresholds.append(_float32_at_most(tree.threshold[split]))
            leaves.append(value[leaf])
            roots.append(code[0])
            n_nodes += int(split.sum())
            n_leaves += int(leaf.sum())
        return cls(np.asarray(roots, dtype=np.int32), np.ascontiguousarray(np.concatenate(nodes), dtype=np.int32),
                   np.concatenate(thresholds), np.ascontiguousarray(np.concatenate(leaves), dtype=np.float64))

    def predict_proba(self, X: np.ndarray, threads: int = 1) -> np.ndarray:
        """(n, classes of the forest) mean leaf fractions of float32 rows ``X``, as ``predict_proba``,
        on ``threads`` threads (each a contiguous run of rows).

        Parameters
        ----------
        X : (n, F) array
            Rows (cast to float32; NaN goes the side each split learnt).
        threads : int, optional
            Threads.

        Returns
        -------
        (n, classes) float64 array
        """
        from ._kernels import forest_proba_rows, in_row_chunks

        X = np.ascontiguousarray(X, dtype=np.float32)
        out = np.empty((len(X), self.leaf_values.shape[1]), dtype=np.float64)
        in_row_chunks(forest_proba_rows, len(X), threads, X, self.roots, self.nodes, self.thresholds, self.leaf_values, out,
                      min_rows=self.MIN_ROWS)
        return out


def _float32_at_most(threshold: np.ndarray) -> np.ndarray:
    """The largest float32 at most each float64 threshold: for a float32 x, x <= t exactly when x <= it."""
    t32 = threshold.astype(np.float32)
    over = t32.astype(np.float64) > threshold
    t32[over] = np.nextafter(t32[over], np.float32(-np.inf))
    return t32


_COMPILED: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def compiled_forest(estimator) -> CompiledForest | None:
    """``estimator`` packed as a :class:`CompiledForest` (kept while the estimator lives, repacked
    where it was refitted), or None where it is not a forest of decision trees.

    Parameters
    ----------
    estimator : scikit-learn estimator
        Fitted.

    Returns
    -------
    CompiledForest or None
    """
    from sklearn.ensemble import ExtraTreesClassifier, RandomForestClassifier

    # only forests whose every tree reads all features: a bagging ensemble's trees are fitted on
    # feature subsets (estimators_features_), which the packed walk would read wrongly
    if not isinstance(estimator, (RandomForestClassifier, ExtraTreesClassifier)):
        return None
    trees = getattr(estimator, "estimators_", None)
    if not isinstance(trees, list) or not hasattr(estimator, "classes_"):
        return None
    try:
        cached = _COMPILED.get(estimator)
    except TypeError:  # not weak-referenceable
        return CompiledForest.from_sklearn(estimator)
    if cached is not None and cached[0] is trees and cached[1] == len(trees):
        return cached[2]
    compiled = CompiledForest.from_sklearn(estimator)
    _COMPILED[estimator] = (trees, len(trees), compiled)
    return compiled


def save_model(model: SemanticModel, path) -> Path:
    """Write ``model`` with its header (atomic).

    Parameters
    ----------
    model : SemanticModel
        The model.
    path : path-like
        The file written (joblib, compressed).

    Returns
    -------
    Path
    """
    import joblib
    import sklearn

    from ..io import atomic_output

    payload = {
        "format": MODEL_FORMAT, "format_version": MODEL_FORMAT_VERSION, "feature_set_version": FEATURE_SET_VERSION,
        "feature_params": dataclasses.asdict(model.feature_params), "feature_names": list(model.feature_names),
        "model_params": dataclasses.asdict(model.model_params), "classes": list(CLASS_NAMES),
        "curbside_version": __version__, "sklearn_version": sklearn.__version__,
        "description": model.description, "training": model.training, "estimator": model.estimator,
        "context_set_version": CONTEXT_SET_VERSION, "context_params": dataclasses.asdict(model.context_params),
        "context_names": list(context_names(model.context_params)), "context_estimator": model.context_estimator,
    }
    path = Path(path)
    with atomic_output(path) as tmp:
        joblib.dump(payload, tmp, compress=("xz", 6))  # a 40-tree forest: 4.4-4.7 MB, against 7.9 MB with zlib
    return path


def _minor(version: str) -> str:
    return ".".join(str(version).split(".")[:2])


def check_header(payload, path) -> None:
    """Raise ModelError where the header does not match this curbside's features and versions.

    Parameters
    ----------
    payload : dict
        The loaded file's contents.
    path : path-like
        The file, named in the message.

    Raises
    ------
    ModelError
        Naming what differs (format, feature or context set, classes, versions) and the fix.
    """
    import sklearn

    if not isinstance(payload, dict) or payload.get("format") != MODEL_FORMAT:
        raise ModelError(f"{path}: not a curbside semantic model (no {MODEL_FORMAT!r} header); {RETRAIN}")
    if payload.get("format_version") not in (1, MODEL_FORMAT_VERSION):
        raise ModelError(f"{path}: model file format {payload.get('format_version')}, this curbside reads "
                         f"{MODEL_FORMAT_VERSION}; {RETRAIN}")
    _check_set(payload, path, "feature", FEATURE_SET_VERSION, FeatureParams, feature_names,
               "model trained on feature set")
    if payload.get("context_estimator") is not None:
        _check_context(payload, path)
    if list(payload.get("classes", [])) != list(CLASS_NAMES):
        raise ModelError(f"{path}: model classes {payload.get('classes')} are not {list(CLASS_NAMES)}; {RETRAIN}")
    for name, mine in (("curbside", __version__), ("scikit-learn", sklearn.__version__)):
        theirs = payload.get("curbside_version" if name == "curbside" else "sklearn_version")
        if _minor(theirs) != _minor(mine):
            raise ModelError(f"{path}: model written with {name} {theirs}, this is {name} {mine}; {RETRAIN}")


def _check_context(payload, path) -> None:
    """Raise ModelError where a second stage's context features are not those this curbside computes."""
    _check_set(payload, path, "context", CONTEXT_SET_VERSION, ContextParams, context_names,
               "model's second stage trained on context set")


def _check_set(payload, path, kind: str, version: int, params_cls, names_of, trained_on: str) -> None:
    """Raise ModelError unless the header's ``{kind}_set_version``, ``{kind}_params`` and
    ``{kind}_names`` are those this curbside computes (the feature set and the context set are
    stamped alike).

    Parameters
    ----------
    payload : dict
        The model file's header and estimators.
    path : path-like
        The file, named in the message.
    kind : str
        ``"feature"`` or ``"context"``: the header keys' prefix.
    version : int
        This curbside's version of that set.
    params_cls : type
        The set's parameter dataclass (FeatureParams, ContextParams).
    names_of : callable
        Column names of a parameter set.
    trained_on : str
        The message's opening for a version mismatch.
    """
    if payload.get(f"{kind}_set_version") != version:
        raise ModelError(f"{path}: {trained_on} {payload.get(f'{kind}_set_version')}, this curbside computes "
                         f"{kind} set {version}; {RETRAIN}")
    try:
        set_params = params_cls(**payload[f"{kind}_params"])
    except (TypeError, KeyError, ValueError) as exc:
        raise ModelError(f"{path}: {kind} parameters {payload.get(f'{kind}_params')} are not this curbside's "
                         f"({exc}); {RETRAIN}") from None
    if list(names_of(set_params)) != list(payload.get(f"{kind}_names", [])):
        columns = "feature names" if kind == "feature" else f"{kind} feature names"
        raise ModelError(f"{path}: the model's {columns} differ from those this curbside computes; {RETRAIN}")


def load_model(path=None) -> SemanticModel:
    """Load a model written by :func:`save_model`; None loads the packaged default.

    Parameters
    ----------
    path : path-like, optional
        A model file; None: the packaged ``models/default.joblib``.

    Returns
    -------
    SemanticModel
        ModelError where the file is missing, unreadable, or of another feature set or version.
    """
    import joblib
    import sklearn

    path = DEFAULT_MODEL_PATH if path is None else Path(path)
    if not path.is_file():
        raise ModelError(f"{path}: no such model file; {RETRAIN}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", category=getattr(sklearn.exceptions, "InconsistentVersionWarning", UserWarning))
            payload = joblib.load(path)
    except Exception as exc:  # a corrupt file, or pickles of another library version
        raise ModelError(f"{path}: not a loadable curbside semantic model ({type(exc).__name__}: {exc}); {RETRAIN}") from None
    check_header(payload, path)
    model_params = dict(payload["model_params"])
    model_params.setdefault("stages", 2 if payload.get("context_estimator") is not None else 1)
    context = payload.get("context_estimator")
    return SemanticModel(payload["estimator"], FeatureParams(**payload["feature_params"]),
                         ModelParams(**model_params), payload.get("description", ""),
                         payload.get("training", {}), context,
                         ContextParams(**payload["context_params"]) if context is not None else ContextParams())
