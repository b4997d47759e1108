"""Training the learned per-point classifier on labelled scans.

A two-stage model (``ModelParams.stages = 2``, auto-context) trains its second stage on first-stage
probabilities the first stage did not see the answers of: out of fold, each sequence (a scan's
folder) predicted by a first stage fitted on the others, so the second stage learns how far to
trust the first on a new street, not how well it remembers its own training scans."""
from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path

import numpy as np

from ..errors import DataError
from .context import ContextParams, stage_two_inputs
from .dataset import LabelledScan, expand_scans, labelled_scan, training_sample
from .features import FeatureParams
from .labels import CLASS_NAMES, N_CLASSES
from .model import ModelParams, SemanticModel, estimator_proba, make_estimator, save_model, thread_limit

log = logging.getLogger(__name__)

#: Classes a training set must hold for each use of the model.
ROADS_CLASSES = ("road", "sidewalk")
OBJECTS_CLASSES = ("pole", "wall", "trunk", "vehicle")
MIN_CLASS_VOXELS = 20
CONTEXT_FOLDS = 5  # at most this many out-of-fold first stages (sequences are merged round robin beyond)


def check_classes(y: np.ndarray, required, source: str = "the training set") -> None:
    """DataError naming the classes of ``required`` with fewer than MIN_CLASS_VOXELS samples in ``y``.

    Parameters
    ----------
    y : array of int
        Voxel class indices (IGNORE and above are not counted).
    required : iterable of str
        Class names (``CLASS_NAMES``) the model needs.
    source : str, optional
        What ``y`` came from, named in the message.

    Raises
    ------
    DataError
        Naming the missing classes, the counts there are, and the fix.
    """
    counts = np.bincount(y[y < N_CLASSES].astype(np.int64), minlength=N_CLASSES)
    missing = [name for name in required if counts[CLASS_NAMES.index(name)] < MIN_CLASS_VOXELS]
    if missing:
        have = ", ".join(f"{n} {counts[k]}" for k, n in enumerate(CLASS_NAMES) if counts[k])
        raise DataError(f"{source} has no (or fewer than {MIN_CLASS_VOXELS} voxels of) {', '.join(missing)} "
                        f"(it has: {have or 'nothing labelled'}); add scans labelled with those classes "
                        "(SemanticKITTI .label files, or LAS classes 11 road, 64 sidewalk, 67 pole, 70 wall, 5 tree, 69 vehicle)")


def _fit_estimator(scans, params: ModelParams, threads: int, memo=None):
    """(fitted estimator, sample classes, fit seconds) of one stage on ``scans``' voxels; ``memo``
    (a dict, or None) keeps first stages by their training scans and parameters, for callers that
    fit many models on overlapping sets (the leave-one-sequence-out benchmark)."""
    # the stage count does not change a first stage: one- and two-stage designs share them
    key = (tuple((s.group, s.name, len(s.y)) for s in scans), dataclasses.replace(params, stages=1)) if memo is not None else None
    if key is not None and key in memo:
        return memo[key]
    X, y, weight = training_sample(scans, params.samples_per_class, params.seed, params.prior_power)
    if params.method == "rf":
        X = np.nan_to_num(X, nan=-1.0)
    start = time.perf_counter()
    estimator = make_estimator(params)
    with thread_limit(threads):
        estimator.fit(X, y, sample_weight=weight)
    out = (estimator, y, time.perf_counter() - start)
    if key is not None:
        memo[key] = out
    return out


def context_folds(scans) -> list[list[int]]:
    """Indices of ``scans`` per out-of-fold group: whole sequences (``scan.group``), at most
    CONTEXT_FOLDS folds; a single sequence is cut into consecutive runs of scans.

    Parameters
    ----------
    scans : list of LabelledScan
        The training scans.

    Returns
    -------
    list of list of int
        DataError where a single sequence has fewer than 2 scans.
    """
    groups = sorted({s.group for s in scans})
    if len(groups) >= 2:
        fold_of = {g: k % CONTEXT_FOLDS for k, g in enumerate(groups)}
        n = min(len(groups), CONTEXT_FOLDS)
        return [[i for i, s in enumerate(scans) if fold_of[s.group] == k] for k in range(n)]
    if len(scans) < 2:
        raise DataError("a two-stage model needs at least 2 training scans (its second stage learns on the first "
                        "stage's out-of-fold probabilities); give more scans, or one stage (--model-stages 1)")
    return [list(c) for c in np.array_split(np.arange(len(scans)), min(len(scans), CONTEXT_FOLDS))]


