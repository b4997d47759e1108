"""Statistical and radius outlier filters (seed paper 002: "filtered to remove any outliers and
isolated noise using a statistical or radius-based outlier filter").

Both run on one scipy cKDTree (built once, queried in parallel) and return a boolean keep-mask;
the statistical filter follows PCL's / Open3D's ``StatisticalOutlierRemoval`` (mean distance to the
``k`` nearest neighbours above the global mean + ``std_ratio`` standard deviations is an outlier),
the radius filter their ``RadiusOutlierRemoval`` (fewer than ``min_neighbours`` within ``radius``).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from ..errors import DataError, ParameterError
from ..params import validate

logger = logging.getLogger(__name__)

METHODS = ("statistical", "radius", "both")


@dataclass(frozen=True)
class OutlierParams:
    """Statistical + radius outlier filters (seed paper 002, section 3.4)."""

    method: str = field(default="statistical", metadata={"help": "statistical, radius or both"})
    k: int = field(default=8, metadata={"help": "neighbours of the statistical filter", "range": (1, 256)})
    std_ratio: float = field(default=2.0, metadata={
        "help": "statistical filter: outlier when the mean neighbour distance exceeds the mean + this many sigma",
        "range": (0, 100.0)})
    radius: float = field(default=0.05, metadata={"help": "radius filter: search radius, m", "range": (0, 10.0)})
    min_neighbours: int = field(default=3, metadata={
        "help": "radius filter: fewest other points within the radius to keep a point", "range": (1, 1000)})
    workers: int = field(default=-1, metadata={"help": "KD-tree query threads (-1: all cores)", "range": (-1, 1024),
                                               "strict_lower": False})

    def __post_init__(self):
        validate(self)
        if self.method not in METHODS:
            raise ParameterError(f"OutlierParams.method = {self.method!r}: use one of {', '.join(METHODS)}")
        if self.workers == 0:
            raise ParameterError("OutlierParams.workers = 0: use -1 (all cores) or a positive count")


def _xyz(cloud) -> np.ndarray:
    xyz = cloud.xyz if hasattr(cloud, "xyz") else np.asarray(cloud, dtype=np.float64)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise DataError(f"outlier filter: expected a Cloud or an (N, 3) array; got shape {xyz.shape}")
    if not np.isfinite(xyz.sum()):
        raise DataError("outlier filter: the cloud has NaN or infinite coordinates; drop them first")
    return xyz


def statistical_keep(tree, xyz: np.ndarray, k: int, std_ratio: float, workers: int = -1) -> np.ndarray:
    """Keep-mask of the statistical filter: mean distance to the k nearest others <= mean + std_ratio sigma.

    Parameters
    ----------
    tree : scipy.spatial.cKDTree
        Built on ``xyz``.
    xyz : array (N, 3)
        The points.
    k : int
        Neighbours per point (fewer when the cloud has fewer than ``k + 1`` points).
    std_ratio : float
        Points whose mean neighbour distance exceeds the cloud's mean by this many standard
        deviations are dropped.
    workers : int
        Threads of the tree query (-1: all).

    Returns
    -------
    array of bool (N,)
        True for the points kept; all True when a point has no other neighbour.
    """
    k_eff = min(k, len(xyz) - 1)
    if k_eff < 1:
        return np.ones(len(xyz), dtype=bool)
    dist, _ = tree.query(xyz, k=k_eff + 1, workers=workers)  # the first neighbour is the point itself
    mean_d = dist[:, 1:].mean(axis=1)
    return mean_d <= mean_d.mean() + std_ratio * mean_d.std()


def radius_keep(tree, xyz: np.ndarray, radius: float, min_neighbours: int, workers: int = -1) -> np.ndarray:
    """Keep-mask of the radius filter: at least ``min_neighbours`` other points within ``radius``.

    Parameters
    ----------
    tree, xyz, workers
        As :func:`statistical_keep` takes them: a cKDTree on the points, the (N, 3) points and the
        query's threads.
    radius : float
        Search radius, in the points' units.
    min_neighbours : int
        Other points (the point itself not counted) a kept point needs within ``radius``.

    Returns
    -------
    array of bool (N,)
        True for the points kept.
    """
    counts = tree.query_ball_point(xyz, r=radius, return_length=True, workers=workers)
    return np.asarray(counts) - 1 >= min_neighbours


def remove_outliers(cloud, params: OutlierParams | None = None) -> np.ndarray:
    """Boolean keep-mask (True = inlier) of the statistical and/or radius outlier filter.

    Nothing is dropped: ``cloud.subset(mask)`` is the caller's decision.
    """
    from scipy.spatial import cKDTree

    p = params or OutlierParams()
    xyz = _xyz(cloud)
    if len(xyz) == 0:
        return np.ones(0, dtype=bool)
    # balanced_tree=False builds several times faster on large clouds at a small query cost
    tree = cKDTree(xyz, balanced_tree=False, compact_nodes=False)
    keep = np.ones(len(xyz), dtype=bool)
    if p.method in ("statistical", "both"):
        keep &= statistical_keep(tree, xyz, p.k, p.std_ratio, p.workers)
    if p.method in ("radius", "both"):
        keep &= radius_keep(tree, xyz, p.radius, p.min_neighbours, p.workers)
    logger.info("outliers (%s): %d of %d points flagged", p.method, int((~keep).sum()), len(keep))
    return keep
