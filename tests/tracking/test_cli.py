"""curbside track / evaluate tracking: outputs beside OUT, world frame from poses, one-line errors."""
import json

import numpy as np
import pytest

from curbside.cli.main import main
from curbside.io.kitti_tracking import read_tracking, table_from_boxes, write_tracking


def _dets(path, n=20, gap=(8,)):
    frames, boxes, types = [], [], []
    for k in range(n):
        if k in gap:
            continue
        frames += [k, k]
        boxes += [[10 + 0.5 * k, 2.0, 0.8, 0.0, 4.0, 1.8, 1.5], [6.0, -3 + 0.14 * k, 0.9, 1.57, 0.8, 0.6, 1.75]]
        types += ["Car", "Pedestrian"]
    write_tracking(table_from_boxes(frames, [-1] * len(frames), types, np.array(boxes), [0.9] * len(frames)), path)
    return path


def test_track_writes_ids_and_tracks_csv(tmp_path, capsys):
    dets = _dets(tmp_path / "dets.txt")
    out = tmp_path / "res" / "tracked.txt"
    assert main(["track", str(dets), str(out), "--filter", "kf"]) == 0
    table = read_tracking(out)
    assert sorted(set(table.track_id)) == [1, 2]
    assert 8 in table.frame  # the empty frame is coasted through
    rows = (tmp_path / "res" / "tracks.csv").read_text().splitlines()
    assert len(rows) == 3 and rows[0].startswith("track_id,class,first_frame")
    car = [r for r in rows if ",Car," in r][0].split(",")
    assert abs(float(car[7]) - 5.0) < 0.6  # mean speed 5 m/s
    assert "2 tracks" in capsys.readouterr().out


def test_track_in_world_frame_with_poses(tmp_path):
    dets = _dets(tmp_path / "dets.txt", gap=())
    # the sensor turns 90 degrees and moves; boxes given in its frame follow from fixed world boxes
    rows = ["frame,time,x,y,z,roll,pitch,yaw"] + [f"{k},{k / 10},{121000 + k},{487000.0},{50.0},0,0,{0.05 * k}" for k in range(20)]
    (tmp_path / "poses.csv").write_text("\n".join(rows) + "\n")
    (tmp_path / "meta.json").write_text(json.dumps({"crs": "EPSG:7415"}))
    out = tmp_path / "tracked.txt"
    assert main(["track", str(dets), str(out)]) == 0
    import csv

    import geopandas as gpd
    from pyproj import Transformer

    rows = {int(r["track_id"]): r for r in csv.DictReader((tmp_path / "tracks.csv").open())}
    # the default product: a GeoPackage in the poses' CRS (RD New + NAP), as QGIS/geopandas read it
    placed = gpd.read_file(tmp_path / "trajectories.gpkg")
    assert placed.crs.equals("EPSG:7415") and len(placed) == 2 and "frame" not in placed.columns
    for tid, line in zip(placed["track_id"], placed.geometry):
        assert line.coords[0][:2] == pytest.approx((float(rows[tid]["start_x"]), float(rows[tid]["start_y"])), abs=1e-3)
    # on request: RFC 7946 GeoJSON, WGS 84 with no crs member
    assert main(["track", str(dets), str(out), "--vector-format", "geojson"]) == 0
    geo = json.loads((tmp_path / "trajectories.geojson").read_text())
    assert "crs" not in geo and len(geo["features"]) == 2
    frame = gpd.read_file(tmp_path / "trajectories.geojson")
    assert frame.crs.to_epsg() == 4326
    # back in RD New each track starts where tracks.csv (world frame of the poses) says, to the millimetre
    to_rd = Transformer.from_crs("EPSG:4326", "EPSG:28992", always_xy=True)
    for tid, line in zip(frame["track_id"], frame.geometry):
        x, y = to_rd.transform(*line.coords[0][:2])
        assert abs(x - float(rows[tid]["start_x"])) < 0.002 and abs(y - float(rows[tid]["start_y"])) < 0.002
    assert (tmp_path / "trajectories.png").stat().st_size > 0
    # output boxes are back in each frame's sensor (camera) frame: they match the input detections
    table, given = read_tracking(out), read_tracking(dets)
    car_out = table.boxes()[(table.type == "Car") & (table.frame == 10)][0]
    car_in = given.boxes()[(given.type == "Car") & (given.frame == 10)][0]
    np.testing.assert_allclose(car_out[:2], car_in[:2], atol=0.3)


