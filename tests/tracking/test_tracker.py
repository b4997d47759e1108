"""Tracker: ids kept through crossings and empty frames, confirmation, deletion, classes, errors."""
from dataclasses import replace

import numpy as np
import pytest

from curbside.errors import DataError, ParameterError
from curbside.tracking.baseline import run_ab3dmot
from curbside.tracking.tracker import TrackerParams, assign, track_frames


def _crossing(n=30, gap=()):
    """Two cars crossing at right angles (x-axis and y-axis, 5 m/s), detected every frame but ``gap``."""
    frames = []
    for k in range(n):
        t = k * 0.1
        boxes = np.array([[-7.5 + 5 * t, 0.0, 0.8, 0.0, 4.0, 1.8, 1.5], [0.0, -7.5 + 5 * t, 0.8, np.pi / 2, 4.0, 1.8, 1.5]])
        frames.append((k, boxes[:0] if k in gap else boxes, [] if k in gap else ["Car", "Car"], None))
    return frames


def _ids_by_truth(records):
    # truth 0 moves along x (y ~ 0), truth 1 along y
    return {int(abs(r.box[1]) > abs(r.box[0]) + 0.5): r.track_id for r in records if max(abs(r.box[0]), abs(r.box[1])) > 3}


@pytest.mark.parametrize("name", ["ukf", "ekf", "kf"])
def test_crossing_keeps_ids(name):
    recs = track_frames(_crossing(), TrackerParams(filter=name, min_hits=2))
    assert len({r.track_id for r in recs}) == 2
    by_id = {}
    for r in recs:
        by_id.setdefault(r.track_id, []).append(r.box[:2])
    for pts in by_id.values():  # each id stays on one straight line
        pts = np.array(pts)
        assert min(np.ptp(pts[:, 0]), np.ptp(pts[:, 1])) < 0.5


def test_coasts_through_empty_frames():
    recs = track_frames(_crossing(gap=(12, 13)), TrackerParams(max_age=3, output_coast=2, min_hits=2))
    assert len({r.track_id for r in recs}) == 2
    coasted = [r for r in recs if r.frame in (12, 13)]
    assert len(coasted) == 4 and not any(r.detected for r in coasted)
    # the coasted boxes are predictions along the path, 0.5 m per frame
    x_car = [r.box[0] for r in coasted if abs(r.box[1]) < 0.5]
    np.testing.assert_allclose(sorted(x_car), [-7.5 + 5 * 1.2, -7.5 + 5 * 1.3], atol=0.2)


def test_confirmation_backfill_and_deletion():
    frames = [(k, np.array([[10.0, 0, 0.8, 0, 4, 1.8, 1.5]]), ["Car"], [0.9]) for k in range(5)]
    frames += [(k, np.empty((0, 7)), [], []) for k in range(5, 12)]
    recs = track_frames(frames, TrackerParams(min_hits=3, max_age=3, output_coast=1, backfill=False))
    assert [r.frame for r in recs] == [2, 3, 4, 5]  # confirmed at its third hit, one coasted frame
    recs = track_frames(frames, TrackerParams(min_hits=3, max_age=3, output_coast=1))
    assert [r.frame for r in recs] == [0, 1, 2, 3, 4, 5]  # backfill reports the tentative frames too
    # a lone detection never becomes a track, nor does a low-scoring one start one
    assert track_frames([(0, frames[0][1], ["Car"], [0.9])], TrackerParams(min_hits=2)) == []
    assert track_frames(frames[:5], TrackerParams(birth_score=0.95)) == []


def test_classes_do_not_match_each_other():
    frames = []
    for k in range(10):
        cls = "Car" if k < 5 else "Pedestrian"  # same place, class changes: a new track
        frames.append((k, np.array([[5.0, 5.0, 0.8, 0, 1, 1, 1.7]]), [cls], None))
    recs = track_frames(frames, TrackerParams(min_hits=2, max_age=1, output_coast=0))
    assert {(r.cls, r.track_id) for r in recs} == {("Car", 1), ("Pedestrian", 2)}


def test_iou_cost_tracks_too():
    recs = track_frames(_crossing(), TrackerParams(cost="iou", min_hits=2))
    assert len({r.track_id for r in recs}) == 2


