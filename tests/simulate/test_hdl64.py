"""HDL-64E S2 on a car (KITTI-like): its 64 lasers, mount, lane, range, labels, CLI, bad sensor names."""
from __future__ import annotations

import json

import numpy as np
import pytest

import curbside
from curbside import classes
from curbside.cli.main import main
from curbside.errors import ParameterError
from curbside.simulate.params import DriveParams, RideParams, sensor_params
from curbside.simulate.ride import HDL64_ELEVATIONS_DEG, simulate_ride
from curbside.simulate.scene import StreetParams, generate_street


@pytest.fixture(scope="module")
def drive():
    scene = generate_street(21, 120.0, StreetParams(road_width=8.0, building_frontage=0.9, parked_per_100m=4.0))
    return simulate_ride(scene, 4, DriveParams(ideal=True, noisy_poses=False), n_frames=3)


@pytest.fixture(scope="module")
def frame(drive):
    return drive.frames[1]


def test_the_elevation_table_is_the_hdl64e_s2s():
    el = HDL64_ELEVATIONS_DEG
    assert len(el) == 64 and np.all(np.diff(el) > 0)
    assert el[0] == pytest.approx(-24.9) and el[-1] == pytest.approx(2.0)
    lower, upper = np.diff(el[:32]), np.diff(el[32:])
    assert np.allclose(upper, 1 / 3, atol=0.01) and np.allclose(lower, 0.52, atol=0.01)  # denser upper block


def test_points_lie_on_the_64_laser_elevations(frame):
    el = np.degrees(np.arctan2(frame.z, np.hypot(frame.x, frame.y)))
    assert np.allclose(el, HDL64_ELEVATIONS_DEG[frame["ring"]], atol=1e-6)
    assert set(np.unique(frame["ring"])) == set(range(64))
    assert el.min() == pytest.approx(-24.9, abs=1e-6) and el.max() == pytest.approx(2.0, abs=1e-6)
    assert 90_000 < len(frame) < 2118 * 64  # KITTI frames hold ~120,000 points
    assert frame.meta["sensor"] == "velodyne_hdl64e_s2"


def test_the_sensor_is_1_73_m_above_the_road_in_the_right_lane(drive, frame):
    scene = drive.scene
    ground = scene.surface_height(drive.stations, drive.offsets)
    assert np.allclose(drive.poses[:, 2, 3] - ground, 1.73, atol=1e-9)
    # no wander when ideal: the right lane's middle, not the bicycle's road edge
    assert np.allclose(drive.offsets, -scene.half_width / 2) and drive.position == "road"
    road = frame["classification"] == classes.ROAD
    near = road & (np.hypot(frame.x, frame.y) < 8.0)
    assert np.median(frame.z[near]) == pytest.approx(-1.73, abs=0.05)


def test_the_car_swerves_round_obstacles_without_turning_off_the_street():
    scene = generate_street(9, 400.0)
    car = simulate_ride(scene, 9, DriveParams())
    off_axis = np.degrees(np.abs(np.unwrap(car.pose_table["yaw"]) - np.unwrap(scene.heading(car.stations))))
    lane = -scene.half_width / 2
    assert np.any(np.abs(car.offsets - lane) > 1.0)  # it did swerve (round parked cars, cones, people)
    assert off_axis.max() < 12.0 and np.median(off_axis) < 1.0  # eased over 30 m, not a bicycle's 6 m
    assert np.all(car.offsets <= scene.half_width - 1.1 + 1e-9 + DriveParams().lateral_wander)


def test_points_lie_within_the_sensor_range(frame):
    r = np.linalg.norm(frame.xyz, axis=1)
    assert r.min() >= DriveParams().min_range and r.max() <= 120.0
    assert DriveParams().max_range == 120.0 and np.any(r > 60.0)


def test_every_point_is_labelled_with_street_classes(frame):
    cls = frame["classification"]
    assert cls.min() > 0 and set(np.unique(cls)) <= set(classes.BY_CODE)
    assert {classes.ROAD, classes.SIDEWALK, classes.BUILDING, classes.CURB} <= set(np.unique(cls))
    assert frame["intensity"].dtype == np.uint16 and frame["ring"].dtype == np.uint16


def test_sensor_names_map_to_their_parameters():
    assert sensor_params("vlp16") is RideParams and sensor_params("hdl64") is DriveParams
    with pytest.raises(ParameterError, match="unknown sensor 'hdl32'.*vlp16, hdl64"):
        sensor_params("hdl32")
    assert DriveParams(mount_height=2.0).mount_height == 2.0
    with pytest.raises(ParameterError, match="speed_min"):
        DriveParams(speed_min=15.0, speed_max=10.0)


def test_cli_drives_the_hdl64_and_refuses_a_bad_sensor(tmp_path, capsys):
    out = tmp_path / "car"
    assert main(["simulate", "ride", "--sensor", "hdl64", "--seed", "5", "--frames", "1", "--out", str(out),
                 "--street-road-width", "7", "--range-noise", "0.01"]) == 0
    assert "1 HDL-64 frames" in capsys.readouterr().out
    doc = json.loads((out / "scene.json").read_text())
    ride = doc["ride"]
    assert ride["sensor"] == "Velodyne HDL-64E S2" and ride["mount_height"] == 1.73
    assert ride["params"]["range_noise"] == 0.01 and ride["params"]["max_range"] == 120.0  # given, and the car's default
    assert "HDL-64E" in (out / "README.md").read_text()
    scan = curbside.read(out / "velodyne" / "000000.bin")
    assert len(scan) == len(np.fromfile(out / "labels" / "000000.label", dtype="<u4")) > 90_000
    assert main(["simulate", "ride", "--sensor", "hdl32", "--out", str(tmp_path / "bad")]) == 2
    assert "unknown sensor 'hdl32'" in capsys.readouterr().err
    assert main(["simulate", "uav", "--sensor", "hdl64", "--out", str(tmp_path / "bad")]) == 2
    assert "applies to the ride only" in capsys.readouterr().err
