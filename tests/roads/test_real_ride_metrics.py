"""The scoring of benchmarks/real_ride.py on a known plan: the figures it reports can be trusted."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "real_ride.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("real_ride_bench", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _street(bench):
    """Road for y < 3, sidewalk 3-6 m, a wall beyond; 0-20 m along x."""
    x, y = np.meshgrid(np.arange(0.05, 20, 0.1), np.arange(-6, 8, 0.1))
    xy = np.column_stack([x.ravel(), y.ravel()])
    cls = np.where(xy[:, 1] < 3.0, bench.ROAD, np.where(xy[:, 1] < 6.0, bench.SIDEWALK, bench.OFF))
    grid = bench.Grid(xy)
    return grid, grid.majority(xy, cls)


def test_a_curb_line_on_the_kerb_scores_zero_and_one_a_metre_off_scores_a_metre(bench):
    grid, truth = _street(bench)
    kerb = bench.kerb_points(grid, truth)
    assert len(kerb) and np.allclose(kerb[:, 1], 3.0, atol=0.11)
    line = lambda y: [{"geometry": {"coordinates": [[1.0, y, 0.0], [19.0, y, 0.0]]}}]
    on = bench.curb_scores(line(3.0), kerb)
    off = bench.curb_scores(line(4.0), kerb)
    assert on["median_m"] < 0.12 and on["kerb_recall"] > 0.85
    assert abs(off["median_m"] - 1.0) < 0.12 and off["kerb_recall"] == 0.0


def test_the_sidewalk_polygon_iou_is_one_on_the_sidewalk_and_half_when_half_wide(bench):
    grid, truth = _street(bench)
    poly = lambda y1: [{"geometry": {"coordinates": [[[0, 3], [20, 3], [20, y1], [0, y1], [0, 3]]]}}]
    scored = truth > 0
    full = bench.polygon_cells(grid, poly(6.0))
    half = bench.polygon_cells(grid, poly(4.5))
    walk = (truth == bench.SIDEWALK) & scored
    assert bench.iou(full & scored, walk) > 0.95
    assert abs(bench.iou(half & scored, walk) - 0.5) < 0.05
