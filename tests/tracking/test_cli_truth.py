"""``evaluate tracking PRED TRUTH``: a UAV flight folder as TRUTH gives its visible truth (the seen boxes
required, the rest of each track don't care: the default, the seed paper's labels) or its filled one (the
blinks of up to --fill-gaps frames filled); a KITTI label file as TRUTH refuses the options that choose a
flight's truth in one line instead of ignoring them."""
import json

import numpy as np
import pytest

from curbside.cli.main import main
from curbside.io.kitti_tracking import table_from_boxes, write_tracking

HEAD = "frame,time,track_id,class,kind,x,y,z,length,width,height,yaw,sensor_x,sensor_y,sensor_z,sensor_yaw,points,moving\n"
SEEN = (0, 1, 2, 6, 7, 8, 9, 20)  # a 3-frame blink (3-5) and a 10-frame one (10-19)


@pytest.fixture
def flight(tmp_path):
    """A UAV folder whose pedestrian walks along x, seen by the scan only in the frames SEEN."""
    folder = tmp_path / "flight"
    folder.mkdir()
    (folder / "tracks.csv").write_text(HEAD + "".join(
        f"{f},{f / 10},7,Pedestrian,pedestrian,0,0,0,0.8,0.6,1.7,0,{10.0 + 0.5 * f},2.0,-49.0,0,9,1\n" for f in SEEN))
    return folder


def _pred(path, frames):
    """A tracker output reporting the pedestrian where it is, in ``frames``."""
    boxes = np.array([[10.0 + 0.5 * f, 2.0, -49.0, 0.0, 0.8, 0.6, 1.7] for f in frames])
    write_tracking(table_from_boxes(list(frames), [1] * len(frames), ["Pedestrian"] * len(frames), boxes,
                                    [0.9] * len(frames)), path)
    return path


def _score(tmp_path, pred, truth, *options):
    out = tmp_path / "ev"
    assert main(["evaluate", "tracking", str(pred), str(truth), *options, "--out", str(out)]) == 0
    report = json.loads(out.with_suffix(".json").read_text())
    ped = report["Pedestrian"]
    return report, (ped["GT"], ped["FN"], ped["FP"])


def test_the_default_visible_truth_of_a_flight_requires_only_its_seen_boxes(flight, tmp_path):
    # the seen boxes are required (GT 8); coasting through the blinks is neither right nor wrong
    coasted, seen_only = _pred(tmp_path / "coasted.txt", range(21)), _pred(tmp_path / "seen.txt", SEEN)
    for pred in (coasted, seen_only):
        report, counts = _score(tmp_path, pred, flight)
        assert counts == (8, 0, 0) and report["Pedestrian"]["MOTA"] == pytest.approx(1.0)
        assert (report["truth_kind"], report["fill_gaps"], report["min_points"]) == ("visible", None, 1)


def test_the_filled_truth_of_a_flight_fills_its_blinks(flight, tmp_path):
    # a tracker coasting through every blink of up to 10 frames: perfect against the filled truth;
    # it was scored against the seen boxes alone (GT 8, FP 13)
    pred = _pred(tmp_path / "coasted.txt", range(21))
    report, counts = _score(tmp_path, pred, flight, "--truth", "filled")
    assert counts == (21, 0, 0) and report["Pedestrian"]["MOTA"] == pytest.approx(1.0)
    assert (report["truth_kind"], report["fill_gaps"], report["min_points"]) == ("filled", 10, None)


def test_fill_gaps_sets_the_longest_blink_filled(flight, tmp_path):
    pred = _pred(tmp_path / "coasted.txt", range(21))
    # 3 frames: the short blink filled (GT 8 + 3), the 10-frame one not (its coasted boxes are FP)
    assert _score(tmp_path, pred, flight, "--truth", "filled", "--fill-gaps", "3")[1] == (11, 0, 10)
    assert _score(tmp_path, pred, flight, "--truth", "filled", "--fill-gaps", "0")[1] == (8, 0, 13)
    # a tracker that reports only the seen boxes misses the filled ones
    seen_only = _pred(tmp_path / "seen.txt", SEEN)
    assert _score(tmp_path, seen_only, flight, "--truth", "filled")[1] == (21, 13, 0)


@pytest.mark.parametrize("options, message", [
    (["--fill-gaps", "5"], "--fill-gaps applies to the filled truth, but this scores the visible one"),
    (["--truth", "filled", "--min-points", "3"], "--min-points applies to the visible truth, but this scores the filled one"),
])
def test_an_option_of_the_other_truth_is_refused_not_ignored(flight, tmp_path, capsys, options, message):
    # --fill-gaps alone meant the filled truth while it was the default; now it would be silently ignored
    pred = _pred(tmp_path / "coasted.txt", range(21))
    out = tmp_path / "ev"
    assert main(["evaluate", "tracking", str(pred), str(flight), *options, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not out.with_suffix(".json").exists()


@pytest.mark.parametrize("options, message", [
    (["--truth", "visible"], "--truth visible needs a UAV folder as TRUTH"),
    (["--min-points", "5"], "--min-points needs a UAV folder as TRUTH"),
    (["--truth", "visible", "--min-points", "5"], "--truth visible and --min-points need a UAV folder as TRUTH"),
    (["--fill-gaps", "3"], "--fill-gaps needs a UAV folder as TRUTH"),
])
def test_a_kitti_label_file_as_truth_refuses_the_flight_truth_options(tmp_path, capsys, options, message):
    labels = _pred(tmp_path / "0000.txt", range(5))
    out = tmp_path / "ev"
    assert main(["evaluate", "tracking", str(labels), str(labels), *options, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and "0000.txt is a KITTI label file" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not out.with_suffix(".json").exists()


def test_a_kitti_label_file_as_truth_is_scored_as_it_is(tmp_path):
    labels = _pred(tmp_path / "0000.txt", range(5))
    report, counts = _score(tmp_path, labels, labels, "--truth", "filled")
    assert counts == (5, 0, 0) and "truth_kind" not in report
