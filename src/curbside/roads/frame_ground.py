"""The ground mask a road split reads: a ground filter by name, as a small picklable callable.

A ride hands each frame with its ground filter to a worker process (:mod:`curbside.roads.pool`),
so the filters are plain objects that carry their parameters, not closures: no cache of filters
per process is needed, and each job says which filter it runs.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .. import classes
from ..cloud import Cloud
from ..errors import DataError, ParameterError
from ..ground import METHODS, CSFParams, classify_ground

#: The corridor of a frame the road split reads (sensor frame, m); beyond it a coarse cloth will do.
CORRIDOR = (25.0, 20.0)


@dataclass(frozen=True)
class ColumnGround:
    """Ground from an existing classification: the ground family (:data:`curbside.classes.GROUND_FAMILY`)."""

    def __call__(self, cloud: Cloud) -> np.ndarray:
        cls = cloud.get("classification")
        if cls is None:
            raise DataError("--ground column needs a classification column; the cloud has none")
        return np.isin(cls, classes.GROUND_FAMILY)


@dataclass(frozen=True)
class MethodGround:
    """A :mod:`curbside.ground` method on the whole frame, with ``params`` (its defaults when None)."""

    method: str
    params: object = None

    def __call__(self, cloud: Cloud) -> np.ndarray:
        return np.asarray(classify_ground(cloud, method=self.method, params=self.params).mask, bool)


@dataclass(frozen=True)
class CorridorGround:
    """CSF (``params``, the defaults when None) on the frame's road corridor |x| <= 25 m, |y| <= 20 m,
    and a coarse cloth (4 m, threshold 0.3 m) on the points outside it, so every point keeps a class.

    The cloth's cost grows with the area it covers: a VLP-16 frame spans some 200 m, the split reads
    the corridor only; this is 9x faster than CSF on the whole frame with the same ground inside
    (benchmarks/roads_bench.py).
    """

    params: object = None
    coarse: object = None
    corridor: tuple[float, float] = CORRIDOR

    def __call__(self, cloud: Cloud) -> np.ndarray:
        params = CSFParams() if self.params is None else self.params
        coarse = CSFParams(cloth_resolution=4.0, class_threshold=0.3) if self.coarse is None else self.coarse
        xyz = cloud.xyz
        inside = (np.abs(xyz[:, 0]) <= self.corridor[0]) & (np.abs(xyz[:, 1]) <= self.corridor[1])
        if inside.sum() < 0.2 * len(xyz):
            inside[:] = True  # not a sensor-centred frame (a georeferenced tile): the full cloth
        mask = np.zeros(len(xyz), bool)
        for sel, prm in ((inside, params), (~inside, coarse)):
            if sel.sum() >= 10:
                mask[sel] = classify_ground(xyz[sel], "csf", prm, require_ground=False).mask
        if not mask.any():
            raise DataError("the ground filter found no ground in this frame: it is not a street scene with terrain")
        return mask


def ground_function(method: str = "csf", params=None) -> Callable[[Cloud], np.ndarray]:
    """A picklable function cloud -> boolean ground mask: 'csf', 'smrf' (curbside.ground) or 'column'
    (an existing classification: the ground family is ground). 'csf' without ``params``: CSF on the
    road corridor only (:class:`CorridorGround`), a coarse cloth outside.

    Parameters
    ----------
    method : str, optional
        ``"csf"``, ``"smrf"`` or ``"column"``.
    params : optional
        The ground method's parameters; None: its defaults (``"csf"``: the corridor CSF).

    Returns
    -------
    callable
        Cloud -> (N,) bool array.
    """
    if method == "column":
        return ColumnGround()
    if method not in METHODS:
        raise ParameterError(f"unknown ground method {method!r}; use {', '.join(METHODS)} or column")
    if method == "csf" and params is None:
        return CorridorGround()
    return MethodGround(method, params)


def corridor_ground(params=None, coarse=None, corridor: tuple[float, float] = CORRIDOR) -> CorridorGround:
    """:class:`CorridorGround` with these CSF parameters (fine inside the corridor, coarse outside).

    Parameters
    ----------
    params : CSFParams, optional
        The fine cloth inside the corridor (None: its defaults).
    coarse : CSFParams, optional
        The cloth outside (None: the default coarse one).
    corridor : tuple of 2 floats, optional
        The corridor's extent, m.

    Returns
    -------
    CorridorGround
    """
    return CorridorGround(params, coarse, corridor)
