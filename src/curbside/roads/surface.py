"""The road's surface under a split: a trimmed least-squares fit near the axis, and the crown's fall.

The split (:mod:`curbside.roads.split`) measures every height against this surface; the junction
search (:mod:`curbside.roads.branches`) fits it along candidate axes to estimate where a split
would find road.
"""
from __future__ import annotations

import numpy as np

from .lsq import best_hinge, fit_band, fit_rows
from .strips import lower_envelope, median, road_run_to_kerb


def fit_road_surface(s: np.ndarray, d: np.ndarray, z: np.ndarray, seed_band: float,
                     solver: tuple = (fit_rows, fit_band)) -> np.ndarray:
    """Robust z = a + b s + c s^2 + e d fitted on the ground near the axis (trimmed least squares).

    Near the axis is road for a sensor riding on it; the quadratic term follows a changing grade and
    the lateral term the sensor's roll.

    Parameters
    ----------
    s, d, z : arrays (N,)
        Along-road, lateral coordinates and height of the ground points, m.
    seed_band : float
        Half-width around the axis taken as road first, m.
    solver : (fit_rows, fit_band)
        The two least-squares solves, :func:`curbside.roads.lsq.fit_rows` and ``fit_band`` (the
        normal equations summed in one compiled pass, not ``np.linalg.lstsq`` on copied rows);
        ``benchmarks/roads_lsq_bench.py`` passes lstsq-based ones to time both on the same fit.

    Returns
    -------
    array (4,)
        ``(a, b, c, e)``, for :func:`surface_height`.
    """
    solve_rows, solve_band = solver
    A, zz, low = surface_design(s, d, z, seed_band)
    coef = np.zeros(4)
    if low.size >= 4:
        coef = solve_rows(A, zz, low)
        # Cells under a pedestrian or a car the ground filter let through are high outliers: drop
        # the cells far from the plane (robust scale) and refit, so one object cannot tilt it.
        for _ in range(3):
            r = zz[low] - A[low] @ coef
            med = median(r)
            keep = np.abs(r - med) < max(0.03, 3.0 * 1.4826 * median(np.abs(r - med)))
            if keep.all() or keep.sum() < 4:
                break
            low = low[keep]
            coef = solve_rows(A, zz, low)
    else:
        coef[0] = np.quantile(zz, 0.2)
    for lo, hi in ((-0.15, 0.06), (-0.08, 0.04), (-0.06, 0.035)):
        coef, kept = solve_band(A, zz, coef, lo, hi)
        if kept < 4:
            break
    return coef


def surface_design(s: np.ndarray, d: np.ndarray, z: np.ndarray, seed_band: float):
    """(design A, heights, lower-envelope rows) of :func:`fit_road_surface`'s seed near the axis.

    Parameters
    ----------
    s, d, z, seed_band
        As :func:`fit_road_surface` takes them: the ground points' along-road and lateral
        coordinates and heights (m), and the half-width around the axis taken as road first (m).

    Returns
    -------
    (array (M, 4), array (M,), array of int)
    """
    for band in (seed_band, 2 * seed_band, 4 * seed_band):
        seed = np.abs(d) < band
        if seed.sum() >= 30:
            break
    else:
        seed = np.abs(d) <= np.quantile(np.abs(d), 0.3)
    seed &= np.abs(s) < 30.0
    if seed.sum() < 30:
        seed = np.abs(d) <= np.quantile(np.abs(d), 0.3)
    # The grade's change (s^2) only where the road is seen on both sides of the sensor: fitted on
    # one side (a van right behind the bicycle), it extrapolates to the other as a steep bowl.
    ss, dd, zz = s[seed], d[seed], z[seed]
    both_ways = (ss < -5.0).sum() >= 30 and (ss > 5.0).sum() >= 30
    A = np.column_stack([np.ones(ss.size), ss, ss ** 2 * both_ways, dd])
    # Start from the lower envelope: per 2 m x 0.5 m cell the 20th percentile of height, a plane
    # through those. A rider 0.8 m from the curb has the sidewalk inside the band; it is always
    # above the road, so a fit that starts low and keeps points in an asymmetric band stays on the road.
    # (strips.lower_envelope: np.lexsort's order by cell then height, compiled; the same indices)
    low = lower_envelope(np.ascontiguousarray(ss, np.float64), np.ascontiguousarray(dd, np.float64),
                         np.ascontiguousarray(zz, np.float64), 0.2)
    return A, zz, low


