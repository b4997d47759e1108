"""Training the learned per-point classifier on labelled scans."""
from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from ..errors import DataError
from .dataset import LabelledScan, expand_scans, labelled_scan, training_sample
from .features import FeatureParams
from .labels import CLASS_NAMES, N_CLASSES
from .model import ModelParams, SemanticModel, make_estimator, save_model, thread_limit

log = logging.getLogger(__name__)

#: Classes a training set must hold for each use of the model.
ROADS_CLASSES = ("road", "sidewalk")
OBJECTS_CLASSES = ("pole", "wall", "trunk", "vehicle")
MIN_CLASS_VOXELS = 20


def check_classes(y: np.ndarray, required, source: str = "the training set") -> None:
    """DataError naming the classes of ``required`` with fewer than MIN_CLASS_VOXELS samples in ``y``."""
    counts = np.bincount(y[y < N_CLASSES].astype(np.int64), minlength=N_CLASSES)
    missing = [name for name in required if counts[CLASS_NAMES.index(name)] < MIN_CLASS_VOXELS]
    if missing:
        have = ", ".join(f"{n} {counts[k]}" for k, n in enumerate(CLASS_NAMES) if counts[k])
        raise DataError(f"{source} has no (or fewer than {MIN_CLASS_VOXELS} voxels of) {', '.join(missing)} "
                        f"(it has: {have or 'nothing labelled'}); add scans labelled with those classes "
                        "(SemanticKITTI .label files, or LAS classes 11 road, 64 sidewalk, 67 pole, 70 wall, 5 tree, 69 vehicle)")


def fit(scans: list[LabelledScan], params: ModelParams = ModelParams(), feature_params: FeatureParams = FeatureParams(),
        required=ROADS_CLASSES, description: str = "", threads: int = 1) -> SemanticModel:
    """Fit a model on already computed labelled scans (see :func:`curbside.semantic.dataset.labelled_scan`);
    ``threads``: scikit-learn's threads (1 keeps a shared machine usable)."""
    if not scans:
        raise DataError("no training scans given")
    check_classes(np.concatenate([s.y for s in scans]), required)
    X, y, weight = training_sample(scans, params.samples_per_class, params.seed, params.prior_power)
    if params.method == "rf":
        X = np.nan_to_num(X, nan=-1.0)
    start = time.perf_counter()
    estimator = make_estimator(params)
    with thread_limit(threads):
        estimator.fit(X, y, sample_weight=weight)
    seconds = time.perf_counter() - start
    log.info("fitted %s on %d voxels of %d scans in %.1f s", params.method, len(y), len(scans), seconds)
    counts = np.bincount(y.astype(np.int64), minlength=N_CLASSES)
    training = {"scans": [s.name for s in scans], "samples": int(len(y)), "fit_seconds": round(seconds, 1),
                "class_samples": {n: int(counts[k]) for k, n in enumerate(CLASS_NAMES)}}
    return SemanticModel(estimator, feature_params, params, description, training)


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
