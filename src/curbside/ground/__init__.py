"""Ground filters: which points are the terrain, and the terrain surface itself.

    >>> result = classify_ground(cloud, "csf", CSFParams(cloth_resolution=0.5))
    >>> result.mask, result.surface.write("dtm.asc")
    >>> labelled = apply_ground(cloud, result)      # class 2 on ground, same points, same order

Methods (each a module with a frozen parameter dataclass; defaults from its paper):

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
from .csf import CSFParams, cloth_simulation_filter
from .histogram import HistogramParams, histogram_threshold
from .plane import PlaneParams, local_plane
from .smrf import SMRFParams, simple_morphological_filter


#: method name -> (parameter class, filter function)
METHODS = {
    "csf": (CSFParams, cloth_simulation_filter),
    "histogram": (HistogramParams, histogram_threshold),
    "plane": (PlaneParams, local_plane),
    "smrf": (SMRFParams, simple_morphological_filter),
}

#: One parameter set per method for airborne tiles, chosen on the five ISPRS reference samples in
#: ../shared/data/isprs (same set for every sample; tests/ground/test_isprs.py holds the errors).
#: SMRF's slope is the one setting tuned: benchmarks/ground_loo.py chooses it leave-one-out
#: (each sample scored with the slope best on the other four) and the value here is the one best
#: on all five; the plane refinement (12 neighbours) is on.
AIRBORNE_PARAMS = {
    "csf": CSFParams(slope_scalar=1.0),
    "smrf": SMRFParams(slope=0.125, refine_neighbours=12),
}
#: CSF for single VLP-16 street frames, chosen on simulated bicycle frames (curbside.simulate) and
#: synthetic street canyons: a 2 m cloth is enough for a road and 4-8x faster than 1 m.
STREET_FRAME_PARAMS = {
    "csf": CSFParams(cloth_resolution=2.0, class_threshold=0.3),
}
#: Named parameter sets (``curbside ground --preset NAME``).
PRESETS = {"airborne": AIRBORNE_PARAMS, "street-frame": STREET_FRAME_PARAMS}


def choose_method(kind) -> tuple[str, object, str]:
    """The method and parameters ``--method auto`` runs on data of this
    :class:`curbside.datakind.DataKind`, and a sentence saying why.

    * an airborne tile: SMRF with the airborne settings (on the five ISPRS samples SMRF beats CSF at
      its best single setting; with the plane refinement and the slope chosen leave-one-out 3.71 %
      mean total error, 3.53 % with the slope set on all five: benchmarks/ground_loo.py);
    * a frame from a sensor at the origin: the street-frame CSF (the bicycle paper's filter, a 2 m
      cloth chosen on simulated VLP-16 frames; on one real HDL-64 scan of each of the 5 SemanticKITTI
      sequences 7.9 % mean total error, against 13.5 % for the paper's CSF and 15.4 % for SMRF);
    * a scan from the ground in world coordinates, or too little data to tell: CSF with the
      paper's defaults (a 1 m cloth follows a street's kerbs and ramps without a sensor model).
    """
    from ..datakind import AIRBORNE_TILE, STREET_FRAME

    if kind.kind == AIRBORNE_TILE:
        return "smrf", AIRBORNE_PARAMS["smrf"], "airborne tile -> SMRF with the airborne settings (chosen on the ISPRS samples)"
    if kind.kind == STREET_FRAME:
        return "csf", STREET_FRAME_PARAMS["csf"], "frame from a sensor at the origin -> the street-frame CSF (2 m cloth)"
    return "csf", CSFParams(), f"{kind.words} -> CSF with the paper's defaults"


def classify_ground(cloud, method: str = "csf", params=None, *, require_ground: bool = True) -> GroundResult:
    """Run one ground filter on a Cloud (or an (N, 3) array) and return its :class:`GroundResult`.

    ``params`` is the method's parameter dataclass (defaults when None).  With
    ``require_ground`` (the default) a result without a single ground point raises DataError:
    the input is then not a scene with terrain, or the parameters do not suit it.
    """
    if method not in METHODS:
        raise ParameterError(f"unknown ground method {method!r}; choose one of {', '.join(METHODS)}")
    cls, run = METHODS[method]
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
    that points without a class (0) or wrongly marked ground (2) become unclassified (1)."""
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
