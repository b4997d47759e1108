"""SMRF's terrain-segment test: an embankment whose ground points climb its flanks is terrain, a flat
roof of the same size that stands metres above the ground beside it is not."""
from __future__ import annotations

import numpy as np
import pytest

from curbside.errors import ParameterError
from curbside.ground import SMRFParams, classify_ground
from curbside.ground.segments import group_medians, terrain_segments
from curbside.ground.smrf import simple_morphological_filter

CORNER = np.array([497000.0, 5421000.0, 40.0])
FLANK = 0.6  # the embankment's flanks rise 0.6 m a metre
EMBANKMENT_TOP, EMBANKMENT_HEIGHT = 4.0, 6.0  # top width and height, m
ROOF = (70.0, 104.0, 20.0, 54.0)  # a 34 m x 34 m flat roof, 4 m high, no points on its walls


def _embankment_height(x):
    """A ridge along y at x = 30 m: flat top, straight flanks."""
    half_base = EMBANKMENT_TOP / 2 + EMBANKMENT_HEIGHT / FLANK
    return np.clip((half_base - np.abs(x - 30.0)) * FLANK, 0.0, EMBANKMENT_HEIGHT)


def _scene(seed=3, density=1.0):
    """(xyz, truth ground, embankment points, roof points) of a 120 m x 80 m tile at 1 point/m2."""
    rng = np.random.default_rng(seed)
    n = int(120 * 80 * density)
    x, y = rng.uniform(0, 120, n), rng.uniform(0, 80, n)
    ground_z = 0.01 * x + 0.005 * y + rng.normal(0, 0.03, n)
    embankment = _embankment_height(x) > 0
    z = ground_z + _embankment_height(x)
    roof = (x > ROOF[0]) & (x < ROOF[1]) & (y > ROOF[2]) & (y < ROOF[3])
    z[roof] = ground_z[roof] + 4.0 + rng.normal(0, 0.02, roof.sum())
    xyz = np.column_stack([x, y, z]) + CORNER
    return xyz, ~roof, embankment & ~roof, roof


def _params(**change):
    base = dict(slope=0.05, refine_neighbours=12, terrain_slope=0.4, terrain_gradient=0.7)
    return SMRFParams(**{**base, **change})


def test_the_segment_test_keeps_the_embankment_and_rejects_the_roof():
    xyz, truth, embankment, roof = _scene()
    top = _embankment_height(xyz[:, 0] - CORNER[0]) > EMBANKMENT_HEIGHT - 0.5
    # one global slope cannot do both: where the embankment's top is ground, so is most of the roof
    for slope in (0.05, 0.1, 0.15, 0.2, 0.3):
        alone = classify_ground(xyz, "smrf", _params(slope=slope, terrain_slope=0.0)).mask
        assert alone[top].mean() < 0.5 or alone[roof].mean() > 0.9, slope
    both = classify_ground(xyz, "smrf", _params())
    # the segment test takes the embankment back (its ground points climb the flanks) and leaves the roof out
    assert both.mask[embankment].mean() > 0.97 and both.mask[top].mean() > 0.95
    assert both.mask[roof].mean() < 0.02  # measured 0.01: the roof's corners
    assert 100.0 * np.mean(both.mask != truth) < 0.5  # measured 0.34 %
    assert both.info["terrain_points"] > 0
    # the DTM follows the embankment's top, not the plain around it
    top_x, top_y = 30.0, 40.0
    assert both.surface.sample(top_x + CORNER[0], top_y + CORNER[1]) - CORNER[2] == pytest.approx(
        EMBANKMENT_HEIGHT + 0.01 * top_x + 0.005 * top_y, abs=0.5)


def test_flanks_steeper_than_the_gradient_limit_stay_objects():
    """The flank rises 0.6 m a metre: a limit of 0.3 rejects the embankment as it rejects the roof."""
    xyz, _, _, roof = _scene()
    top = _embankment_height(xyz[:, 0] - CORNER[0]) > EMBANKMENT_HEIGHT - 0.5
    strict = classify_ground(xyz, "smrf", _params(terrain_gradient=0.3)).mask
    shallow = classify_ground(xyz, "smrf", _params(terrain_slope=0.0)).mask
    assert not (shallow & ~strict).any()  # points are only added
    assert strict[top].mean() < 0.2 and not strict[roof].any()


def test_terrain_segments_adds_only_candidates_and_nothing_without_them():
    xyz, _, _, _ = _scene(density=0.3)
    ground = xyz[:, 2] - CORNER[2] < 1.0
    assert not terrain_segments(xyz, ground, ground, 2.5, 3.0, 0.6).any()  # no candidate
    steep = np.ones(len(xyz), dtype=bool)
    added = terrain_segments(xyz, ground, steep, 2.5, 3.0, 0.6)
    assert not added[ground].any()
    assert added.any() and not added.all()


