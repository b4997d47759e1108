"""Where a dash line's next dash lies on a curving road, and whether the scan shows paint there.

One period (12 m in the Dutch standard) along a road of radius R, a dash line leaves the tangent
of the dash it starts from by s^2 / (2 R) across: 1.8 m at the tightest radius the pattern check
allows (``min_radius``, 40 m), 1.2 m on the simulator's 60 m curves, against a 0.15 m wide line.
A dash's own heading therefore cannot say where its neighbour lies.  :func:`arc_poses` gives the
poses (centre, heading) one arclength ``s`` along every circular arc leaving the dash tangentially,
for curvatures up to ``1 / min_radius`` either way; :func:`paint_profile` says how much of a dash
rectangle at a pose is white, stretch by stretch along it, over the pixels the scan covers.

A rectangle on an arc that bends across onto the next dash of a line beside it (a false dash 0.6 m
beside the line reaching a real dash) arrives at an angle of 2 * offset / s to it and crosses it:
paint in its middle, bare ends.  :func:`shows_whole_dash` asks for paint in every stretch, which
such a crossing does not give.
"""
from __future__ import annotations

import numpy as np


def rect_samples(raster, centre, heading, length, width, step=0.05):
    """Raster pixels of a grid of points over a rectangle, row by row across it (each row along all
    of it), and which of them lie on the raster.

    Parameters
    ----------
    raster : TopDownRaster
        The raster whose pixels are wanted (its ``to_pixel`` and ``shape``).
    centre : array (2,)
        The rectangle's centre, plan x, y.
    heading : float
        Direction of its length, rad.
    length, width : float
        Its sides along and across ``heading``, m.
    step : float
        Spacing of the grid of sample points, m.

    Returns
    -------
    px : (K, 2) int64 array
        Column, row of each sample's nearest pixel (off the raster where ``inside`` is False).
    inside : (K,) bool array
        Which samples lie on the raster.
    """
    u = np.array([np.cos(heading), np.sin(heading)])
    v = np.array([-u[1], u[0]])
    a, b = np.meshgrid(np.arange(-length / 2, length / 2 + 1e-9, step), np.arange(-width / 2, width / 2 + 1e-9, step))
    xy = centre + a.ravel()[:, None] * u + b.ravel()[:, None] * v
    px = np.rint(raster.to_pixel(xy)).astype(np.int64)
    ny, nx = raster.shape
    inside = (px[:, 0] >= 0) & (px[:, 0] < nx) & (px[:, 1] >= 0) & (px[:, 1] < ny)
    return px, inside


def arc_poses(centre, heading: float, s: float, max_curvature: float, step: float = 0.05):
    """Poses one signed arclength ``s`` along the circular arcs that leave a dash tangentially, at
    curvatures from -max_curvature to +max_curvature, spaced so that the end moves about ``step``
    across the line; the straight pose is the middle one.

    Parameters
    ----------
    centre : array (2,)
        The dash's centre, plan x, y.
    heading : float
        The dash's heading, rad (the arcs' tangent at ``centre``).
    s : float
        Signed arclength to travel, m (negative: backwards).
    max_curvature : float
        Largest curvature either way, 1/m (``1 / min_radius``).
    step : float
        Sideways spacing of neighbouring arcs' ends, m.

    Returns
    -------
    centres : (K, 2) float64 array
        Plan x, y of each arc's end, K odd (1 where the arcs' ends span less than a step).
    headings : (K,) float64 array
        The arc's tangent at each end, rad.
    """
    reach = 0.5 * s * s * max_curvature
    n = int(np.ceil(reach / step))
    kappa = np.linspace(-max_curvature, max_curvature, 2 * n + 1) if n else np.zeros(1)
    half = kappa * s / 2  # the chord turns by half the arc's turn
    with np.errstate(invalid="ignore", divide="ignore"):
        chord = np.where(np.abs(half) > 1e-12, np.sin(half) / np.where(half == 0, 1, half), 1.0) * s
    centres = np.asarray(centre, dtype=np.float64) + chord[:, None] * np.column_stack(
        [np.cos(heading + half), np.sin(heading + half)])
    return centres, heading + 2 * half


