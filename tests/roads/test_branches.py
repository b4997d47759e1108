"""Side-road search (curbside.roads.branches): the cheap reach estimate, the verify loop that splits
only the best candidates, and the merge of the side roads' labels, on synthetic geometry."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from curbside import Cloud, classes
from curbside.roads import branches
from functools import partial

from curbside.roads.params import BranchParams, SplitParams
from curbside.roads.split import frame_input, split_main_axis, split_side_road

from .test_junction import SIDE_ANGLE, _side_road, junction_frame

P = SplitParams()
B = BranchParams()


@pytest.fixture(scope="module")
def junction():
    cloud, truth = junction_frame()
    ground = np.ones(len(cloud), bool)
    return cloud, truth, ground, split_main_axis(frame_input(cloud, ground), P, None)


def _direction(a):
    return np.array([np.cos(a), np.sin(a)])


def _estimated_and_split_reach(cloud, ground, main, angle):
    """(estimated, split) on-road reach along ``angle``, both ways, before the smoothness screen."""
    axes = branches.CandidateAxes(cloud, ground, main.classification, P)
    s, d, seg, near = axes.along(_direction(angle))
    est = branches.reach_along(axes.likely_road(s, d, seg, near), P)
    run = split_main_axis(frame_input(cloud, ground), P, _direction(angle))
    on = branches.segment_on_road(seg, near, run.classification[axes.gidx], P)
    return est, branches.reach_along(on, P)


def test_estimate_follows_the_side_road_as_far_as_a_split(junction):
    cloud, _, ground, main = junction
    (est_fwd, _), (split_fwd, _) = _estimated_and_split_reach(cloud, ground, main, SIDE_ANGLE)
    # The side road runs out to the scan's edge (40 m): both see it far beyond branch_reach.
    assert split_fwd >= B.branch_reach
    assert est_fwd >= split_fwd


@pytest.mark.parametrize("offset_deg", [45.0, 90.0, 130.0])
def test_estimate_errs_high_not_low(junction, offset_deg):
    # Axes off the side road: the verify loop leaves a candidate unsplit only when its estimate is
    # already too short to be chosen, so an estimate below the split's reach would lose side roads.
    cloud, _, ground, main = junction
    est, split = _estimated_and_split_reach(cloud, ground, main, SIDE_ANGLE + np.deg2rad(offset_deg))
    assert est[0] >= split[0] and est[1] >= split[1]


def test_side_road_is_found_where_intensity_falls_with_range(junction):
    # Returns fall with range, so the asphalt near the sensor is several times brighter than the
    # asphalt far out; the split compares intensity at the same range and keeps it road. An estimate
    # that called it bright would rank the side road's axis short and never split along it.
    cloud, truth, ground, _ = junction
    r = np.hypot(cloud.x, cloud.y)
    lit = Cloud(cloud.xyz, intensity=(4000.0 / np.maximum(r, 1.0)).astype(np.uint16))
    run = split_main_axis(frame_input(lit, ground), P, None)
    found = branches.side_roads(lit, ground, P, B, run, partial(split_side_road, frame_input(lit, ground)))
    assert any(abs(np.angle(np.exp(1j * (b - SIDE_ANGLE)))) < np.deg2rad(15) for b in found.angles)
    side = _side_road(lit) & (truth == classes.ROAD)
    assert np.mean(found.classification[side] == classes.ROAD) > 0.88


def _search(cloud, ground, main, monkeypatch=None, estimate=None):
    """(branch directions, classification, axes split) of the side-road search from ``main``'s split."""
    if estimate is not None:
        monkeypatch.setattr(branches.CandidateAxes, "likely_road", estimate)
    frame = frame_input(cloud, ground)
    run = split_main_axis(frame, P, None)
    calls = []

    def split_along(p, direction):
        calls.append(np.arctan2(direction[1], direction[0]))
        return split_side_road(frame, p, direction)

    found = branches.side_roads(cloud, ground, P, B, run, split_along)
    return (found.angles, found.classification, calls) if found else ((), run.classification, calls)


