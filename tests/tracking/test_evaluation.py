"""Tracking metrics: a hand-computed HOTA / MOTA case, the fast CLEAR MOT equals motmetrics, the
noise protocol, the paper's scenarios."""
import numpy as np
import pytest

from curbside.evaluation.tracking import (NoiseProtocol, noisy_detections, quick_mota, records_table,
                                          score_sequences)
from curbside.io.kitti_tracking import table_from_boxes
from curbside.tracking.scenarios import noisy, pedestrian_turn, position_rmse
from curbside.tracking.tracker import TrackerParams, track_frames


def _table(frames, ids, xs, cls="Car"):
    boxes = np.array([[x, 0.0, 0.8, 0.0, 4.0, 1.8, 1.5] for x in xs])
    return table_from_boxes(frames, ids, [cls] * len(frames), boxes, None)


def test_hand_computed_case():
    pytest.importorskip("trackeval", reason="HOTA comes from TrackEval (pip install trackeval)")
    # one truth track over 4 frames; the tracker reports it perfectly placed but with id 7 in frames
    # 0-1 and id 8 in frames 2-3, plus one false box far away in frame 3.
    truth = _table([0, 1, 2, 3], [1, 1, 1, 1], [0, 1, 2, 3])
    hyp = _table([0, 1, 2, 3, 3], [7, 7, 8, 8, 9], [0, 1, 2, 3, 30])
    s = score_sequences([(truth, hyp, 4)], "Car")
    # CLEAR MOT: 0 misses, 1 false positive, 1 switch over 4 truth boxes -> MOTA 0.5
    assert (s["FN"], s["FP"], s["IDSW"], s["GT"]) == (0, 1, 1, 4)
    assert s["MOTA"] == pytest.approx(0.5)
    assert s["MOTP_m"] == pytest.approx(0.0)
    # IDF1: best id 7 (or 8) covers 2 of 4 truth boxes; IDTP 2, IDFN 2, IDFP 3 -> 4 / 11
    assert s["IDF1"] == pytest.approx(2 * 2 / (2 * 2 + 2 + 3))
    # HOTA (Luiten et al. 2021), similarity 1 at every alpha: DetA = 4 / (4 + 0 + 1) = 0.8; each TP's
    # association: TPA 2, FNA 2, FPA 0 -> 0.5; HOTA = sqrt(0.8 * 0.5)
    assert s["DetA"] == pytest.approx(0.8)
    assert s["AssA"] == pytest.approx(0.5)
    assert s["HOTA"] == pytest.approx(np.sqrt(0.4))


def test_motp_over_sequences_ignores_one_without_matches():
    # one sequence matched 0.5 m off in 2 frames, one whose car is never found: MOTP is the matched 0.5 m
    seen = (_table([0, 1], [1, 1], [0.0, 1.0]), _table([0, 1], [5, 5], [0.5, 1.5]), 2)
    missed = (_table([0, 1], [1, 1], [0.0, 1.0]), _table([], [], []), 2)
    s = score_sequences([seen, missed], "Car")
    assert s["MOTP_m"] == pytest.approx(0.5) and (s["FN"], s["GT"]) == (2, 4)
    assert np.isnan(score_sequences([missed], "Car")["MOTP_m"])


def test_quick_mota_equals_motmetrics():
    rng = np.random.default_rng(4)
    n = 40
    frames, ids, xs = [], [], []
    for k in range(n):
        for tid in range(5):
            frames.append(k)
            ids.append(tid)
            xs.append(tid * 3.0 + 0.05 * k)
    truth = _table(frames, ids, xs)
    keep = rng.random(len(frames)) > 0.2
    hyp_ids = np.array(ids) + 10 + (rng.random(len(ids)) < 0.05) * 100  # some id swaps
    hyp = _table(np.array(frames)[keep], hyp_ids[keep], (np.array(xs) + rng.normal(0, 0.8, len(xs)))[keep])
    s = score_sequences([(truth, hyp, n)], "Car")
    fn, fp, sw, gt = quick_mota(truth, hyp, "Car", 2.0, n)
    assert (fn, fp, sw, gt) == (s["FN"], s["FP"], s["IDSW"], s["GT"])