def surface_height(coef: np.ndarray, s: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Height of the fitted surface (:func:`fit_road_surface`'s ``coef``) at along-road ``s``, lateral ``d``.

    Parameters
    ----------
    coef : array
        :func:`fit_road_surface`'s coefficients.
    s, d : arrays
        Along-road and lateral positions, m.

    Returns
    -------
    array
        m.
    """
    return coef[0] + coef[1] * s + coef[2] * s * s + coef[3] * d


def crown_fall(level: np.ndarray, valid: np.ndarray, centers: np.ndarray, seed_band: float, min_step: float,
               max_slope: float, max_gap: int, persist: int = 3, grass: np.ndarray | None = None, min_strips: int = 4):
    """(d0, d1, slope) of the road's cross-fall beyond a crown on one side's lateral profile, or None.

    ``level`` is the profile above the surface fit (zero near the axis by construction). The road
    is the run of strips outward from the axis up to the first rise of more than half ``min_step``
    over the lowest of the metre before it that holds over ``persist`` strips (a kerb); without a kerb
    before a gap of more than ``max_gap`` strips or the profile's end, None. On the run a hinge, 0 inward of d0 and ``slope`` per metre outward, is fitted by least squares over the
    candidate d0. The hinge holds from d0 to d1, the run's outer edge. None when the run is short,
    ends at a rise onto ``grass`` (a verge), rises, falls too little to matter (under ``min_step``
    over the run: the scan's drop test cannot fire on it) or steeper than ``max_slope`` (not a road's crossfall).

    Parameters
    ----------
    level, valid : arrays (K,)
        One side's pooled profile above the surface fit, and which strips hold data.
    centers : array (K,)
        The strips' lateral centres, m.
    seed_band, min_step, max_slope : float
        The split's seed band and step (m) and the steepest crossfall.
    max_gap, persist, min_strips : int
        Strips: the widest gap, how long a rise must hold, the shortest run.
    grass : array (K,) of bool or None
        Strips as bright as vegetation.

    Returns
    -------
    (float, float, float) or None
    """
    # A rise counts as a kerb only if it holds over the next strips too (one odd strip, a lane line,
    # a tussock of a verge is not a kerb).
    ks, kerb = road_run_to_kerb(np.ascontiguousarray(level, np.float64), np.ascontiguousarray(valid, bool),
                                np.ascontiguousarray(centers, np.float64), float(min_step), int(max_gap), int(persist),
                                np.zeros(level.shape, bool) if grass is None else np.ascontiguousarray(grass, bool))
    # Only a road that runs up to a kerb: without one the run's outer part may be a verge or terrain
    # falling away, whose fall is no crossfall.
    if not kerb or ks.size < min_strips:
        return None
    dd, ll = centers[ks], level[ks]
    d1 = float(dd[-1] + 0.5 * (centers[1] - centers[0]))  # the outer edge of the run's last strip
    knots = dd[(dd >= seed_band) & (dd <= d1 - min_strips * (centers[1] - centers[0]))]
    if knots.size == 0:
        return None
    k, slope, _ = best_hinge(np.ascontiguousarray(dd, np.float64), np.ascontiguousarray(ll, np.float64),
                             np.ascontiguousarray(knots, np.float64))
    d0, slope = float(knots[k]), float(slope)
    # A crown falls to the gutter; a profile rising to its kerb is a sidewalk's corner seen obliquely
    # (a junction), not a crossfall.
    if slope >= 0 or -slope * (d1 - d0) < min_step or -slope > max_slope:
        return None
    return d0, d1, slope
