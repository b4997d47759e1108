"""Auto-context features of the learned classifier's second stage (Tu and Bai 2010, "Auto-context
and its application to high-level vision tasks").

The first stage classes every voxel alone from its geometry. The second stage reads, for every
voxel, the first stage's class probabilities of its surroundings: their mean in bird's-eye-view
(BEV) windows of several sizes, and along the sensor's ray (nearer to and farther from the
sensor, in the voxel's azimuth). A voxel of road with sidewalk-like geometry is surrounded by
road; a sidewalk lies beyond a road seen from the sensor; a pole's foot has a pole above it.
None of these depend on the sensor's ring count: they are means of probabilities over metres.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from ..params import validate
from .labels import CLASS_NAMES, N_CLASSES

#: Bumped whenever a context feature's definition changes: second stages stamped with another are refused.
CONTEXT_SET_VERSION = 1


@dataclass(frozen=True)
class ContextParams:
    """Auto-context features of the second stage."""

    bev_cell: float = field(default=0.5, metadata={"help": "cell of the bird's-eye-view probability grid, m", "range": (0.05, 5.0)})
    bev_windows: tuple = field(default=(1, 3, 5, 9, 17), metadata={"help": "BEV window sizes, cells (odd)"})
    ray_bins: int = field(default=360, metadata={"help": "azimuth bins of the along-the-ray features", "range": (8, 7200)})
    ray_cell: float = field(default=0.5, metadata={"help": "range bin of the along-the-ray features, m", "range": (0.05, 5.0)})
    ray_reaches: tuple = field(default=(4, 16), metadata={"help": "along-the-ray windows, range bins (nearer and farther)"})

    def __post_init__(self):
        validate(self)
        from ..errors import ParameterError

        for name in ("bev_windows", "ray_reaches"):
            value = getattr(self, name)
            if not value or any(int(v) < 1 for v in value):
                raise ParameterError(f"ContextParams.{name} = {value!r}: give positive whole numbers")


def context_names(params: ContextParams = ContextParams()) -> tuple[str, ...]:
    """Names of the context columns for ``params``, in order."""
    names = [f"p_{c}" for c in CLASS_NAMES]
    names += [f"bev{w * params.bev_cell:g}m_{c}" for w in params.bev_windows for c in CLASS_NAMES]
    names += [f"ray_{side}{k * params.ray_cell:g}m_{c}" for k in params.ray_reaches for side in ("in", "out")
              for c in CLASS_NAMES]
    return tuple(names)


def _bev_means(xy: np.ndarray, proba: np.ndarray, params: ContextParams, out: np.ndarray, col: int) -> int:
    """Write into ``out[:, col:]`` the mean probability of each class over the voxels of BEV windows
    around each voxel; return the next free column."""
    from ._kernels import cell_means  # numba: compiled (and cached) on first use

    ij = np.floor((xy - xy.min(axis=0)) / params.bev_cell).astype(np.int64)
    shape = (int(ij[:, 0].max()) + 1, int(ij[:, 1].max()) + 1)
    flat = ij[:, 0] * shape[1] + ij[:, 1]
    size = shape[0] * shape[1]
    grids = np.empty((1 + proba.shape[1], size))  # voxel count, then each class's probability sum
    grids[0] = np.bincount(flat, minlength=size)
    for c in range(proba.shape[1]):
        grids[1 + c] = np.bincount(flat, weights=proba[:, c], minlength=size)
    grids = grids.reshape((-1,) + shape)
    filtered = np.empty_like(grids)
    for w in params.bev_windows:
        # uniform_filter gives window means of sums and counts; their ratio is the voxels' mean
        # (a 1-cell window is the grid itself), read at the voxels' cells only
        if int(w) == 1:
            filtered[:] = grids
        else:
            for g in range(len(grids)):
                ndimage.uniform_filter(grids[g], size=int(w), output=filtered[g], mode="constant")
        cell_means(filtered.reshape(len(grids), -1), flat, out, col)
        col += proba.shape[1]
    return col


def _ray_means(xy: np.ndarray, proba: np.ndarray, params: ContextParams, out: np.ndarray, col: int) -> int:
    """Write into ``out[:, col:]`` the mean probability of each class nearer to and farther from the
    sensor in each voxel's azimuth (over 3 azimuth bins), within each reach; return the next free column."""
    from ._kernels import window_means  # numba: compiled (and cached) on first use

    rng = np.hypot(xy[:, 0], xy[:, 1])
    az = ((np.arctan2(xy[:, 1], xy[:, 0]) + np.pi) / (2 * np.pi) * params.ray_bins).astype(np.int64) % params.ray_bins
    rb = np.minimum((rng / params.ray_cell).astype(np.int64), int(1e6))
    n_r = int(rb.max()) + 2
    flat = az * n_r + rb
    size = params.ray_bins * n_r
    stack = np.empty((1 + proba.shape[1], size))  # (1 + classes, azimuth, range)
    stack[0] = np.bincount(flat, minlength=size)
    for c in range(proba.shape[1]):
        stack[1 + c] = np.bincount(flat, weights=proba[:, c], minlength=size)
    stack = ndimage.uniform_filter1d(stack.reshape(-1, params.ray_bins, n_r), size=3, axis=1, mode="wrap") * 3
    # cumulative sums along range (a leading zero) give every window's sum in O(1)
    cum = np.concatenate([np.zeros(stack.shape[:2] + (1,)), np.cumsum(stack, axis=2)], axis=2)
    cum = np.ascontiguousarray(cum.reshape(len(cum), -1).T)  # a cell's count and sums side by side: one read
    row = az * (n_r + 1)
    for k in params.ray_reaches:
        k = int(k)
        lo_in, hi_in = np.maximum(rb - k, 0), rb            # bins [rb - k, rb)
        lo_out, hi_out = rb + 1, np.minimum(rb + 1 + k, n_r)  # bins (rb, rb + k]
        for lo, hi in ((lo_in, hi_in), (lo_out, hi_out)):
            window_means(cum, row + lo, row + hi, out, col)
            col += proba.shape[1]
    return col


