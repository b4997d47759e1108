"""curbside detect FRAMES OUT and its one-line errors."""
from __future__ import annotations

import numpy as np

from curbside.cli.main import main
from curbside.detection.boxes import iou_3d, read_kitti_label, read_seed_boxes
from curbside.io.kitti import read_calib

from .scenes import write_frames


def test_detect_writes_kitti_and_paper_boxes(tmp_path, capsys):
    frames = write_frames(tmp_path / "frames", n=2)
    assert main(["detect", str(frames), str(tmp_path / "out")]) == 0
    assert "2 frames" in capsys.readouterr().out
    calib = read_calib(tmp_path / "out" / "calib.txt")
    for k in range(2):
        truth, _, _ = read_seed_boxes(frames / "boxes" / f"{k:06d}.txt")
        boxes, labels, scores = read_seed_boxes(tmp_path / "out" / "boxes" / f"{k:06d}.txt")
        kitti, kitti_labels, kitti_scores = read_kitti_label(tmp_path / "out" / "label_2" / f"{k:06d}.txt", calib)
        assert sorted(labels) == ["Car", "Pedestrian"] and kitti_labels == labels
        assert scores is not None and np.allclose(kitti_scores, scores, atol=1e-4)
        assert np.allclose(kitti[:, :3], boxes[:, :3], atol=0.01)  # the camera frame goes back to the sensor frame
        assert iou_3d(boxes[np.array(labels) == "Car"], truth[:1])[0, 0] > 0.7
    line = (tmp_path / "out" / "label_2" / "000000.txt").read_text().splitlines()[0].split()
    assert len(line) == 16  # type truncated occluded alpha x1 y1 x2 y2 h w l x y z ry score


def test_bad_input_is_one_line(tmp_path, capsys):
    frames = write_frames(tmp_path / "nocalib", n=1, calib=False)
    assert main(["detect", str(frames), str(tmp_path / "o1")]) == 2
    err = capsys.readouterr().err.strip()
    assert "without calibration" in err and len(err.splitlines()) == 1
    frames = write_frames(tmp_path / "frames", n=1)
    assert main(["detect", str(frames), str(tmp_path / "o2"), "--model", "yolo"]) == 2
    assert "unknown model name 'yolo'" in capsys.readouterr().err
    (frames / "velodyne" / "000001.bin").write_bytes(b"")
    assert main(["detect", str(frames), str(tmp_path / "o3")]) == 2
    assert "empty" in capsys.readouterr().err
    assert not (tmp_path / "o3").exists()  # a failed run leaves no output folder behind
    assert main(["detect", "train", str(frames), str(tmp_path / "w.pt"), "--model", "baseline"]) == 2
    assert "training-free" in capsys.readouterr().err


def test_evaluate_detection_table(tmp_path, capsys):
    frames = write_frames(tmp_path / "frames", n=2)
    out = tmp_path / "eval"
    assert main(["evaluate", "detection", str(frames), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "baseline" in text
    import json

    report = json.loads(out.with_suffix(".json").read_text())
    car = report["detectors"][0]["rows"][0]
    assert car["class"] == "Car" and car["ap11"] == 100.0 and car["truth"] == 2


def test_evaluate_detection_also_scores_other_truth_definitions(tmp_path, capsys):
    import json

    frames = write_frames(tmp_path / "frames", n=2)
    out = tmp_path / "eval"
    # the synthetic pedestrian is a few head hits: from 5 points on, at least one of the two is DontCare
    assert main(["evaluate", "detection", str(frames), "--out", str(out), "--also-min-points", "5"]) == 0
    assert "truth >= 5 points" in capsys.readouterr().out
    entry = json.loads(out.with_suffix(".json").read_text())["detectors"][0]
    also = entry["also_min_points"]["5"]["rows"]
    assert entry["rows"][1]["truth"] == 2 and also[1]["truth"] < 2 and also[0]["truth"] == 2  # cars have hundreds
    # the same table a separate run with --min-points 5 gives
    assert main(["evaluate", "detection", str(frames), "--out", str(tmp_path / "e5"), "--min-points", "5"]) == 0
    alone = json.loads((tmp_path / "e5.json").read_text())["detectors"][0]["rows"]
    assert [(r["truth"], r["ap11"], r["ap40"]) for r in also] == [(r["truth"], r["ap11"], r["ap40"]) for r in alone]
    assert main(["evaluate", "detection", str(frames), "--out", str(out), "--also-min-points", "-1"]) == 2


def test_weights_from_another_version_are_refused(tmp_path, capsys):
    torch = __import__("pytest").importorskip("torch")
    from curbside.detection import learned

    frames = write_frames(tmp_path / "frames", n=1)
    old = tmp_path / "old.pt"
    torch.save({"format": learned.FILE_FORMAT, "curbside_version": "0.0.1", "model": "pvrcnn"}, old)
    assert main(["detect", str(frames), str(tmp_path / "out"), "--model", "pvrcnn", "--weights", str(old)]) == 2
    err = capsys.readouterr().err.strip()
    assert "0.0.1" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_detect_on_the_kitti_object_layout(tmp_path):
    from tests.conftest import shared_file

    calib_path = shared_file("kitti_object/training/calib/000000.txt")
    assert main(["detect", str(calib_path.parent.parent), str(tmp_path / "out")]) == 0
    calib = read_calib(calib_path)
    boxes, labels, _ = read_seed_boxes(tmp_path / "out" / "boxes" / "000000.txt")
    kitti, kitti_labels, _ = read_kitti_label(tmp_path / "out" / "label_2" / "000000.txt", calib)
    # KITTI's own calibration (not axis-aligned): label_2 maps back onto the sensor-frame boxes
    assert kitti_labels == labels
    assert np.allclose(kitti[:, :3], boxes[:, :3], atol=0.02)