def test_verify_loop_splits_few_and_finds_the_side_road(junction):
    cloud, _, ground, main = junction
    found, _, calls = _search(cloud, ground, main)
    assert len(found) == 1
    assert abs(np.angle(np.exp(1j * (found[0] - SIDE_ANGLE)))) < np.deg2rad(15)
    n_candidates = int(np.arange(B.branch_step_deg, 180.0 - 1e-9, B.branch_step_deg).size)
    assert 1 <= len(calls) < n_candidates


def test_an_optimistic_estimate_costs_splits_not_the_choice(junction, monkeypatch):
    # With every segment estimated as road, every ray looks long; the loop must split until the
    # chosen rays and the neighbours scored with them are measured, and choose what it chose with
    # the real estimate (that is what splitting every candidate the screen passes would choose).
    cloud, _, ground, main = junction
    found, cls, calls = _search(cloud, ground, main)
    n_seg = branches.n_segments(P)
    found_hi, cls_hi, calls_hi = _search(cloud, ground, main, monkeypatch,
                                         lambda self, s, d, seg, near: np.ones(n_seg))
    assert len(calls_hi) >= len(calls)
    assert np.allclose(found_hi, found)
    assert np.array_equal(cls_hi, cls)


def test_a_neighbour_estimate_does_not_turn_the_choice(junction, monkeypatch):
    # Estimates that flatter one neighbour of the side road's best ray: scored on estimates, its
    # other neighbour would win; once the neighbours are split the choice is the real one.
    cloud, _, ground, main = junction
    found, cls, _ = _search(cloud, ground, main)
    real = branches.CandidateAxes.likely_road
    target = np.array([np.cos(found[0] + np.deg2rad(20)), np.sin(found[0] + np.deg2rad(20))])

    def flatter(self, s, d, seg, near):
        on = real(self, s, d, seg, near)
        # s, d are the axis's coordinates: recover its direction from one point.
        i = np.flatnonzero(near)[0]
        x, y = self.xyz[i, 0], self.xyz[i, 1]
        a = np.arctan2(s[i] * y - d[i] * x, s[i] * x + d[i] * y)
        if min(abs(np.angle(np.exp(1j * (a - b)))) for b in (np.arctan2(target[1], target[0]),
                                                              np.arctan2(-target[1], -target[0]))) < 1e-3:
            return np.ones_like(on)
        return on

    found_f, cls_f, _ = _search(cloud, ground, main, monkeypatch, flatter)
    assert np.allclose(found_f, found)
    assert np.array_equal(cls_f, cls)


def _fake_run(s, d, cls, left_curb=np.nan, right_curb=np.nan, direction=(1.0, 0.0)):
    n_seg = branches.n_segments(P)
    return SimpleNamespace(s=s, d=d, classification=cls, axis_direction=np.asarray(direction),
                           segment_curb={"left": np.full(n_seg, left_curb), "right": np.full(n_seg, right_curb)})


def test_band_distance_is_measured_from_the_curb_on_each_side():
    s = np.array([10.0, 10.0, 10.0, 10.0, -10.0, np.nan])
    d = np.array([2.0, 5.0, -1.0, -4.5, 5.0, 0.0])
    run = _fake_run(s, d, np.zeros(6, np.uint8), left_curb=3.0, right_curb=-2.5)
    out = branches.band_distance(run, 1.0, P)
    assert np.allclose(out[:4], [0.0, 2.0, 0.0, 2.0])
    assert np.isinf(out[4]) and np.isinf(out[5])  # behind the ray; off the analysed ground
    back = branches.band_distance(run, -1.0, P)
    assert np.allclose(back[4], 2.0) and np.isinf(back[0])
    # No curb found on a side: distance from the axis itself.
    assert np.allclose(branches.band_distance(_fake_run(s, d, np.zeros(6, np.uint8)), 1.0, P)[:4], [2, 5, 1, 4.5])


