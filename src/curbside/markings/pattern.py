"""Pattern validation (seed paper 002, section 3.4: "the extraction algorithm validates the pattern
to determine whether any markings were missed or to reject falsely detected markings").

1. Shape: a candidate of the standard's line width and rectangular enough is a dash when its
   length is the standard's dash length, a solid line when it is long (edge lines come as pieces
   of a long blob), a zebra bar when it has the bar width and stands in a row of parallel bars.
   Anything else is rejected (a false white patch, an arrow, text, a blotch).
2. Pattern: dashes form lines. Two dashes belong to one line when the chord between their
   centroids runs along their mean heading (on a circular arc the chord is exactly the mean of the
   two tangents), their headings differ by no more than the distance over ``min_radius``, and their
   spacing is a whole number of periods (dash + gap) within ``phase_tolerance``.  A dash-shaped
   candidate that sits within ``lane_separation`` across another dash line but off its pattern is
   rejected; two lone candidates in that conflict are both rejected (ambiguous).
3. Missing: along each dash line, every period step inside the scanned area without an accepted
   dash (between its dashes, and one period beyond each end) is predicted as a missing dash.
"""
from __future__ import annotations

import numpy as np

from .extract import Candidate
from .params import MarkingParams, MarkingStandard


def _wrap(a):
    return (np.asarray(a) + np.pi / 2) % np.pi - np.pi / 2


def shape_class(c: Candidate, std: MarkingStandard, p: MarkingParams) -> tuple[str, str]:
    """A candidate's kind from its shape alone.

    Parameters
    ----------
    c : Candidate
        The candidate rectangle.
    std : MarkingStandard
        Line width, dash length and zebra bar width.
    p : MarkingParams
        Length, width and rectangularity tolerances, the solid-line length.

    Returns
    -------
    kind : str
        dash, solid, zebra or other.
    reason : str
        Empty when the shape fits a marking of the standard, else why not (a line-wide candidate
        that the scan cut is a dash with reason "cut by the edge of the scan").
    """
    rect_ok = c.rectangularity >= p.min_rectangularity
    line_w = abs(c.width - std.line_width) <= p.width_tolerance
    if line_w and rect_ok:
        if abs(c.length - std.dash_length) <= p.length_tolerance and not c.piece_of_long_line:
            return "dash", ""
        if c.piece_of_long_line or c.length >= p.solid_min_length:
            return "solid", ""
        if c.truncated:
            return "dash", "cut by the edge of the scan"
        return "other", f"line {c.length:.2f} m long: neither a {std.dash_length:g} m dash nor a solid line"
    if rect_ok and abs(c.width - std.zebra_width) <= 2 * p.width_tolerance and 1.5 <= c.length <= 8.0:
        return "zebra", ""
    if not rect_ok:
        return "other", f"not rectangular ({c.rectangularity:.2f} of its rectangle)"
    return "other", f"{c.width:.2f} m wide: not a {std.line_width:g} m line"


def _same_line(a: Candidate, b: Candidate, std: MarkingStandard, p: MarkingParams) -> tuple[bool, float, float]:
    """(on one dash line, spacing along the line, offset across it) of two dashes."""
    chord = b.centre - a.centre
    dist = float(np.hypot(*chord))
    mean_h = float(a.heading + _wrap(b.heading - a.heading) / 2)
    u = np.array([np.cos(mean_h), np.sin(mean_h)])
    along, across = float(chord @ u), float(chord @ np.array([-u[1], u[0]]))
    dh = abs(float(_wrap(b.heading - a.heading)))
    periods = round(abs(along) / std.period)
    ok = (periods >= 1 and abs(abs(along) - periods * std.period) <= p.phase_tolerance
          and abs(across) <= p.lateral_tolerance + 0.01 * dist
          and dh <= np.radians(p.heading_tolerance_deg) + dist / p.min_radius)
    return ok, along, across


