"""Ground filters: which points are the terrain, and the terrain surface itself.

    >>> result = classify_ground(cloud, "csf", CSFParams(cloth_resolution=0.5))
    >>> result.mask, result.surface.write("dtm.asc")
    >>> labelled = apply_ground(cloud, result)      # class 2 on ground, same points, same order

Methods (each a module; its frozen parameter dataclass, defaults from its paper, lives in the light
:mod:`curbside.ground.params`, and the filters load on first use, so importing the parameters
does not import numba):

* ``csf``: Cloth Simulation Filter (Zhang et al. 2016), numba, returns the cloth as a DTM;
* ``histogram``: elevation-histogram peak + height threshold (seed 001);
* ``plane``: RANSAC local planes per cell (seed 002), seeded;
* ``smrf``: Simple Morphological Filter (Pingel et al. 2013), the strongest on airborne tiles.
"""
from __future__ import annotations

import time

import numpy as np

from ..classes import GROUND, UNCLASSIFIED
from ..errors import DataError, ParameterError
from .base import DTMGrid, GroundResult
from .params import (AIRBORNE_PARAMS, PARAM_CLASSES, PRESETS, STREET_FRAME_PARAMS, CSFParams, HistogramParams,
                     PlaneParams, SMRFParams)

# PEP 562: the filters (numba kernels) are imported on first use of one of their names, so
# ``import curbside.ground.params`` (the CLI's start-up) does not load numba.
#: filter function name -> the module that defines it
_FILTERS = {"cloth_simulation_filter": "csf", "histogram_threshold": "histogram", "local_plane": "plane",
            "simple_morphological_filter": "smrf"}
#: method name -> filter function name
_METHOD_FILTERS = {"csf": "cloth_simulation_filter", "histogram": "histogram_threshold", "plane": "local_plane",
                   "smrf": "simple_morphological_filter"}
_methods: dict | None = None


def _load_methods() -> dict:
    """METHODS, built on first use: method name -> (parameter class, filter function)."""
    global _methods
    if _methods is None:
        _methods = {name: (PARAM_CLASSES[name], __getattr__(function)) for name, function in _METHOD_FILTERS.items()}
    return _methods


