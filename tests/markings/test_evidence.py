"""The pattern check's evidence on hand-made masks: a worn neighbour is no bare road (no bare stretch
longer than worn_bin_length, wherever it falls), a wide patch shows no dash, an arc swerving onto a
zebra bar from bare road finds no paint, and two dash lines the evidence ties are both refused."""
from __future__ import annotations

import numpy as np

from curbside.markings import MarkingParams
from curbside.markings.arc import longest_bare
from curbside.markings.candidate import Candidate
from curbside.markings.neighbours import neighbour_evidence
from curbside.markings.pattern import validate_dashes

from .test_neighbours import _box, _dash, _raster


def _worn(raster, x0, x1, y=0.0, patch=0.08, step=0.3):
    """A dash's paint worn to patches: ``patch`` m of every ``step`` m along it."""
    mask = np.zeros(raster.shape, bool)
    for a in np.arange(x0, x1 - 1e-9, step):
        mask |= _box(raster, a, a + patch, y - 0.075, y + 0.075)
    return mask


def test_a_neighbour_worn_past_a_worn_dash_is_no_evidence_against_the_pattern():
    raster = _raster(x0=0.0)
    covered = np.ones(raster.shape, bool)
    dash = _box(raster, 2.5, 5.5, -0.075, 0.075)
    p = MarkingParams()
    # 12 m on, bare road: evidence against
    assert neighbour_evidence([_dash(4.0)], [], raster, covered, p.pattern, p, dash)(0) == (1, 0)
    # worn to about a quarter of its paint, patchy but along the whole dash: neither
    white = dash | _worn(raster, 14.5, 17.5)
    assert neighbour_evidence([_dash(4.0)], [], raster, covered, p.pattern, p, white)(0) == (0, 0)
    # the same paint on half of the place only (a patch, not a worn dash): bare road still
    white = dash | _worn(raster, 14.5, 16.0)
    assert neighbour_evidence([_dash(4.0)], [], raster, covered, p.pattern, p, white)(0) == (1, 0)


def _gapped(raster, x0, x1, gaps, y=0.0):
    """A line's paint from ``x0`` to ``x1`` with bare gaps (a, b)."""
    mask = _box(raster, x0, x1, y - 0.075, y + 0.075)
    for a, b in gaps:
        mask &= ~_box(raster, a, b, -1.0, 1.0)
    return mask


def test_longest_bare_is_the_longest_scanned_gap_wherever_it_falls():
    raster = _raster(x0=0.0)
    covered = np.ones(raster.shape, bool)
    std = MarkingParams().pattern
    white = _gapped(raster, 14.5, 17.5, [(15.0, 15.25), (16.05, 16.45)])
    assert abs(longest_bare(raster, white, covered, np.array([16.0, 0.0]), 0.0, std) - 0.4) <= 0.05 + 1e-9
    # the scan's edge is no bare road: an unscanned gap does not count
    covered &= ~_box(raster, 16.0, 16.5, -1.0, 1.0)
    assert abs(longest_bare(raster, white, covered, np.array([16.0, 0.0]), 0.0, std) - 0.25) <= 0.05 + 1e-9


def test_a_worn_neighbour_is_bare_road_only_with_a_bare_stretch_longer_than_worn_bin_length():
    raster = _raster(x0=0.0)
    covered = np.ones(raster.shape, bool)
    dash = _box(raster, 2.5, 5.5, -0.075, 0.075)
    p = MarkingParams()
    # worn patches 0.08 m of every 0.3 m (gaps 0.22 m): a worn dash, evidence neither way
    white = dash | _worn(raster, 14.5, 17.5)
    assert neighbour_evidence([_dash(4.0)], [], raster, covered, p.pattern, p, white)(0) == (0, 0)
    # worn almost bare over 0.6 m but for two specks 0.3 m apart: no stretch longer than worn_bin_length
    # is bare, though a stretch around a speck is under 5 % white: still a worn dash
    specks = _box(raster, 15.43, 15.47, 0.055, 0.095) | _box(raster, 15.73, 15.77, 0.055, 0.095)
    white = dash | (_worn(raster, 14.5, 17.5) & ~_box(raster, 15.4, 15.98, -1.0, 1.0)) | specks
    assert neighbour_evidence([_dash(4.0)], [], raster, covered, p.pattern, p, white)(0) == (0, 0)
    # the same paint with 0.6 m of it gone in one piece: no worn dash there, bare road
    white = dash | (_worn(raster, 14.5, 17.5) & ~_box(raster, 15.5, 16.1, -1.0, 1.0))
    assert neighbour_evidence([_dash(4.0)], [], raster, covered, p.pattern, p, white)(0) == (1, 0)