def test_errors():
    with pytest.raises(DataError, match="increasing order"):
        track_frames([(3, np.empty((0, 7)), [], None), (2, np.empty((0, 7)), [], None)])
    with pytest.raises(DataError, match="must match"):
        track_frames([(0, np.zeros((2, 7)), ["Car"], None)])
    with pytest.raises(ParameterError, match="output_coast"):
        TrackerParams(max_age=1, output_coast=2)


def test_assign_gates():
    cost = np.array([[0.5, 3.0], [2.9, 0.4], [np.inf, 9.0]])
    rows, cols = assign(cost, 1.0)
    assert sorted(zip(rows.tolist(), cols.tolist())) == [(0, 0), (1, 1)]


def test_baseline_tracks_the_crossing():
    recs = run_ab3dmot(_crossing())
    assert len({r.track_id for r in recs}) == 2


def test_interpolate_fills_inner_gaps_only():
    frames = []
    for k in range(20):
        seen = k not in (6, 7, 8) and k < 15  # a three-frame gap, then the car is gone
        box = np.array([[2.0 + 0.5 * k, 0, 0.8, 0, 4, 1.8, 1.5]])
        frames.append((k, box if seen else box[:0], ["Car"] if seen else [], [0.9] if seen else []))
    recs = track_frames(frames, TrackerParams(min_hits=2, max_age=5, output_coast=0, interpolate=True))
    assert [r.frame for r in recs] == list(range(15))  # the gap filled, nothing after the last detection
    gap = {r.frame: r.box[0] for r in recs if r.frame in (6, 7, 8)}
    np.testing.assert_allclose([gap[6], gap[7], gap[8]], [5.0, 5.5, 6.0], atol=0.1)
    assert not any(r.detected for r in recs if r.frame in (6, 7, 8))
    online = track_frames(frames, TrackerParams(min_hits=2, max_age=5, output_coast=2, interpolate=False))
    assert [r.frame for r in online] == [f for f in range(17) if f != 8]  # predictions: two frames into each gap


def _blinking_car(gap, offset=0.0):
    """A car at 5 m/s along x, detected in frames 0-9 and again after ``gap`` missed frames (``offset`` m
    to the side of its path then)."""
    frames = []
    for k in range(20 + gap):
        box = np.array([[0.5 * k, 0.0, 0.8, 0, 4, 1.8, 1.5]])
        seen = k < 10 or k >= 10 + gap
        if k >= 10 + gap:
            box[0, 1] += offset
        frames.append((k, box if seen else box[:0], ["Car"] if seen else [], [0.9] if seen else []))
    return frames


def test_long_gap_keeps_the_id_but_is_not_filled():
    params = dict(min_hits=2, max_age=20, interpolate=True, gate_car=2.0)
    filled = track_frames(_blinking_car(8), TrackerParams(**params))
    assert len({r.track_id for r in filled}) == 1 and len(filled) == 28  # the 8-frame gap interpolated
    bounded = track_frames(_blinking_car(8), TrackerParams(**params, max_gap_fill=5))
    assert len({r.track_id for r in bounded}) == 1  # the same id across the gap
    assert [r.frame for r in bounded] == list(range(10)) + list(range(18, 28))  # nothing reported inside it


def test_straight_gap_fills_a_long_gap_only_where_the_track_went_straight_on():
    params = dict(min_hits=2, max_age=5, interpolate=True, gate_car=2.0, max_gap_fill=5, gate_growth=1.0, stitch_gap=40)
    straight = track_frames(_blinking_car(30), TrackerParams(**params, straight_gap=1.0))
    assert len({r.track_id for r in straight}) == 1 and [r.frame for r in straight] == list(range(50))
    np.testing.assert_allclose([r.box[0] for r in straight], 0.5 * np.arange(50), atol=0.3)
    # came back 3 m aside after its 3 s blink: the straight fill would cut the corner, so the gap stays empty
    turned = track_frames(_blinking_car(30, offset=3.0), TrackerParams(**params, straight_gap=1.0))
    assert len({r.track_id for r in turned}) == 1 and [r.frame for r in turned] == list(range(10)) + list(range(40, 50))
    off = track_frames(_blinking_car(30), TrackerParams(**params))
    assert [r.frame for r in off] == list(range(10)) + list(range(40, 50))