def _lines(dashes: list[Candidate], std, p) -> list[list[int]]:
    """Connected groups of dashes on one line (union-find over compatible pairs)."""
    parent = list(range(len(dashes)))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(len(dashes)):
        for j in range(i + 1, len(dashes)):
            if _same_line(dashes[i], dashes[j], std, p)[0]:
                parent[root(i)] = root(j)
    groups: dict[int, list[int]] = {}
    for i in range(len(dashes)):
        groups.setdefault(root(i), []).append(i)
    return list(groups.values())


def conflicts(a: Candidate, b: Candidate, std: MarkingStandard, p: MarkingParams) -> bool:
    """Whether ``b`` lies close across ``a``'s dash line (parallel) but off its pattern.

    Parameters
    ----------
    a, b : Candidate
        Two dash-shaped candidates.
    std : MarkingStandard
        The pattern's period.
    p : MarkingParams
        ``heading_tolerance_deg`` (three times it counts as parallel), ``lane_separation`` (across)
        and the tolerances of one line (:func:`_same_line`).

    Returns
    -------
    bool
        True where ``b`` is not on ``a``'s line, is parallel to it, lies within ``lane_separation``
        across it and within two periods along it.
    """
    same, along, across = _same_line(a, b, std, p)
    if same:
        return False
    parallel = abs(float(_wrap(b.heading - a.heading))) <= np.radians(3 * p.heading_tolerance_deg)
    return parallel and abs(across) < p.lane_separation and abs(along) < 2 * std.period


def validate_dashes(dashes: list[Candidate], std: MarkingStandard, p: MarkingParams, neighbours=None):
    """Per dash: (accepted, reason), and the dash lines (lists of indices) whose dashes were accepted.

    In a conflict (a dash beside another line, off its pattern) the dash of the longer line wins.
    Between lines of equal length, the one whose pattern the scan contradicts less wins, and where
    that ties, the one it confirms more: ``neighbours(i)`` gives (empty, seen) for dash ``i``, how
    many of the places one period before and after it the scan covers and shows no dash on, and how
    many show one (also where the scan saw only part of the place: a real line's next dash cut by
    the scan's end, against bare road beside it).  A tie on both rejects both.

    Parameters
    ----------
    dashes : list of Candidate
        Candidates whose shape is a dash's.
    std : MarkingStandard
        Dash and gap lengths of the pattern.
    p : MarkingParams
        Tolerances of the pattern check.
    neighbours : callable, optional
        ``neighbours(i) -> (int, int)`` as above; None breaks no tie.

    Returns
    -------
    verdict : list of (bool, str)
        Per dash: accepted, and the reason when rejected.
    accepted_lines : list of list of int
        Dash lines (indices into ``dashes``) all of whose dashes were accepted.
    """
    groups = _lines(dashes, std, p)
    group_of = {i: g for g in groups for i in g}

    def evidence(group):
        if not neighbours:
            return 0, 0
        counts = [neighbours(i) for i in group]
        return sum(e for e, _ in counts), sum(s for _, s in counts)

    verdict = [(True, "")] * len(dashes)
    for i, a in enumerate(dashes):
        for j, b in enumerate(dashes):
            if i == j or group_of[i] is group_of[j]:
                continue
            if conflicts(b, a, std, p) or conflicts(a, b, std, p):
                gi, gj = group_of[i], group_of[j]
                if len(gj) > len(gi):
                    verdict[i] = (False, "off the pattern of the dash line beside it")
                elif len(gj) == len(gi):
                    (ei, si), (ej, sj) = evidence(gi), evidence(gj)
                    if ei > ej:
                        verdict[i] = (False, "off the pattern: the scan shows no dash where its pattern needs one")
                    elif ei == ej and si < sj:
                        verdict[i] = (False, "off the pattern: the scan shows a dash one period from the dash beside "
                                             "it, none from this one")
                    elif ei == ej and si == sj:
                        verdict[i] = (False, "ambiguous: another dash off its pattern lies beside it")
    accepted_lines = [g for g in groups if all(verdict[i][0] for i in g)]
    return verdict, accepted_lines


