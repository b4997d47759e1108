"""The demo's aerial and smartphone steps: figures computed from what they wrote; a refused scan still finishes."""
from __future__ import annotations

import re

import pytest

from curbside.cli import demo_aerial, demo_smartphone


def test_aerial_step_scores_what_an_independent_detector_run_scores(tmp_path, monkeypatch):
    # 3 frames (seed 7: 15 car and 8 pedestrian boxes, tracks of both classes): warm, the step costs ~5 CPU-s
    # whatever the frame count; from an empty numba cache ~44 CPU-s, the rest compiling the simulator's, the rotated
    # IoU's and the filters' kernels, which tests/simulate, tests/detection and tests/tracking compile as well
    monkeypatch.setattr(demo_aerial, "FRAMES", 3)
    lines = demo_aerial.run_demo(tmp_path, 7)
    monitor = tmp_path / "aerial" / "monitor"
    assert (monitor / "trajectories.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (monitor / "tracks.txt").stat().st_size > 0
    assert len(list((monitor / "detections" / "boxes").glob("*.txt"))) == 3

    from curbside.detection.registry import get_detector
    from curbside.evaluation.detection import detection_table, labelled_frames, run_detector

    results, _ = run_detector(get_detector(demo_aerial.DETECTOR, None), labelled_frames(tmp_path / "aerial" / "flight"))
    table = detection_table(results)
    assert table["rows"][0]["tp"] > 0 and table["rows"][1]["tp"] > 0  # both classes found: the figures say something
    ap_line = next(line for line in lines if line.startswith("detection vs simulator truth"))
    car, ped, m = (float(v) for v in re.findall(r"(?:@0\.7|@0\.55|, mAP) (\d+\.\d+)", ap_line))
    assert car == pytest.approx(table["rows"][0]["ap11"], abs=0.006)
    assert ped == pytest.approx(table["rows"][1]["ap11"], abs=0.006)
    assert m == pytest.approx(table["map_ap11"], abs=0.006)
    mota = [float(v) for line in lines for v in re.findall(r"MOTA (-?\d+\.\d+)", line)]
    assert mota and all(v <= 1.0 for v in mota)


def test_smartphone_step_reports_a_refused_registration_and_finishes(tmp_path, monkeypatch):
    # seed 3's 10 m walk sees 4 control points on a repeating dash pattern: registration refuses it
    monkeypatch.setattr(demo_smartphone, "WALK", {"length": 10.0, "max_passes": 3})
    lines = demo_smartphone.run_demo(tmp_path, 3)
    assert lines[0].startswith("phone walk, seed 3")
    assert lines[-1].startswith("harmonise refused this scan:") and "repeats" in lines[-1]
    gnss = (tmp_path / "smartphone" / "control_gnss.csv").read_text().splitlines()
    assert gnss[0] == "id,x,y,z" and len(gnss) == 5