def test_merge_keeps_the_sidewalk_of_the_road_whose_band_is_nearest():
    # Main road along x (rays 0 and 180 degrees), curbs at 4 m; a wider side road along +y (90
    # degrees), curbs at 8 m. A point at (9, 7) is 38 degrees from the main ray and 52 from the side
    # road's: the main run owns it, but saw other ground there. It lies 1 m behind the side road's
    # curb and 3 m behind the main road's, and the side run found sidewalk: sidewalk. At (12, 5.5)
    # the side run says road, which does not override the owner's other ground.
    xy = np.array([[9.0, 7.0], [30.0, 1.0], [-3.0, 20.0], [-6.0, 5.0], [12.0, 5.5]])
    xyz = np.column_stack([xy, np.zeros(len(xy))])
    main_cls = np.full(len(xy), classes.GROUND, np.uint8)
    main = _fake_run(xy[:, 0], xy[:, 1], main_cls, left_curb=4.0, right_curb=4.0)
    side_cls = np.array([classes.SIDEWALK, classes.GROUND, classes.ROAD, classes.SIDEWALK, classes.ROAD], np.uint8)
    side = _fake_run(xy[:, 1], -xy[:, 0], side_cls, left_curb=8.0, right_curb=8.0, direction=(0.0, 1.0))
    cls = main_cls.copy()
    take = np.ones(len(xy), bool)
    owner = branches.merge_branches(xyz, take, cls, take, [0.0, np.pi, np.pi / 2], [main, main, side],
                                    [True, False, True], 2, P)
    assert owner.tolist() == [0, 0, 2, 2, 0]
    assert cls.tolist() == [classes.SIDEWALK, classes.GROUND, classes.ROAD, classes.SIDEWALK, classes.GROUND]
    # Points the merge may not take keep their label.
    cls = main_cls.copy()
    branches.merge_branches(xyz, take, cls, np.zeros(len(xy), bool), [0.0, np.pi, np.pi / 2], [main, main, side],
                            [True, False, True], 2, P)
    assert (cls == classes.GROUND).all()


def test_merge_keeps_a_sidewalk_seen_behind_a_curb_where_the_owner_saw_other_ground():
    # Both points are nearest the main ray in azimuth and nearer the main road's band (0 m and 13 m
    # beyond its curb at 5 m) than the side run's (1 m and 14 m beyond its curb at 4 m), and the
    # main run called them other ground. The side run found sidewalk at both: 1 m behind its curb
    # that is believed, 14 m behind it (a lawn or plaza at paving height, perhaps) it is not.
    xyz = np.array([[20.0, 5.0, 0.0], [30.0, 18.0, 0.0]])
    main = _fake_run(xyz[:, 0], xyz[:, 1], np.full(2, classes.GROUND, np.uint8), left_curb=5.0, right_curb=5.0)
    side = _fake_run(np.array([6.0, 6.0]), np.array([5.0, 18.0]), np.full(2, classes.SIDEWALK, np.uint8),
                     left_curb=4.0, right_curb=4.0, direction=(np.cos(1.5), np.sin(1.5)))
    cls = main.classification.copy()
    take = np.ones(2, bool)
    owner = branches.merge_branches(xyz, take, cls, take, [0.0, np.pi, 1.5], [main, main, side],
                                    [True, False, True], 2, P)
    assert owner.tolist() == [0, 0]
    assert cls.tolist() == [classes.SIDEWALK, classes.GROUND]