def test_noise_protocol_rates():
    truth = _table(np.repeat(np.arange(400), 5), np.tile(np.arange(5), 400), np.tile(np.arange(5) * 5.0, 400))
    dets = noisy_detections(truth, seed=1)
    true = dets.score >= 0.6
    assert np.mean(dets.score[dets.score > 0.6] > 0) == 1
    n_fp_expected = 0.5 * 400
    n_true_expected = 0.85 * 2000
    assert abs(len(dets) - n_true_expected - n_fp_expected) < 80
    assert np.all(np.diff(dets.frame) >= 0) and np.all(dets.track_id == -1)
    again = noisy_detections(truth, seed=1)
    np.testing.assert_array_equal(again.values, dets.values)
    assert true.sum() > 0
    zero = noisy_detections(truth, 2, NoiseProtocol(miss=0.0, fp_rate=0.0, sigma_xz=0.0, sigma_y=0.0, size=0.0, heading=0.0))
    np.testing.assert_allclose(zero.boxes(), truth.boxes(), atol=1e-9)


def test_tracker_scores_well_on_noisy_truth():
    truth = _table(np.repeat(np.arange(100), 4), np.tile(np.arange(4), 100),
                   np.concatenate([np.arange(4) * 6.0 + 0.5 * k for k in range(100)]))
    dets = noisy_detections(truth, seed=3)
    recs = track_frames(dets.frames(), TrackerParams())
    s = score_sequences([(truth, records_table(recs), 100)], "Car")
    assert s["MOTA"] > 0.9 and s["IDSW"] <= 2


def test_scenario_filters_beat_raw_detections():
    truth = pedestrian_turn()
    raw = np.sqrt(np.mean(np.sum((noisy(truth, 0)[10:, :2] - truth[10:, :2]) ** 2, axis=1)))
    for name in ("ukf", "kf"):
        assert position_rmse(name, truth, [0]) < raw


def test_uav_truth_blinks_filled(tmp_path):
    from curbside.evaluation.tracking import read_uav_truth

    head = "frame,time,track_id,class,kind,x,y,z,length,width,height,yaw,sensor_x,sensor_y,sensor_z,sensor_yaw,points,moving\n"
    rows = [(0, 10.0), (3, 13.0), (20, 30.0)]  # a gap of 2 frames (filled) and one of 16 (not)
    text = head + "".join(f"{f},{f / 10},7,Pedestrian,pedestrian,0,0,0,0.8,0.6,1.7,0,{x},2.0,-49.0,0.5,9,1\n" for f, x in rows)
    (tmp_path / "tracks.csv").write_text(text)
    seen, filled = read_uav_truth(tmp_path), read_uav_truth(tmp_path, fill_gaps=10)
    assert seen.frame.tolist() == [0, 3, 20]
    assert filled.frame.tolist() == [0, 1, 2, 3, 20]
    np.testing.assert_allclose(filled.boxes()[:4, 0], [10, 11, 12, 13])
    np.testing.assert_allclose(filled.boxes()[:, 1], 2.0)


def test_tuning_never_worsens_the_objective():
    from curbside.evaluation.tracking import SequenceSet, tune

    truth = _table(np.repeat(np.arange(60), 3), np.tile(np.arange(3), 60),
                   np.concatenate([np.arange(3) * 8.0 + 0.4 * k for k in range(60)]))
    data = SequenceSet({"a": truth}, seeds=(0,))
    start = {"min_hits": 4, "max_age": 1, "output_coast": 0}
    best, score = tune(data, ["a"], start, grid={"min_hits": (1, 2, 4), "output_coast": (0, 1)}, passes=1)
    assert score >= data.objective(start, ["a"])
    assert set(best) == set(start)
    lines = []  # a grid entry the start leaves to the declared default is logged as such when it never wins
    tune(data, ["a"], start, grid={"max_gap_fill": (1000,)}, passes=1, log=lines.append)
    coupled, _ = tune(data, ["a"], start, grid={"min_hits+output_coast": ((2, 1), (4, 0))}, passes=1)
    assert (coupled["min_hits"], coupled["output_coast"]) in ((2, 1), (4, 0))
    assert lines and "max_gap_fill = " in lines[0]


def test_scenarios_known_motion_bounded_and_ordered():
    from curbside.tracking.scenarios import MPH, car_speed_steps, seed_rmse

    truth = car_speed_steps()
    speed = np.diff(truth[:, 0]) / 0.1
    assert speed[0] == pytest.approx(10 * MPH) and set(np.round(speed[truth[1:, 0] > 80] / MPH, 6)) == {5.0, 15.0}
    raw = np.sqrt(np.mean(np.sum((noisy(truth, 0)[10:, :2] - truth[10:, :2]) ** 2, axis=1)))
    rmse = {f: seed_rmse(f, truth, [0, 1]) for f in ("ukf", "ekf", "kf")}
    for f, r in rmse.items():  # every filter beats its detections (0.28 m) and stays bounded
        assert np.all(r < raw) and np.all(r < 0.26), f
    # the 13-D filters share one model and one tuning: they differ by far less than the noise
    assert np.all(np.abs(rmse["ukf"] - rmse["ekf"]) < 0.02)


