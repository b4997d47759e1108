"""Past the end of a sidewalk's band behind an obstacle, points still on its surface are its paving."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from curbside import classes
from curbside.roads import strips
from curbside.roads.params import SplitParams
from curbside.roads.strips import StripLabel

from .synthetic import label_points_of

_ROAD, _WALK, _OTHER = StripLabel.ROAD, StripLabel.WALK, StripLabel.OTHER

K = 60
W = 0.25
P = SplitParams()


def _label(d, h, rough_from=None):
    """One segment on the left: road to 2 m, a 0.12 m kerb, sidewalk strips to 5 m, other ground
    beyond; the band behind the obstacle runs 5-8 m on paving rising 4 % from 0.24 m at 5 m. Cells
    are smooth, or rough from ``rough_from`` metres out (a lawn)."""
    labels = np.zeros((2, 1, K), np.int8)
    labels[0, 0, :8] = _ROAD
    labels[0, 0, 8:20] = _WALK
    labels[0, 0, 20:] = _OTHER
    behind = np.full((2, 1, 4), np.nan)
    behind[0, 0] = (5.0, 8.0, 0.24, 0.04)
    curb = np.full((2, 1), 2.0)
    present = np.array([[True], [False]])
    road_ref = np.zeros((2, 1))
    walk_level = np.full((2, 1), 0.12)
    d = np.asarray(d, float)
    n = d.size
    rough = np.full((2, 1, K), 0.005)
    if rough_from is not None:
        rough[0, 0, int(rough_from / W):] = 0.05
    centers = (np.arange(K) + 0.5) * W
    level = np.broadcast_to(np.where(centers < 2.0, 0.0, 0.12 + 0.04 * np.maximum(centers - 2.0, 0.0)), (2, 1, K))
    cells = SimpleNamespace(valid=np.ones((2, 1, K), bool), level=np.ascontiguousarray(level), rough=rough)
    return label_points_of(d, h, labels, curb, present, road_ref, walk_level, p=P, behind=behind, cells=cells)


def _surface(d):
    return 0.24 + 0.04 * (np.asarray(d, float) - 5.0)


def test_paving_just_past_the_band_on_its_surface_is_sidewalk():
    d = np.array([8.5, 9.0, 9.5, 8.0 + strips.BEHIND_REACH - 0.1])
    # Within a step of the extrapolated surface (the band's own cells were within half a step).
    h = _surface(d) + np.array([0.0, 0.03, -0.03, 0.01])
    assert (_label(d, h) == classes.SIDEWALK).all()
    # The same heights in rough cells past the band are terrain at the paving's level, not paving.
    assert not (_label(d, h, rough_from=8.0) == classes.SIDEWALK).any()


def test_ground_off_the_surface_or_beyond_the_reach_is_not_sidewalk():
    d = np.array([9.0, 9.0, 8.0 + strips.BEHIND_REACH + 0.5])
    h = _surface(d) + np.array([0.08, -0.3, 0.0])  # a step above it, fallen away, too far out
    out = _label(d, h)
    assert not (out == classes.SIDEWALK).any()
    assert out[1] == classes.GROUND
