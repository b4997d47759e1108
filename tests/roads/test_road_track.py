"""The road's course from a rider's trajectory: swerves removed, curves and corners kept, and the
rider's lateral position on the road carried into the fusion of curbs."""
from __future__ import annotations

import numpy as np

from curbside.roads.fusion import FrameRecord, SplitSummary, fuse_curbs
from curbside.roads.track import road_track, track_arc, trajectory_axis
from curbside.roads.params import RoadParams
from curbside.roads.split import SIDES, SideResult, split_frame
from curbside.transforms import rotation_rpy

from .synthetic import vlp16_frame


def _poses(xy: np.ndarray) -> np.ndarray:
    """(F,4,4) poses along a path, heading along it."""
    d = np.gradient(xy, axis=0)
    yaw = np.arctan2(d[:, 1], d[:, 0])
    M = np.tile(np.eye(4), (len(xy), 1, 1))
    M[:, :3, :3] = rotation_rpy(np.zeros(len(xy)), np.zeros(len(xy)), yaw)
    M[:, :2, 3] = xy
    return M


def _swerve(x: np.ndarray, at: float = 0.0, amount: float = 3.0) -> np.ndarray:
    """A rider 'amount' metres left for 10 m around ``at`` (abrupt out, eased back over 3 m)."""
    y = np.zeros_like(x)
    y[(x >= at - 5.0) & (x <= at + 5.0)] = amount
    back = (x > at + 5.0) & (x < at + 8.0)
    y[back] = amount * (1.0 - (x[back] - at - 5.0) / 3.0)
    return y


def test_a_swerve_leaves_the_axis_straight_and_the_lateral_position_on_the_road():
    x = np.arange(-60.0, 60.0, 0.45)
    M = _poses(np.column_stack([x, _swerve(x)]))
    track, lateral = road_track(M)
    k = int(np.argmin(np.abs(x - 1.0)))  # a frame in the middle of the swerve
    raw = trajectory_axis(M, M[k], 30.0)
    axis = trajectory_axis(M, M[k], 30.0, track)
    assert np.ptp(raw[:, 1]) > 2.5  # the rider's path bends by the swerve
    assert np.max(np.abs(axis[:, 1])) < 0.05  # the road's course through the sensor does not
    assert np.ptp(axis[:, 0]) > 55.0
    assert abs(lateral[k] - 3.0) < 0.05 and abs(lateral[0]) < 1e-9 and abs(lateral[-1]) < 0.05
    # Distance along the course: the sideways steps add nothing.
    assert abs(track_arc(track)[-1] - (x[-1] - x[0])) < 0.1


def test_curves_and_corners_are_kept():
    # A 40 m radius curve: the course follows the rider's path.
    theta = np.linspace(-1.2, 1.2, 200)
    M = _poses(np.column_stack([40 * np.sin(theta), 40 - 40 * np.cos(theta)]))
    track, lateral = road_track(M)
    for k in (50, 100, 150):
        assert np.max(np.abs(trajectory_axis(M, M[k], 30.0, track) - trajectory_axis(M, M[k], 30.0))) < 0.1
    assert np.max(np.abs(lateral)) < 0.1
    # A right-angle corner (straight, quarter circle of 8 m radius, straight): heading changes one way only.
    a = np.linspace(0, np.pi / 2, 30)
    leg = np.arange(0.45, 40.0, 0.45)
    xy = np.vstack([np.column_stack([-leg[::-1], np.full(leg.size, 8.0)]),
                    np.column_stack([8 * np.sin(a), 8 * np.cos(a)]),
                    np.column_stack([np.full(leg.size, 8.0), -leg])])
    M = _poses(xy)
    track, _ = road_track(M)
    k = leg.size + 15  # in the corner
    err = np.linalg.norm(trajectory_axis(M, M[k], 20.0, track) - trajectory_axis(M, M[k], 20.0), axis=1)
    assert err.max() < 0.05


def test_the_split_at_a_swerve_measures_curbs_from_the_sensor():
    # The frame is taken 3 m left of the rider's usual line (the sensor's own street has curbs
    # 3 m left and 4 m right of it); the ride's raw path bends back 5 m behind.
    cloud, truth, ground = vlp16_frame(seed=3, left=3.0, right=4.0)
    x = np.arange(-60.0, 60.0, 0.45)
    y = _swerve(x) - 3.0  # the sensor (x ~ 0) sits at y = 0, the rest of the ride 3 m to the right
    M = _poses(np.column_stack([x, y]))
    k = int(np.argmin(np.abs(x)))
    pose = M[k].copy()
    pose[:2, 3] = (0.0, 0.0)
    track, _ = road_track(M)
    bent = split_frame(cloud, ground, axis=trajectory_axis(M, pose, 40.0))
    straight = split_frame(cloud, ground, axis=trajectory_axis(M, pose, 40.0, track))
    assert abs(straight.sides["left"].curb_offset - 3.0) < 0.1
    assert abs(straight.sides["right"].curb_offset - 4.0) < 0.1
    wrong = lambda fs: np.mean((fs.classification == 64) != (truth == 64))  # noqa: E731
    assert wrong(straight) < 0.6 * wrong(bent)


