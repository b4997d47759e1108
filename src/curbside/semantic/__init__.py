"""Learned per-point classifier (issue 14): road, sidewalk, other ground, wall, pole, trunk,
vegetation, vehicle and other, from multi-scale geometric features that do not depend on the
sensor's ring count, so one model serves HDL-64 scans and VLP-16 frames.

    from curbside.semantic import classify, train
    codes = classify(cloud)                    # curbside class codes per point, packaged model
    codes = classify(cloud, smooth=None)       # each voxel's own most probable class, unsmoothed
    model = train(["scans/"], "my.joblib")     # SemanticKITTI .bin + .label, or LAS with classes

The packaged model (``models/default.joblib``, two random-forest stages: auto-context) is trained on SemanticKITTI scans
(CC BY-NC-SA, non-commercial use only) and 8 simulated HDL-64E frames; see ``models/README.md``. Leave-one-sequence-out figures:
``benchmarks/real_scans.py``. By default the voxels' class probabilities are smoothed over their
neighbourhood before each takes its class (:mod:`curbside.semantic.smooth`): leave one sequence
out, road IoU 0.753 -> 0.762, sidewalk IoU 0.408 -> 0.429, vehicle precision 0.553 -> 0.627, mean
of the ten columns 0.481 -> 0.495 (``benchmarks/real_scans.py --designs rf2,rf2_smooth``).
"""
from __future__ import annotations

import importlib

import numpy as np

_EXPORTS = {
    "FeatureParams": "features", "compute_features": "features", "feature_names": "features",
    "FEATURE_SET_VERSION": "features",
    "ModelParams": "model", "SemanticModel": "model", "load_model": "model", "save_model": "model",
    "DEFAULT_MODEL_PATH": "model",
    "train": "training", "fit": "training", "ROADS_CLASSES": "training", "OBJECTS_CLASSES": "training",
    "CLASS_NAMES": "labels",
    "SmoothParams": "smooth", "smooth_labels": "smooth",
}
__all__ = list(_EXPORTS) + ["classify", "classify_labels"]


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _model(model, cloud):
    """The model to use, once the cloud is known to be in its sensor's frame (checked first: a
    scan moved by its pose is refused before a model is loaded)."""
    from .features import check_sensor_origin
    from .model import SemanticModel, load_model

    check_sensor_origin(np.asarray(cloud.xyz, dtype=np.float64))
    return model if isinstance(model, SemanticModel) else load_model(model)


def _intensity(cloud):
    if "reflectance" in cloud:
        return np.asarray(cloud["reflectance"], dtype=np.float64)
    value = cloud.get("intensity")
    return None if value is None else np.asarray(value, dtype=np.float64)


_DEFAULT = object()


def _predict(cloud, model, workers: int, smooth):
    """(labels, height above ground) per point; ``smooth``: SmoothParams, None (off), or the default."""
    fitted = _model(model, cloud)
    if smooth is None:
        return fitted.predict_points(cloud.xyz, _intensity(cloud), workers)
    from .smooth import SmoothParams, predict_points

    params = SmoothParams() if smooth is _DEFAULT else smooth
    return predict_points(fitted, cloud.xyz, _intensity(cloud), workers, params)


def classify_labels(cloud, model=None, workers: int = 2, smooth=_DEFAULT) -> np.ndarray:
    """Class index per point (``CLASS_NAMES`` order) of a cloud with its sensor at the origin.

    Parameters
    ----------
    cloud : Cloud
        The scan, in a frame with its sensor at the origin.
    model : SemanticModel or path, optional
        The classifier, or a model file; None: the packaged default.
    workers : int, optional
        Threads for the features and the forests.
    smooth : SmoothParams or None, optional
        The smoothing of the voxels' probabilities (left out: its defaults; None: off, each voxel's
        own most probable class).

    Returns
    -------
    (N,) array of int
    """
    labels, _ = _predict(cloud, model, workers, smooth)
    return labels


def classify(cloud, model=None, workers: int = 2, smooth=_DEFAULT) -> np.ndarray:
    """Curbside class code per point (uint8; ``curbside.classes``): 11 road, 64 sidewalk, 2 other
    ground, 70 wall (building and fence), 67 pole, 5 tree (trunks and vegetation over 2 m),
    4 bush (vegetation up to 2 m), 69 vehicle, 1 other.

    Parameters
    ----------
    cloud, model, workers, smooth
        As in :func:`classify_labels` (a KITTI or simulator scan, say).

    Returns
    -------
    (N,) array of uint8
    """
    from .labels import to_curbside_codes

    labels, height = _predict(cloud, model, workers, smooth)
    return to_curbside_codes(labels, height)