def paint_profile(raster, white, centre, heading, std, bin_length: float, covered=None,
                  width: float | None = None) -> tuple[float, float, float]:
    """How much of a dash rectangle the scan covers and how much of it, and of its weakest stretch,
    is white.

    Without ``covered`` every sample counts (off the raster: bare) and the scanned share is 1.  With
    it the white shares are over the scanned samples only and a stretch less than half scanned is
    left out of the lowest one (the scan's edge is no bare paint).

    Parameters
    ----------
    raster : TopDownRaster
        The scan's raster.
    white : (ny, nx) array
        White mask (nonzero: paint).
    centre : array (2,)
        The rectangle's centre, plan x, y.
    heading : float
        Its heading, rad.
    std : MarkingStandard
        Gives the rectangle's length (``dash_length``) and default width (``line_width``).
    bin_length : float
        Length of the stretches along the rectangle whose white shares are compared, m (0 or less:
        one stretch).
    covered : (ny, nx) bool array, optional
        Scanned pixels; None counts every sample as scanned.
    width : float, optional
        Width of the rectangle, m (default the standard's line width; ``core_width`` of it
        (:class:`~curbside.markings.params.MarkingParams`) leaves out the rows on the line's edges, which a pose 2 cm off, or a white mask a pixel narrower than
        the paint, leave half bare).

    Returns
    -------
    seen : float
        Share of the rectangle's samples that the scan covers (1 without ``covered``).
    share : float
        White share of the scanned samples.
    weakest : float
        Lowest white share of the stretches at least half scanned (0 where none is).
    """
    painted, seen, n_along = _rect_paint(raster, white, covered, centre, heading, std,
                                         std.line_width if width is None else width)
    if not len(painted):
        return 0.0, 0.0, 0.0
    n_bins = max(1, int(round(std.dash_length / bin_length))) if bin_length > 0 else 1
    column_bin = np.minimum(np.arange(n_along) * n_bins // n_along, n_bins - 1)
    bins = np.tile(column_bin, len(painted) // n_along)
    n_seen = np.bincount(bins, weights=seen, minlength=n_bins)
    n_all = np.bincount(bins, minlength=n_bins)
    n_white = np.bincount(bins, weights=painted & seen, minlength=n_bins)
    if not seen.any():
        return 0.0, 0.0, 0.0
    judged = n_seen >= 0.5 * n_all
    weakest = float((n_white[judged] / n_seen[judged]).min()) if judged.any() else 0.0
    return float(seen.mean()), float((painted & seen).sum() / seen.sum()), weakest


def _rect_paint(raster, white, covered, centre, heading, std, width):
    """(painted, seen, n_along) of a dash rectangle's samples: which are white and which scanned
    (every one where ``covered`` is None; off the raster: neither), and how many lie along it.
    rect_samples lays its samples (a 0.05 m grid) row by row across the dash, each row along all of it."""
    px, inside = rect_samples(raster, centre, heading, std.dash_length, width)
    painted = np.zeros(len(px), dtype=bool)
    painted[inside] = white[px[inside, 1], px[inside, 0]].astype(bool)
    seen = np.ones(len(px), dtype=bool) if covered is None else np.zeros(len(px), dtype=bool)
    if covered is not None:
        seen[inside] = covered[px[inside, 1], px[inside, 0]]
    n_along = np.arange(-std.dash_length / 2, std.dash_length / 2 + 1e-9, 0.05).size
    return painted, seen, n_along


def longest_bare(raster, white, covered, centre, heading, std) -> float:
    """Longest stretch along a dash rectangle that the scan covers and shows no paint on, m.

    Alignment-free, unlike the stretches of :func:`paint_profile`: a bare gap that straddles two of
    them counts at its whole length.  An unscanned column of samples ends a stretch (the scan's
    edge is no bare road).

    Parameters
    ----------
    raster : TopDownRaster
        The scan's raster.
    white : (ny, nx) array
        White mask (nonzero: paint).
    covered : (ny, nx) bool array
        Scanned pixels.
    centre : array (2,)
        The rectangle's centre, plan x, y.
    heading : float
        Its heading, rad.
    std : MarkingStandard
        Gives the rectangle's length and width (``dash_length``, ``line_width``).

    Returns
    -------
    float
        Length of the longest run of sample columns (0.05 m apart, across the whole width) that are
        scanned and hold no white sample, m.
    """
    painted, seen, n_along = _rect_paint(raster, white, covered, centre, heading, std, std.line_width)
    bare = seen.reshape(-1, n_along).any(axis=0) & ~(painted & seen).reshape(-1, n_along).any(axis=0)
    run = longest = 0
    for b in bare:
        run = run + 1 if b else 0
        longest = max(longest, run)
    return 0.05 * longest


def shows_whole_dash(share: float, weakest: float, p) -> bool:
    """Whether paint runs along all of a dash rectangle: ``p.whole_min_paint`` of it white and every
    stretch ``p.whole_min_bin`` white, or a worn dash's profile (``p.worn_min_paint``,
    ``p.worn_min_bin``, where ``p.accept_worn``).

    Parameters
    ----------
    share : float
        White share of the rectangle (:func:`paint_profile`).
    weakest : float
        Lowest white share of its stretches (:func:`paint_profile`).
    p : MarkingParams
        Gives the whole-dash and worn-dash thresholds and ``accept_worn``.

    Returns
    -------
    bool
        True where either profile holds.
    """
    if share >= p.whole_min_paint and weakest >= p.whole_min_bin:
        return True
    return bool(p.accept_worn and share >= p.worn_min_paint and weakest >= p.worn_min_bin)