def _record(i: int, arc: float, curb: float, p: RoadParams) -> FrameRecord:
    """A frame whose every segment sees a right-side curb ``curb`` metres from its own sensor."""
    n_seg = int(np.ceil(2 * p.split.max_along / p.split.segment_length))
    centers = -p.split.max_along + (np.arange(n_seg) + 0.5) * p.split.segment_length
    observed = np.abs(centers) < 14.0
    sides = {sd: SideResult(sd, "ok") for sd in SIDES}
    sides["right"] = SideResult("right", "ok", sidewalk=True, curb_offset=curb)
    ones, nan = np.ones(n_seg), np.full(n_seg, np.nan)
    fs = SplitSummary("ok", sides,
                    centers, segment_curb={"left": nan.copy(), "right": np.full(n_seg, curb)},
                    segment_present={"left": np.zeros(n_seg), "right": ones},
                    segment_observed={sd: observed.copy() for sd in SIDES},
                    segment_walk_extent={"left": np.full((n_seg, 2), np.nan), "right": np.full((n_seg, 2), np.nan)})
    return FrameRecord(f"{i:06d}", i, fs, np.eye(4), arc)


def test_fused_curbs_follow_the_rider_across_the_road():
    # A straight kerb 4 m right of the rider's usual line; frames 40-59 ride 2 m further left, so
    # they see it 6 m away. Each fused offset is from the frame's own sensor.
    p = RoadParams()
    arc = np.arange(100) * 0.45
    lateral = np.where((np.arange(100) >= 40) & (np.arange(100) < 60), 2.0, 0.0)
    records = [_record(i, a, 4.0 + lat, p) for i, (a, lat) in enumerate(zip(arc, lateral))]
    fused = fuse_curbs(records, arc, p, lateral=lateral)["right"]
    assert fused["sidewalk"].all()
    np.testing.assert_allclose(fused["curb_offset"], 4.0 + lateral, atol=1e-9)
    # Without the lateral positions the frames beside the swerve take a mixture.
    blind = fuse_curbs(records, arc, p)["right"]["curb_offset"]
    assert np.max(np.abs(blind - (4.0 + lateral))) > 1.0


def test_a_dense_noisy_trajectory_and_a_stop():
    # 100 Hz at 5 m/s with 2 cm of position noise (each 5 cm step turned by up to tens of degrees),
    # and a 30 s stop in the middle, jittering in place.
    rng = np.random.default_rng(0)
    x = np.concatenate([np.arange(1500) * 0.05, np.full(3000, 75.0), 75.0 + np.arange(1, 1501) * 0.05])
    M = np.tile(np.eye(4), (x.size, 1, 1))
    M[:, 0, 3] = x
    M[:, 1, 3] = rng.normal(0.0, 0.02, x.size)
    track, lateral = road_track(M)
    assert abs(track_arc(track)[-1] - 150.0) < 1.0  # the stop adds no length
    for k in (700, 3000, 5200):
        axis = trajectory_axis(M, M[k], 20.0, track)
        assert np.max(np.abs(axis[:, 1] + M[k, 1, 3])) < 0.15  # the road's line (y = 0) in the sensor frame
    near = slice(2000, 4000)
    assert np.max(np.abs(lateral[near] - lateral[2000] - (M[near, 1, 3] - M[2000, 1, 3]))) < 0.15


def test_a_swerve_at_the_end_of_the_ride_is_left_out_too():
    # Within a half-window of the ride's end the centred window has narrowed to a few chords; the
    # heading there is continued from the full windows instead.
    x = np.arange(-60.0, 60.0, 0.45)
    M = _poses(np.column_stack([x, _swerve(x, at=50.0)]))
    track, lateral = road_track(M)
    for at in (44.0, 50.0, 54.0):
        k = int(np.argmin(np.abs(x - at)))
        assert np.max(np.abs(trajectory_axis(M, M[k], 30.0, track)[:, 1])) < 0.05  # straight through the sensor
    assert abs(lateral[int(np.argmin(np.abs(x - 50.0)))] - 3.0) < 0.05