def test_gate_widens_while_coasting():
    # back 2.5 m off its predicted path after a one-second blink: outside a 1.5 m gate, inside 1.5 + 1.5 m/s x 1 s
    frames = _blinking_car(10, offset=2.5)
    fixed = track_frames(frames, TrackerParams(min_hits=2, max_age=20, gate_car=1.5))
    assert len({r.track_id for r in fixed}) == 2
    growing = track_frames(frames, TrackerParams(min_hits=2, max_age=20, gate_car=1.5, gate_growth=1.5))
    assert len({r.track_id for r in growing}) == 1


def test_high_scores_confirm_at_birth():
    box = np.array([[10.0, 0, 0.8, 0, 4, 1.8, 1.5]])
    params = TrackerParams(min_hits=3, confirm_score=0.8)
    assert [r.frame for r in track_frames([(0, box, ["Car"], [0.9])], params)] == [0]  # one sure detection is a track
    assert track_frames([(0, box, ["Car"], [0.5])], params) == []  # an unsure one needs its three hits
    assert track_frames([(0, box, ["Car"], [0.9])], TrackerParams(min_hits=3)) == []  # off by default


def test_score_history_confirms_and_pedestrians_have_their_own_scores():
    car = [0.0, 0, 0.8, 0, 4, 1.8, 1.5]
    walker = [6.0, 0, 0.9, 0, 0.8, 0.6, 1.7]

    def frames(car_scores, walker_scores):
        return [(k, np.array([car, walker]), ["Car", "Pedestrian"], [c, w]) for k, (c, w) in enumerate(zip(car_scores, walker_scores))]

    params = dict(min_hits=100, confirm_score=0.8, confirm_hits=2, interpolate=False)
    # one sure box among unsure ones confirms nothing; the second sure one confirms, and the frames before are backfilled
    out = track_frames(frames([0.9, 0.5, 0.5, 0.9, 0.5], [0.9, 0.5, 0.5, 0.5, 0.5]), TrackerParams(**params))
    assert {r.cls for r in out} == {"Car"} and [r.frame for r in out] == [0, 1, 2, 3, 4]
    assert track_frames(frames([0.9, 0.5], [0.9, 0.5]), TrackerParams(**params)) == []
    # pedestrians confirmed at their own score (one sure box at 0.6), cars still need two at 0.8
    out = track_frames(frames([0.9, 0.5], [0.65, 0.5]), TrackerParams(**{**params, "confirm_hits": 1, "confirm_score_pedestrian": 0.6}))
    assert {r.cls for r in out} == {"Car", "Pedestrian"}
    out = track_frames(frames([0.7, 0.5], [0.65, 0.5]), TrackerParams(**{**params, "confirm_hits": 1, "confirm_score_pedestrian": 0.6}))
    assert {r.cls for r in out} == {"Pedestrian"}
    # a pedestrian birth score above the box's score starts no pedestrian track; -1 leaves birth_score to them
    born = TrackerParams(min_hits=1, birth_score=0.3, birth_score_pedestrian=0.7)
    assert {r.cls for r in track_frames(frames([0.5], [0.5]), born)} == {"Car"}
    assert {r.cls for r in track_frames(frames([0.5], [0.5]), TrackerParams(min_hits=1, birth_score=0.3))} == {"Car", "Pedestrian"}
    with pytest.raises(ParameterError, match="birth_score_pedestrian"):
        TrackerParams(birth_score_pedestrian=-0.5)


def _walk_then_stand(walk=15, gap=20):
    """A pedestrian walking 1.5 m/s along x for ``walk`` frames, then standing where it stopped,
    unseen for ``gap`` frames, then seen there again for 4 frames."""
    stop = 0.15 * (walk - 1)
    frames = [(k, np.array([[0.15 * k, 0.0, 0.9, 0.0, 0.6, 0.6, 1.7]]), ["Pedestrian"], None) for k in range(walk)]
    frames += [(k, np.zeros((0, 7)), [], None) for k in range(walk, walk + gap)]
    frames += [(k, np.array([[stop, 0.0, 0.9, 0.0, 0.6, 0.6, 1.7]]), ["Pedestrian"], None) for k in range(walk + gap, walk + gap + 4)]
    return frames


