"""Objects: segmentation, features and classifiers (Song et al., BPNN object classification, seed 001).

    from curbside.objects import classify_cloud
    result = classify_cloud(cloud)            # the packaged default model
    result.classification, result.instance   # per point, same order as the cloud

Stages: :mod:`segment` (ground removal, raster clustering, profile splits), :mod:`features`
(the paper's five and an extended set, vectorised), :mod:`classify` (estimators, persistence,
the whole scene), :mod:`dataset` (labelled object sets), :mod:`inventory` (CSV, GeoJSON, PNG).
Names are imported lazily so the CLI can read the segmentation parameters without scikit-learn.
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "segment_objects": "segment", "SegmentParams": "segment", "Segmentation": "segment",
    "object_features": "features", "ObjectFeatures": "features", "PAPER_FEATURES": "features",
    "EXTENDED_FEATURES": "features", "feature_names": "features",
    "ObjectClassifier": "classify", "classify_cloud": "classify", "ObjectResult": "classify",
    "load_model": "classify", "save_model": "classify", "METHODS": "classify",
    "PAPER_CLASSES": "classify", "DEFAULT_CLASSES": "classify",
    "ObjectDataset": "dataset",
}
__all__ = list(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