def test_track_bad_input_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.txt"
    bad.write_text("0 -1 Car 0 0 0 0 0 0 0 1.5 1.6 3.9 1 1.7 nan 0 0.9\n")
    assert main(["track", str(bad), str(tmp_path / "o.txt")]) == 2
    err = capsys.readouterr().err.strip()
    assert "NaN" in err and len(err.splitlines()) == 1
    bad.write_text("1 -1 Car 0 0 0 0 0 0 0 1.5 1.6 3.9 1 1.7 9 0 0.9\n0 -1 Car 0 0 0 0 0 0 0 1.5 1.6 3.9 1 1.7 9 0 0.9\n")
    assert main(["track", str(bad), str(tmp_path / "o.txt")]) == 2
    assert "sorted" in capsys.readouterr().err
    bad.write_text("0 -1 Car 0 0 0 0 0 0 1.5 1.6 3.9 1 1.7 9 0.9\n")  # 16 columns
    assert main(["track", str(bad), str(tmp_path / "o.txt")]) == 2
    assert "columns" in capsys.readouterr().err


def test_evaluate_tracking_scores_an_output(tmp_path, capsys):
    dets = _dets(tmp_path / "dets.txt", gap=())
    out = tmp_path / "tracked.txt"
    assert main(["track", str(dets), str(out)]) == 0
    assert main(["evaluate", "tracking", str(out), str(dets), "--out", str(tmp_path / "ev")]) == 0
    report = json.loads((tmp_path / "ev.json").read_text())
    assert report["Car"]["MOTA"] > 0.95 and report["Pedestrian"]["IDSW"] == 0
    assert "MOTA" in capsys.readouterr().out


