"""Fusing per-segment sidewalk observations along a ride: a sidewalk's start is a real edge."""
from __future__ import annotations

import numpy as np

from curbside.roads.fusion import FrameRecord, SplitSummary, fuse_curbs
from curbside.roads.params import RoadParams
from curbside.roads.split import SIDES, SideResult

START = 20.0  # the sidewalk (right side) starts at this arclength of the ride
CURB = 1.2


def _record(i: int, arc: float, p: RoadParams) -> FrameRecord:
    """A frame at ``arc`` whose segments see the sidewalk exactly where it is (points every 0.1 m)."""
    n_seg = int(np.ceil(2 * p.split.max_along / p.split.segment_length))
    centers = -p.split.max_along + (np.arange(n_seg) + 0.5) * p.split.segment_length
    lo, hi = arc + centers - p.split.segment_length / 2, arc + centers + p.split.segment_length / 2
    observed = np.abs(centers) < 14.0  # what a VLP-16 sees of the ground
    present = (hi > START).astype(float)
    extent = np.full((n_seg, 2), np.nan)
    walk = hi > START
    extent[walk, 0] = np.maximum(lo[walk], START) - arc  # frame coordinates: s of the sidewalk points
    extent[walk, 1] = hi[walk] - 0.05 - arc
    sides = {sd: SideResult(sd, "ok") for sd in SIDES}
    sides["right"] = SideResult("right", "ok", sidewalk=bool(arc > START - 2.0))  # the frame's own (smeared) answer
    empty = np.zeros(n_seg)
    fs = SplitSummary("ok", sides,
                    centers,
                    segment_curb={"left": np.full(n_seg, np.nan), "right": np.where(present > 0, CURB, np.nan)},
                    segment_present={"left": empty.copy(), "right": present},
                    segment_observed={sd: observed.copy() for sd in SIDES},
                    segment_walk_extent={"left": np.full((n_seg, 2), np.nan), "right": extent})
    return FrameRecord(f"{i:06d}", i, fs, np.eye(4), arc)


def test_sidewalk_start_is_not_spread_over_the_segment():
    p = RoadParams()
    arc = np.arange(0.0, 40.0, 0.45)
    records = [_record(i, a, p) for i, a in enumerate(arc)]
    fused = fuse_curbs(records, arc, p)
    right = fused["right"]["sidewalk"]
    truth = arc >= START
    # Only frames within the margin (0.25 m) of the start may disagree; a 4 m segment holding the
    # start must not make the 4 m before it "sidewalk".
    wrong = right != truth
    assert not np.any(wrong & (np.abs(arc - START) > 0.5)), arc[wrong]
    assert not fused["left"]["sidewalk"].any()
    assert np.allclose(fused["right"]["curb_offset"][truth], CURB)
    assert np.all(np.isnan(fused["right"]["curb_offset"][~right]))


def _far_curb_records(p: RoadParams, short_reach: float, n_none: int):
    """Frames along a street with a far curb at 9 m: one in three segments sees it; the others end
    their road early (a passing car, the rings' reach) at ``short_reach`` and say "none"."""
    n_seg = int(np.ceil(2 * p.split.max_along / p.split.segment_length))
    centers = -p.split.max_along + (np.arange(n_seg) + 0.5) * p.split.segment_length
    records = []
    arc = np.arange(0.0, 40.0, 0.5)
    for i, a in enumerate(arc):
        observed = np.abs(centers) < 14.0
        sees = (np.arange(n_seg) + i) % (n_none + 1) == 0
        present = sees.astype(float)
        sides = {sd: SideResult(sd, "ok") for sd in SIDES}
        fs = SplitSummary("ok", sides,
                        centers,
                        segment_curb={"left": np.where(sees, 9.0, np.nan), "right": np.full(n_seg, np.nan)},
                        segment_present={"left": present, "right": np.zeros(n_seg)},
                        segment_observed={sd: observed.copy() for sd in SIDES},
                        segment_walk_extent={sd: np.full((n_seg, 2), np.nan) for sd in SIDES},
                        segment_road_end={"left": np.where(sees, 8.9, short_reach), "right": np.full(n_seg, 3.0)},
                        segment_end_kind={sd: np.ones(n_seg, np.int64) for sd in SIDES})
        records.append(FrameRecord(f"{i:06d}", i, fs, np.eye(4), a))
    return records, arc


