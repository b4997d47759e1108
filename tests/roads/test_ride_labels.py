"""The ride's fused curbs relabel a frame's paving behind them: known street in, known labels out."""
from __future__ import annotations

import numpy as np

from curbside import classes
from curbside.roads.ride_labels import relabel_behind_curbs

from .synthetic import jittered_grid

CURB, HEIGHT = 3.0, 0.12


def _frame():
    """Left of a straight ride along x: road to 3 m, paving 3-6 m at +12 cm, grass 6-8 m at the
    paving's height. The frame's own split found the sidewalk only for x < -4 (its kerb seen there)."""
    x, y, rng = jittered_grid(-10.0, 10.0, 0.0, 8.0, 0.1, 0)
    z = np.where(y >= CURB, HEIGHT, 0.02 * (CURB - y) / CURB) + rng.normal(0.0, 0.003, x.size)
    inten = np.where(y < CURB, 20.0, np.where(y < 6.0, 60.0, 100.0)) * rng.uniform(0.95, 1.05, x.size)
    cls = np.where(y < CURB, classes.ROAD, classes.GROUND).astype(np.uint8)
    cls[(y >= CURB) & (y < 6.0) & (x < -4.0)] = classes.SIDEWALK
    return np.column_stack([x, y, z]), cls, inten


def _bands(present=True):
    arc = np.arange(-20.0, 20.5, 0.5)
    left = {"sidewalk": np.full(arc.size, present), "curb_offset": np.full(arc.size, CURB),
            "curb_height": np.full(arc.size, HEIGHT), "width": np.full(arc.size, 3.0)}
    right = {"sidewalk": np.zeros(arc.size, bool), "curb_offset": np.full(arc.size, np.nan),
             "curb_height": np.full(arc.size, np.nan), "width": np.full(arc.size, 3.0)}
    return arc, {"left": left, "right": right}


def test_paving_behind_the_ride_curb_becomes_sidewalk_and_grass_does_not():
    xyz, cls, inten = _frame()
    arc, bands = _bands()
    out = relabel_behind_curbs(xyz[:, 2], cls, inten, xyz[:, 0], xyz[:, 1], arc, bands)
    y = xyz[:, 1]
    paving = (y >= CURB + 0.02) & (y < 6.0)  # right behind the kerb too
    assert np.mean(out[paving] == classes.SIDEWALK) > 0.98
    assert (out[y >= 6.1] == classes.GROUND).all()  # grass-bright: a verge, not paving
    assert (out[y < CURB] == classes.ROAD).all()  # only other ground changes
    assert ((out != cls) <= (cls == classes.GROUND)).all()  # the road here is asphalt-dark


def test_nothing_changes_without_a_ride_sidewalk_or_without_intensity():
    xyz, cls, inten = _frame()
    arc, bands = _bands(present=False)
    assert (relabel_behind_curbs(xyz[:, 2], cls, inten, xyz[:, 0], xyz[:, 1], arc, bands) == cls).all()
    arc, bands = _bands()
    assert (relabel_behind_curbs(xyz[:, 2], cls, None, xyz[:, 0], xyz[:, 1], arc, bands) == cls).all()
    # Intensity that does not tell paving from asphalt: height alone cannot tell paving from a verge.
    flat = np.full(len(cls), 50.0)
    assert (relabel_behind_curbs(xyz[:, 2], cls, flat, xyz[:, 0], xyz[:, 1], arc, bands) == cls).all()


def test_an_obstacle_foot_behind_the_curb_stays():
    xyz, cls, inten = _frame()
    box = (xyz[:, 1] > 4.0) & (xyz[:, 1] < 5.0) & (xyz[:, 0] > 2.0) & (xyz[:, 0] < 3.0)
    xyz[box, 2] = 0.8  # a low wall's foot the ground filter kept
    arc, bands = _bands()
    out = relabel_behind_curbs(xyz[:, 2], cls, inten, xyz[:, 0], xyz[:, 1], arc, bands)
    assert (out[box] == classes.GROUND).all()


def test_paving_the_frame_called_road_behind_the_ride_curb_becomes_sidewalk():
    # For x > 5 the frame's own curb was 1 m too far out: its paving 3-4 m was called road.
    xyz, cls, inten = _frame()
    x, y = xyz[:, 0], xyz[:, 1]
    wrong = (x > 5.0) & (y >= CURB) & (y < CURB + 1.0)
    cls[wrong] = classes.ROAD
    arc, bands = _bands()
    out = relabel_behind_curbs(xyz[:, 2], cls, inten, x, y, arc, bands)
    inner = wrong & (y >= CURB + 0.2)
    assert np.mean(out[inner] == classes.SIDEWALK) > 0.98
    assert (out[y < CURB] == classes.ROAD).all()  # the asphalt in front of the curb stays road


def test_unclassified_paving_at_sidewalk_level_becomes_sidewalk_and_objects_stay():
    xyz, cls, inten = _frame()
    x, y = xyz[:, 0], xyz[:, 1]
    hidden = (x > 6.0) & (y >= CURB + 0.5) & (y < 6.0)
    cls[hidden] = classes.UNCLASSIFIED  # the split's obstacle rule, fooled by a bad road fit
    thing = hidden & (x > 8.0)
    xyz[thing, 2] = 0.6  # but these stand above the sidewalk: an object's points
    arc, bands = _bands()
    out = relabel_behind_curbs(xyz[:, 2], cls, inten, x, y, arc, bands)
    assert np.mean(out[hidden & ~thing] == classes.SIDEWALK) > 0.98
    assert (out[thing] == classes.UNCLASSIFIED).all()