def test_monitor_counts_tracks_on_a_simulated_flight(tmp_path, capsys):
    frames = tmp_path / "flight"
    assert main(["simulate", "uav", "--seed", "1", "--frames", "4", "--out", str(frames)]) == 0
    out = tmp_path / "monitor"
    assert main(["monitor", str(frames), str(out), "--min-hits", "2"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 4 and summary["world_frame"].endswith("poses.csv")
    assert sum(summary["detections"].values()) > 0
    assert (out / "detections" / "label_2" / "000003.txt").is_file()
    table = read_tracking(out / "tracks.txt")
    assert len(table) > 0 and sum(c["tracks"] for c in summary["classes"].values()) == len(set(table.track_id))
    assert (out / "trajectories.gpkg").is_file() and (out / "tracks.csv").is_file()
    assert summary["provenance"]["software"] == "curbside" and summary["provenance"]["argv"][1] == "monitor"


def test_monitor_frames_without_calibration(tmp_path, capsys):
    (tmp_path / "f" / "velodyne").mkdir(parents=True)
    np.zeros((10, 4), np.float32).tofile(tmp_path / "f" / "velodyne" / "000000.bin")
    assert main(["monitor", str(tmp_path / "f"), str(tmp_path / "o")]) == 2
    assert "calibration" in capsys.readouterr().err


def test_track_preset_and_options_on_top(tmp_path, capsys):
    from curbside.cli.main import build_parser
    from curbside.cli.track import tracking_params

    args = build_parser().parse_args(["track", "d.txt", "o.txt", "--preset", "uav", "--max-age", "7", "--f-jerk", "3"])
    tp, fp = tracking_params(args)
    from curbside.tracking.tracker import PRESETS

    uav_t, uav_f = PRESETS["uav"]
    assert (tp.max_age, fp.jerk) == (7, 3.0)  # given ones win
    assert (tp.min_hits, tp.gate_growth, tp.hold_gate, fp.accel_time) == (uav_t["min_hits"], uav_t["gate_growth"],
                                                                         uav_t["hold_gate"], uav_f["accel_time"])
    det_t, det_f = PRESETS["uav-pointrcnn"]
    tp, fp = tracking_params(build_parser().parse_args(["monitor", "f", "o", "--preset", "uav-pointrcnn"]))
    assert (tp.birth_score, tp.high_score, tp.stitch_gap, fp.jerk) == (det_t["birth_score"], det_t["high_score"],
                                                                       det_t["stitch_gap"], det_f["jerk"])
    tp, fp = tracking_params(build_parser().parse_args(["track", "d.txt", "o.txt", "--min-hits", "3"]))
    assert (tp.min_hits, tp.max_age, fp.accel_time) == (3, 5, 0.0)  # no preset: the declared defaults
    dets = _dets(tmp_path / "dets.txt", gap=tuple(range(6, 12)))  # a 6-frame gap: one id each through it
    out = tmp_path / "res" / "tracked.txt"
    assert main(["track", str(dets), str(out), "--preset", "uav"]) == 0
    table = read_tracking(out)
    assert sorted(set(table.track_id)) == [1, 2] and 8 in table.frame


def test_evaluate_tracking_visible_truth_of_a_flight_folder(tmp_path):
    # a UAV flight folder whose pedestrian is seen in frames 0, 5 and 10 only; the tracker's output
    # reports it in every frame 0-10: under the filled truth (no gaps filled here) the 8 coasted boxes
    # are false positives, under the visible truth they are don't care
    head = "frame,time,track_id,class,kind,x,y,z,length,width,height,yaw,sensor_x,sensor_y,sensor_z,sensor_yaw,points,moving\n"
    (tmp_path / "flight").mkdir()
    (tmp_path / "flight" / "tracks.csv").write_text(head + "".join(
        f"{f},{f / 10},7,Pedestrian,pedestrian,0,0,0,0.8,0.6,1.7,0,{10.0 + f},2.0,-49.0,0,9,1\n" for f in (0, 5, 10)))
    pred = tmp_path / "tracked.txt"
    boxes = np.array([[10.0 + f, 2.0, -49.0, 0.0, 0.8, 0.6, 1.7] for f in range(11)])
    write_tracking(table_from_boxes(list(range(11)), [1] * 11, ["Pedestrian"] * 11, boxes, [0.9] * 11), pred)
    for kind, fp, extra in (("filled", 8, ["--fill-gaps", "0"]), ("visible", 0, [])):
        assert main(["evaluate", "tracking", str(pred), str(tmp_path / "flight"), "--truth", kind, *extra,
                     "--out", str(tmp_path / kind)]) == 0
        report = json.loads((tmp_path / f"{kind}.json").read_text())
        assert (report["Pedestrian"]["GT"], report["Pedestrian"]["FN"], report["Pedestrian"]["FP"]) == (3, 0, fp), kind


@pytest.mark.parametrize("options, message", [
    (["--filter", "kf", "--f-motion", "ctra"], "--f-motion ctra is a UKF/EKF model"),
    (["--f-yaw-accel", "0.5"], "--f-yaw-accel is a noise of the UKF/EKF's ctra model"),
    (["--filter", "ekf", "--f-init-turn-rate", "2"], "--f-init-turn-rate is a noise"),
    (["--filter", "kf", "--f-motion", "ca", "--f-yaw-accel", "0.5"], "--f-yaw-accel is a noise"),
])
def test_ctra_options_that_would_change_nothing_are_refused(tmp_path, capsys, options, message):
    dets = _dets(tmp_path / "dets.txt")
    for command in (["track", str(dets), str(tmp_path / "o.txt")], ["monitor", str(tmp_path / "f"), str(tmp_path / "m")]):
        assert main([*command, *options]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o.txt").exists()
    assert main(["track", str(dets), str(tmp_path / "u.txt"), "--f-motion", "ctra", "--f-yaw-accel", "0.5"]) == 0


def test_scenario_tuning_on_a_measured_seed_is_refused(capsys):
    assert main(["evaluate", "tracking", "--scenarios", "--scenario-tuning", "--tune-seeds", "3", "--seeds", "3", "4"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--tune-seeds 3 are also measured" in err and len(err.splitlines()) == 1


def test_uav_tuning_on_a_scored_flight_is_refused(tmp_path, capsys):
    flight = tmp_path / "f"
    flight.mkdir()
    assert main(["evaluate", "tracking", "--uav", str(flight), "--tune-on", str(flight) + "/"]) == 2
    err = capsys.readouterr().err.strip()
    assert "is also scored (--uav)" in err and len(err.splitlines()) == 1


def test_an_unknown_motion_model_is_named_as_the_option(capsys):
    assert main(["track", "a.txt", "b.txt", "--f-motion", "ctrv"]) == 2
    err = capsys.readouterr().err.strip()
    assert "argument --f-motion: invalid choice: 'ctrv' (choose from 'ca', 'ctra')" in err and len(err.splitlines()) == 1


def test_uav_saved_detections_and_tune_from_refusals(tmp_path, capsys):
    flight = tmp_path / "421"
    flight.mkdir()
    assert main(["evaluate", "tracking", "--uav", str(flight), "--detections", str(tmp_path / "det")]) == 2
    err = capsys.readouterr().err.strip()
    assert "--detections: no `curbside detect` output" in err and "det/421" in err and len(err.splitlines()) == 1
    assert main(["evaluate", "tracking", "--uav", str(flight), "--tune-from", "uav"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--tune-from needs --tune-on" in err and len(err.splitlines()) == 1