def test_a_none_that_saw_too_little_does_not_vote():
    p = RoadParams()
    records, arc = _far_curb_records(p, short_reach=4.5, n_none=2)
    fused = fuse_curbs(records, arc, p)
    assert fused["left"]["sidewalk"].mean() > 0.9
    assert np.nanmedian(fused["left"]["curb_offset"]) == 9.0
    # The same "none" observations, but their road ran on to where the curb should be: they saw
    # that there is none, and outvote the one segment in three.
    records, arc = _far_curb_records(p, short_reach=8.8, n_none=2)
    assert fuse_curbs(records, arc, p)["left"]["sidewalk"].mean() < 0.1


def test_curb_offset_running_median_removes_a_one_frame_hook_and_keeps_a_step():
    from curbside.roads.fusion import running_median

    arc = np.arange(0.0, 20.0, 0.4)
    offset = np.where(arc < 10.0, 3.0, 4.5)  # the kerb steps out by 1.5 m at 10 m
    offset[5] = 6.0  # one frame's outlier
    present = np.ones(arc.size, bool)
    out = running_median(offset, present, arc, 1.0)
    assert out[5] == 3.0
    assert np.all(out[arc < 9.0] == 3.0) and np.all(out[arc > 11.0] == 4.5)
    assert np.array_equal(running_median(offset, present, arc, 0.0), offset)


def _one_frame(p: RoadParams, arc: float, observed_segments: dict) -> FrameRecord:
    """A frame at ``arc`` that observed only the given right-side segments: centre -> (present, extent)."""
    n_seg = int(np.ceil(2 * p.split.max_along / p.split.segment_length))
    centers = -p.split.max_along + (np.arange(n_seg) + 0.5) * p.split.segment_length
    observed, present = np.zeros(n_seg, bool), np.zeros(n_seg)
    extent = np.full((n_seg, 2), np.nan)
    for c, (pres, ext) in observed_segments.items():
        g = int(np.argmin(np.abs(centers - c)))
        observed[g], present[g] = True, float(pres)
        if ext is not None:
            extent[g] = ext
    sides = {sd: SideResult(sd, "ok") for sd in SIDES}
    fs = SplitSummary("ok", sides,
                    centers,
                    segment_curb={"left": np.full(n_seg, np.nan), "right": np.where(present > 0, CURB, np.nan)},
                    segment_present={"left": np.zeros(n_seg), "right": present},
                    segment_observed={"left": np.zeros(n_seg, bool), "right": observed},
                    segment_walk_extent={sd: extent.copy() for sd in SIDES})
    return FrameRecord("f", 0, fs, np.eye(4), arc)


def test_a_none_beside_a_sidewalk_segment_leaves_their_boundary_to_it():
    # The sidewalk starts right at the start of the segment ahead (its points from 2 m); the sensor's
    # own segment (mostly verge) says "none" and outweighs it (nearer the sensor). A station 0.2 m
    # before their boundary is the sidewalk segment's to decide.
    p = RoadParams()
    seen = _one_frame(p, 0.0, {0.0: (False, None), 4.0: (True, (2.0, 6.0))})
    station = _one_frame(p, 1.8, {})
    arc = np.array([0.0, 1.8])
    assert fuse_curbs([seen, station], arc, p)["right"]["sidewalk"][1]
    assert not fuse_curbs([seen, station], arc, p, none_margin=0.0)["right"]["sidewalk"][1]
    # Well inside the none segment the none decides.
    near = _one_frame(p, 0.5, {})
    assert not fuse_curbs([seen, near], np.array([0.0, 0.5]), p)["right"]["sidewalk"][1]
