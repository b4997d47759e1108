"""A rough cell a sidewalk run kept (a hedge's base on the paving, a cell shared with the road or a
parking bay): only its points at the paving's level are sidewalk."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from curbside import classes
from curbside.roads import strips
from curbside.roads.params import SplitParams
from curbside.roads.strips import StripLabel

from .synthetic import label_points_of

_ROAD, _WALK, _OTHER = StripLabel.ROAD, StripLabel.WALK, StripLabel.OTHER

K = 40
W = 0.25
P = SplitParams()


def _row():
    """Two sides, one segment; on the left road to 2 m, a 0.12 m kerb, paving rising 4 % to 8 m with
    a hedge over 5-5.5 m (two rough strips the run passed over), then other ground."""
    labels = np.zeros((2, 1, K), np.int8)
    labels[0, 0, :8] = _ROAD
    labels[0, 0, 8:32] = _WALK
    labels[0, 0, 32:] = _OTHER
    centers = (np.arange(K) + 0.5) * W
    level = np.zeros((2, 1, K))
    level[0, 0, 8:] = 0.12 + 0.04 * (centers[8:] - 2.0)
    rough = np.full((2, 1, K), 0.005)
    rough[0, 0, 20:22] = 0.15
    level[0, 0, 20:22] += 0.2  # the hedge lifts the cells' medians
    valid = np.ones((2, 1, K), bool)
    return labels, valid, level, rough


def test_rough_walk_surface_interpolates_the_smooth_paving_across_a_rough_cell():
    labels, valid, level, rough = _row()
    out = strips.rough_walk_surface(labels, valid, level, rough, P.roughness_threshold)
    paving = 0.12 + 0.04 * ((np.arange(K) + 0.5) * W - 2.0)
    assert np.allclose(out[0, 0, 20:22], paving[20:22])
    assert np.isnan(out[0, 0, :20]).all() and np.isnan(out[0, 0, 22:]).all()  # smooth or not sidewalk
    assert np.isnan(out[1]).all()
    # A run with fewer than two smooth strips has no paving to read.
    rough[0, 0, 8:31] = 0.15
    assert np.isnan(strips.rough_walk_surface(labels, valid, level, rough, P.roughness_threshold)).all()


def test_points_in_a_rough_sidewalk_cell_are_sidewalk_only_at_the_paving_level():
    labels, valid, level, rough = _row()
    d = np.array([5.1, 5.2, 5.3, 5.4, 4.0, 6.0])
    paving = 0.12 + 0.04 * (d - 2.0)
    # On the paving, a hedge's base 0.1 m above it, a parking bay's surface 0.1 m below it; the
    # smooth strips keep their points whatever their height within the obstacle limit.
    h = paving + np.array([0.01, 0.10, -0.10, -0.01, 0.08, -0.08])
    n = d.size
    curb = np.full((2, 1), 2.0)
    present = np.zeros((2, 1), bool)
    present[0] = True
    road_ref = np.zeros((2, 1))
    walk_level = np.full((2, 1), 0.12)

    def label(cells):
        return label_points_of(d, h, labels, curb, present, road_ref, walk_level, p=P, cells=cells)

    out = label(SimpleNamespace(valid=valid, level=level, rough=rough))
    assert out[0] == classes.SIDEWALK and out[3] == classes.SIDEWALK
    assert out[1] != classes.SIDEWALK and out[2] != classes.SIDEWALK
    assert out[4] == classes.SIDEWALK and out[5] == classes.SIDEWALK
    # Without the cells (the old rule) the whole rough strip was sidewalk.
    assert (label(None) == classes.SIDEWALK).all()
