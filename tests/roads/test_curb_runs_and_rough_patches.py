"""Behaviours added for real 64-beam junction scans (SemanticKITTI 00/000000), on synthetic geometry.

* a curb that runs consistently over several segments keeps its own position even when the fitted
  curb line (grown from the segments nearest the sensor) says otherwise: at a junction or a
  widening the road's edge really moves;
* a sidewalk interrupted by a rough patch (a tree pit, a drain, a bike rack) resumes behind it at
  its own level, while ground at another level behind rough terrain does not become sidewalk.
"""
from __future__ import annotations

import numpy as np

from curbside import Cloud, classes
from curbside.roads.curbs import consistent_curb_runs
from curbside.roads.params import SplitParams
from curbside.roads.split import split_frame

from .synthetic import jittered_grid


def _grid(x0=-40.0, x1=40.0, y0=-12.0, y1=12.0, step=0.15, seed=0):
    return jittered_grid(x0, x1, y0, y1, step, seed)


def _split(x, y, z):
    cloud = Cloud(np.column_stack([x, y, z]))
    return split_frame(cloud, np.ones(x.size, bool), SplitParams(), axis=np.array([1.0, 0.0]))


def test_consistent_curb_runs_marks_runs_not_lone_segments():
    curb = np.array([4.5, 4.5, 4.4, np.nan, 3.0, 3.1, 3.0, 3.2, 6.0, 3.1, np.nan])
    runs = consistent_curb_runs(curb)
    assert runs.tolist() == [True, True, True, False, True, True, True, True, False, False, False]


def test_curb_that_moves_for_good_is_not_pulled_onto_the_fitted_line():
    # Left curb at 4.5 m behind the sensor (x < 4) and 3.0 m ahead: the road narrows after a junction
    # mouth. The segments nearest the sensor are mostly the wide part, so a fit grown from them is 4.5.
    x, y, rng = _grid()
    curb = np.where(x < 4.0, 4.5, 3.0)
    z = rng.normal(0, 0.005, x.size)
    walk = (y >= curb) & (y < curb + 3.0)
    z[walk] += 0.12
    beyond = y >= curb + 3.0
    z[beyond] += 0.12 + rng.normal(0, 0.06, beyond.sum())  # rough terrain behind the sidewalk
    right = y < -3.5
    z[right] += 0.12
    res = _split(x, y, z)
    cls = res.classification
    ahead = (x > 8) & (x < 30) & (y > 3.3) & (y < 4.2)  # sidewalk ahead, road behind
    behind = (x < -8) & (x > -30) & (y > 3.3) & (y < 4.2)
    assert np.mean(cls[ahead] == classes.SIDEWALK) > 0.9
    assert np.mean(cls[behind] == classes.ROAD) > 0.9


def _pit_street(behind_level: float):
    """Left: road to 3 m, curb 0.12 m, paving 3.0-4.5 m, a rough patch 4.5-5.5 m, then ground at
    ``behind_level`` above the paving from 5.5 to 8 m."""
    x, y, rng = _grid(y0=-6.0)
    z = rng.normal(0, 0.005, x.size)
    z[y >= 3.0] += 0.12
    pit = (y >= 4.5) & (y < 5.5)
    z[pit] += rng.normal(0, 0.08, pit.sum())
    z[y >= 5.5] += behind_level
    z[y >= 8.0] += rng.normal(0, 0.08, (y >= 8.0).sum())
    z[y < -3.0] += 0.12
    return x, y, _split(x, y, z).classification


def test_sidewalk_resumes_behind_a_rough_patch_at_its_own_level():
    x, y, cls = _pit_street(0.0)
    before = (np.abs(x) < 25) & (y > 3.3) & (y < 4.3)
    after = (np.abs(x) < 25) & (y > 5.8) & (y < 7.7)
    assert np.mean(cls[before] == classes.SIDEWALK) > 0.9
    assert np.mean(cls[after] == classes.SIDEWALK) > 0.8


def test_ground_at_another_level_behind_rough_terrain_is_not_sidewalk():
    x, y, cls = _pit_street(0.15)  # 15 cm above the paving: a planter bed, a terrace
    after = (np.abs(x) < 25) & (y > 5.8) & (y < 7.7)
    assert np.mean(cls[after] == classes.SIDEWALK) < 0.1
