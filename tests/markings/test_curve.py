"""Dash lines on a curving road: the next dash found along the curve, a dash inside a white patch
placed by the pattern, and a tie between a real dash and a false one beside it broken by what the
scan shows one period on."""
from __future__ import annotations

import numpy as np

from curbside.cloud import Cloud
from curbside.markings import MarkingParams, extract_markings

from .scenes import ASPHALT, PAINT

ORIGIN = np.array([100.0, 50.0])
RADIUS = 60.0  # the simulator's tightest curve


def _pose(s, d=0.0, radius=RADIUS):
    """Plan points (..., 2) and headings at arclength ``s`` along the line, ``d`` to its left (a
    left curve of ``radius``; ``radius=None``: straight along x)."""
    s, d = np.asarray(s, dtype=np.float64), np.asarray(d, dtype=np.float64)
    if radius is None:
        return ORIGIN + np.stack([s + 0 * d, d + 0 * s], axis=-1), 0.0 * s
    a = s / radius
    return ORIGIN + np.array([0.0, radius]) + (radius - d)[..., None] * np.stack([np.sin(a), -np.cos(a)], axis=-1), a


def _cloud(length, width, paint, radius=RADIUS, spacing=0.014, seed=0):
    """Asphalt points over a road strip along the line (s from 0 to ``length``, d within ``width / 2``);
    ``paint(s, d)`` is True on paint."""
    rng = np.random.default_rng(seed)
    s, d = np.meshgrid(np.arange(0, length, spacing), np.arange(-width / 2, width / 2, spacing))
    s = s.ravel() + rng.uniform(0, spacing, s.size)
    d = d.ravel() + rng.uniform(0, spacing, d.size)
    xy, _ = _pose(s, d, radius)
    rgb = np.where(paint(s, d)[:, None], PAINT, ASPHALT) * rng.normal(1.0, 0.03, (len(s), 3))
    z = 2.0 + 0.01 * s + rng.normal(0, 0.003, s.size)
    return Cloud(np.column_stack([xy, z]), {"rgb": np.clip(rgb, 0, 65535).astype(np.uint16)})


def _dash(s, d, s0, d0=0.0):
    return (np.abs(s - s0) <= 1.5) & (np.abs(d - d0) <= 0.075)


def _at(result, s, d=0.0, status="accepted", radius=RADIUS):
    c, _ = _pose(s, d, radius)
    return [m for m in result.markings if m.status == status and m.kind == "dash"
            and np.hypot(*(m.centroid[:2] - c)) < 0.3]


def test_the_next_dash_inside_a_white_patch_is_found_along_the_curve():
    # dashes at 6 and 18 m; a white patch (0.9 x 0.5 m, too small for markings.fused to split it
    # off) painted over the second's near end makes one blob of it that no shape check accepts
    def paint(s, d):
        patch = (s >= 16.0) & (s <= 16.9) & (d >= -0.2) & (d <= 0.3)
        return _dash(s, d, 6.0) | _dash(s, d, 18.0) | patch

    # one period along the first dash's own heading lies 1.2 m off the curve: bare road
    straight = _pose(6.0)[0] + 12.0 * np.array([np.cos(_pose(6.0)[1]), np.sin(_pose(6.0)[1])])
    assert np.hypot(*(straight - _pose(18.0)[0])) > 1.0
    result = extract_markings(_cloud(24.0, 3.0, paint))
    assert _at(result, 6.0), [(m.kind, m.status, m.reason) for m in result.markings]
    (second,) = _at(result, 18.0)
    assert "pattern" in second.reason
    assert abs(np.degrees(second.heading - _pose(18.0)[1])) < 1.0


def test_a_false_dash_beside_the_line_does_not_take_the_patch_for_its_neighbour():
    # as above, and a false dash 1.1 m beside the first: both lone, both shaped alike; an arc from the
    # false one reaches the wide patch only across it, so the scan shows the real one's neighbour only
    def paint(s, d):
        patch = (s >= 16.0) & (s <= 16.9) & (d >= -0.2) & (d <= 0.3)
        return _dash(s, d, 6.0) | _dash(s, d, 18.0) | patch | _dash(s, d, 6.8, 1.1)

    result = extract_markings(_cloud(24.0, 3.6, paint))
    assert _at(result, 6.0) and _at(result, 18.0), [(m.kind, m.status, m.reason) for m in result.markings]
    assert _at(result, 6.8, 1.1, "rejected")


def test_a_tie_goes_to_the_dash_whose_next_dash_the_scan_end_cuts():
    # a straight road scanned from 0 to 19.6 m: the real dash at 8 m, its next one at 20 m partly
    # seen (1.1 m of it), a false dash 1.2 m beside the real one (as the perturbed scans paint them);
    # the places one period back lie outside the scan, so neither has an empty neighbour
    def paint(s, d):
        return _dash(s, d, 8.0) | _dash(s, d, 20.0) | _dash(s, d, 8.5, 1.2)

    cloud = _cloud(19.6, 4.0, paint, radius=None)
    result = extract_markings(cloud)
    assert _at(result, 8.0, radius=None), [(m.kind, m.status, m.reason, m.centroid) for m in result.markings]
    (fake,) = _at(result, 8.5, 1.2, "rejected", radius=None)
    # refused for the paint the scan shows from the real one, or (arcs that bend 1.2 m towards the
    # line reach scanned bare road past the scan's end) for the bare road it shows from the fake
    assert "one period" in fake.reason or "no dash where its pattern needs one" in fake.reason
    # two dashes alike, side by side, with bare road where their next dashes would be partly seen:
    # the scan tells them apart in nothing and speaks against both, so both are refused
    result = extract_markings(_cloud(19.6, 4.0, lambda s, d: _dash(s, d, 8.0) | _dash(s, d, 8.0, 1.2), radius=None),
                              MarkingParams())
    assert not [m for m in result.markings if m.status == "accepted" and m.kind == "dash"]


def test_a_lone_dash_is_refused_where_the_scan_end_shows_bare_road_one_period_on():
    # the place one period on is a third scanned (the scan ends at 19.6 m) and bare: a real line's
    # next dash would show paint there; with its next dash painted, the same dash stands
    bare = extract_markings(_cloud(19.6, 3.0, lambda s, d: _dash(s, d, 8.0), radius=None))
    assert not [m for m in bare.markings if m.status == "accepted" and m.kind == "dash"]
    (lone,) = _at(bare, 8.0, status="rejected", radius=None)
    assert "one period" in lone.reason
    cut = extract_markings(_cloud(19.6, 3.0, lambda s, d: _dash(s, d, 8.0) | _dash(s, d, 20.0), radius=None))
    assert _at(cut, 8.0, radius=None)
