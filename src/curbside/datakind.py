"""What a point cloud is, with the evidence: an airborne tile, a frame from a sensor at the origin,
or a scan from the ground placed in world coordinates.

Stages need to know it: ``curbside ground`` picks its method from it, ``curbside objects`` and
``curbside roads`` refuse data they were not made for, and each says why in one line.

    >>> kind = describe(cloud)
    >>> kind.kind, kind.evidence
    ('street_frame', ('the points surround (0, 0): 36 of 36 10-degree sectors ...', ...))
    >>> require(cloud, expects="street_frame", command="roads", path="tile.laz")   # DataKindError

Kinds (``KINDS``):

* ``street_frame``: one rotation of a spinning scanner in its own coordinates (a KITTI velodyne
  ``.bin``, a VLP-16 frame): the sensor sits at (0, 0, 0), the points surround it, and their
  plan density falls off with range (a spinning sensor's rings spread as they go out);
* ``airborne_tile``: a tile seen from above (ALS: AHN, ISPRS, an aerial survey): no sensor at
  the origin, the footprint filled evenly, about as many points per square metre on a roof as on
  the ground, few points on walls;
* ``ground_scan``: a scan from the ground placed in world coordinates (a mobile-mapping ride, a
  phone walk, a frame moved by its pose): no sensor at the origin, and the points pile up on
  walls and near the path, so the plan density is very uneven;
* ``unknown``: too few points to tell.

The thresholds below were set on the clouds in ../shared/data (ISPRS, AHN, PDAL's airborne files,
SemanticKITTI and KITTI frames, VLP-16 captures) and on simulated VLP-16 frames, ALS tiles and
phone walks (``curbside simulate``), with a wide margin on each side (tests/test_datakind.py).
A user whose data is misread names its kind with ``--data-kind``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import CRSError, DataError

STREET_FRAME = "street_frame"
AIRBORNE_TILE = "airborne_tile"
GROUND_SCAN = "ground_scan"
UNKNOWN = "unknown"
KINDS = (STREET_FRAME, AIRBORNE_TILE, GROUND_SCAN, UNKNOWN)
#: what each kind is, in the words the messages use
KIND_WORDS = {
    STREET_FRAME: "a frame from a sensor at (0, 0, 0)",
    AIRBORNE_TILE: "an airborne tile (seen from above, no sensor at the origin)",
    GROUND_SCAN: "a scan from the ground in world coordinates (no sensor at the origin)",
    UNKNOWN: "a cloud too small to tell what it is",
}

MIN_POINTS = 200
SAMPLE = 200_000  # points looked at; the measures are fractions and ratios, a sample is enough
SECTORS = 36
# street frame: a quarter of the sectors around (0, 0) hold points (KITTI, VLP-16 and simulated
# frames: all 36; the 41 packets of vlp16_decimated.pcap: 12; a frame cropped to a camera's 90
# degrees: 9) ...
MIN_SECTOR_FRACTION = 0.25
# ... (0, 0) lies within the footprint or this close to it (a partial sweep's points start metres
# out: the 41 packets of vlp16_decimated.pcap lie 1.6 m from it) ...
MAX_ORIGIN_GAP = 5.0
# ... and the density within 10 m of the origin is this many times the density at 20-40 m
# (KITTI and VLP-16 frames: 20-400; an airborne tile whose corner is at the origin: about 1)
MIN_FALLOFF = 5.0
# airborne: counts per occupied plan cell vary little (coefficient of variation: ISPRS, AHN and
# PDAL tiles 0.25-1.0; KITTI frames moved into world coordinates 2.0-3.3) ...
MAX_AIRBORNE_CV = 1.5
MIN_AIRBORNE_OCCUPANCY = 0.3  # ... the footprint is mostly filled (0.45-1.0; street frames 0.08-0.23) ...
# ... few planar patches are vertical (walls: 0-4.2 % of planar patches on the tiles; 6-98 % in
# street frames) ...
MAX_AIRBORNE_WALLS = 0.15
# ... and the density is that of a survey from the air (ISPRS 0.2-1, AHN 16 points/m2; a phone walk
# 12,000): a scanner this dense is on the ground, metres from what it sees
MAX_AIRBORNE_DENSITY = 1000.0


class DataKindError(DataError):
    """The data is not what a command expects (an airborne tile given to a street-frame method ...)."""


@dataclass(frozen=True)
class DataKind:
    """What a cloud is (``kind``, one of ``KINDS``), the sentences that say why, and the measures."""

    kind: str
    evidence: tuple[str, ...]
    measures: dict = field(default_factory=dict)

    @property
    def words(self) -> str:
        """The kind in words, e.g. "an airborne tile (seen from above, no sensor at the origin)"."""
        return KIND_WORDS[self.kind]

    def summary(self) -> str:
        """One line: the kind and its evidence."""
        return f"{self.words}: " + "; ".join(self.evidence)


def describe(cloud, *, seed: int = 0) -> DataKind:
    """Measure what ``cloud`` (a Cloud or an (N, 3) array) is; see the module docstring.

    Every k-th point is measured, at most ``SAMPLE``; ``seed`` draws the patches whose normals
    are looked at."""
    xyz = np.asarray(getattr(cloud, "xyz", cloud), dtype=np.float64)
    if not np.isfinite(xyz.sum()):
        xyz = xyz[np.isfinite(xyz).all(axis=1)]
    if len(xyz) < MIN_POINTS:
        return DataKind(UNKNOWN, (f"{len(xyz)} points, fewer than {MIN_POINTS}",), {"points": len(xyz)})
    if len(xyz) > SAMPLE:
        xyz = xyz[:: int(np.ceil(len(xyz) / SAMPLE))]  # a stride: files in scan order are sampled evenly
    m = _origin_measures(xyz)
    m.update(_plan_measures(xyz, n_total=len(getattr(cloud, "xyz", cloud))))
    if not _sensor_at_origin(m):
        m["wall_fraction"] = _wall_fraction(xyz, seed)
    return _decide(m)


def _origin_measures(xyz: np.ndarray) -> dict:
    """Is there a spinning sensor at (0, 0, 0)? Sectors around it and the density fall-off."""
    r = np.hypot(xyz[:, 0], xyz[:, 1])
    lo, hi = xyz[:, :2].min(axis=0), xyz[:, :2].max(axis=0)
    # distance from (0, 0) to the footprint's bounding box (0 inside it)
    outside = np.maximum(np.maximum(lo, 0.0), np.maximum(-hi, 0.0))
    near = r < 50.0
    sectors = 0
    if near.any():
        az = np.arctan2(xyz[near, 1], xyz[near, 0])
        sectors = int(np.count_nonzero(np.bincount(((az + np.pi) / (2 * np.pi) * SECTORS).astype(int) % SECTORS,
                                                   minlength=SECTORS)))
    inner = np.count_nonzero(r < 10.0) / (np.pi * 10.0 ** 2)
    outer = np.count_nonzero((r >= 20.0) & (r < 40.0)) / (np.pi * (40.0 ** 2 - 20.0 ** 2))
    falloff = inner / outer if outer > 0 else (np.inf if inner > 0 else 0.0)
    return {"origin_to_footprint_m": float(np.hypot(*outside)), "sectors": sectors,
            "density_falloff": float(falloff), "median_range_m": float(np.median(r))}


def _plan_measures(xyz: np.ndarray, n_total: int) -> dict:
    """How evenly the footprint is filled: occupied cells and the spread of their counts."""
    lo, hi = xyz[:, :2].min(axis=0), xyz[:, :2].max(axis=0)
    extent = np.maximum(hi - lo, 1e-6)
    # a cell holding about 4 points on average over the box, at least 0.5 m
    cell = max(0.5, float(np.sqrt(extent[0] * extent[1] * 4.0 / len(xyz))))
    n = np.maximum((extent / cell).astype(int) + 1, 1)
    ix = np.minimum(((xyz[:, :2] - lo) / cell).astype(int), n - 1)
    counts = np.bincount(ix[:, 1] * n[0] + ix[:, 0], minlength=int(n[0] * n[1]))
    occupied = counts[counts > 0]
    return {"extent_m": [float(extent[0]), float(extent[1])], "cell_m": cell,
            "occupancy": float(len(occupied) / counts.size),
            "count_cv": float(occupied.std() / occupied.mean()),
            "density_per_m2": float(n_total / (len(occupied) * cell * cell))}


def _wall_fraction(xyz: np.ndarray, seed: int, queries: int = 2000, k: int = 12) -> float:
    """Of the planar patches (k nearest neighbours of random points), the fraction that stand
    vertical (normal within 17 degrees of horizontal): walls, which a sensor above hardly sees."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    base = xyz if len(xyz) <= 50_000 else xyz[rng.choice(len(xyz), 50_000, replace=False)]
    k = min(k, len(base))
    q = base[rng.choice(len(base), min(queries, len(base)), replace=False)]
    _, idx = cKDTree(base).query(q, k=k)
    nb = base[idx] - base[idx].mean(axis=1, keepdims=True)
    w, v = np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb) / k)
    w = np.sqrt(np.maximum(w, 0.0))
    planar = (w[:, 1] - w[:, 0]) > 0.5 * (w[:, 2] + 1e-12)
    vertical = np.abs(v[:, 2, 0]) < 0.3
    return float(np.count_nonzero(planar & vertical) / max(np.count_nonzero(planar), 1))


