"""``curbside roads`` on a short simulated VLP-16 ride (curbside.simulate): truth from the simulator."""
from __future__ import annotations

import json

import numpy as np
import pytest

from curbside.cli.main import main

N_FRAMES = 30


@pytest.fixture(scope="module")
def sim_ride(tmp_path_factory):
    from curbside.simulate.ride import simulate_ride
    from curbside.simulate.scene import generate_street

    root = tmp_path_factory.mktemp("sim_ride")
    # Seed 3 on a 60 m street: sidewalk on the left all along, mostly none on the right (a verge).
    simulate_ride(generate_street(3, length=60.0), 3, n_frames=N_FRAMES).write(root)
    return root


@pytest.fixture(scope="module")
def roads_out(sim_ride, tmp_path_factory):
    """``curbside roads`` of the ride with its poses on 2 workers (one run serves both tests below)."""
    out = tmp_path_factory.mktemp("roads") / "w2"
    assert main(["roads", str(sim_ride), str(out), "--poses", str(sim_ride / "poses.csv"), "--workers", "2"]) == 0
    return out


def test_simulated_ride_frames_and_points(sim_ride, roads_out):
    out = roads_out
    assert main(["evaluate", "roads", str(out), str(sim_ride)]) == 0
    report = json.loads((out / "roads_eval.json").read_text())
    for side in ("left", "right"):
        t = report["frames"][side]
        assert t["accuracy"] >= 0.8, side
        if t["tp"] >= 10:
            assert t["recall"] >= 0.95, side
            assert t["curb_offset_error"]["median"] < 0.05, side
    assert report["frames"]["left"]["tp"] >= 25 and report["frames"]["right"]["tn"] >= 20
    assert report["truth_mapping"]["road"] == [11, 66]
    assert report["points_in_range"]["road"]["iou"] > 0.7


def test_workers_give_the_same_answer(sim_ride, roads_out, tmp_path):
    out = tmp_path / "w1"
    assert main(["roads", str(sim_ride), str(out), "--poses", str(sim_ride / "poses.csv"), "--workers", "1"]) == 0
    assert (out / "frames.csv").read_text() == (roads_out / "frames.csv").read_text()


def test_bad_workers_is_an_error(sim_ride, tmp_path, capsys):
    assert main(["roads", str(sim_ride), str(tmp_path / "o"), "--workers", "0"]) == 2
    assert "workers" in capsys.readouterr().err