def context_features(xyz: np.ndarray, proba: np.ndarray, params: ContextParams = ContextParams()) -> np.ndarray:
    """(m, len(context_names)) context features of voxel centroids ``xyz`` (sensor at the origin)
    from their first-stage class probabilities ``proba`` (m, N_CLASSES)."""
    out = np.empty((len(xyz), len(context_names(params))), dtype=np.float32)
    _write_context(xyz, proba, params, out)
    return out


def _write_context(xyz, proba, params: ContextParams, out: np.ndarray) -> None:
    """Fill ``out`` (m, len(context_names)), any float dtype, with the context features (each value
    computed in float64 and rounded once into ``out``)."""
    proba = np.asarray(proba, dtype=np.float64)
    if proba.shape != (len(xyz), N_CLASSES):
        raise ValueError(f"proba has shape {proba.shape}, expected ({len(xyz)}, {N_CLASSES})")
    xy = np.asarray(xyz, dtype=np.float64)[:, :2]
    out[:, :N_CLASSES] = proba
    col = _bev_means(xy, proba, params, out, N_CLASSES)
    _ray_means(xy, proba, params, out, col)


def stage_two_inputs(X: np.ndarray, xyz: np.ndarray, proba: np.ndarray, params: ContextParams = ContextParams()) -> np.ndarray:
    """The second stage's rows: the voxel features ``X`` followed by their context features.

    Parameters
    ----------
    X : (m, F) array
        First-stage voxel features.
    xyz : (m, 3) array
        Voxel centroids, sensor at the origin.
    proba : (m, N_CLASSES) array
        First-stage class probabilities of those voxels.
    params : ContextParams
        Context feature parameters.

    Returns
    -------
    (m, F + len(context_names)) float32 array
    """
    X = np.asarray(X)
    out = np.empty((len(X), X.shape[1] + len(context_names(params))), dtype=np.float32)
    out[:, :X.shape[1]] = X
    _write_context(xyz, proba, params, out[:, X.shape[1]:])
    return out
