"""The plan k-nearest search on a grid (curbside.ground.neighbours) that SMRF's plane refinement and the
terrain-segment test use: exact against brute force, ties in the order of the points' numbers, and the
refinement's labels equal to those of scipy's cKDTree on real samples (whose quantised coordinates tie)."""
from __future__ import annotations

import numpy as np
import pytest

import curbside
from curbside.ground.neighbours import PlanNeighbours

from ..conftest import shared_file


def _brute(xy, queries, k):
    d2 = ((queries[:, None, :] - xy[None, :, :]) ** 2).sum(-1)
    return np.array([np.lexsort((np.arange(len(xy)), row))[:k] for row in d2])


@pytest.mark.parametrize("spread", ["uniform", "clustered", "on a lattice (ties)"])
def test_the_k_nearest_are_exact_nearest_first_ties_by_number(spread):
    rng = np.random.default_rng(3)
    if spread == "uniform":
        xy = rng.uniform(0, 50, (1500, 2))
    elif spread == "clustered":  # dense spots and an empty middle: rings grow far for some queries
        xy = np.concatenate([rng.normal((5, 5), 0.3, (700, 2)), rng.normal((45, 40), 2.0, (700, 2)),
                             rng.uniform(0, 50, (20, 2))])
    else:
        xy = np.stack(np.meshgrid(np.arange(30.0), np.arange(30.0)), -1).reshape(-1, 2) * 0.5
    queries = np.concatenate([xy[::7], rng.uniform(xy.min(0), xy.max(0), (50, 2))])
    got = PlanNeighbours(xy).query(queries, 13)
    assert np.array_equal(got, _brute(xy, queries, 13))


def test_a_query_outside_the_points_and_k_equal_to_their_number():
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0], [5.0, 5.0]])
    assert PlanNeighbours(xy).query(np.array([[-3.0, -1.0], [9.0, 9.0]]), 4).tolist() == [[0, 1, 2, 3], [3, 2, 1, 0]]


@pytest.mark.parametrize("name", ["isprs/samp11-utm.laz", "ahn/ahn_2386_9702.laz"])
def test_the_plane_refinement_labels_as_with_a_kd_tree(name):
    """samp11's coordinates tie at the 13th neighbour for 47 points, where cKDTree and the grid may pick another
    point at the same distance: the refined labels are still the same, every point."""
    from scipy.spatial import cKDTree

    from curbside.ground.smrf import _plane_keep, refine_ground

    xyz = np.ascontiguousarray(curbside.read(shared_file(name)).xyz)
    low = xyz[:, 2] < np.quantile(xyz[:, 2], 0.9)  # a ground-like mask with objects' lower parts in it
    ground = np.flatnonzero(low)
    _, idx = cKDTree(xyz[ground, :2]).query(xyz[ground, :2], k=13)
    keep = np.ones(len(ground), dtype=bool)
    _plane_keep(xyz, ground, np.arange(len(ground)), np.ascontiguousarray(idx), 0.5, 1.25, keep)
    expected = low.copy()
    expected[ground[~keep]] = False
    got = refine_ground(xyz, low, 12, 0.5, 1.25)
    assert (~keep).sum() > 100 and np.array_equal(got, expected)