def _fit_context(scans, folds, params: ModelParams, context_params: ContextParams, threads: int, memo=None):
    """The second stage: fitted on each scan's features plus the context of out-of-fold first-stage
    probabilities (a first stage fitted without the scan's fold). Returns (estimator, seconds)."""
    rows, seconds = [], 0.0
    for fold in folds:
        inner = [s for i, s in enumerate(scans) if i not in set(fold)]
        estimator, _, sec = _fit_estimator(inner, params, threads, memo)
        seconds += sec
        for i in fold:
            s = scans[i]
            proba = estimator_proba(estimator, s.X, params.method, threads)
            rows.append(dataclasses.replace(s, X=stage_two_inputs(s.X, s.centroids, proba, context_params)))
    estimator, _, sec = _fit_estimator(rows, params, threads)
    return estimator, seconds + sec


def fit(scans: list[LabelledScan], params: ModelParams = ModelParams(), feature_params: FeatureParams = FeatureParams(),
        required=ROADS_CLASSES, description: str = "", threads: int = 1,
        context_params: ContextParams = ContextParams(), first_stages: dict | None = None) -> SemanticModel:
    """Fit a model on already computed labelled scans (see :func:`curbside.semantic.dataset.labelled_scan`).

    Parameters
    ----------
    scans : labelled scans (with their groups: the second stage's folds).
    params, feature_params, context_params : estimator, feature and context settings.
    required : class names the training set must hold.
    description : free text stored in the model file.
    threads : scikit-learn's threads (1 keeps a shared machine usable).
    first_stages : a dict that keeps fitted first stages by their training scans, shared between
        calls on overlapping scan sets (a first stage is the same model whichever call fits it), or None.

    Returns
    -------
    The fitted SemanticModel (two stages where ``params.stages`` is 2).
    """
    if not scans:
        raise DataError("no training scans given")
    check_classes(np.concatenate([s.y for s in scans]), required)
    folds = context_folds(scans) if params.stages == 2 else None  # refused before any fitting
    estimator, y, seconds = _fit_estimator(scans, params, threads, first_stages)
    context = None
    if folds is not None:
        context, more = _fit_context(scans, folds, params, context_params, threads, first_stages)
        seconds += more
    log.info("fitted %s (%d stages) on %d voxels of %d scans in %.1f s", params.method, params.stages, len(y),
             len(scans), seconds)
    counts = np.bincount(y.astype(np.int64), minlength=N_CLASSES)
    training = {"scans": [s.name for s in scans], "samples": int(len(y)), "fit_seconds": round(seconds, 1),
                "class_samples": {n: int(counts[k]) for k, n in enumerate(CLASS_NAMES)}}
    return SemanticModel(estimator, feature_params, params, description, training, context, context_params)


def train(scans, out_path=None, params: ModelParams = ModelParams(), feature_params: FeatureParams = FeatureParams(),
          required=ROADS_CLASSES, label_set: str = "auto", cache_dir=None, description: str = "") -> SemanticModel:
    """Train a model on labelled scans and (with ``out_path``) save it.

    Parameters
    ----------
    scans : paths of labelled scans or folders of them (KITTI .bin + .label, LAS/LAZ with classes).
    out_path : model file to write (joblib), or None.
    params, feature_params : estimator and feature settings.
    required : class names the training set must hold (:data:`ROADS_CLASSES`, :data:`OBJECTS_CLASSES`).
    label_set : "auto", "semantickitti" or "curbside" (how .label values are read).
    cache_dir : folder for per-scan feature caches, or None.
    description : free text stored in the model file.

    Returns
    -------
    The fitted SemanticModel.
    """
    from ..progress import progress

    files = expand_scans(scans)
    data = [labelled_scan(f, feature_params, label_set, cache_dir)
            for f in progress(files, total=len(files), description="features")]
    model = fit(data, params, feature_params, required, description)
    if out_path is not None:
        save_model(model, Path(out_path))
    return model