@pytest.mark.parametrize("name", ["ukf", "kf"])
def test_hold_gate_finds_a_track_that_stopped_unseen(name):
    from curbside.tracking.filters import FilterParams

    params = dict(filter=name, min_hits=2, max_age=50, gate_pedestrian=1.5, max_gap_fill=5)
    fade = FilterParams(accel_time=0.5)  # the UKF extrapolates its velocity, not its acceleration, over the gap
    moved_on = track_frames(_walk_then_stand(), TrackerParams(**params), fade)
    # the filter extrapolated the walk for 2 s (about 3 m on): the return is outside its gate, a new id
    assert len({r.track_id for r in moved_on}) == 2
    held = track_frames(_walk_then_stand(), TrackerParams(**params, hold_gate=1.0), fade)
    assert len({r.track_id for r in held}) == 1
    assert [r.frame for r in held] == list(range(15)) + [35, 36, 37, 38]  # the 20-frame gap is longer than max_gap_fill
    # the pedestrians' own hold gate: on for them alone, or off for them alone
    alone = track_frames(_walk_then_stand(), TrackerParams(**params, hold_gate_pedestrian=1.0), fade)
    assert len({r.track_id for r in alone}) == 1
    assert len({r.track_id for r in track_frames(_walk_then_stand(), TrackerParams(**params, hold_gate=1.0, hold_gate_pedestrian=0.0), fade)}) == 2
    with pytest.raises(ParameterError):
        TrackerParams(hold_gate=-1.0)


def test_stitch_gap_joins_a_track_lost_longer_than_max_age():
    # a 15-frame blink: the track is deleted after max_age 5 and the car comes back a new track; stitching
    # within 20 frames gives it the first id and the gap is interpolated like any other
    frames = _blinking_car(15)
    params = dict(min_hits=2, max_age=5, gate_car=2.0, gate_growth=1.0)
    lost = track_frames(frames, TrackerParams(**params))
    assert len({r.track_id for r in lost}) == 2
    joined = track_frames(frames, TrackerParams(**params, stitch_gap=20))
    assert len({r.track_id for r in joined}) == 1 and [r.frame for r in joined] == list(range(35))
    np.testing.assert_allclose([r.box[0] for r in joined], 0.5 * np.arange(35), atol=0.3)
    assert all(np.isfinite(r.score) and r.score > 0.5 for r in joined)
    online = track_frames(frames, TrackerParams(**params, stitch_gap=20, interpolate=False))
    assert len({r.track_id for r in online}) == 1 and [r.frame for r in online] == list(range(10)) + list(range(25, 35))
    assert len({r.track_id for r in track_frames(frames, TrackerParams(**params, stitch_gap=10))}) == 2  # gap too long
    # 6 m to the side of where the first would be: another object, not stitched
    aside = track_frames(_blinking_car(15, offset=6.0), TrackerParams(**params, stitch_gap=20))
    assert len({r.track_id for r in aside}) == 2
    # ... unless the stitching gate grows faster than the tracker's: 2 m + 3 m/s x 1.5 s
    wide = track_frames(_blinking_car(15, offset=6.0), TrackerParams(**params, stitch_gap=20, stitch_growth=3.0))
    assert len({r.track_id for r in wide}) == 1
    # the pedestrians' own growth leaves a car's alone
    for ped, ids in ((3.0, 2), (0.0, 1)):
        car = track_frames(_blinking_car(15, offset=6.0), TrackerParams(**params, stitch_gap=20, stitch_growth=3.0 - ped,
                                                                        stitch_growth_pedestrian=ped))
        assert len({r.track_id for r in car}) == ids


def _car_with_a_low_score_ghost():
    """A car at 5 m/s along x, score 0.9; in frame 5 a box scoring 0.2 lies nearer its prediction than
    the car's own box, which lies 1.1 m ahead (a detector's duplicate)."""
    frames = []
    for k in range(10):
        boxes, scores = [[0.5 * k, 0, 0.8, 0, 4, 1.8, 1.5]], [0.9]
        if k == 5:
            boxes, scores = [[0.5 * k + 1.1, 0, 0.8, 0, 4, 1.8, 1.5], [0.5 * k + 0.1, 0.3, 0.8, 0, 4, 1.8, 1.5]], [0.9, 0.2]
        frames.append((k, np.array(boxes), ["Car"] * len(boxes), np.array(scores)))
    return frames


