"""Materials from intensity: the return per asphalt at the same range, bright cells, the frame's
asphalt and paving references (used by :mod:`curbside.roads.split`).

Asphalt is dark, paving two to three times as bright, grass some five times (near infrared); raw
intensity falls with range and incidence, so every rule here reads intensity divided by the road's
own at the same range (:func:`intensity_per_asphalt`).
"""
from __future__ import annotations

import numpy as np

from ..cloud import Cloud
from .params import SplitParams
from .strips import StripLabel, binned_medians, neighbour_intensity_noise, road_cell_intensity

# Intensity whose neighbouring strips of one surface scatter by more than this (relative) cannot
# show where a material changes (uncalibrated or random).
INTENSITY_NOISE_MAX = 0.10


def point_intensity(cloud: Cloud, gidx: np.ndarray) -> np.ndarray | None:
    """Return intensity of the ground points as float (reflectance if the cloud has it), None if absent.

    Parameters
    ----------
    cloud : Cloud
        The frame.
    gidx : array of int
        Its ground points.

    Returns
    -------
    (len(gidx),) float array or None
    """
    for name in ("reflectance", "intensity"):
        v = cloud.get(name)
        if v is not None:
            v = np.asarray(np.asarray(v)[gidx], np.float64)  # the ground's only, then as float
            return v if np.isfinite(v).all() and np.ptp(v) > 0 else None
    return None


def intensity_per_asphalt(intensity: np.ndarray, r: np.ndarray, road: np.ndarray, bin_width: float = 2.0) -> np.ndarray:
    """Intensity as a multiple of the road surface's at the same range.

    Returned energy falls with range and incidence (grazing on flat ground far away), so raw
    intensity mixes material with distance: concrete seen at 7 m and grass at 3 m can return the
    same value. The road near the axis is seen at every range, so its median per range bin is the
    sensor's own fall-off curve; dividing by it leaves the material (asphalt about 1, concrete and
    grass several times brighter) whatever the sensor's gain model. Unchanged where the road is seen
    at too few ranges to draw the curve.

    Parameters
    ----------
    intensity : array (N,)
        The points' raw intensity.
    r : array (N,)
        Their horizontal range from the sensor, m.
    road : array (N,) of bool
        The points that are surely road (near the axis, at the surface).
    bin_width : float
        Range bins of the fall-off curve, m.

    Returns
    -------
    array (N,)
    """
    ok = road & np.isfinite(intensity) & (intensity > 0)
    if ok.sum() < 50:
        return intensity
    b = np.floor(r[ok] / bin_width).astype(np.int64)
    medians = binned_medians(b, np.ascontiguousarray(intensity[ok], np.float64), int(b.max()) + 1, 20)
    seen = np.flatnonzero(np.isfinite(medians))  # range bins of at least 20 road points
    if seen.size < 3 or medians[seen].min() <= 0:
        return intensity
    curve = np.interp(r, (seen + 0.5) * bin_width, medians[seen])
    return intensity / curve


def intensity_noise(stats) -> float:
    """Typical relative intensity difference between neighbouring strips of the same level (inf if unknown).

    A calibrated sensor gives a few per cent on one surface; an uncalibrated or random channel gives
    tens of per cent, and then intensity cannot show where a material changes.

    Parameters
    ----------
    stats : CellStats
        The frame's strip cells.

    Returns
    -------
    float
    """
    q = stats.intensity
    if not np.isfinite(q).any():
        return float("inf")
    K = q.shape[-1]
    pairs, noise = neighbour_intensity_noise(stats.valid.reshape(-1, K), stats.level.reshape(-1, K), q.reshape(-1, K))
    return float("inf") if pairs < 10 else float(noise)


