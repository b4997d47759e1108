"""Dashes fused with a zebra bar: split from the bar (markings.fused) or placed by the pattern."""
from __future__ import annotations

import numpy as np
import pytest

from curbside.markings import MarkingParams, extract_markings

from .scenes import painted_cloud, rect, road

HEADING = np.radians(12.0)
ORIGIN = np.array([100.0, 50.0])


def _scene(bar_along, bar_across, extra=()):
    """Dashes centred 6 and 18 m along the line; a row of three zebra bars (3 x 0.5 m, 1 m apart
    across) centred ``bar_along`` m along, the first ``bar_across`` m across the line."""
    xy, z, u, v = road(length=27.0, width=3.0, heading=HEADING)
    dashes = [rect(ORIGIN + s * u, HEADING, 3.0, 0.15) for s in (6.0, 18.0)]
    bars = [rect(ORIGIN + bar_along * u + (bar_across + k) * v, HEADING, 3.0, 0.5) for k in (0.0, 1.0, -1.0)]
    return painted_cloud(xy, z, dashes + bars + list(extra)), dashes, bars, u, v


def _near(result, poly, status="accepted", kind=None):
    c = poly.mean(axis=0)
    return [m for m in result.markings if m.status == status and (kind is None or m.kind == kind)
            and np.hypot(*(m.centroid[:2] - c)) < 0.5]


@pytest.mark.parametrize("bar_along, bar_across", [(19.2, 0.05), (19.2, 0.25), (16.0, -0.2), (20.5, 0.3)])
def test_a_dash_fused_with_a_zebra_bar_is_split_from_it(bar_along, bar_across):
    cloud, dashes, bars, u, v = _scene(bar_along, bar_across)
    whole = extract_markings(cloud, MarkingParams(split_fused=False, accept_worn=False))
    assert not _near(whole, dashes[1], kind="dash"), "the scene must fuse the dash with the bar"
    result = extract_markings(cloud)
    (dash,) = _near(result, dashes[1], kind="dash")
    assert np.hypot(*(dash.centroid[:2] - dashes[1].mean(axis=0))) < 0.05
    assert abs(dash.length - 3.0) < 0.1 and abs(dash.width - 0.15) < 0.03
    # the two corners at the free end are painted ends, the two inside the bar are not
    assert dash.painted_corners.sum() == 2
    free_end = 16.5 if bar_along > 18.0 else 19.5
    along = (dash.corners[dash.painted_corners, :2] - ORIGIN) @ u
    # found where the brightness falls to mid-level (the moment fit of the split's pixels was 1-4 cm off)
    assert np.all(np.abs(along - free_end) < 0.01)
    # what is left of the blob is the bar, a zebra bar of its row
    assert _near(result, bars[0], kind="other"), [(m.kind, m.status, m.reason) for m in result.markings]


def test_a_dash_hidden_in_a_bar_is_placed_by_the_pattern():
    cloud, dashes, bars, _, _ = _scene(18.1, 0.05)  # only 0.1 m of the dash shows beyond the bar
    (dash,) = _near(extract_markings(cloud), dashes[1], kind="dash")
    assert "pattern" in dash.reason and not dash.painted_corners.any()
    assert np.hypot(*(dash.centroid[:2] - dashes[1].mean(axis=0))) < 0.05


def test_an_arrow_is_not_split_into_a_dash():
    xy, z, u, v = road(length=27.0, width=3.0, heading=HEADING)
    o = ORIGIN - 1.0 * v
    shaft, head_l, head_w, w = 2.6, 0.8, 0.6, 0.15
    pts = [(-shaft / 2, -w / 2), (shaft / 2, -w / 2), (shaft / 2, -head_w / 2), (shaft / 2 + head_l, 0),
           (shaft / 2, head_w / 2), (shaft / 2, w / 2), (-shaft / 2, w / 2)]
    arrow = np.array([o + 12.0 * u + a * u + b * v for a, b in pts])
    dashes = [rect(ORIGIN + s * u, HEADING, 3.0, 0.15) for s in (6.0, 18.0)]
    result = extract_markings(painted_cloud(xy, z, dashes + [arrow]))
    assert not _near(result, arrow), [(m.kind, m.status, m.reason) for m in _near(result, arrow, "rejected")]
    assert all(_near(result, d, kind="dash") for d in dashes)