@pytest.mark.parametrize("name", ["ukf", "kf"])
def test_two_stage_association_keeps_low_scores_from_taking_tracks(name):
    params = dict(filter=name, birth_score=0.1, min_hits=1)
    one = track_frames(_car_with_a_low_score_ghost(), TrackerParams(**params))
    # one association: the ghost takes the track, the car's own box starts a second one
    assert len({r.track_id for r in one}) == 2
    two = track_frames(_car_with_a_low_score_ghost(), TrackerParams(**params, high_score=0.5))
    assert len({r.track_id for r in two}) == 1 and len(two) == 10
    # an unsure box may still update a track no sure box took, but never starts one
    lone = [(0, np.array([[0.0, 0, 0.8, 0, 4, 1.8, 1.5]]), ["Car"], [0.3])]
    assert track_frames(lone, TrackerParams(**params, high_score=0.5)) == []
    frames = _blinking_car(0)
    frames[5] = (5, frames[5][1], ["Car"], [0.3])
    kept = track_frames(frames, TrackerParams(**params, high_score=0.5, interpolate=False))
    assert [r.frame for r in kept if r.detected] == list(range(20))


def test_negative_scores_are_one_association_by_default():
    # logit detectors (AB3DMOT's PointRCNN boxes) score below 0: with high_score off nothing is split, so a
    # -1.0 box next to the first of two standing pedestrians updates it, and the 2.0 box between them the second
    box = [0.0, 0, 0.9, 0, 0.8, 0.6, 1.7]
    frames = [(k, np.array([box, [3.0, *box[1:]]]), ["Pedestrian"] * 2, np.array([5.0, 5.0])) for k in range(3)]
    frames.append((3, np.array([[1.4, *box[1:]], [-0.2, *box[1:]]]), ["Pedestrian"] * 2, np.array([2.0, -1.0])))
    params = TrackerParams(min_hits=1, birth_score=0.0, gate_pedestrian=2.0, interpolate=False)
    last = {r.track_id: (r.box[0], r.detected) for r in track_frames(frames, params) if r.frame == 3}
    assert sorted(last) == [1, 2] and all(detected for _, detected in last.values())
    assert -0.2 <= last[1][0] < 0.0 and 1.4 <= last[2][0] < 3.0


def _walker(frames_seen, scores, x0=0.0, speed=1.5, n=None):
    """A pedestrian walking ``speed`` m/s along x from ``x0``, detected in ``frames_seen`` with ``scores``."""
    n = n or max(frames_seen) + 1
    out = []
    for k in range(n):
        if k in frames_seen:
            box = np.array([[x0 + speed * 0.1 * k, 0.0, 0.9, 0.0, 0.8, 0.6, 1.7]])
            out.append((k, box, ["Pedestrian"], [scores[frames_seen.index(k)]]))
        else:
            out.append((k, np.zeros((0, 7)), [], []))
    return out


def test_stitch_tentative_takes_a_lone_unsure_first_sighting():
    # seen once at frame 0 with an unsure score (a track of its own is never confirmed), then from frame 20 on
    # with sure ones: the lone box is the confirmed track's first sighting, 3 m back along its walk
    seen = [0] + list(range(20, 30))
    frames = _walker(seen, [0.5] + [0.9] * 10)
    params = dict(min_hits=2, confirm_score=0.8, max_age=5, max_age_tentative=2, gate_pedestrian=1.0, stitch_gap=30,
                  stitch_growth=0.0, max_gap_fill=0, stitch_back=True)
    plain = track_frames(frames, TrackerParams(**params))
    assert [r.frame for r in plain] == list(range(20, 30))
    joined = track_frames(frames, TrackerParams(**params, stitch_tentative=1))
    assert [r.frame for r in joined] == seen and len({r.track_id for r in joined}) == 1
    # a lone box 3 m off the walk's line is another object's: not taken
    off = _walker(seen, [0.5] + [0.9] * 10)
    off[0] = (0, off[0][1] + np.array([[0.0, 3.0, 0, 0, 0, 0, 0]]), off[0][2], off[0][3])
    assert [r.frame for r in track_frames(off, TrackerParams(**params, stitch_tentative=1))] == list(range(20, 30))
    with pytest.raises(ParameterError):
        TrackerParams(stitch_tentative=-1)


