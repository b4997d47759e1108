"""The learned classifier's nine classes, and how training labels and curbside codes map onto them.

One model serves the road split (road / sidewalk) and the object inventory (pole, wall, trunk,
vehicle). Its classes are indices 0..8 (:data:`CLASS_NAMES`); :func:`to_curbside_codes` turns them
into curbside class codes (``curbside.classes``). Truth comes from SemanticKITTI ``.label`` ids
(:func:`from_semantickitti`) or from curbside codes (simulator labels, LAS classifications:
:func:`from_curbside_codes`).
"""
from __future__ import annotations

import numpy as np

from .. import classes as C

ROAD, SIDEWALK, OTHER_GROUND, WALL, POLE, TRUNK, VEGETATION, VEHICLE, OTHER = range(9)
CLASS_NAMES = ("road", "sidewalk", "other_ground", "wall", "pole", "trunk", "vegetation", "vehicle", "other")
N_CLASSES = len(CLASS_NAMES)
IGNORE = 255  # unlabelled / outlier points: not trained on, not scored

# SemanticKITTI ids (low 16 bits) -> class index. Lane markings are road and parking is other
# ground, as curbside.evaluation.roads.TRUTH_SETS["semantickitti"] scores road and sidewalk; the
# vehicle, wall and pole groups are those of curbside.objects.dataset.SEMANTICKITTI_MAP.
_KITTI = {
    40: ROAD, 60: ROAD, 48: SIDEWALK, 44: OTHER_GROUND, 49: OTHER_GROUND, 72: OTHER_GROUND,
    50: WALL, 51: WALL, 52: OTHER, 80: POLE, 81: POLE, 71: TRUNK, 70: VEGETATION,
    10: VEHICLE, 13: VEHICLE, 18: VEHICLE, 20: VEHICLE,
    252: VEHICLE, 256: VEHICLE, 257: VEHICLE, 258: VEHICLE, 259: VEHICLE,
    0: IGNORE, 1: IGNORE,  # unlabeled, outlier
}

# curbside codes -> class index. Curb faces count as sidewalk (SemanticKITTI labels the kerb as
# part of the sidewalk). Trees (code 5) are split into trunk and crown by height in
# :func:`from_curbside_codes`.
_CURBSIDE = {
    C.ROAD: ROAD, C.ROAD_MARKING: ROAD, C.SIDEWALK: SIDEWALK, C.CURB: SIDEWALK,
    C.GROUND: OTHER_GROUND, 3: OTHER_GROUND, C.BUILDING: WALL, C.WALL: WALL, C.POLE: POLE,
    C.BUSH: VEGETATION, C.VEHICLE: VEHICLE, 0: IGNORE, C.LOW_NOISE: IGNORE, C.HIGH_NOISE: IGNORE,
}
# The simulator's crowns start at least 2.8 m above the ground (simulate/scene.py); below this
# height a tree point is its trunk.
TRUNK_MAX_HEIGHT = 2.5

# class index -> curbside code written by classify(); vegetation is tree above 2 m, else bush
# (the rule of curbside.objects.dataset.semantickitti_to_curbside).
_TO_CODE = np.array([C.ROAD, C.SIDEWALK, C.GROUND, C.WALL, C.POLE, C.TREE, C.BUSH, C.VEHICLE, C.UNCLASSIFIED],
                    dtype=np.uint8)
TREE_MIN_HEIGHT = 2.0


def _lookup(values: np.ndarray, table: dict, default: int) -> np.ndarray:
    values = np.asarray(values, dtype=np.int64)
    lut = np.full(max(int(values.max(initial=0)) + 1, max(table) + 1), default, dtype=np.uint8)
    for k, v in table.items():
        lut[k] = v
    return lut[values]


def from_semantickitti(semantic) -> np.ndarray:
    """Class indices of SemanticKITTI labels (uint32 or low 16 bits); unlabelled points get IGNORE.

    Parameters
    ----------
    semantic : array of int
        SemanticKITTI labels.

    Returns
    -------
    array of uint8
        Class indices (``CLASS_NAMES`` order), or IGNORE.
    """
    return _lookup(np.asarray(semantic, dtype=np.int64) & 0xFFFF, _KITTI, OTHER)


def from_curbside_codes(codes, height_above_ground) -> np.ndarray:
    """Class indices of curbside codes; tree points below TRUNK_MAX_HEIGHT above ground are trunk.

    Parameters
    ----------
    codes : array of int
        Curbside class codes (``curbside.classes``).
    height_above_ground : array of float
        Each point's height above the local ground, m.

    Returns
    -------
    array of uint8
        Class indices (``CLASS_NAMES`` order), or IGNORE.
    """
    out = _lookup(codes, _CURBSIDE, OTHER)
    tree = np.asarray(codes) == C.TREE
    out[tree] = np.where(np.asarray(height_above_ground)[tree] < TRUNK_MAX_HEIGHT, TRUNK, VEGETATION)
    return out


def to_curbside_codes(labels, height_above_ground) -> np.ndarray:
    """Curbside codes of class indices: vegetation is tree above TREE_MIN_HEIGHT, else bush.

    Parameters
    ----------
    labels : array of int
        Class indices (``CLASS_NAMES`` order).
    height_above_ground : array of float
        Each point's height above the local ground, m.

    Returns
    -------
    array of uint8
        Curbside class codes.
    """
    codes = _TO_CODE[np.asarray(labels, dtype=np.int64)]
    veg = np.asarray(labels) == VEGETATION
    codes[veg] = np.where(np.asarray(height_above_ground)[veg] > TREE_MIN_HEIGHT, C.TREE, C.BUSH)
    return codes
