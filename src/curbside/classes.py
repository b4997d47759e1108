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
    c = BY_CODE.get(int(code))
    return c.name if c else f"class_{int(code)}"


def code_of(name: str) -> int:
    try:
        return BY_NAME[name].code
    except KeyError:
        from .errors import ParameterError

        raise ParameterError(f"unknown class name {name!r}; known: {', '.join(BY_NAME)}") from None


def color_of(code: int) -> tuple[int, int, int]:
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
