"""The scan's evidence about a dash's pattern: what lies one period before and after it.

A real dash has dashes one period away along its line (unless one is missing, or the scan ends);
a false dash-shaped patch has bare road there.  For each of the two places this module says
whether the scan covers it and shows no dash (``empty``: evidence against the pattern) or shows
one (``seen``: evidence for it), and where along the road the next dash lies
(:func:`painted_pose`).  Both follow the road's curve (:mod:`curbside.markings.arc`): the places
are searched over every arc the pattern check allows, not along the dash's own heading, which on
a 60 m curve misses the next dash by more than a metre.

Paint on an accepted solid line (an edge line beside a dash line) shows no dash.  The thresholds
are :class:`~curbside.markings.params.MarkingParams` fields (``neighbour_min_seen``,
``neighbour_max_bare``, ``road_heading_reach``, ``refine_*``, ``min_painted``, ``core_width``).
"""
from __future__ import annotations

import numpy as np

from .arc import arc_poses, longest_bare, paint_profile, rect_samples, shows_whole_dash


def on_line(centre, lines, std) -> bool:
    """Whether a dash centred at ``centre`` lies on one of ``lines``.

    Parameters
    ----------
    centre : array (2,) or (3,)
        The dash's centre (plan x, y are used).
    lines : iterable of (centre, heading, length)
        Line pieces (accepted solid lines), plan centre, heading in rad, length in m.
    std : MarkingStandard
        Gives the line width and dash length.

    Returns
    -------
    bool
        True where the centre is within a line width across a piece and within half the piece's and
        a dash's length along it.
    """
    for c, heading, length in lines:
        u = np.array([np.cos(heading), np.sin(heading)])
        d = np.asarray(centre)[:2] - np.asarray(c)[:2]
        along, across = abs(float(d @ u)), abs(float(d @ np.array([-u[1], u[0]])))
        if across < std.line_width and along < (length + std.dash_length) / 2:
            return True
    return False


def road_heading(centre, solids, max_across: float):
    """Heading of the road at ``centre`` from the accepted solid line piece beside it (edge lines run
    parallel to the dash line: the road's tangent at the same station).

    Parameters
    ----------
    centre : array (2,) or (3,)
        Where the heading is wanted (plan x, y are used).
    solids : iterable of (centre, heading, length)
        Accepted solid line pieces.
    max_across : float
        Farthest a piece may lie across the road from ``centre``, m (``MarkingParams.road_heading_reach``).

    Returns
    -------
    float or None
        Heading of the nearest piece spanning the station (within 1 m beyond its ends), rad; None
        where none does.
    """
    best, heading = max_across, None
    for c, h, length in solids:
        u = np.array([np.cos(h), np.sin(h)])
        d = np.asarray(centre)[:2] - np.asarray(c)[:2]
        along, across = abs(float(d @ u)), abs(float(d @ np.array([-u[1], u[0]])))
        if along <= length / 2 + 1.0 and across < best:
            best, heading = across, float(h)
    return heading


def _turn(a: float, b: float) -> float:
    """Angle between two undirected headings, rad."""
    return abs((a - b + np.pi / 2) % np.pi - np.pi / 2)


def _straight_place(raster, covered, white, centre, heading, std, p, worn=True) -> tuple[bool | None, bool]:
    """(scanned, shows paint) of the place straight along the dash's heading.

    ``scanned`` is True over ``min_coverage`` of it scanned (or over ``neighbour_min_seen`` with at
    most ``neighbour_max_bare`` of the scanned part white); None where it is scanned, shows no dash,
    but holds more than ``neighbour_max_bare`` white along its whole length (no scanned stretch
    longer than ``worn_bin_length`` bare, :func:`~curbside.markings.arc.longest_bare`: with
    ``accept_worn``, a dash worn past ``worn_min_paint`` is no bare road, so no evidence either
    way); False elsewhere.  Paint is over ``whole_min_paint``
    of it white or a worn dash's profile, confined to a line: a rectangle three line widths wide is
    at most ``neighbour_wide_ratio`` times as white (a wider patch over the place is no dash).  No
    paint without a white mask."""
    px, inside = rect_samples(raster, centre, heading, std.dash_length, std.line_width)
    seen = px[inside]
    on = covered[seen[:, 1], seen[:, 0]]
    share = float(on.sum()) / max(len(px), 1)
    if white is None:
        return share >= p.min_coverage, False
    paint = white[seen[:, 1], seen[:, 0]].astype(bool)
    painted = bool(len(seen)) and float(paint.mean()) >= p.whole_min_paint
    if not painted and p.accept_worn and worn:  # a worn dash there is no evidence against the pattern
        _, worn_share, weakest = paint_profile(raster, white, centre, heading, std, p.worn_bin_length)
        painted = worn_share >= p.worn_min_paint and weakest >= p.worn_min_bin
    if painted:
        _, wide, _ = paint_profile(raster, white, centre, heading, std, 0.0, width=3 * std.line_width)
        painted = wide <= p.neighbour_wide_ratio * float(paint.mean())
    # partly scanned, the place still says no dash where its scanned part is bare: a dash there
    # would show paint on it (as a partly seen one counts for the pattern, :func:`painted_pose`)
    bare = bool(on.any()) and float(paint[on].mean()) <= p.neighbour_max_bare
    scanned = share >= p.min_coverage or (share >= p.neighbour_min_seen and bare)
    if scanned and not bare and not painted and p.accept_worn and (
            longest_bare(raster, white, covered, centre, heading, std) <= p.worn_bin_length + 1e-9):
        scanned = None
    return scanned, painted