def test_stitch_takes_the_later_track_back_at_its_velocity():
    # a walker seen once (no velocity), unseen 2 s, then seen walking: 3 m from where it was seen, but
    # where the later track, taken back at its velocity, was then
    seen = [0] + list(range(21, 35))
    frames = _walker(seen, [0.9] * len(seen))
    params = TrackerParams(min_hits=1, max_age=3, gate_pedestrian=1.0, stitch_gap=30, stitch_growth=0.0, max_gap_fill=0,
                           stitch_back=True)
    assert len({r.track_id for r in track_frames(frames, params)}) == 1
    # without the backward hypothesis: 3 m from where it was seen, two objects
    assert len({r.track_id for r in track_frames(frames, replace(params, stitch_back=False))}) == 2
    # standing there instead: 3 m from both hypotheses, another object
    frames = _walker([0], [0.9], n=21) + [(k, b + np.array([[3.0, 0, 0, 0, 0, 0, 0]]) if len(b) else b, c, s)
                                          for k, b, c, s in _walker(list(range(21, 35)), [0.9] * 14, speed=0.0)[21:]]
    assert len({r.track_id for r in track_frames(frames, params)}) == 2


def _two_walkers(height_a, height_b, aside=0.0):
    """Walker a (``height_a`` m tall) seen in frames 0-9 walking 1.5 m/s along x, unseen for 2 s; then walker b
    (``height_b``) seen in frames 30-39 where a would be (``aside`` m to the side)."""
    frames = []
    for k in range(40):
        height = height_a if k < 10 else height_b
        box = np.array([[0.15 * k, aside if k >= 30 else 0.0, 0.9, 0.0, 0.5, 0.5, height]])
        seen = k < 10 or k >= 30
        frames.append((k, box if seen else box[:0], ["Pedestrian"] if seen else [], [0.9] if seen else []))
    return frames


def test_stitch_size_keeps_two_walkers_of_different_heights_apart():
    params = dict(min_hits=1, max_age=3, gate_pedestrian=1.0, stitch_gap=30, stitch_growth=0.0, max_gap_fill=0)
    assert len({r.track_id for r in track_frames(_two_walkers(1.6, 1.9), TrackerParams(**params))}) == 1
    # 0.3 m taller after 10 boxes each (the filters' height sigma about 0.05 m): another walker
    sized = TrackerParams(**params, stitch_size=2.0)
    assert len({r.track_id for r in track_frames(_two_walkers(1.6, 1.9), sized)}) == 2
    # the same height: the same walker, stitched as before
    assert len({r.track_id for r in track_frames(_two_walkers(1.7, 1.7), sized)}) == 1
    # 2 m off where it would be after 2 s: stitched only with the pedestrians' gate growing by 0.75 m/s
    assert len({r.track_id for r in track_frames(_two_walkers(1.7, 1.7, aside=2.0), sized)}) == 2
    grown = TrackerParams(**params, stitch_size=2.0, stitch_growth_pedestrian=0.75)
    assert len({r.track_id for r in track_frames(_two_walkers(1.7, 1.7, aside=2.0), grown)}) == 1
    with pytest.raises(ParameterError):
        TrackerParams(stitch_size=-0.1)
    with pytest.raises(ParameterError):
        TrackerParams(stitch_growth_pedestrian=-0.5)


def test_stitch_size_tolerance_follows_the_size_variances():
    # 0.1 m apart: within 2 sigma of the difference for variances 0.01 each (one box's), outside for 0.001 each;
    # track 1 starts 2.1 s after track 0's end exactly where track 0, walking 1.5 m/s along x, would be
    from curbside.tracking.stitch import TrackEnds, link_tracks

    def ends(var):
        return TrackEnds(key=np.array([0, 1]), cls=np.zeros(2, np.int64), first=np.array([0, 30]), last=np.array([9, 39]),
                         first_xy=np.array([[0.0, 0.0], [4.5, 0.0]]), last_xy=np.array([[1.35, 0.0], [5.85, 0.0]]),
                         last_v=np.array([[1.5, 0.0], [1.5, 0.0]]), confirmed=np.ones(2, bool),
                         size=np.array([[0.5, 0.5, 1.7], [0.5, 0.5, 1.8]]), size_var=np.full((2, 3), var))

    params = TrackerParams(stitch_gap=30, stitch_size=2.0)
    assert link_tracks(ends(0.01), np.array([1.0]), np.array([0.0]), params) == {1: 0}
    assert link_tracks(ends(0.001), np.array([1.0]), np.array([0.0]), params) == {}
    assert link_tracks(ends(0.001), np.array([1.0]), np.array([0.0]), TrackerParams(stitch_gap=30)) == {1: 0}