def _sensor_at_origin(m: dict) -> bool:
    return (m["origin_to_footprint_m"] <= MAX_ORIGIN_GAP and m["sectors"] / SECTORS >= MIN_SECTOR_FRACTION
            and m["density_falloff"] >= MIN_FALLOFF)


def _decide(m: dict) -> DataKind:
    sensor = _sensor_at_origin(m)
    where = (f"(0, 0) lies {m['origin_to_footprint_m']:.0f} m from the footprint" if m["origin_to_footprint_m"] > 0
             else f"points in {m['sectors']} of {SECTORS} 10-degree sectors around (0, 0)")
    falloff = (f"density within 10 m of (0, 0) {m['density_falloff']:.1f}x that at 20-40 m" if np.isfinite(m["density_falloff"])
               else "points within 10 m of (0, 0) and none at 20-40 m")
    if sensor:
        return DataKind(STREET_FRAME, (f"the points surround (0, 0) ({m['sectors']} of {SECTORS} 10-degree sectors)",
                                       falloff + " (a spinning sensor's rings spread with range)"), m)
    evenness = (f"{100 * m['occupancy']:.0f} % of {m['cell_m']:.1f} m plan cells hold points, "
                f"their counts vary by {m['count_cv']:.2f} (std / mean)")
    walls = f"{100 * m['wall_fraction']:.0f} % of planar patches are walls"
    density = f"{m['density_per_m2']:,.1f} points/m2"
    no_sensor = f"no sensor at (0, 0, 0): {where}" + ("" if m["origin_to_footprint_m"] > 0 else f", {falloff}")
    if (m["count_cv"] <= MAX_AIRBORNE_CV and m["occupancy"] >= MIN_AIRBORNE_OCCUPANCY
            and m["wall_fraction"] <= MAX_AIRBORNE_WALLS and m["density_per_m2"] <= MAX_AIRBORNE_DENSITY):
        return DataKind(AIRBORNE_TILE, (no_sensor, f"seen from above: {evenness}, {walls}, {density}"), m)
    return DataKind(GROUND_SCAN, (no_sensor, f"seen from the ground: {evenness}, {walls}, {density}"), m)


