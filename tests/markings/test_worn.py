"""A worn dash where the dash pattern predicts one: accepted when patchy paint runs along all of it."""
from __future__ import annotations

import numpy as np

from curbside.markings import MarkingParams, extract_markings

from .scenes import inside, painted_cloud, rect, road

HEADING = np.radians(12.0)
ORIGIN = np.array([100.0, 50.0])


def _scene(worn_paint=None, blocks=False, wear=0.7, seed=3):
    """An intact dash 6 m along the line and, 12 m on (where the pattern puts the next), either a dash
    whose paint is worn off in 5 cm patches (``wear`` of them), three pieces with 0.4 m gaps (``blocks``:
    73 % of the dash painted, but not along all of it; gaps too wide to join as one worn line), or bare road."""
    xy, z, u, v = road(length=24.0, width=2.0, heading=HEADING)
    intact = rect(ORIGIN + 6.0 * u, HEADING, 3.0, 0.15)
    second = rect(ORIGIN + 18.0 * u, HEADING, 3.0, 0.15)
    polys = [intact]
    if blocks:
        polys += [rect(ORIGIN + a * u, HEADING, n, 0.15) for a, n in ((16.9, 0.8), (18.1, 0.8), (19.2, 0.6))]
    cloud = painted_cloud(xy, z, polys)
    if worn_paint:
        rng = np.random.default_rng(seed)
        a, b = (xy - ORIGIN) @ u, (xy - ORIGIN) @ v
        cell = np.floor(a / 0.05).astype(np.int64) * 1000 + np.floor(b / 0.05).astype(np.int64)
        keys, inverse = np.unique(cell, return_inverse=True)
        kept = rng.uniform(size=len(keys)) >= wear
        on = inside(xy, second) & kept[inverse.ravel()]
        rgb = cloud["rgb"].astype(np.float64)
        rgb[on] = np.array([242, 242, 238]) * 257 * rng.normal(1.0, 0.03, (on.sum(), 3))
        cloud["rgb"] = np.clip(rgb, 0, 65535).astype(np.uint16)
    return cloud, second


def _at(result, poly, status):
    c = poly.mean(axis=0)
    return [m for m in result.markings if m.status == status and np.hypot(*(m.centroid[:2] - c)) < 0.5]


def test_a_worn_dash_the_pattern_predicts_is_accepted_and_keeps_its_neighbour():
    cloud, worn = _scene(worn_paint=True)  # 70 % of the paint worn off, as the simulator's worst
    intact = rect(ORIGIN + 6.0 * np.array([np.cos(HEADING), np.sin(HEADING)]), HEADING, 3.0, 0.15)
    before = extract_markings(cloud, MarkingParams(accept_worn=False))
    assert not _at(before, worn, "accepted"), "the scene must be too worn for the other checks"
    # without the check the worn place even counts against the intact dash's pattern
    assert not _at(before, intact, "accepted")
    result = extract_markings(cloud)
    (dash,) = _at(result, worn, "accepted")
    assert dash.kind == "dash" and "worn" in dash.reason and not dash.painted_corners.any()
    assert np.hypot(*(dash.centroid[:2] - worn.mean(axis=0))) < 0.1
    assert _at(result, intact, "accepted")


def test_paint_with_gaps_along_the_dash_stays_missing_and_bare_road_shows_no_dash():
    cloud, place = _scene(blocks=True)
    result = extract_markings(cloud)
    assert not _at(result, place, "accepted"), [(m.kind, m.status, m.reason) for m in _at(result, place, "accepted")]
    assert _at(result, place, "missing")
    # bare road one period on: no worn dash there, and the lone dash is refused as before
    cloud, place = _scene()
    result = extract_markings(cloud)
    assert not [m for m in result.markings if m.status == "accepted"]


def test_a_predicted_dash_on_a_solid_line_is_not_taken_for_worn_paint():
    # dashes 24 m apart (two periods): the pattern puts one between them, where a solid line runs
    # 0.07 m beside the dash line, so about half of the dash's rectangle is the solid line's paint
    xy, z, u, v = road(length=30.0, width=2.0, heading=HEADING)
    dashes = [rect(ORIGIN + s * u, HEADING, 3.0, 0.15) for s in (3.0, 27.0)]
    solid = rect(ORIGIN + 15.0 * u + 0.07 * v, HEADING, 8.0, 0.15)
    result = extract_markings(painted_cloud(xy, z, dashes + [solid]))
    assert [m for m in result.markings if m.kind == "solid" and m.status == "accepted"]
    place = rect(ORIGIN + 15.0 * u, HEADING, 3.0, 0.15)
    assert not _at(result, place, "accepted"), [(m.kind, m.reason) for m in _at(result, place, "accepted")]
    assert all(_at(result, d, "accepted") for d in dashes)


