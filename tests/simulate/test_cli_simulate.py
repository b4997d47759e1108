"""``curbside simulate``: the on-disk layout, errors, platform dispatch, the demo step."""
from __future__ import annotations

import json
import sys

import numpy as np
import pytest

import curbside
from curbside.cli.main import main
from curbside.errors import ParameterError


def test_simulate_ride_writes_the_layout(tmp_path, capsys):
    out = tmp_path / "ride"
    assert main(["simulate", "ride", "--seed", "3", "--out", str(out), "--frames", "4", "--street-road-width", "7"]) == 0
    assert "4 VLP-16 frames" in capsys.readouterr().out
    for k in range(4):
        assert (out / "velodyne" / f"{k:06d}.bin").stat().st_size % 16 == 0
        assert (out / "labels" / f"{k:06d}.label").exists()
    assert len((out / "poses.csv").read_text().splitlines()) == 5
    assert len((out / "poses_noisy.csv").read_text().splitlines()) == 5
    assert len((out / "frame_truth.csv").read_text().splitlines()) == 9
    doc = json.loads((out / "scene.json").read_text())
    assert doc["seed"] == 3 and doc["params"]["road_width"] == 7.0 and doc["ride"]["frames"] == 4
    assert doc["objects"] and doc["markings"] and doc["crs"] == "EPSG:28992"
    assert "velodyne/NNNNNN.bin" in (out / "README.md").read_text()
    scan = curbside.read(out / "velodyne" / "000002.bin")
    raw = np.fromfile(out / "labels" / "000002.label", dtype="<u4")
    assert len(scan) == len(raw) and np.array_equal(scan["semantic_label"], raw & 0xFFFF)
    # nothing half-written is left behind
    assert not list(out.rglob("*.tmp*"))


def test_bad_arguments_exit_2(tmp_path, capsys):
    assert main(["simulate", "ride", "--out", str(tmp_path), "--frames", "0"]) == 2
    assert "--frames" in capsys.readouterr().err
    assert main(["simulate", "ride", "--out", str(tmp_path), "--street-road-width", "100"]) == 2
    assert "--street-road-width 100.0 is out of range" in capsys.readouterr().err


def test_missing_platform_module_says_not_available(monkeypatch, tmp_path, capsys):
    from curbside.cli.simulate import platform_module

    monkeypatch.setitem(sys.modules, "curbside.simulate.uav", None)
    with pytest.raises(ParameterError, match="not available"):
        platform_module("uav")
    assert main(["simulate", "uav", "--out", str(tmp_path), "--length", "40"]) == 2
    assert "not available" in capsys.readouterr().err


def test_demo_step_writes_a_short_ride(tmp_path, monkeypatch):
    from curbside.cli import demo_simulate

    monkeypatch.setattr(demo_simulate, "N_FRAMES", 6)
    lines = demo_simulate.run_demo(tmp_path, 7)
    assert any("6 VLP-16 frames" in line for line in lines)
    assert len(list((tmp_path / "ride" / "velodyne").glob("*.bin"))) == 6


@pytest.mark.parametrize("start", [-20.0, 0.0, 5.0, 30.0, 200.0])
def test_ride_length_keeps_15_m_ahead_of_a_vlp16_ride_at_any_start(start):
    # 100 frames at 6 m/s and 10 Hz: 60 m of ride; the VLP-16's street is what it was before the HDL-64E
    from curbside.cli.simulate import ride_length
    from curbside.simulate.params import RideParams

    assert ride_length(100, RideParams(start_station=start)) == pytest.approx(max(40.0, start + 60.0 + 15.0))


@pytest.mark.parametrize("start, tail", [(40.0, 50.0), (20.0, 30.0), (2.0, 15.0), (-30.0, 15.0)])
def test_ride_length_leaves_a_car_as_much_street_ahead_as_behind(start, tail):
    # 100 frames at 12 m/s and 10 Hz: 120 m of drive; ahead of it the start station and 10 m, 15 m at least
    from curbside.cli.simulate import ride_length
    from curbside.simulate.params import DriveParams

    assert ride_length(100, DriveParams(start_station=start)) == pytest.approx(start + 120.0 + tail)