def _fan_scanned(raster, covered, white, centre, heading, s, std, p, solids) -> bool:
    """Whether the scan covers a place one arclength ``s`` from a dash at ``centre``, ``heading``
    on some arc the road allows (:func:`~curbside.markings.arc.arc_poses`, arriving within
    ``heading_tolerance_deg`` of the road's heading where a solid line gives it), as
    :func:`_straight_place` judges a place: the paint is searched along every such arc
    (:func:`painted_pose`), so the coverage is judged along them too, not straight on alone."""
    centres, headings = arc_poses(centre, heading, s, 1.0 / p.min_radius)
    tolerance = np.radians(p.heading_tolerance_deg)
    for c, h in zip(centres, headings):
        road = road_heading(c, solids, p.road_heading_reach)
        if (road is None or _turn(road, h) <= tolerance) and _straight_place(raster, covered, white, c, h, std, p,
                                                                              worn=False)[0]:
            return True
    return False


def painted_pose(raster, white, covered, centre, heading: float, s: float, std, p, solids=(), min_share=0.0,
                 width=None):
    """(centre, heading, white share) of the best-painted dash rectangle one signed arclength ``s``
    along any arc the pattern allows (curvature up to ``1 / p.min_radius``) from a dash at
    ``centre``, ``heading``, where paint runs along all of it (:func:`~curbside.markings.arc.shows_whole_dash`,
    over the scanned samples, at least ``neighbour_min_seen`` scanned, ``min_share`` white) and it is on no
    solid line; None where no arc shows one.

    Parameters
    ----------
    raster, white, covered
        The scan's raster, white mask and scanned pixels.
    centre, heading : array (2,), float
        The dash the arcs leave from.
    s : float
        Signed arclength along it, m (a period, or a whole number of them).
    std, p
        The marking standard and parameters.
    solids : list of (centre, heading, length)
        Accepted solid lines, whose paint shows no dash.
    min_share : float
        White share the rectangle needs.
    width : float, optional
        Width of the rectangle judged (default: the line's).

    Returns
    -------
    tuple or None
        (centre (2,), heading in rad, white share) of the best-painted pose after a small shift and
        turn (:func:`_refine`), or None where no arc shows a dash.
    """
    centres, headings = arc_poses(centre, heading, s, 1.0 / p.min_radius)
    tolerance = np.radians(p.heading_tolerance_deg)

    def fits(c, h):
        seen, share, weakest = paint_profile(raster, white, c, h, std, p.worn_bin_length, covered, width)
        if seen < p.neighbour_min_seen or share < min_share or not shows_whole_dash(share, weakest, p):
            return None
        if on_line(c, solids, std):
            return None
        road = road_heading(c, solids, p.road_heading_reach)
        return share if road is None or _turn(road, h) <= tolerance else None

    best = None
    for c, h in zip(centres, headings):
        share = fits(c, h)
        if share is not None and (best is None or share > best[2]):
            best = (c, float(h), share)
    return _refine(best, fits, p) if best is not None else None


def _refine(pose, fits, p):
    """The pose near ``pose`` (shifted across up to ``p.refine_shift``, turned up to
    ``p.refine_turn_deg``) whose rectangle ``fits`` the paint best: the arcs step 5 cm across and
    the line is 15 cm wide, so the best arc may run along its edge."""
    shifts = np.arange(-p.refine_shift, p.refine_shift + p.refine_shift_step / 2, p.refine_shift_step)
    turns = np.radians(np.arange(-p.refine_turn_deg, p.refine_turn_deg + p.refine_turn_step_deg / 2,
                                 p.refine_turn_step_deg))
    c0, h0, best_share = pose
    best = pose
    for dh in turns:
        h = h0 + dh
        v = np.array([-np.sin(h), np.cos(h)])
        for dv in shifts:
            share = fits(c0 + dv * v, h)
            if share is not None and share > best_share:
                best, best_share = (c0 + dv * v, float(h), share), share
    return best