def _lone_worn_scene(piece_beyond=False):
    """A road scanned from 0 to 19 m: a dash at 6 m with 60 % of its paint worn off in 5 cm patches
    (one blob of a dash's size, too ragged for the shape check) and its next dash at 18 m, cut by
    the scan's end (1 m of it seen); ``piece_beyond``: a 1 m piece of line paint 0.4 m past the worn
    dash's end, as a worn edge line broken into pieces shows."""
    xy, z, u, v = road(length=19.0, width=2.0, heading=HEADING)
    worn = rect(ORIGIN + 6.0 * u, HEADING, 3.0, 0.15)
    polys = [rect(ORIGIN + 18.0 * u, HEADING, 3.0, 0.15)]
    if piece_beyond:
        polys.append(rect(ORIGIN + 8.4 * u, HEADING, 1.0, 0.15))
    cloud = painted_cloud(xy, z, polys)
    rng = np.random.default_rng(3)
    a, b = (xy - ORIGIN) @ u, (xy - ORIGIN) @ v
    cell = np.floor(a / 0.05).astype(np.int64) * 1000 + np.floor(b / 0.05).astype(np.int64)
    keys, inverse = np.unique(cell, return_inverse=True)
    on = inside(xy, worn) & (rng.uniform(size=len(keys)) >= 0.6)[inverse.ravel()]
    rgb = cloud["rgb"].astype(np.float64)
    rgb[on] = np.array([242, 242, 238]) * 257 * rng.normal(1.0, 0.03, (on.sum(), 3))
    cloud["rgb"] = np.clip(rgb, 0, 65535).astype(np.uint16)
    return cloud, worn


def test_a_worn_blob_that_no_dash_line_predicts_is_not_accepted():
    # no whole dash in the scan makes a line to predict it (its next dash is cut by the scan's end):
    # the worn blob stays refused (session 18's rule for it, _lone_worn, recovered one dash on the 45
    # dev walks, the one it was fitted to, and was dropped in session 19); so does a worn edge line's
    # piece beside it
    for piece_beyond in (False, True):
        cloud, worn = _lone_worn_scene(piece_beyond=piece_beyond)
        assert not _at(extract_markings(cloud), worn, "accepted")


def test_a_worn_dash_shortened_by_its_worn_end_takes_the_standards_rectangle():
    from curbside.markings import Marking
    from curbside.markings.params import STANDARDS
    from curbside.markings.pipeline import _placed_worn

    std = STANDARDS["nl"]
    u = np.array([np.cos(HEADING), np.sin(HEADING)])
    # the paint left runs 2.6 m (its front 0.4 m worn off): the true dash starts at its rear end
    blob = np.column_stack([rect(ORIGIN + 1.3 * u, HEADING, 2.6, 0.13), np.full(4, 2.0)])
    m = Marking(blob, np.array([*(ORIGIN + 1.3 * u), 2.0]), 2.6, 0.13, HEADING, "other", "rejected", "rgb")
    # the pattern puts the dash 0.25 m further on than the paint allows: held at the paint's rear end
    placed = _placed_worn(m, ORIGIN + 1.75 * u, std, MarkingParams().worn_end_slack)
    assert placed.length == 3.0 and placed.width == std.line_width
    assert np.allclose(placed.centroid[:2], ORIGIN + 1.5 * u)
    truth = rect(ORIGIN + 1.5 * u, HEADING, 3.0, 0.15)
    assert np.abs(np.sort(placed.corners[:, :2], axis=0) - np.sort(truth, axis=0)).max() < 1e-9
    assert np.allclose(placed.corners[:, 2], 2.0)
    # the rear corners are where the paint ends; the front ones lie past the worn end
    assert placed.painted_corners.tolist() == [True, False, False, True]


def test_the_worn_end_slack_decides_which_placed_corners_are_painted():
    from curbside.markings import Marking
    from curbside.markings.params import STANDARDS
    from curbside.markings.pipeline import _placed_worn

    std = STANDARDS["nl"]
    u = np.array([np.cos(HEADING), np.sin(HEADING)])
    blob = np.column_stack([rect(ORIGIN + 1.3 * u, HEADING, 2.6, 0.13), np.full(4, 2.0)])
    m = Marking(blob, np.array([*(ORIGIN + 1.3 * u), 2.0]), 2.6, 0.13, HEADING, "other", "rejected", "rgb")
    # centred on the paint: each end of the 3 m rectangle lies 0.2 m past the 2.6 m of paint
    assert _placed_worn(m, ORIGIN + 1.3 * u, std, 0.02).painted_corners.tolist() == [False] * 4
    assert _placed_worn(m, ORIGIN + 1.3 * u, std, 0.25).painted_corners.tolist() == [True] * 4
    assert MarkingParams(worn_end_slack=0.25).worn_end_slack == 0.25


def _pieces_scene(gap_at=None):
    """An intact dash 6 m along the line and, 12 m on, a dash worn to 0.07 m pieces every 0.25 m (28 %
    of it white, no bare stretch over 0.2 m); ``gap_at``: three pieces around that station gone (0.68 m bare)."""
    xy, z, u, v = road(length=24.0, width=2.0, heading=HEADING)
    polys = [rect(ORIGIN + 6.0 * u, HEADING, 3.0, 0.15)]
    for s in np.arange(16.5, 19.5 - 0.07 + 1e-9, 0.25):
        if gap_at is None or abs(s + 0.035 - gap_at) > 0.3:
            polys.append(rect(ORIGIN + (s + 0.035) * u, HEADING, 0.07, 0.15))
    return painted_cloud(xy, z, polys), rect(ORIGIN + 18.0 * u, HEADING, 3.0, 0.15)


def test_a_dash_worn_past_worn_min_paint_with_no_bare_stretch_is_accepted_where_the_pattern_predicts_it():
    cloud, worn = _pieces_scene()
    (dash,) = _at(extract_markings(cloud), worn, "accepted")
    assert dash.kind == "dash" and "no bare stretch" in dash.reason
    # with 0.68 m of it bare in one piece the place is bare road: nothing accepted there
    cloud, worn = _pieces_scene(gap_at=18.0)
    assert not _at(extract_markings(cloud), worn, "accepted")
