"""The lateral scan on a side road's profile (SemanticKITTI 00/000000): an axis off the road's crown
sees the road rise, then fall to its gutter; the far lane may be relaid, bright asphalt. Both are
road up to the kerb, not terrain (``off_crown``: a side road's axis; along the main axis or the
trajectory the crown's fall is taken out beforehand and these rules are off)."""
from __future__ import annotations

import numpy as np

from curbside.roads.strips import RoadEnd, StripLabel

from .synthetic import scan_row

K = 48
W = 0.25
CENTERS = (np.arange(K) + 0.5) * W
ROAD, WALK, OTHER = StripLabel.ROAD, StripLabel.WALK, StripLabel.OTHER


def _scan(level, bright=None, rough=None, off_crown=True):
    level = np.asarray(level, float)
    bright = np.zeros(K, bool) if bright is None else np.asarray(bright, bool)
    rough = np.full(K, 0.005) if rough is None else np.asarray(rough, float)
    return scan_row(level, CENTERS, rough=rough, bright=bright, off_crown=off_crown)


def _crowned(kerb_at=7.0, crest=2.0, grade=0.04, kerb=0.12):
    """Rising at ``grade`` to the crest, falling at it to the gutter at ``kerb_at``, a kerb, a flat sidewalk."""
    road = np.where(CENTERS < crest, grade * CENTERS, grade * crest - grade * (CENTERS - crest))
    gutter = grade * crest - grade * (kerb_at - crest)
    return np.where(CENTERS < kerb_at, road, gutter + kerb)


def test_a_crown_beside_the_axis_is_road_down_to_its_gutter_and_kerb():
    labels, curb_k, road_ref, walk_level, *_ = _scan(_crowned())
    assert (labels[CENTERS < 6.9] == ROAD).all()
    assert abs(CENTERS[curb_k] - 7.0) <= W
    assert (labels[CENTERS > 7.3] == WALK).all()
    assert abs((walk_level - road_ref) - 0.12) < 0.03


def test_a_real_drop_off_the_road_still_ends_it():
    level = np.zeros(K)
    level[CENTERS > 5.0] = -0.25  # a ditch: no crown's fall, a step down
    labels, curb_k, *_rest = _scan(level)
    assert curb_k == -1
    assert (labels[CENTERS > 5.3] == OTHER).all()
    assert _rest[4] == RoadEnd.TERRAIN


def test_a_bright_lane_at_the_road_level_up_to_a_kerb_is_road():
    level = np.where(CENTERS < 8.0, 0.0, 0.12)
    bright = CENTERS > 4.5  # relaid lane and then the (bright) paving
    labels, curb_k, *_ = _scan(level, bright)
    assert (labels[CENTERS < 7.9] == ROAD).all()
    assert abs(CENTERS[curb_k] - 8.0) <= W
    assert (labels[CENTERS > 8.3] == WALK).all()


def test_bright_level_ground_with_no_kerb_within_a_lane_is_not_road():
    bright = CENTERS > 4.5  # a bright plaza or verge at the road's level, no kerb within 4 m
    labels, curb_k, *_rest = _scan(np.zeros(K), bright)
    assert curb_k == -1
    assert labels[np.argmax(bright)] == OTHER  # the road ends where the bright ground starts
    assert _rest[4] == RoadEnd.TERRAIN


def test_along_the_main_axis_the_crown_and_lane_rules_are_off():
    labels, curb_k, *_ = _scan(_crowned(), off_crown=False)
    assert curb_k == -1 and (labels[CENTERS > 4.0] == OTHER).all()  # the fall read as a drop, as before
    level = np.where(CENTERS < 8.0, 0.0, 0.12)
    labels, curb_k, *_ = _scan(level, CENTERS > 4.5, off_crown=False)
    assert labels[np.argmax(CENTERS > 4.5)] == OTHER



def test_off_the_crown_the_first_road_strip_sets_the_level():
    # The fit sits 4 cm under the road out here and the road falls to its kerb at 0.8 %: read against
    # the fit, the strip at 5.5 cm would be a kerb; from the first strip's own level it is road.
    level = np.where(CENTERS < 6.0, 0.04 + 0.008 * CENTERS, 0.04 + 0.008 * 6.0 + 0.12)
    labels, curb_k, *_ = _scan(level)
    assert (labels[CENTERS < 5.9] == ROAD).all()
    assert abs(CENTERS[curb_k] - 6.0) <= W
    labels, curb_k, *_ = _scan(level, off_crown=False)
    assert CENTERS[curb_k] < 2.0  # along the main axis the fit is the road's level, as before


def test_a_first_strip_a_kerb_above_the_fit_does_not_set_the_level():
    # A kerb's top seen first (12 cm over the fit), then rough ground: not a road level to extrapolate.
    level = np.where(CENTERS < 0.5, 0.12, 0.30)
    rough = np.where(CENTERS < 0.5, 0.005, 0.16)
    labels, *_ = _scan(level, rough=rough)
    assert labels[0] != ROAD