def resolve(cloud, given: str | None = None) -> DataKind:
    """``describe(cloud)``, or the kind the user named (``--data-kind``), said to be given."""
    if given in (None, "auto"):
        return describe(cloud)
    if given not in KINDS:
        from .errors import ParameterError

        raise ParameterError(f"--data-kind {given!r}: choose auto or one of {', '.join(KINDS)}")
    return DataKind(given, ("named with --data-kind",), {})


def require(cloud, expects: str | tuple[str, ...], command: str, path=None, given: str | None = None,
            option: str | None = "--data-kind") -> DataKind:
    """Raise :class:`DataKindError` unless ``cloud`` is of a kind in ``expects``.

    The one-line message says what the data is (with the evidence), what ``command`` expects and
    how to go on (``--data-kind`` where the reading is wrong).  Returns the :class:`DataKind`.

    Parameters
    ----------
    cloud : Cloud or (N, 3) array.
    expects : one kind or a tuple of kinds the command works on.
    command : the command's name for the message (``"roads"``).
    path : the input's name for the message.
    given : the user's ``--data-kind`` (None or "auto": measure it).
    option : the command's option that names the kind, for the fix; None where it has none.
    """
    wanted = (expects,) if isinstance(expects, str) else tuple(expects)
    kind = resolve(cloud, given)
    if kind.kind in wanted or kind.kind == UNKNOWN:
        return kind  # too small to tell: the command's own checks speak
    name = f"{path}: " if path else ""
    expected = " or ".join(KIND_WORDS[k] for k in wanted)
    raise DataKindError(f"{name}{command} expects {expected}, but this is {kind.summary()}; "
                        f"{_fix(command, wanted, kind.kind, option)}")


