"""Sidewalk recall: segments whose own scan could not see their kerb take their neighbours' sidewalk."""
from __future__ import annotations

import numpy as np

from curbside import classes
from curbside.roads.params import SplitParams
from curbside.roads.strips import StripLabel

from .synthetic import label_points_of

_ROAD, _WALK, _OTHER = StripLabel.ROAD, StripLabel.WALK, StripLabel.OTHER

K = 40
W = 0.25
N_SEG = 3
P = SplitParams()


def _grid(middle_row, road=0.0, walk=0.12):
    """Left side: segments 0 and 2 see road to 2 m, a kerb, paving to 5 m, grass; segment 1 is given."""
    labels = np.zeros((2, N_SEG, K), np.int8)
    for g in (0, 2):
        labels[0, g, :8] = _ROAD
        labels[0, g, 8:20] = _WALK
        labels[0, g, 20:] = _OTHER
    labels[0, 1] = middle_row
    curb = np.full((2, N_SEG), np.nan)
    curb[0] = 2.0
    present = np.zeros((2, N_SEG), bool)
    present[0] = True
    road_ref = np.full((2, N_SEG), np.nan)
    walk_level = np.full((2, N_SEG), np.nan)
    road_ref[0, [0, 2]] = road
    walk_level[0, [0, 2]] = walk
    return labels, curb, present, road_ref, walk_level


def _label(middle_row, d, h, road=0.0, walk=0.12):
    labels, curb, present, road_ref, walk_level = _grid(middle_row, road, walk)
    seg = np.ones(np.size(d), np.int64)
    return label_points_of(d, h, labels, curb, present, road_ref, walk_level, seg=seg, p=P)


def _blind_row():
    # The sensor's blind circle: nothing seen within 2.5 m, then the paving read as other ground.
    row = np.zeros(K, np.int8)
    row[10:] = _OTHER
    return row


def test_a_segment_blind_to_its_kerb_takes_its_neighbours_sidewalk():
    d = np.array([2.6, 3.0, 3.5, 4.0, 4.9])
    out = _label(_blind_row(), d, np.full(d.size, 0.11))
    assert (out == classes.SIDEWALK).all()


def test_borrowed_sidewalk_stops_at_the_neighbours_outer_edge():
    out = _label(_blind_row(), [6.0, 7.0], [0.11, 0.11])
    assert (out == classes.GROUND).all()


def test_ground_at_road_level_behind_a_hidden_kerb_is_not_sidewalk():
    out = _label(_blind_row(), [3.0, 3.5], [0.01, 0.0])
    assert not (out == classes.SIDEWALK).any()


def test_a_road_running_on_past_the_curb_line_keeps_its_labels():
    # A side road: the segment sees its road from the axis out past where its neighbours' kerb is,
    # rising a little (the road fit's zero lies between their road and sidewalk levels).
    row = np.zeros(K, np.int8)
    row[:30] = _ROAD
    row[30:] = _OTHER
    out = _label(row, [3.0, 3.5, 4.0], [0.02, 0.02, 0.02], road=-0.06, walk=0.06)
    assert not (out == classes.SIDEWALK).any()
    # The same heights behind a hidden kerb are the neighbours' paving.
    out = _label(_blind_row(), [3.0, 3.5, 4.0], [0.02, 0.02, 0.02], road=-0.06, walk=0.06)
    assert (out == classes.SIDEWALK).all()


# ---------------------------------------------------------------------------------------------
# the lateral scan (strips.scan_profile)

from .synthetic import scan_row  # noqa: E402

CENTERS = (np.arange(K) + 0.5) * W


def _scan(level, rough=None, inten=None, material_change=0.25, vegetation=None):
    level = np.asarray(level, float)
    rough = np.zeros(K) if rough is None else np.asarray(rough, float)
    inten = np.full(K, np.nan) if inten is None else np.asarray(inten, float)
    vegetation = np.zeros(K, bool) if vegetation is None else np.asarray(vegetation, bool)
    out = scan_row(level, CENTERS, rough=rough, inten=inten, vegetation=vegetation, material_change=material_change)
    return out[0], out[1]


def test_paving_below_a_raised_strip_behind_the_kerb_stays_sidewalk():
    # Kerb at 3 m (12 cm); strips 12-14 read 22 cm (a pedestrian's feet, a pole's base), the paving
    # behind them at 12 cm, all of one material: one sidewalk.
    level = np.zeros(K)
    level[12:15] = 0.22
    level[15:30] = 0.12
    level[30:] = 0.12
    inten = np.full(K, 1.0)
    inten[12:30] = 3.0
    inten[30:] = 5.0  # grass behind
    labels, curb_k = _scan(level, inten=inten)
    assert curb_k == 12
    assert (labels[12:30] == 2).all()
    assert (labels[30:] == 3).all()  # the material change still ends it


def test_a_drop_to_other_material_still_ends_the_sidewalk():
    level = np.zeros(K)
    level[12:15] = 0.22
    level[15:] = 0.12
    inten = np.full(K, 1.0)
    inten[12:15] = 3.0
    inten[15:] = 5.0
    labels, _ = _scan(level, inten=inten)
    assert (labels[15:] == 3).all()


def test_a_drop_without_intensity_still_ends_the_sidewalk():
    level = np.zeros(K)
    level[12:15] = 0.22
    level[15:] = 0.12
    labels, _ = _scan(level, material_change=0.0)
    assert (labels[15:] == 3).all()