def test_in_its_own_sector_the_side_run_decides_road_against_a_raised_label():
    # Main road along x, side road along +y. Main called three points sidewalk or curb in segments it
    # trusts (not ``take``); the side run, looking along its road, calls them road. At (1, 15) and
    # (-1, 25) (near 90 degrees: the side ray's sector) the side run decides: road. At (20, 6) (the
    # main ray's sector) main's sidewalk stays, and a point main called road stays road.
    xy = np.array([[1.0, 15.0], [-1.0, 25.0], [20.0, 6.0], [15.0, 0.5]])
    xyz = np.column_stack([xy, np.zeros(len(xy))])
    main_cls = np.array([classes.SIDEWALK, classes.CURB, classes.SIDEWALK, classes.ROAD], np.uint8)
    main = _fake_run(xy[:, 0], xy[:, 1], main_cls, left_curb=4.0, right_curb=4.0)
    side = _fake_run(xy[:, 1], -xy[:, 0], np.full(len(xy), classes.ROAD, np.uint8), left_curb=4.0,
                     right_curb=4.0, direction=(0.0, 1.0))
    cls = main_cls.copy()
    owner = branches.merge_branches(xyz, np.ones(len(xy), bool), cls, np.zeros(len(xy), bool),
                                    [0.0, np.pi, np.pi / 2], [main, main, side], [True, False, True], 2, P)
    assert owner.tolist() == [2, 2, 0, 0]
    assert cls.tolist() == [classes.ROAD, classes.ROAD, classes.SIDEWALK, classes.ROAD]


@pytest.mark.parametrize("seed", [1, 2])
def test_thinning_the_ground_keeps_the_side_road_and_its_labels(junction, seed):
    # Known junction in; 0.4 % of the ground removed at random: the same side road is found and the
    # road found stays road.
    cloud, truth, ground, _ = junction
    found, cls, _ = _search(cloud, ground, split_main_axis(frame_input(cloud, ground), P, None))
    thin = ground.copy()
    rng = np.random.default_rng(seed)
    thin[rng.choice(np.flatnonzero(ground), int(0.004 * ground.sum()), replace=False)] = False
    found_t, cls_t, _ = _search(cloud, thin, split_main_axis(frame_input(cloud, thin), P, None))
    assert len(found_t) == len(found) == 1
    # (the candidate rays turn with the PCA main axis, which a thinning moves by a fraction of a degree)
    assert abs(np.angle(np.exp(1j * (found_t[0] - found[0])))) < np.deg2rad(1.0)
    # The road found stays the road (the split's own sidewalk/curb/other-ground calls beside it may
    # move more: that is the split's, not the search's).
    road = truth == classes.ROAD
    recall, recall_t = np.mean(cls[road] == classes.ROAD), np.mean(cls_t[thin & road] == classes.ROAD)
    assert recall > 0.9 and abs(recall_t - recall) < 0.03


# ---------------------------------------------------------------------------------------------
# the compiled kernels against the plain numpy rules they replace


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


def test_smooth_segments_tells_a_plane_from_rough_ground():
    rng = np.random.default_rng(2)
    n_seg = branches.n_segments(P)
    n = 3000
    seg = rng.integers(0, n_seg, n)
    s = -P.max_along + (seg + rng.random(n)) * P.segment_length
    d = rng.uniform(-1.4, 1.4, n)
    z = 0.02 * s - 0.03 * d + rng.normal(0, 0.004, n)  # a tilted plane: smooth
    rough_seg = seg % 3 == 1
    z[rough_seg] += rng.normal(0, 0.08, rough_seg.sum())
    near = np.ones(n, bool)
    near[(seg == 4) & (np.arange(n) % 50 != 0)] = False  # segment 4: too few points near the axis
    wanted = np.ones(n_seg, bool)
    wanted[7] = False
    out = branches.smooth_segments(s, d, z, seg, near, wanted, P)
    g = np.arange(n_seg)
    assert out[(g % 3 != 1) & wanted & (g != 4)].all()
    assert not out[g % 3 == 1].any()
    assert not out[4] and not out[7]
    assert not branches.smooth_segments(s, d, z, seg, near, np.zeros(n_seg, bool), P).any()


