"""Class codes: ASPRS LAS 1.4 where one fits, curbside's own from 64 up.

These codes are part of the public interface (QGIS styles and user scripts depend on
them): never renumber. Colours are RGB 0-255, used by plots and the LAS lookup.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PointClass:
    code: int
    name: str
    color: tuple[int, int, int]
    description: str


_CLASSES = [
    PointClass(0, "created", (200, 200, 200), "created, never classified"),
    PointClass(1, "unclassified", (170, 170, 170), "unclassified"),
    PointClass(2, "ground", (150, 110, 60), "ground other than road and sidewalk"),
    PointClass(3, "low_vegetation", (140, 220, 120), "low vegetation"),
    PointClass(4, "bush", (60, 170, 60), "medium vegetation: bush"),
    PointClass(5, "tree", (20, 110, 30), "high vegetation: tree"),
    PointClass(6, "building", (220, 80, 60), "building"),
    PointClass(7, "low_noise", (255, 0, 255), "low noise"),
    PointClass(9, "water", (60, 120, 230), "water"),
    PointClass(11, "road", (70, 70, 80), "road surface"),
    PointClass(17, "bridge_deck", (150, 150, 100), "bridge deck"),
    PointClass(18, "high_noise", (255, 0, 200), "high noise"),
    PointClass(64, "sidewalk", (200, 180, 150), "sidewalk"),
    PointClass(65, "curb", (250, 210, 0), "curb"),
    PointClass(66, "road_marking", (255, 255, 255), "road marking"),
    PointClass(67, "pole", (30, 144, 255), "pole (lamp, sign, post)"),
    PointClass(68, "pedestrian", (255, 60, 160), "pedestrian"),
    PointClass(69, "vehicle", (0, 220, 220), "vehicle"),
    PointClass(70, "wall", (160, 60, 200), "wall / fence"),
    PointClass(71, "cone", (255, 130, 0), "traffic cone"),
]

BY_CODE: dict[int, PointClass] = {c.code: c for c in _CLASSES}
BY_NAME: dict[str, PointClass] = {c.name: c for c in _CLASSES}

UNCLASSIFIED = 1
GROUND = 2
BUSH = 4
TREE = 5
BUILDING = 6
LOW_NOISE = 7
ROAD = 11
HIGH_NOISE = 18
SIDEWALK = 64
CURB = 65
ROAD_MARKING = 66
POLE = 67
PEDESTRIAN = 68
VEHICLE = 69
WALL = 70
CONE = 71

# Class families: the one place each is stated; import them, never repeat the codes.
# The ground surface in all its kinds (what a ground filter's "ground" means to every stage).
GROUND_FAMILY = (GROUND, ROAD, SIDEWALK, CURB, ROAD_MARKING)
# The kinds of ground the road split itself writes (road markings come from the markings stage).
SPLIT_GROUND_FAMILY = (GROUND, ROAD, SIDEWALK, CURB)
# Noise, dropped before any geometry is fitted.
NOISE_FAMILY = (LOW_NOISE, HIGH_NOISE)

# Codes curbside writes into the LAS 1.4 classification lookup (user-defined range).
CURBSIDE_CODES = tuple(c.code for c in _CLASSES if c.code >= 64)


def name_of(code: int) -> str:
    """curbside's own short name of a code it assigns ("bush", "curb"), for its stages and models.

    To name the classes of a file (``info``, reports, legends) use :func:`class_name`, which
    follows the ASPRS table and the file's own classification lookup.
    """
    c = BY_CODE.get(int(code))
    return c.name if c else f"class_{int(code)}"


# ASPRS LAS 1.4 R15 standard point classes (table 17, point formats 6-10), 0-63.
ASPRS_NAMES: dict[int, str] = {
    0: "created, never classified", 1: "unclassified", 2: "ground", 3: "low vegetation",
    4: "medium vegetation", 5: "high vegetation", 6: "building", 7: "low point (noise)",
    9: "water", 10: "rail", 11: "road surface", 13: "wire guard (shield)",
    14: "wire conductor (phase)", 15: "transmission tower", 16: "wire-structure connector",
    17: "bridge deck", 18: "high noise", 19: "overhead structure", 20: "ignored ground",
    21: "snow", 22: "temporal exclusion",
}
# Point formats 0-5 (LAS 1.1-1.3, table 9 of 1.4): 8 and 12 meant these there. Their other codes
# take the 1.4 names, as producers of LAS 1.2 files (wire, tower, bridge classes) use them.
_LEGACY_NAMES: dict[int, str] = {8: "model key-point", 12: "overlap"}


def class_name(code: int, lookup=None, *, curbside: bool = False, point_format: int | None = None) -> str:
    """The name of class ``code`` in a file, as a GIS user should read it.

    Parameters
    ----------
    code : int
        The class code (0-255).
    lookup : dict[int, str] or laspy ClassificationLookupVlr, optional
        The file's LAS classification lookup (``cloud.meta["las_class_lookup"]``, or the VLR).
        It names user-definable classes (64-255) in the producer's own words.
    curbside : bool
        The file says curbside wrote its classes (curbside's provenance VLR, or a cloud a
        curbside stage classified): codes 64+ the lookup does not name get curbside's names.
    point_format : int, optional
        The LAS point format; 0-5 name 8 and 12 as their table did (model key-point, overlap).

    Returns
    -------
    str
        The ASPRS name for 0-63 ("medium vegetation", "wire conductor (phase)", "reserved 23");
        for 64-255 the lookup's name, else curbside's name when ``curbside``, else "user class 65".
    """
    code = int(code)
    legacy = point_format is not None and int(point_format) < 6
    if legacy and code in _LEGACY_NAMES:
        return _LEGACY_NAMES[code]
    if code < 64:
        return ASPRS_NAMES.get(code, f"reserved {code}")
    named = _lookup_dict(lookup).get(code)
    if named:
        return named
    if curbside and code in BY_CODE:
        return BY_CODE[code].name.replace("_", " ")
    return f"user class {code}"


def class_names(codes, lookup=None, *, curbside: bool = False, point_format: int | None = None) -> dict[int, str]:
    """``{code: class_name(code, ...)}`` for every distinct code in ``codes``.

    Parameters
    ----------
    codes : iterable of int
        Class codes, repeated or not (a classification column).
    lookup : optional
        A LAS classification lookup, as :func:`class_name` takes it.
    curbside : bool
        Name codes 64+ the lookup does not name with curbside's names.
    point_format : int, optional
        The LAS point format (0-5 use the legacy names of 8 and 12).

    Returns
    -------
    dict of int to str
        One entry per distinct code, in increasing code order.
    """
    return {int(c): class_name(c, lookup, curbside=curbside, point_format=point_format) for c in sorted({int(c) for c in codes})}


def file_class_names(codes, meta: dict) -> dict[int, str]:
    """Names for the classes of a read cloud, from its ``meta`` (what ``curbside.read`` filled).

    Uses the file's classification lookup, its point format, and whether curbside assigned its classes
    (its provenance VLR, ``meta["curbside_provenance"]["classes_by"] == "curbside"``, or a cloud's
    ``meta["classes_by"] == "curbside"``; a file curbside only converted keeps its producer's meaning).
    """
    recorded = meta.get("curbside_provenance") or {}
    by_curbside = recorded.get("classes_by") == "curbside" or meta.get("classes_by") == "curbside"
    return class_names(codes, meta.get("las_class_lookup"), curbside=by_curbside,
                       point_format=meta.get("las_point_format"))


def _lookup_dict(lookup) -> dict[int, str]:
    if lookup is None:
        return {}
    items = getattr(lookup, "lookups", lookup)  # a laspy ClassificationLookupVlr or a plain dict
    return {int(k): str(v).strip() for k, v in dict(items).items() if str(v).strip()}


def code_of(name: str) -> int:
    """The code of the class called ``name`` (a ParameterError naming the known ones otherwise)."""
    try:
        return BY_NAME[name].code
    except KeyError:
        from .errors import ParameterError

        raise ParameterError(f"unknown class name {name!r}; known: {', '.join(BY_NAME)}") from None


def color_of(code: int) -> tuple[int, int, int]:
    """The display colour (r, g, b) of class ``code``; grey for a code curbside does not know."""
    c = BY_CODE.get(int(code))
    return c.color if c else (128, 128, 128)


def color_table(codes) -> "numpy.ndarray":  # noqa: F821
    """(N,3) float colours in 0-1 for an array of codes (for matplotlib)."""
    import numpy as np

    codes = np.asarray(codes, dtype=np.int64)
    lut = np.full((256, 3), 128, dtype=np.float64)
    for c in _CLASSES:
        lut[c.code] = c.color
    return lut[np.clip(codes, 0, 255)] / 255.0