def test_scenario_table_pairs_the_filters():
    from curbside.tracking.scenarios import scenario_table

    table = scenario_table(seeds=[0, 1])
    for row in table.values():
        assert set(row) >= {"ukf", "ekf", "kf", "detections", "ukf_minus_ekf", "ukf_minus_ekf_se"}
        assert row["ukf"] < row["detections"] and row["ukf_minus_ekf_se"] >= 0


def test_ctra_follows_the_turn_closer_than_constant_acceleration():
    from curbside.tracking.filters import FilterParams
    from curbside.tracking.scenarios import YAW_GRID, tuned_params

    truth = pedestrian_turn()
    for name in ("ukf", "ekf"):  # the same model in both filters: the heading drives the velocity round the turn
        ca = position_rmse(name, truth, [0, 1], FilterParams())
        ctra = position_rmse(name, truth, [0, 1], FilterParams(motion="ctra"))
        assert ctra < 0.85 * ca
    # with ctra both of its noises are tuned, on one grid for the UKF and the EKF
    picked = tuned_params("ekf", truth[:60], [0], FilterParams(motion="ctra"), grid=(1.0,))
    assert picked.motion == "ctra" and picked.jerk == 1.0 and picked.yaw_accel in YAW_GRID


def test_uav_protocol_tracks_given_detections(tmp_path):
    from curbside.evaluation.tracking import read_uav_truth, uav_protocol

    head = "frame,time,track_id,class,kind,x,y,z,length,width,height,yaw,sensor_x,sensor_y,sensor_z,sensor_yaw,points,moving\n"
    rows = "".join(f"{f},{f / 10},{i},Car,car,0,0,0,4.2,1.8,1.5,0,{x0 + 0.8 * f},{y},-49.0,0,30,1\n"
                   for f in range(30) for i, (x0, y) in enumerate([(-20.0, 3.0), (5.0, -6.0)]))
    (tmp_path / "tracks.csv").write_text(head + rows)
    perfect = {str(tmp_path): read_uav_truth(tmp_path)}  # the truth boxes themselves as the detector's output
    res = uav_protocol([tmp_path], {"min_hits": 1}, filters=("ukf",), detections=perfect)
    assert res["detections"] == "detector" and res["seeds"] is None
    assert res["ukf"]["Car"]["MOTA"] == pytest.approx(1.0) and res["ukf"]["Car"]["IDSW"] == 0


_HEAD = "frame,time,track_id,class,kind,x,y,z,length,width,height,yaw,sensor_x,sensor_y,sensor_z,sensor_yaw,points,moving\n"


def _walker_csv(path, rows):
    """tracks.csv of one pedestrian (id 7) walking along sensor x: (frame, x, points) per sighting."""
    text = _HEAD + "".join(f"{f},{f / 10},7,Pedestrian,pedestrian,0,0,0,0.8,0.6,1.7,0,{x},2.0,-49.0,0.5,{n},1\n" for f, x, n in rows)
    (path / "tracks.csv").write_text(text)


def test_visible_truth_requires_seen_boxes_and_ignores_the_rest(tmp_path):
    from curbside.evaluation.tracking import read_uav_visible_truth

    # seen in frames 0, 3 (one point only) and 20; unseen in between
    _walker_csv(tmp_path, [(0, 10.0, 9), (3, 13.0, 1), (20, 30.0, 12)])
    required, dont_care = read_uav_visible_truth(tmp_path, min_points=2)
    assert required.frame.tolist() == [0, 20]
    # don't care: the 1-point box and every unseen frame between first and last sighting, interpolated
    assert dont_care.frame.tolist() == list(range(1, 20))
    np.testing.assert_allclose(dont_care.boxes()[:, 0], np.arange(11.0, 30.0))
    required1, dont_care1 = read_uav_visible_truth(tmp_path)  # min_points 1: the 1-point box is required
    assert required1.frame.tolist() == [0, 3, 20] and 3 not in dont_care1.frame.tolist()


