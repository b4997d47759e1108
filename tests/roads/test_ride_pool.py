"""The ride's worker pool (curbside.roads.pool) and its ground filters: order kept, cores bounded, picklable."""
from __future__ import annotations

import os
import pickle

import numpy as np
import pytest

from curbside import classes
from curbside.cloud import Cloud
from curbside.roads import pool
from curbside.roads.frame_ground import ColumnGround, CorridorGround, ground_function


def test_jobs_come_back_in_order_with_their_context():
    out = list(pool.in_order(lambda j: j * j, ((f"c{k}", k) for k in range(6)), workers=1))
    assert out == [(f"c{k}", k * k) for k in range(6)]


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one core: the ride never starts a pool")
def test_pool_never_exceeds_the_cores(monkeypatch):
    asked = []

    def refuse(workers):
        asked.append(workers)
        raise RuntimeError("no pool in this test")

    monkeypatch.setattr(pool, "process_pool", refuse)
    with pytest.raises(RuntimeError):
        list(pool.in_order(lambda j: j, iter([(0, 0)]), workers=10 ** 9))
    assert asked == [os.cpu_count()]


def test_ground_filters_travel_to_workers_and_column_takes_the_whole_ground_family():
    for method in ("csf", "smrf", "column"):
        f = ground_function(method)
        assert pickle.loads(pickle.dumps(f)) == f
    assert isinstance(ground_function("csf"), CorridorGround)
    codes = np.array([classes.GROUND, classes.ROAD, classes.SIDEWALK, classes.CURB, classes.ROAD_MARKING,
                      classes.BUILDING, classes.UNCLASSIFIED], np.uint8)
    mask = ColumnGround()(Cloud(np.zeros((codes.size, 3)), {"classification": codes}))
    assert mask.tolist() == [True] * 5 + [False] * 2