def __getattr__(name: str):
    if name == "METHODS":  # method name -> (parameter class, filter function)
        return _load_methods()
    if name in _FILTERS:
        import importlib

        return getattr(importlib.import_module(f".{_FILTERS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def choose_method(kind) -> tuple[str, object, str]:
    """The method and parameters ``--method auto`` runs on data of this
    :class:`curbside.datakind.DataKind`, and a sentence saying why.

    * an airborne tile: SMRF with the airborne settings (on the five ISPRS samples SMRF beats CSF at
      its best single setting): the slope is a factor of the tile's measured terrain steepness, with
      the plane refinement and the terrain-segment test.  ISPRS, every tuned setting chosen
      leave-one-out: 3.08 % mean total error (2.94 % with them set on all five;
      benchmarks/ground_loo.py --steepness; 3.96 % for an absolute slope with the test, 3.71 % for
      the slope alone).  The AHN tile in ../shared/data/ahn, nothing tuned on it: 0.72 % (0.81 % with
      the previous airborne SMRF, slope 0.125 and no segment test; 0.88 % with session 17's absolute
      slope 0.05 and the segment test);
    * a frame from a sensor at the origin: the street-frame CSF (the bicycle paper's filter, a 2 m
      cloth chosen on simulated VLP-16 frames; on one real HDL-64 scan of each of the 5 SemanticKITTI
      sequences 7.9 % mean total error, against 13.5 % for the paper's CSF and 15.4 % for SMRF);
    * a scan from the ground in world coordinates, or too little data to tell: CSF with the
      paper's defaults (a 1 m cloth follows a street's kerbs and ramps without a sensor model).

    A tiled run (``curbside ground --tile``) runs the same settings, with the slope and the segment
    test's point spacing measured once on the mosaic (one file whole, or a sample of its files pooled): the segments stay in 256 m blocks (tiles
    are whole blocks) and their ground is searched within 16 m, so one file tiled gets the untiled
    labels.

    Parameters
    ----------
    kind : DataKind
        What the data is, from :func:`curbside.datakind.describe` (or ``resolve``).

    Returns
    -------
    method : str
        The ground method's name.
    params : dataclass
        Its parameters.
    why : str
        The sentence the log and the summary show.
    """
    from ..datakind import AIRBORNE_TILE, STREET_FRAME

    if kind.kind == AIRBORNE_TILE:
        return "smrf", AIRBORNE_PARAMS["smrf"], ("airborne tile -> SMRF with the airborne settings (chosen on the ISPRS "
                                                 "samples; slope from the measured terrain steepness, terrain-segment "
                                                 "test on)")
    if kind.kind == STREET_FRAME:
        return "csf", STREET_FRAME_PARAMS["csf"], "frame from a sensor at the origin -> the street-frame CSF (2 m cloth)"
    return "csf", CSFParams(), f"{kind.words} -> CSF with the paper's defaults"


def classify_ground(cloud, method: str = "csf", params=None, *, require_ground: bool = True) -> GroundResult:
    """Run one ground filter on a Cloud (or an (N, 3) array) and return its :class:`GroundResult`.

    ``params`` is the method's parameter dataclass (defaults when None).  With
    ``require_ground`` (the default) a result without a single ground point raises DataError:
    the input is then not a scene with terrain, or the parameters do not suit it.

    Parameters
    ----------
    cloud : Cloud or (N, 3) array
        The points.
    method : str
        Ground filter name (e.g. ``"csf"``, ``"smrf"``).
    params : optional
        That method's parameter dataclass; None takes its defaults.
    require_ground : bool
        Raise DataError when no point is ground.

    Returns
    -------
    GroundResult
        The ground mask, the method's surface where it makes one, and timings (``total`` included).

    Raises
    ------
    ParameterError
        For an unknown method or parameters of another method.
    DataError
        With ``require_ground``, when no ground was found.
    """
    methods = _load_methods()
    if method not in methods:
        raise ParameterError(f"unknown ground method {method!r}; choose one of {', '.join(methods)}")
    cls, run = methods[method]
    if params is None:
        params = cls()
    elif not isinstance(params, cls):
        raise ParameterError(f"method {method!r} takes {cls.__name__}, got {type(params).__name__}")
    t0 = time.perf_counter()
    result = run(cloud, params)
    result.timings["total"] = time.perf_counter() - t0
    if require_ground and result.n_ground == 0:
        raise DataError(f"{method}: no ground found among {len(result.mask)} points; the cloud has no terrain "
                        "the filter can see, or its parameters do not suit the data (see --help)")
    return result


def apply_ground(cloud, result: GroundResult):
    """A copy of ``cloud`` whose ground points have class 2; other points keep their class, except
    that points without a class (0) or wrongly marked ground (2) become unclassified (1).

    Parameters
    ----------
    cloud : Cloud
        The points the filter ran on.
    result : GroundResult
        Its result (one label per point of ``cloud``; DataError otherwise).

    Returns
    -------
    Cloud
        The copy, with ``classification`` set and the classes named as curbside names them.
    """
    if len(result.mask) != len(cloud):
        raise DataError(f"ground result has {len(result.mask)} labels for a cloud of {len(cloud)} points")
    out = cloud.copy()
    previous = cloud.get("classification")
    labels = np.zeros(len(cloud), dtype=np.uint8) if previous is None else previous.astype(np.uint8).copy()
    mask = np.asarray(result.mask, dtype=bool)
    labels[~mask & ((labels == 0) | (labels == GROUND))] = UNCLASSIFIED
    labels[mask] = GROUND
    out["classification"] = labels
    out.meta["classes_by"] = "curbside"  # the written file names the classes as curbside does
    return out


__all__ = [
    "classify_ground", "apply_ground", "choose_method", "GroundResult", "DTMGrid", "METHODS", "AIRBORNE_PARAMS", "STREET_FRAME_PARAMS", "PRESETS",
    "CSFParams", "cloth_simulation_filter", "HistogramParams", "histogram_threshold", "PlaneParams", "local_plane",
    "SMRFParams", "simple_morphological_filter",
]