def neighbour_evidence(dashes, cands, raster, covered, std, p, white=None, solids=(), others=()):
    """A function of dash index: (empty, seen), how many of the two places one period before and
    after it the scan covers and shows no dash on (evidence against its pattern) and how many
    show a dash (evidence for it, also where the scan saw only part of the place).

    A place shows a dash where straight along the dash's heading half of it is white (or a worn
    dash's profile), the paint no wider than a line, or along some arc of the road paint covers nearly all of a dash's core
    (:func:`painted_pose`, ``p.min_painted`` of the middle ``p.core_width`` of its width: worn
    paint or a wide patch that an arc crosses says too little).  A place without paint is scanned
    where the scan covers it straight on or on some arc the road allows (:func:`_fan_scanned`).
    Paint on another accepted marking (``others``: zebra bars, as (centre, heading, length,
    width)) is neither: a real dash may lie inside a bar, and a false dash in a gap of the line
    may reach the bars of a crossing; but a dash-shaped candidate of its own there (a dash split
    from the bar it touches) is seen; where the straight place counts as empty, paint that only an
    arc finds on a bar leaves it empty (bare road between zebra bars).  A scanned place with worn
    paint along all of it is neither (:func:`_straight_place`).  Without a white mask: a candidate
    centred within the phase tolerance of the straight place.

    Parameters
    ----------
    dashes : list of Candidate
        The dash-shaped candidates whose evidence is asked for (by index).
    cands : list of Candidate
        Every candidate (the evidence without a white mask).
    raster : TopDownRaster
        The scan's raster.
    covered : (ny, nx) bool array
        Scanned pixels.
    std : MarkingStandard
        Gives the period, dash length and line width.
    p : MarkingParams
        Coverage, curvature, heading and worn-dash thresholds.
    white : (ny, nx) array, optional
        White mask; None falls back to the candidates' centres.
    solids : iterable of (centre, heading, length)
        Accepted solid line pieces, whose paint shows no dash.
    others : iterable of (centre, heading, length, width)
        Other accepted markings (zebra bars), whose paint counts neither way.

    Returns
    -------
    callable
        ``evidence(i) -> (empty, seen)`` for dash ``dashes[i]``, each 0, 1 or 2 (memoised).
    """
    memo: dict[int, tuple[int, int]] = {}

    def evidence(i):
        if i in memo:
            return memo[i]
        d = dashes[i]
        u = np.array([np.cos(d.heading), np.sin(d.heading)])
        empty = seen = 0
        for sign in (-1.0, 1.0):
            centre = d.centre + sign * std.period * u
            scanned, painted = _straight_place(raster, covered, white, centre, d.heading, std, p)
            straight_painted = painted
            if white is None:
                painted = any(np.hypot(*(c.centre - centre)) <= p.phase_tolerance for c in cands)
            elif not painted:
                found = painted_pose(raster, white, covered, d.centre, d.heading, sign * std.period, std, p, solids,
                                     p.min_painted, p.core_width * std.line_width)
                if found is not None:
                    painted, centre = True, found[0]
            if white is not None and not painted and scanned is False:
                scanned = _fan_scanned(raster, covered, white, d.centre, d.heading, sign * std.period, std, p, solids)
            if painted and on_marking(centre, others, std) and not any(
                    k != i and np.hypot(*(c.centre - centre)) <= p.phase_tolerance for k, c in enumerate(dashes)):
                # paint on a bar says nothing, unless a dash-shaped candidate of its own stands there (a
                # dash split from the bar it touches is seen as any dash is); but where the straight
                # place counts as empty, only an arc swerving onto a bar beside it found paint
                empty += bool(scanned) and not straight_painted
                continue
            seen += painted
            empty += bool(scanned) and not painted
        memo[i] = (empty, seen)
        return memo[i]

    return evidence


def on_marking(centre, others, std) -> bool:
    """Whether a dash rectangle centred at ``centre`` overlaps another marking.

    Parameters
    ----------
    centre : array (2,) or (3,)
        The dash's centre (plan x, y are used).
    others : iterable of (centre, heading, length, width)
        The other markings (accepted zebra bars), each parallel to the dash: plan centre, heading
        in rad, length and width in m.
    std : MarkingStandard
        Gives the dash length and line width.

    Returns
    -------
    bool
        True where the dash's rectangle and one of ``others`` overlap (centres closer than half
        the sum of their widths across and of their lengths along).
    """
    for c, heading, length, width in others:
        u = np.array([np.cos(heading), np.sin(heading)])
        d = np.asarray(centre)[:2] - np.asarray(c)[:2]
        along, across = abs(float(d @ u)), abs(float(d @ np.array([-u[1], u[0]])))
        if across < (width + std.line_width) / 2 and along < (length + std.dash_length) / 2:
            return True
    return False