def test_early_velocity_window_follows_straight_window_and_frame_period():
    # a track detected in frames 0-20 whose velocity is its frame number: its velocity near its start is
    # that of its last detection within straight_window_s of its first (10 frames at 1 s and 10 Hz, 5 at 0.5 s)
    from curbside.tracking.stitch import track_ends

    n = 21
    frame, key = np.arange(n), np.zeros(n, np.int64)
    vel = np.column_stack([frame, frame]).astype(float)
    args = (frame, key, np.ones(n, bool), np.zeros(n, np.int64), np.zeros((n, 7)), vel, np.ones(n, np.int64))
    for window_s, period, expect in ((1.0, 0.1, 10), (0.5, 0.1, 5), (1.0, 0.2, 5), (0.01, 0.1, 1)):
        early = TrackerParams(straight_window_s=window_s, frame_period=period).early_frames
        assert track_ends(*args, tentative=0, early_frames=early).first_v[0, 0] == expect


def test_still_gap_fills_a_long_gap_of_a_standing_object_unless_another_track_saw_it():
    seen = [0, 1, 2, 40, 41, 42]
    frames = _walker(seen, [0.9] * 6, speed=0.0)
    params = dict(min_hits=1, max_age=50, gate_pedestrian=1.0, max_gap_fill=10)
    assert [r.frame for r in track_frames(frames, TrackerParams(**params))] == seen
    assert [r.frame for r in track_frames(frames, TrackerParams(**params, still_gap=0.5))] == list(range(43))
    # a second track sees it 1.5 m away meanwhile (it walked off and back): the still fill would report it twice
    frames[20] = (20, np.array([[1.5, 0.0, 0.9, 0.0, 0.8, 0.6, 1.7]]), ["Pedestrian"], [0.9])
    cleared = track_frames(frames, TrackerParams(**params, still_gap=0.5, gap_clearance=2.0))
    assert sorted(r.frame for r in cleared if r.track_id == cleared[0].track_id) == seen
    assert len(track_frames(frames, TrackerParams(**params, still_gap=0.5))) == 43 + 1


def test_min_hits_0_confirms_by_sure_boxes_only():
    # 150 unsure boxes in a row: min_hits 100 would confirm the track at its 100th; 0 never does
    frames = _walker(list(range(150)), [0.5] * 150)
    params = dict(confirm_score=0.8, confirm_hits=2, interpolate=False)
    assert len(track_frames(frames, TrackerParams(**params, min_hits=100))) == 150
    assert track_frames(frames, TrackerParams(**params, min_hits=0)) == []
    sure = _walker(list(range(10)), [0.5] * 8 + [0.9, 0.9])
    assert len(track_frames(sure, TrackerParams(**params, min_hits=0))) == 10  # two sure boxes confirm (and backfill)


def test_straight_window_sets_how_much_track_the_speeds_need():
    # detected 0.6 s before and after a 3 s gap, walking straight on: a 1 s window needs 0.5 s each side, 2 s needs 1 s
    seen = list(range(0, 7)) + list(range(37, 44))
    frames = _walker(seen, [0.9] * len(seen))
    params = dict(min_hits=1, max_age=5, gate_pedestrian=2.0, max_gap_fill=5, straight_gap=1.0, stitch_gap=40)
    assert len(track_frames(frames, TrackerParams(**params))) == 44
    assert len(track_frames(frames, TrackerParams(**params, straight_window_s=2.0))) == len(seen)
    # straight_gap_pedestrian sets the pedestrians' own limit (0: off for them; a car's gap is still filled)
    assert len(track_frames(frames, TrackerParams(**params, straight_gap_pedestrian=0.0))) == len(seen)
    car = dict(min_hits=2, max_age=5, interpolate=True, gate_car=2.0, max_gap_fill=5, gate_growth=1.0, stitch_gap=40)
    assert len(track_frames(_blinking_car(30), TrackerParams(**car, straight_gap=1.0, straight_gap_pedestrian=0.0))) == 50
    assert len(track_frames(frames, TrackerParams(**{**params, "straight_gap": 0.0}, straight_gap_pedestrian=1.0))) == 44
    with pytest.raises(ParameterError):
        TrackerParams(straight_gap_pedestrian=-0.5)