def test_drop_dont_care_scores_only_required_boxes(tmp_path):
    from curbside.evaluation.tracking import drop_dont_care, read_uav_visible_truth

    _walker_csv(tmp_path, [(0, 10.0, 9), (5, 15.0, 9), (10, 20.0, 9)])
    required, dont_care = read_uav_visible_truth(tmp_path)
    frames = np.arange(11)
    # a tracker that coasts through the unseen frames (on the truth), plus one false box far away
    hyp = table_from_boxes(np.r_[frames, 4], np.r_[np.ones(11, int), 2], ["Pedestrian"] * 12,
                           np.array([[10.0 + f, 2.0, -48.15, 0.5, 0.8, 0.6, 1.7] for f in frames] + [[40.0, 2.0, -48.15, 0, 0.8, 0.6, 1.7]]))
    order = np.argsort(hyp.frame, kind="stable")
    hyp = hyp.subset(order)
    kept = drop_dont_care(required, dont_care, hyp, 2.0, 11)
    assert sorted(kept.frame.tolist()) == [0, 4, 5, 10]  # the coasted boxes are neither right nor wrong; the false one stays
    s = score_sequences([(required, kept, 11)], "Pedestrian")
    assert (s["FN"], s["FP"], s["IDSW"], s["GT"]) == (0, 1, 0, 3)
    # a tracker reporting only its detections scores the same FN / GT: coasting is not required
    only_seen = hyp.subset(np.isin(hyp.frame, [0, 5, 10]) & (hyp.track_id == 1))
    s = score_sequences([(required, drop_dont_care(required, dont_care, only_seen, 2.0, 11), 11)], "Pedestrian")
    assert (s["FN"], s["FP"], s["GT"]) == (0, 0, 3)


def test_uav_protocol_visible_truth(tmp_path):
    from curbside.evaluation.tracking import read_uav_truth, uav_protocol

    _walker_csv(tmp_path, [(f, 5.0 + 0.12 * f, 9) for f in range(0, 40, 3)])  # seen every third frame
    perfect = {str(tmp_path): read_uav_truth(tmp_path)}
    cfg = {"min_hits": 1, "max_gap_fill": 1000}
    vis = uav_protocol([tmp_path], cfg, filters=("kf",), detections=perfect, truth="visible")
    assert vis["truth"] == "visible" and vis["kf"]["Pedestrian"]["GT"] == 14
    assert vis["kf"]["Pedestrian"]["MOTA"] == pytest.approx(1.0)
    filled = uav_protocol([tmp_path], {**cfg, "interpolate": False}, filters=("kf",), detections=perfect, fill_gaps=10,
                          truth="filled")
    # the default is the visible truth (the paper's)
    assert uav_protocol([tmp_path], cfg, filters=("kf",), detections=perfect)["truth"] == "visible"
    # the filled truth counts the unseen frames too: a tracker that reports only detections misses 2 in 3
    assert filled["kf"]["Pedestrian"]["GT"] == 40 and filled["kf"]["Pedestrian"]["FN"] == 26


def test_uav_tunings_search_values_of_the_uav_grid_from_complete_starts():
    import dataclasses

    from curbside.evaluation.tracking import UAV_TUNING_GRID, UAV_TUNINGS, split_params, uav_tuning
    from curbside.tracking.tracker import PRESETS

    for name in UAV_TUNINGS:
        start, grid = uav_tuning(name)
        for key, values in grid.items():
            names = key.split("+")
            for v in values:
                assert all(x in UAV_TUNING_GRID[n] for n, x in zip(names, v if len(names) > 1 else (v,))), (key, v)
            assert set(names) <= set(start)
        tp, fp = split_params(start)  # a valid configuration
        assert (name in PRESETS or name == "uav-s20") and dataclasses.is_dataclass(tp)  # uav-s20: recorded, not shipped
    from curbside.errors import ParameterError

    with pytest.raises(ParameterError, match="unknown tuning"):
        uav_tuning("kitti")


def test_false_boxes_in_a_sequence_without_truth_of_the_class_count():
    # two sequences: one with a car tracked perfectly, one with no car at all but a reported (false) one
    truth = _table(np.arange(10), np.zeros(10, int), np.linspace(0, 9, 10))
    empty = truth.subset(np.zeros(len(truth), bool))
    hyp = records_table([])
    s = score_sequences([(truth, truth, 10), (empty, _table(np.arange(4), np.zeros(4, int), np.zeros(4)), 10)], "Car")
    assert (s["GT"], s["FP"], s["FN"]) == (10, 4, 0) and s["MOTA"] == pytest.approx(0.6)
    assert quick_mota(empty, _table(np.arange(4), np.zeros(4, int), np.zeros(4)), "Car", 2.0, 10)[1] == 4
    assert score_sequences([(empty, hyp, 10)], "Car") == {"sequences": 0}