def test_a_wide_patch_at_the_neighbour_place_shows_no_dash():
    raster = _raster(x0=0.0)
    covered = np.ones(raster.shape, bool)
    dash = _box(raster, 2.5, 5.5, -0.075, 0.075)
    p = MarkingParams()
    # a real next dash is seen
    white = dash | _box(raster, 14.5, 17.5, -0.075, 0.075)
    assert neighbour_evidence([_dash(4.0)], [], raster, covered, p.pattern, p, white)(0) == (0, 1)
    # a 0.4 m wide strip over 1.8 m of the place is white over more than half of the line's
    # rectangle, but spreads beyond it: no dash there
    white = dash | _box(raster, 15.0, 16.8, -0.2, 0.2)
    assert neighbour_evidence([_dash(4.0)], [], raster, covered, p.pattern, p, white)(0) == (1, 0)


def test_bare_road_between_zebra_bars_is_no_paint_though_an_arc_reaches_a_bar():
    raster = _raster(x0=0.0, y0=-3.0, y1=4.0)
    covered = np.ones(raster.shape, bool)
    # zebra bars 3 x 0.5 m along the road at y = 0, 1, 2 (gaps of 0.5 m), 14.5-17.5 m along
    bars = [(np.array([16.0, y]), 0.0, 3.0, 0.5) for y in (0.0, 1.0, 2.0)]
    zebra = np.zeros(raster.shape, bool)
    for c, _, length, width in bars:
        zebra |= _box(raster, c[0] - length / 2, c[0] + length / 2, c[1] - width / 2, c[1] + width / 2)
    p = MarkingParams()
    # a dash at y = 0.5: 12 m on the straight place lies in the gap between two bars, bare road
    white = zebra | _box(raster, 2.5, 5.5, 0.425, 0.575)
    assert neighbour_evidence([_dash(4.0, 0.5)], [], raster, covered, p.pattern, p, white, others=bars)(0) == (1, 0)
    # a dash at y = 0: its place lies on a bar (a dash may be painted inside it): neither
    white = zebra | _box(raster, 2.5, 5.5, -0.075, 0.075)
    assert neighbour_evidence([_dash(4.0)], [], raster, covered, p.pattern, p, white, others=bars)(0) == (0, 0)


def _cand(x, y, heading_deg):
    h = np.radians(heading_deg)
    return Candidate(np.array([x, y]), 3.0, 0.15, h, 0.45, 1.0, 4, 1.0, False, np.zeros((0, 2), np.int64))


def test_two_dash_lines_the_evidence_ties_are_both_refused():
    # two 2-dash lines on one lateral line, 5.3 m out of phase; each sees its partner, nothing else
    p = MarkingParams()
    dashes = [_cand(0.0, 0.0, 0.0), _cand(12.0, 0.0, 0.0), _cand(5.3, 0.0, 0.0), _cand(17.3, 0.0, 0.0)]
    verdict, lines = validate_dashes(dashes, p.pattern, p, lambda i: (0, 1))
    assert [v[0] for v in verdict] == [False] * 4 and "ambiguous" in verdict[0][1] and not lines
    # one more place with a dash seen beside the first line breaks the tie for it
    verdict, lines = validate_dashes(dashes, p.pattern, p, lambda i: (0, 2 if i == 0 else 1))
    assert [v[0] for v in verdict] == [True, True, False, False] and sorted(map(sorted, lines)) == [[0, 1]]
