"""curbside track / evaluate tracking: outputs beside OUT, world frame from poses, one-line errors."""
import json

import numpy as np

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
    rows = ["frame,time,x,y,z,roll,pitch,yaw"] + [f"{k},{k / 10},{1000 + k},{2000.0},{50.0},0,0,{0.05 * k}" for k in range(20)]
    (tmp_path / "poses.csv").write_text("\n".join(rows) + "\n")
    (tmp_path / "meta.json").write_text(json.dumps({"crs": "EPSG:7415"}))
    out = tmp_path / "tracked.txt"
    assert main(["track", str(dets), str(out)]) == 0
    geo = json.loads((tmp_path / "trajectories.geojson").read_text())
    assert geo["crs"]["properties"]["name"].endswith("28992")
    assert len(geo["features"]) == 2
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
    assert (out / "trajectories.geojson").is_file() and (out / "tracks.csv").is_file()


def test_monitor_frames_without_calibration(tmp_path, capsys):
    (tmp_path / "f" / "velodyne").mkdir(parents=True)
    np.zeros((10, 4), np.float32).tofile(tmp_path / "f" / "velodyne" / "000000.bin")
    assert main(["monitor", str(tmp_path / "f"), str(tmp_path / "o")]) == 2
    assert "calibration" in capsys.readouterr().err
