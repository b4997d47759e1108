"""What the scan shows one period from a dash (markings.neighbours.neighbour_evidence), on hand-made
masks: coverage judged along the arcs the road allows, and a dash touching a zebra bar seen."""
from __future__ import annotations

import numpy as np

from curbside.markings import MarkingParams
from curbside.markings.candidate import Candidate
from curbside.markings.neighbours import neighbour_evidence
from curbside.markings.raster import TopDownRaster

RES = 0.02


def _raster(x0=-2.0, x1=30.0, y0=-3.0, y1=3.0):
    nx, ny = int(round((x1 - x0) / RES)), int(round((y1 - y0) / RES))
    count = np.ones((ny, nx), np.int32)
    return TopDownRaster(np.array([x0, y0]), RES, count, np.zeros((ny, nx, 3), np.float32),
                         np.zeros((ny, nx), np.float32))


def _box(raster, x0, x1, y0, y1):
    """Boolean mask of the pixels whose centres lie in the box."""
    ny, nx = raster.shape
    cols, rows = np.meshgrid(np.arange(nx), np.arange(ny))
    xy = raster.to_xy(cols.ravel(), rows.ravel())
    x, y = xy[:, 0].reshape(ny, nx), xy[:, 1].reshape(ny, nx)
    return (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)


def _dash(x, y=0.0):
    return Candidate(np.array([x, y]), 3.0, 0.15, 0.0, 0.45, 1.0, 4, 1.0, False, np.zeros((0, 2), np.int64))


def test_a_bare_place_on_the_curve_counts_where_the_straight_place_is_unscanned():
    # a lone dash at x = 4; 12 m on, the straight place (16, 0) is a hole in the scan, but the arcs
    # of a 40-60 m curve end 1.2-1.8 m to the side, on scanned bare road; behind it the raster ends
    raster = _raster(x0=0.0)
    white = _box(raster, 2.5, 5.5, -0.075, 0.075)
    covered = ~_box(raster, 14.0, 18.0, -0.4, 0.4)
    p = MarkingParams()
    evidence = neighbour_evidence([_dash(4.0)], [], raster, covered, p.pattern, p, white)
    assert evidence(0) == (1, 0)
    # nowhere scanned beside the hole either: no evidence against the pattern
    covered = ~_box(raster, 14.0, 18.0, -2.5, 2.5)
    assert neighbour_evidence([_dash(4.0)], [], raster, covered, p.pattern, p, white)(0) == (0, 0)


def test_a_dash_touching_a_zebra_bar_is_seen_from_its_neighbour():
    # dashes at 4 and 16 m; a zebra bar (3 x 0.5 m) runs on from the second's end, painted as one blob
    raster = _raster()
    white = (_box(raster, 2.5, 5.5, -0.075, 0.075) | _box(raster, 14.5, 17.5, -0.075, 0.075)
             | _box(raster, 17.4, 20.4, -0.25, 0.25))
    covered = np.ones(raster.shape, bool)
    bar = (np.array([18.9, 0.0]), 0.0, 3.0, 0.5)
    p = MarkingParams()
    dashes = [_dash(4.0), _dash(16.0)]
    evidence = neighbour_evidence(dashes, [], raster, covered, p.pattern, p, white, others=[bar])
    # the first sees the second (a dash of its own, though it touches the bar); behind the first
    # the scan shows bare road (x = -8 lies beyond the raster: no evidence)
    assert evidence(0) == (0, 1)
    # the bar's paint alone, where no dash-shaped candidate stands, counts neither way
    evidence = neighbour_evidence([dashes[0]], [], raster, covered, p.pattern, p, white, others=[bar])
    assert evidence(0) == (0, 0)