def _pose_along(line: list[Candidate], s: float):
    """Centre and heading at arclength ``s`` along a dash line (interpolated between its dashes,
    extrapolated along the end dash's heading beyond them)."""
    if len(line) == 1:
        c = line[0]
        return c.centre + s * np.array([np.cos(c.heading), np.sin(c.heading)]), c.heading
    u0 = np.array([np.cos(line[0].heading), np.sin(line[0].heading)])
    pos = np.array([(c.centre - line[0].centre) @ u0 for c in line])
    order = np.argsort(pos)
    pos = pos[order]
    cs = [line[k] for k in order]
    heads = np.unwrap(np.array([c.heading for c in cs]) * 2) / 2
    # a heading that flips by pi between dashes would break the interpolation: align to the first
    heads = heads[0] + _wrap(heads - heads[0])
    if s <= pos[0] or s >= pos[-1]:
        end = 0 if s <= pos[0] else -1
        c, d = cs[end], s - pos[end]
        h = heads[end]
        # continue along the curve: heading changes at the line's mean rate
        rate = (heads[-1] - heads[0]) / max(pos[-1] - pos[0], 1e-9)
        hm = h + rate * d / 2
        return c.centre + d * np.array([np.cos(hm), np.sin(hm)]), float(h + rate * d)
    k = int(np.searchsorted(pos, s) - 1)
    t = (s - pos[k]) / max(pos[k + 1] - pos[k], 1e-9)
    return cs[k].centre * (1 - t) + cs[k + 1].centre * t, float(heads[k] * (1 - t) + heads[k + 1] * t)


def predict_missing(line: list[Candidate], std: MarkingStandard, p: MarkingParams, covered_share,
                    occupied) -> list[tuple[np.ndarray, float]]:
    """(centre, heading) of each dash the line's pattern puts where no accepted dash is, inside the
    scan (``covered_share(centre, heading)`` >= min_coverage) and not ``occupied(centre)``.

    Parameters
    ----------
    line : list of Candidate
        The accepted dashes of one line.
    std : MarkingStandard
        The pattern's period.
    p : MarkingParams
        ``min_coverage``: scanned share a predicted dash needs.
    covered_share : callable
        ``covered_share(centre, heading) -> float``, the scanned share of a dash there.
    occupied : callable
        ``occupied(centre) -> bool``, True where another marking lies.

    Returns
    -------
    list of (ndarray, float)
        Plan centre (2,) and heading (rad) of each predicted missing dash, one period before the
        first to one after the last.
    """
    u0 = np.array([np.cos(line[0].heading), np.sin(line[0].heading)])
    pos = sorted(float((c.centre - line[0].centre) @ u0) for c in line)
    first, last = pos[0], pos[-1]
    steps = np.arange(first - std.period, last + std.period + 1e-6, std.period)
    out = []
    for s in steps:
        if min(abs(s - q) for q in pos) < std.period / 2:
            continue
        centre, heading = _pose_along(line, float(s))
        if occupied(centre):
            continue
        if covered_share(centre, heading) >= p.min_coverage:
            out.append((centre, float(_wrap(heading))))
    return out


def zebra_rows(bars: list[Candidate], std: MarkingStandard, p: MarkingParams) -> list[bool]:
    """Which zebra-shaped candidates stand in a row: a parallel bar beside them 1-3 whole bar + gap
    steps away across the bars (within 0.15 m), level with them along (within 0.5 m).

    Parameters
    ----------
    bars : list of Candidate
        Candidates whose shape is a zebra bar's.
    std : MarkingStandard
        Bar width and gap.
    p : MarkingParams
        Heading tolerance (three times it for bars).

    Returns
    -------
    list of bool
        Accepted, per bar.
    """
    step = std.zebra_width + std.zebra_gap
    ok = [False] * len(bars)
    for i, a in enumerate(bars):
        u = np.array([np.cos(a.heading), np.sin(a.heading)])
        for j, b in enumerate(bars):
            if i == j or abs(float(_wrap(b.heading - a.heading))) > np.radians(3 * p.heading_tolerance_deg):
                continue
            d = b.centre - a.centre
            along, across = abs(float(d @ u)), abs(float(d @ np.array([-u[1], u[0]])))
            k = round(across / step)
            if k >= 1 and k <= 3 and abs(across - k * step) <= 0.15 and along <= 0.5:
                ok[i] = True
                break
    return ok