def road_intensity(stats, centers: np.ndarray, p: SplitParams) -> tuple[int, float]:
    """(cells, median lower-quartile intensity) of the level cells within ``seed_band`` of the axis.

    Parameters
    ----------
    stats : CellStats
        The frame's strip cells.
    centers : (K,) array
        Lateral strip centres, m.
    p : SplitParams
        Its ``seed_band``.

    Returns
    -------
    cells : int
    intensity : float
    """
    K = stats.intensity.shape[-1]
    return road_cell_intensity(stats.valid.reshape(-1, K), stats.level.reshape(-1, K), stats.intensity.reshape(-1, K),
                               centers < p.seed_band, p.min_step)


def bright_cells(stats, centers: np.ndarray, p: SplitParams, ratio: float, noise: float = 0.0, road=None) -> np.ndarray:
    """Cells whose lower-quartile intensity is over ``ratio`` times the road's (asphalt is dark; grass,
    gravel are not).

    The road's intensity is the median over the level cells within ``seed_band`` of the axis (or
    ``road``, its (cells, intensity) already known); with no intensity, or too few road cells to know
    it, no cell is bright.

    Parameters
    ----------
    stats : CellStats
        The cells' statistics (lower-quartile intensity per cell).
    centers : array (K,)
        The strips' lateral centres.
    p : SplitParams
    ratio : float
        How many times the road's intensity is bright (0 = none is).
    noise : float
        The intensity's scatter (:func:`intensity_noise`): too noisy, none is bright.
    road : (int, float) or None
        The road's (cells, intensity) when known (:func:`road_intensity`).

    Returns
    -------
    array of bool, the cells' shape
    """
    q = stats.intensity
    out = np.zeros(q.shape, bool)
    if ratio <= 0 or not np.isfinite(q).any() or noise > 0.25 * (ratio - 1.0):
        return out
    cells, ref = road_intensity(stats, centers, p) if road is None else road
    if cells < 5:
        return out
    ref = float(ref)
    if ref <= 0:
        return out
    with np.errstate(invalid="ignore"):
        out = stats.valid & (q > ratio * ref)
    return out


def material_refs(stats, strip_labels, curb_k, seen, centers, p: SplitParams, noise: float, road_median: float):
    """(asphalt, paving) intensity of this frame, or None where intensity cannot tell them apart.

    Parameters
    ----------
    stats : CellStats
        The cells' statistics (their lower-quartile intensity).
    strip_labels, curb_k, seen : arrays
        The lateral scan's labels, curb strip per (side, segment) (-1 none) and the segments it saw.
    centers : array
        The strips' lateral centres.
    p : SplitParams
    noise, road_median : float
        The intensity's scatter (:func:`intensity_noise`) and the road's median point intensity.

    Returns
    -------
    (float, float) or None

    Asphalt: the level cells near the axis; paving: the sidewalk cells just behind a curb found by
    its height step (lower-quartile intensities; a "curb" found where the surface turned bright may
    be a grass verge rising from the road, so it cannot say what paving looks like). Both must be
    known and the paving clearly brighter than the road (``road_intensity_ratio``), else intensity
    is noise or uncalibrated and is not used. So is an intensity whose road cells' lower quartile is
    under half the road's median point intensity (``road_median``): one surface then spreads over
    more than the factor between materials (a 64-beam scanner's lasers differ in gain).
    """
    q = stats.intensity
    if p.road_intensity_ratio <= 0 or not np.isfinite(q).any() or noise > INTENSITY_NOISE_MAX:
        return None
    cells, road = road_intensity(stats, centers, p)
    if cells < 5:
        return None
    road = float(road)
    if not road >= 0.5 * road_median:
        return None
    K = strip_labels.shape[-1]
    k = np.arange(K)[None, None, :]
    ck = curb_k[..., None]
    behind = seen[..., None] & (ck >= 0) & (k > ck) & (k <= ck + 4) & (strip_labels == StripLabel.WALK) & stats.valid & np.isfinite(q)
    if behind.sum() < 3:
        return None
    walk = float(np.median(q[behind]))
    if road <= 0 or walk < p.road_intensity_ratio * road:
        return None
    return road, walk