def _fix(command: str, wanted: tuple[str, ...], got: str, option: str | None) -> str:
    if STREET_FRAME in wanted and got == GROUND_SCAN:
        fix = ("give the frames in their sensor's coordinates (before a pose moved them), e.g. KITTI velodyne "
               "scans, with --poses to place them")
        return fix + (f"; or {option} street_frame if the sensor is at (0, 0, 0)" if option else "")
    if got == AIRBORNE_TILE:
        fix = (f"{command} works on street scans from a ground-based sensor; for an airborne tile use "
               "`curbside ground` (and `curbside dtm`)")
    else:
        fix = f"give {' or '.join(KIND_WORDS[k] for k in wanted)}"
    return fix + (f"; or {option} to say what the data is" if option else "")


def require_metres(cloud, command: str, path=None) -> None:
    """Raise CRSError naming the fix when ``cloud``'s CRS is geographic or not in metres.

    The fix names a metric CRS of the area (its UTM zone) and, for a CRS in feet, that the
    heights are in feet too (``convert --crs`` changes x and y, not z)."""
    from .crs import horizontal_unit

    crs = getattr(cloud, "crs", None)
    if crs is None:
        return
    name = f"{path}: " if path else ""
    unit = horizontal_unit(crs)
    if not crs.is_geographic and (unit is None or unit[1] == 1.0):
        return
    utm = _utm_of(cloud)
    target = f"EPSG:{utm}" if utm else "EPSG:<a metric CRS of the area>"
    if crs.is_geographic:
        raise CRSError(f"{name}{command} works in metres; the cloud is in {crs.name} (degrees): reproject it "
                       f"first: curbside convert IN OUT --crs {target}")
    raise CRSError(f"{name}{command} works in metres; the unit of {crs.name} is the {unit[0]} "
                   f"({unit[1]:g} m): reproject it first: curbside convert IN OUT --crs {target} "
                   f"(that converts x and y; heights in {unit[0].replace('foot', 'feet')} need scaling by {unit[1]:g} as well)")


def _utm_of(cloud) -> int | None:
    """EPSG code of the WGS 84 UTM zone of the cloud's centre, or None where PROJ cannot say."""
    try:
        from pyproj import Transformer

        centre = np.asarray(cloud.xyz[:: max(1, len(cloud) // 1000)], dtype=np.float64).mean(axis=0)
        lon, lat = Transformer.from_crs(cloud.crs, "EPSG:4326", always_xy=True).transform(centre[0], centre[1])
    except Exception:  # noqa: BLE001 - a hint only: no hint rather than a second error
        return None
    if not (np.isfinite(lon) and np.isfinite(lat)) or abs(lat) > 84:
        return None
    zone = int((lon + 180.0) // 6.0) % 60 + 1
    return (32600 if lat >= 0 else 32700) + zone

