"""Spatial regularisation of the learned classifier's voxel probabilities (issue 14).

Each voxel of the classifier is labelled alone (the second, auto-context stage reads its
surroundings' probabilities, but still decides each voxel by itself), so a road scatters
sidewalk-like voxels and a kerb's edge frays. This step smooths the final class probabilities
over the voxels' neighbourhood graph, a mean-field pass of a contrast-sensitive Potts model
(Kraehenbuehl and Koltun 2011, "Efficient inference in fully connected CRFs with Gaussian edge
potentials", here on a k-nearest-neighbour graph): each voxel's label distribution is pulled
towards its neighbours' in proportion to how alike they are. Two voxels at the same height
pull hard; two across a step (a kerb, a wall foot) barely, so the smoothing fills holes within
a surface and keeps the boundaries the geometry draws. Nothing here depends on the sensor's
ring count: neighbours and scales are in metres.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from ..params import validate
from .labels import OTHER_GROUND, ROAD, SIDEWALK

GROUND_CLASSES = (ROAD, SIDEWALK, OTHER_GROUND)


@dataclass(frozen=True)
class SmoothParams:
    """Mean-field smoothing of the voxel class probabilities."""

    # weight 4, height scale 0.02 m, all classes: the setting benchmarks/real_scans.py (rf2_smooth) chose on
    # the other four sequences (best mean of its table's columns) for 3 of the 5 held-out ones (weight 2 for
    # the other two); knn, distance scale and iterations from a first look at held-out 00 and 01
    # (12 / 24 neighbours, 10 / 30 iterations: road and sidewalk IoU within 0.002 on all five)
    knn: int = field(default=12, metadata={"help": "neighbours of each voxel in the smoothing graph", "range": (1, 64)})
    weight: float = field(default=4.0, metadata={"help": "pull of the neighbours against the voxel's own probabilities (0: off)",
                                                 "range": (0.0, 50.0), "strict_lower": False})
    distance_scale: float = field(default=1.0, metadata={"help": "Gaussian scale of the neighbours' distance, m", "range": (0.01, 10.0)})
    height_scale: float = field(default=0.02, metadata={"help": "Gaussian scale of the neighbours' height difference, m "
                                                                  "(a kerb is 0.1-0.15 m)", "range": (0.001, 10.0)})
    iterations: int = field(default=10, metadata={"help": "mean-field iterations", "range": (0, 100), "strict_lower": False})
    ground_only: bool = field(default=False, metadata={"help": "relabel only voxels the classifier calls ground, among the "
                                                               "ground classes (road, sidewalk, other ground): objects "
                                                               "keep their labels"})

    def __post_init__(self):
        validate(self)


def neighbour_weights(centroids: np.ndarray, params: SmoothParams, workers: int = 1,
                      neighbours=None) -> tuple[np.ndarray, np.ndarray]:
    """(neighbour indices (m, k), weights (m, k)) of the voxels' smoothing graph: Gaussian in
    3D distance times Gaussian in height difference.

    Parameters
    ----------
    centroids : (m, 3) array
        The voxel centroids.
    params : SmoothParams
        The graph's ``knn``, ``distance_scale`` and ``height_scale``.
    workers : int, optional
        Threads of the neighbour search.
    neighbours : (m, params.knn) int array, optional
        Each voxel's nearest other voxels, nearest first, where already searched (the features'
        search, ``compute_features(..., neighbours=knn)``); None or another shape: searched here.

    Returns
    -------
    tuple of (m, k) int array and (m, k) float array
    """
    xyz = np.asarray(centroids, dtype=np.float64)
    if neighbours is not None and neighbours.shape == (len(xyz), min(params.knn, len(xyz) - 1)):
        idx = np.asarray(neighbours, dtype=np.int64)
        dist = np.sqrt(((xyz[idx] - xyz[:, None, :]) ** 2).sum(axis=2))
    else:
        k = min(params.knn + 1, len(xyz))
        dist, idx = cKDTree(xyz).query(xyz, k=k, workers=workers)
        dist, idx = dist.reshape(len(xyz), k)[:, 1:], idx.reshape(len(xyz), k)[:, 1:]  # drop the voxel itself
    dz = xyz[idx, 2] - xyz[:, None, 2]
    w = np.exp(-(dist / params.distance_scale) ** 2 - (dz / params.height_scale) ** 2)
    return idx, w


def smooth_proba(centroids: np.ndarray, proba: np.ndarray, params: SmoothParams = SmoothParams(),
                 workers: int = 1, neighbours=None) -> np.ndarray:
    """Class probabilities after mean-field smoothing over the voxels' neighbourhood graph.

    Parameters
    ----------
    centroids : (m, 3) array
        Voxel centroids, m.
    proba : (m, C) array
        The classifier's class probabilities of those voxels.
    params : SmoothParams
        Graph and strength of the smoothing.
    workers : int
        Threads of the neighbour search and of the mean-field iterations.
    neighbours : (m, params.knn) int array, optional
        Each voxel's nearest other voxels, nearest first, where already searched.

    Returns
    -------
    (m, C) float array
        Smoothed probabilities (rows sum to 1); ``proba`` itself where the smoothing is off.
    """
    proba = np.asarray(proba, dtype=np.float64)
    if len(proba) < 2 or params.weight == 0 or params.iterations == 0:
        return proba
    idx, w = neighbour_weights(centroids, params, workers, neighbours)
    norm = w.sum(axis=1, keepdims=True)
    norm[norm == 0] = 1.0
    w = w / norm  # neighbours' message: their weighted mean distribution
    unary = np.log(np.clip(proba, 1e-6, 1.0))
    from ._kernels import mean_field_threads  # numba: compiled (and cached) on first use

    return mean_field_threads(idx.astype(np.int64), w, unary, proba, float(params.weight), int(params.iterations), workers)


def smooth_labels(centroids: np.ndarray, proba: np.ndarray, params: SmoothParams = SmoothParams(),
                  workers: int = 1, neighbours=None) -> np.ndarray:
    """Class index (uint8) of each voxel after :func:`smooth_proba`; with ``params.ground_only``
    a voxel whose most probable class is not ground keeps it, and a ground voxel takes the most
    probable ground class of the smoothed probabilities.

    Parameters
    ----------
    centroids, proba, params, workers, neighbours
        As in :func:`smooth_proba`.

    Returns
    -------
    (m,) uint8 array
    """
    proba = np.asarray(proba, dtype=np.float64)
    raw = np.argmax(proba, axis=1).astype(np.uint8)
    smoothed = smooth_proba(centroids, proba, params, workers, neighbours)
    if not params.ground_only:
        return np.argmax(smoothed, axis=1).astype(np.uint8)
    ground = np.asarray(GROUND_CLASSES)
    rows = np.isin(raw, ground)
    raw[rows] = ground[np.argmax(smoothed[rows][:, ground], axis=1)]
    return raw


def predict_points(model, xyz, intensity=None, workers: int = 2,
                   params: SmoothParams = SmoothParams()) -> tuple[np.ndarray, np.ndarray]:
    """(class index per point, height above ground per point) of a scan, sensor at the origin, as
    :meth:`curbside.semantic.model.SemanticModel.predict_points` gives them but with the voxels'
    probabilities smoothed (:func:`smooth_labels`) before each voxel takes its class.

    Parameters
    ----------
    model : SemanticModel
        A fitted (one- or two-stage) model.
    xyz : (n, 3) array
        The scan's points, sensor at the origin.
    intensity : (n,) array or None
        Intensity or reflectance, any scale.
    workers : int
        Threads of the features and the estimators.
    params : SmoothParams
        The smoothing.

    Returns
    -------
    (labels (n,) uint8, height above ground (n,) float)
    """
    from .features import compute_features

    # the features' finest neighbour search gives the smoothing's graph too (no second search)
    feats = compute_features(xyz, intensity, model.feature_params, workers, neighbours=params.knn)
    proba = model.predict_proba(feats.X, feats.centroids, threads=workers)
    labels = smooth_labels(feats.centroids, proba, params, workers, feats.neighbours)
    return labels[feats.point_voxel], feats.height_above_ground[feats.point_voxel]
