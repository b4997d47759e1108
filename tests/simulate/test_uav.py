"""UAV LiDAR at 50 m: points per frame, field of view, boxes vs points, moving agents, files, determinism."""
from __future__ import annotations

import csv

import numpy as np
import pytest

import curbside
from curbside import classes
from curbside.errors import ParameterError
from curbside.io.kitti import boxes_to_velo, read_calib, read_kitti_boxes
from curbside.simulate import platforms_common as pc
from curbside.simulate.scene import StreetParams, generate_street
from curbside.simulate.uav import UAVParams, simulate_uav


@pytest.fixture(scope="module")
def scene():
    # busy traffic so that every frame has moving cars and walking pedestrians below the drone
    return generate_street(31, length=80.0, params=StreetParams(moving_cars_per_100m=4.0, walkers_per_100m=6.0))


@pytest.fixture(scope="module")
def flight(scene):
    return simulate_uav(scene, seed=3, frames=4)


def test_every_frame_has_at_least_20k_points_at_10_hz(flight):
    assert len(flight.frames) == 4
    assert all(len(f.cloud) >= 20_000 for f in flight.frames)
    times = np.array([f.time for f in flight.frames])
    np.testing.assert_allclose(np.diff(times), 0.1)


def test_drone_hovers_50_m_above_the_ground_and_looks_over_a_hemisphere(flight, scene):
    f = flight.frames[0]
    x, y, z = f.pose[:3, 3]
    assert z - scene.ground_height(np.array([x]), np.array([y]))[0] == pytest.approx(50.0, abs=1e-6)
    p = f.cloud.xyz
    off_nadir = np.degrees(np.arccos(np.clip(-p[:, 2] / np.linalg.norm(p, axis=1), -1, 1)))
    assert off_nadir.min() < 5.0 and off_nadir.max() > 70.0  # from straight down to near the horizon
    ground = np.isin(f.cloud["classification"], [classes.ROAD, classes.SIDEWALK, classes.GROUND, classes.ROAD_MARKING])
    assert np.median(p[ground & (off_nadir < 10), 2]) == pytest.approx(-50.0, abs=0.5)
    # a hovering drone stays within its wander radius
    positions = flight.poses[:, :3, 3]
    assert np.linalg.norm(positions[:, :2] - positions[0, :2], axis=1).max() <= 2 * flight.params.hover_wander + 1e-9


def test_scan_pattern_does_not_repeat_between_frames(flight):
    a, b = flight.frames[0].cloud.xyz, flight.frames[1].cloud.xyz
    da = a / np.linalg.norm(a, axis=1, keepdims=True)
    db = b / np.linalg.norm(b, axis=1, keepdims=True)
    assert not np.allclose(da[:1000], db[:1000], atol=1e-3)


def test_boxes_hold_their_agents_points(flight, scene):
    moving = {a.track_id for a in scene.agents}
    labelled = 0
    for f in flight.frames:
        assert f.boxes, "every frame of the busy street shows some road user"
        for b in f.boxes:
            mine = f.cloud["instance"] == b["instance"]
            assert mine.sum() == b["points"] >= 1
            inside = pc.points_in_box(f.cloud.xyz[mine], b["sensor_box"], margin=0.05)
            assert inside.all(), f"track {b['track_id']}: {(~inside).sum()} of its points outside its box"
            assert b["class"] in ("Car", "Pedestrian")
            labelled += b["track_id"] in moving
    assert labelled > 0


def test_moving_agents_move_between_frames(flight, scene):
    first = {b["track_id"]: b["world_box"] for b in flight.frames[0].boxes if b["moving"]}
    last = {b["track_id"]: b["world_box"] for b in flight.frames[-1].boxes if b["moving"]}
    common = set(first) & set(last)
    assert common
    agents = {a.track_id: a for a in scene.agents}
    dt = flight.frames[-1].time - flight.frames[0].time
    for tid in common:
        expected = np.array(agents[tid].box_at(flight.frames[-1].time)[:3])
        np.testing.assert_allclose(last[tid][:3], expected)
    moved = [np.linalg.norm(last[t][:2] - first[t][:2]) for t in common]
    assert max(moved) > 0.5 * dt  # at least a slow walker's displacement


def test_written_frames_boxes_and_poses_read_back(flight, tmp_path):
    paths = flight.write(tmp_path)
    assert all(p.exists() for p in paths)
    f = flight.frames[1]
    scan = curbside.read(tmp_path / "velodyne" / "000001.bin")
    assert len(scan) == len(f.cloud)
    np.testing.assert_allclose(scan.xyz, f.cloud.xyz, atol=1e-4)  # float32
    np.testing.assert_array_equal(scan["semantic_label"], f.cloud["classification"])
    np.testing.assert_array_equal(scan["instance"], f.cloud["instance"])
    # the seed paper's text format
    lines = (tmp_path / "boxes" / "000001.txt").read_text().splitlines()
    assert len(lines) == len(f.boxes)
    for line, b in zip(lines, f.boxes):
        name, box = pc.parse_seed_box_line(line)
        assert name == b["class"]
        np.testing.assert_allclose(box, b["sensor_box"], atol=2e-3)
    # KITTI labels through the calibration give the sensor-frame boxes back
    kitti = read_kitti_boxes(tmp_path / "label_2" / "000001.txt")
    velo = boxes_to_velo(kitti, read_calib(tmp_path / "calib.txt"))
    for k, b in enumerate(f.boxes):
        np.testing.assert_allclose(velo[k, :6], b["sensor_box"][:6], atol=0.011)  # 2 decimals in KITTI text
        yaw_error = (velo[k, 6] - b["sensor_box"][6] + np.pi) % (2 * np.pi) - np.pi
        assert abs(yaw_error) < 0.011
    with open(tmp_path / "poses.csv") as fh:
        poses = list(csv.DictReader(fh))
    assert len(poses) == len(flight.frames)
    np.testing.assert_allclose([float(poses[1][k]) for k in "xyz"], f.pose[:3, 3], atol=1e-5)
    with open(tmp_path / "tracks.csv") as fh:
        assert sum(1 for _ in csv.DictReader(fh)) == sum(len(fr.boxes) for fr in flight.frames)
    assert "boxes/NNNNNN.txt" in (tmp_path / "README.md").read_text()


def test_drift_mode_flies_along_the_road(scene):
    drift = simulate_uav(scene, seed=3, frames=3, params=UAVParams(mode="drift", drift_speed=2.0, hover_wander=0.0,
                                                                    rays_per_frame=20000))
    step = np.linalg.norm(np.diff(drift.poses[:, :2, 3], axis=0), axis=1)
    np.testing.assert_allclose(step, 0.2, atol=0.01)  # 2 m/s at 10 Hz


def test_same_seed_same_flight(scene, flight):
    again = simulate_uav(scene, seed=3, frames=2)
    np.testing.assert_array_equal(again.frames[1].cloud.xyz, flight.frames[1].cloud.xyz)
    assert [b["track_id"] for b in again.frames[1].boxes] == [b["track_id"] for b in flight.frames[1].boxes]


def test_bad_parameters_are_refused():
    with pytest.raises(ParameterError, match="mode"):
        UAVParams(mode="orbit")
    with pytest.raises(ParameterError, match="prism_hz"):
        UAVParams(prism_hz=(100.0, 80.0))
    with pytest.raises(ParameterError, match="frames"):
        simulate_uav(None, seed=1, frames=0)