def test_group_medians_equal_numpy_medians():
    rng = np.random.default_rng(0)
    labels = rng.integers(0, 7, 200)
    labels[labels == 4] = 5  # label 4 holds nothing
    values = rng.normal(size=200)
    out = group_medians(labels, values, 8)
    for k in range(8):
        if (labels == k).any():
            assert out[k] == pytest.approx(np.median(values[labels == k]))
        else:
            assert np.isnan(out[k])


def test_a_terrain_slope_not_steeper_than_the_slope_is_refused():
    with pytest.raises(ParameterError, match="not steeper than slope"):
        SMRFParams(slope=0.2, terrain_slope=0.15)
    assert SMRFParams(slope=0.2, terrain_slope=0.0).terrain_slope == 0.0  # 0 = off


def test_a_tiled_call_with_an_unbounded_segment_test_is_refused():
    """The tile engine passes the untiled grid's origin; a tile sees whole segments only within blocks, with the
    nearest ground searched within a bound, in one point spacing for every tile."""
    xyz, _, _, _ = _scene(density=0.2)
    with pytest.raises(ParameterError, match=r"give terrain_block \(--smrf-terrain-block\), terrain_search "
                                             r"\(--smrf-terrain-search\), terrain_spacing"):
        simple_morphological_filter(xyz, _params(), origin=CORNER[:2])
    bounded = _params(terrain_block=64.0, terrain_search=16.0, terrain_spacing=1.0)
    assert simple_morphological_filter(xyz, bounded, origin=CORNER[:2]).info["terrain_points"] > 0


def test_blocks_and_the_search_bound_keep_the_embankment_and_reject_the_roof():
    """The shipped bounds (blocks of 256 m, ground searched within 16 m) change nothing here.  Blocks of 40 m,
    whose lines cut the embankment and the roof, still take the embankment back piece by piece, but let a
    piece of the roof through: why the shipped blocks are large."""
    xyz, truth, embankment, roof = _scene()
    free = classify_ground(xyz, "smrf", _params())
    bounded = classify_ground(xyz, "smrf", _params(terrain_block=256.0, terrain_search=16.0))
    assert np.array_equal(free.mask, bounded.mask)
    assert bounded.params.terrain_spacing > 0  # measured and recorded: the settings repeat the run
    cut = classify_ground(xyz, "smrf", _params(terrain_block=40.0, terrain_search=16.0)).mask
    assert cut[embankment].mean() > 0.97 and 0.02 < cut[roof].mean() < 0.1  # measured 0.064


def test_segments_stay_in_their_block_and_ground_beyond_the_search_is_not_seen():
    from curbside.ground.segments import _segments, segment_gradients

    xy = np.column_stack([np.arange(0.0, 20.0, 0.5), np.zeros(40)])  # one row of points 0.5 m apart
    assert len(np.unique(_segments(xy, 0.6))) == 1
    halves = _segments(xy, 0.6, block=10.0, origin=(0.0, -5.0))
    assert len(np.unique(halves)) == 2 and len(np.unique(halves[xy[:, 0] < 10])) == 1
    # a candidate strip 1 m above ground 5 m away: seen within a 6 m search, not within 4 m (NaN: not terrain)
    strip = np.column_stack([xy, np.ones(40)])
    ground_row = np.column_stack([xy[:, 0], np.full(40, 5.0), np.zeros(40)])
    pts = np.concatenate([strip, ground_row])
    ground = np.arange(80) >= 40
    _, near = segment_gradients(pts, ground, np.ones(80, bool), 1.2, 2.0, spacing=0.5, search=6.0)
    _, far = segment_gradients(pts, ground, np.ones(80, bool), 1.2, 2.0, spacing=0.5, search=4.0)
    assert np.allclose(near, 0.2) and np.isnan(far).all()


def test_refining_only_some_points_gives_them_the_labels_the_full_refinement_gives():
    from curbside.ground.smrf import refine_ground

    xyz, _, _, _ = _scene(density=0.5)
    mask = xyz[:, 2] - CORNER[2] < 5.0  # terrain and embankment, the roof left out
    rng = np.random.default_rng(1)
    xyz = xyz.copy()
    xyz[rng.choice(len(xyz), 300, replace=False), 2] += 1.5  # points the refinement drops
    full = refine_ground(xyz, mask, 12, 0.5, 1.25)
    only = rng.random(len(xyz)) < 0.3
    part = refine_ground(xyz, mask, 12, 0.5, 1.25, only=only)
    assert (full != mask).sum() > 100  # the refinement drops points
    assert np.array_equal(part[only], full[only])
    assert np.array_equal(part[~only], mask[~only])
