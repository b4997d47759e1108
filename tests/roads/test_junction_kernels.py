"""The junction search's compiled kernels (curbside.roads.branches) against the plain numpy rules
they replace: the points' coordinates and segments along a candidate axis, the per-segment
estimate of road, and the owner of each point among the rays. What the search finds is tested
through ``split_frame`` and the CLI in test_junction_side_roads.py."""
from __future__ import annotations

import numpy as np

from curbside import Cloud, classes
from curbside.roads import branches
from curbside.roads.params import SplitParams

P = SplitParams()


def _direction(a):
    return np.array([np.cos(a), np.sin(a)])


def test_axes_along_matches_segments():
    rng = np.random.default_rng(0)
    xyz = np.column_stack([rng.uniform(-70, 70, 3000), rng.uniform(-30, 30, 3000), rng.normal(0, 0.05, 3000)])
    cloud = Cloud(xyz)
    ground = rng.random(3000) < 0.8
    axes = branches.CandidateAxes(cloud, ground, np.full(3000, classes.GROUND, np.uint8), P)
    t = _direction(0.7)
    s, d, seg, near = axes.along(t)
    x, y = axes.xyz[:, 0], axes.xyz[:, 1]
    assert np.allclose(s, x * t[0] + y * t[1]) and np.allclose(d, t[0] * y - t[1] * x)
    ref_seg, ref_near = branches.segments_along(s, d, P)
    assert np.array_equal(seg, ref_seg) and np.array_equal(near, ref_near)
    assert (seg[np.abs(s) >= P.max_along] == -1).all() and near.any()


def _likely_road_reference(seg, dd, h, p):
    """The per-cell rule of likely_road in plain numpy (lexsort per cell, lower median)."""
    n_lat = max(int(np.ceil(2 * p.seed_band / 0.5)), 1)
    n_seg = branches.n_segments(p)
    cell = seg * n_lat + np.clip(((dd + p.seed_band) / 0.5).astype(np.int64), 0, n_lat - 1)
    n_cell = n_seg * n_lat
    count = np.bincount(cell, minlength=n_cell)
    med = np.full(n_cell, np.nan)
    order = np.lexsort((h, cell))
    cs = cell[order]
    starts = np.flatnonzero(np.r_[True, cs[1:] != cs[:-1]])
    ends = np.r_[starts[1:], cs.size]
    med[cs[starts]] = h[order[starts + (ends - starts - 1) // 2]]
    level = (count < p.min_strip_points) | ((med < max(p.min_step, 0.5 * p.max_curb_height)) & (med > -p.max_curb_height))
    cls = np.where(level[cell], classes.ROAD, classes.GROUND).astype(np.uint8)
    return branches.segment_on_road(seg, np.ones(seg.size, bool), cls, p)


def test_likely_road_kernel_matches_the_numpy_rule():
    rng = np.random.default_rng(1)
    n_seg = branches.n_segments(P)
    n = 4000
    seg = rng.integers(0, n_seg, n)
    dd = rng.uniform(-P.seed_band + 1e-6, P.seed_band - 1e-6, n)
    # Segments at road level, raised (a sidewalk), sunk, and a mix near the 70 % line.
    offset = np.array([0.0, 0.15, -0.5, 0.3, 0.0] * (n_seg // 5 + 1))[:n_seg]
    h = offset[seg] + rng.normal(0, 0.03, n)
    h[rng.random(n) < 0.2] += 0.5
    n_lat = max(int(np.ceil(2 * P.seed_band / 0.5)), 1)
    out = branches.likely_road_kernel(seg, dd, h, n_seg, n_lat, P.seed_band, P.min_strip_points,
                                       max(P.min_step, 0.5 * P.max_curb_height), P.max_curb_height)
    ref = _likely_road_reference(seg, dd, h, P)
    assert np.array_equal(out, ref, equal_nan=True)
    assert np.nansum(out) > 0 and np.nansum(out) < np.isfinite(out).sum()


def test_owners_match_the_nearest_azimuth_and_band():
    rng = np.random.default_rng(4)
    n = 500
    az = rng.uniform(-np.pi, np.pi, n)
    angles = np.array([0.3, 0.3 + np.pi, 1.9, -2.0])
    owns = np.array([True, False, True, True])
    dist = rng.uniform(0, 10, (4, n))
    dist[rng.random((4, n)) < 0.5] = np.inf
    dist[~owns] = np.inf
    owner, band_owner = branches.owners(az, angles, owns, dist)
    gaps = np.array([np.abs(np.angle(np.exp(1j * (az - a)))) for a in angles])
    gaps[~owns] = np.inf
    ref_owner = np.argmin(gaps, axis=0)
    ref_band = np.where(np.isfinite(dist.min(axis=0)), np.argmin(dist + 1e-3 * gaps, axis=0), ref_owner)
    assert np.array_equal(owner, ref_owner) and np.array_equal(band_owner, ref_band)
    assert (owner != 1).all()