def test_road_like_axes_supports_a_level_smooth_dark_band_only():
    rng = np.random.default_rng(3)
    # The main road along x (ROAD), a side road along +y at its level, a raised plateau along -y,
    # and rough ground along 45 degrees.
    road_xy = np.column_stack([rng.uniform(-14, 14, 2000), rng.uniform(-3, 3, 2000)])
    side_xy = np.column_stack([rng.uniform(-1.4, 1.4, 800), rng.uniform(4, 28, 800)])
    walk_xy = np.column_stack([rng.uniform(-1.4, 1.4, 800), rng.uniform(-28, -4, 800)])
    t = rng.uniform(4, 28, 800)
    rough_xy = np.column_stack([t, t]) / np.sqrt(2) + rng.uniform(-1, 1, (800, 2))
    xy = np.vstack([road_xy, side_xy, walk_xy, rough_xy])
    z = np.concatenate([rng.normal(0, 0.005, 2000), rng.normal(0, 0.005, 800), 0.3 + rng.normal(0, 0.005, 800),
                        rng.normal(0, 0.2, 800)])
    xyz = np.column_stack([xy, z])
    road = np.r_[np.ones(2000, bool), np.zeros(2400, bool)]
    angles = np.deg2rad([90.0, 45.0, 0.0])
    support = branches.road_like_axes(xyz, None, ~road, road, angles, P, B.branch_reach)
    assert support[0] > 500  # the side road, one way; the plateau the other way is too high
    assert support[1] == 0 and support[2] == 0  # rough; nothing left over along the main road
    # Much brighter than the main road's asphalt: grass, not a side road.
    intensity = np.where(np.arange(len(xy)) < 2000, 100, 400).astype(np.uint16)
    assert branches.road_like_axes(xyz, intensity, ~road, road, angles, P, B.branch_reach)[0] == 0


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


def _axis_ground(z_of_s):
    """(s, d, z, segment, near) of a dense ground grid along an axis through the sensor."""
    s, d = np.meshgrid(np.arange(-49.9, 50.0, 0.2), np.arange(-1.4, 1.45, 0.2), indexing="ij")
    s, d = s.ravel(), d.ravel()
    z = z_of_s(s) + np.random.default_rng(0).normal(0, 0.005, s.size)
    seg, near = branches.segments_along(s, d, P)
    return s, d, z, seg, near


def _walk_input():
    # Road segments from the sensor (12) out to 14 and from 16 on; segment 15 (s 10-14 m) off road.
    on = np.ones(branches.n_segments(P))
    on[15] = 0.0
    return on


def test_reach_stops_where_the_axis_climbs_a_kerb_onto_a_plateau():
    # Known step in: road at 0 up to s = 12 m, a plateau 12 cm up beyond (a split along the axis may
    # call the plateau road). The walk passes the off-road segment only where the road runs on at
    # its level on both sides of it.
    s, d, z, seg, near = _axis_ground(lambda s: np.where(s < 12.0, 0.0, 0.12))
    joins = branches.SegmentJoins(s, d, z, seg, near, P)
    to_edge = (branches.n_segments(P) - branches.n_segments(P) // 2) * P.segment_length
    assert branches.reach_along(_walk_input(), P)[0] == to_edge  # without the check: on across the kerb
    assert branches.reach_along(_walk_input(), P, joins)[0] == 12.0  # up to the last road segment before it


def test_reach_passes_an_off_road_segment_on_a_graded_road():
    # A side road climbing at 3 %: the planes either side of the skipped segment meet at its middle.
    s, d, z, seg, near = _axis_ground(lambda s: 0.03 * s)
    joins = branches.SegmentJoins(s, d, z, seg, near, P)
    to_edge = (branches.n_segments(P) - branches.n_segments(P) // 2) * P.segment_length
    assert branches.reach_along(_walk_input(), P, joins)[0] == to_edge
