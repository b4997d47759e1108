"""VLP-16 bicycle ride: ring geometry, labels, instances, truth, determinism, files."""
from __future__ import annotations

import numpy as np
import pytest

import curbside
from curbside import classes
from curbside.errors import ParameterError
from curbside.simulate.ride import VLP16_ELEVATIONS_DEG, RideParams, simulate_ride
from curbside.simulate.scene import StreetParams, generate_street

KNOWN = {c for c in classes.BY_CODE}


@pytest.fixture(scope="module")
def scene():
    return generate_street(12, 90.0, StreetParams(parked_per_100m=6.0, pedestrians_per_100m=6.0, cones_per_100m=4.0,
                                                  moving_cars_per_100m=1.5, walkers_per_100m=3.0))


@pytest.fixture(scope="module")
def ideal(scene):
    return simulate_ride(scene, 5, RideParams(ideal=True, noisy_poses=False), n_frames=40)


def test_points_lie_on_the_16_ring_elevations(ideal):
    frame = ideal.frames[3]
    el = np.degrees(np.arctan2(frame.z, np.hypot(frame.x, frame.y)))
    assert np.allclose(el, VLP16_ELEVATIONS_DEG[frame["ring"]], atol=1e-6)
    assert set(np.unique(frame["ring"])) == set(range(16))
    assert len(frame) > 15_000
    az = np.arctan2(frame.y, frame.x)
    assert np.allclose(np.angle(np.exp(1j * (az - frame["azimuth"]))), 0.0, atol=1e-5)


def test_every_point_has_a_known_class(ideal):
    frame = ideal.frames[10]
    cls = frame["classification"]
    assert cls.min() > 0 and set(np.unique(cls)) <= KNOWN
    assert {classes.ROAD, classes.BUILDING} <= set(np.unique(cls))
    assert frame["intensity"].dtype == np.uint16 and frame["instance"].dtype == np.int32


def test_points_of_an_instance_lie_in_its_box(ideal, scene):
    boxes = {o["instance"]: o for o in scene.objects_truth()}
    checked = 0
    for k in (0, 15, 30):
        world = ideal.world_frame(k)
        for b in ideal.agent_boxes(k, radius=1e9):
            boxes[b["track_id"]] = b
        inst = world["instance"]
        for i in np.unique(inst[inst > 0]):
            b = boxes[int(i)]
            p = world.xyz[inst == i] - [b["cx"], b["cy"], b["cz"]]
            c, s = np.cos(b["yaw"]), np.sin(b["yaw"])
            along, across = p[:, 0] * c + p[:, 1] * s, -p[:, 0] * s + p[:, 1] * c
            assert np.all(np.abs(along) <= b["length"] / 2 + 0.02), b
            assert np.all(np.abs(across) <= b["width"] / 2 + 0.02), b
            assert np.all(np.abs(p[:, 2]) <= b["height"] / 2 + 0.1), b
            checked += 1
        # and points inside a vehicle / pedestrian / cone box above the ground belong to it
        for b in boxes.values():
            if b["cls"] not in (classes.VEHICLE, classes.PEDESTRIAN, classes.CONE) or "track_id" in b:
                continue
            p = world.xyz - [b["cx"], b["cy"], b["cz"]]
            c, s = np.cos(b["yaw"]), np.sin(b["yaw"])
            inside = (np.abs(p[:, 0] * c + p[:, 1] * s) < b["length"] / 2) & (np.abs(-p[:, 0] * s + p[:, 1] * c) < b["width"] / 2) \
                & (np.abs(p[:, 2]) < b["height"] / 2)
            above = world.z > curbside_ground(scene, world.xyz) + 0.05
            sel = inside & above & (world["classification"] != classes.CURB)
            moving = np.isin(world["instance"][sel], [a.track_id for a in scene.agents])
            assert np.all((world["instance"][sel] == b["instance"]) | moving)
    assert checked > 20


def curbside_ground(scene, xyz):
    return scene.ground_height(xyz[:, 0], xyz[:, 1])


def test_poses_put_road_points_on_the_road(ideal, scene):
    world = ideal.world_frame(20)
    road = world["classification"] == classes.ROAD
    assert np.allclose(world.z[road], curbside_ground(scene, world.xyz[road]), atol=2e-3)


def test_same_seed_same_frames_and_noise_is_applied(scene):
    a = simulate_ride(scene, 9, n_frames=3)
    b = simulate_ride(scene, 9, n_frames=3)
    fa, fb = a.frames[2], b.frames[2]
    assert np.array_equal(fa.xyz, fb.xyz) and np.array_equal(fa["classification"], fb["classification"])
    c = simulate_ride(scene, 10, n_frames=3).frames[2]
    assert len(c) != len(fa) or not np.array_equal(c.xyz, fa.xyz)
    assert a.poses_noisy is not None
    err = np.abs(a.poses_noisy[:, :3, 3] - a.poses[:, :3, 3])
    assert 0 < err.max() < 0.5


def test_ride_speed_height_and_frame_truth(scene):
    ride = simulate_ride(scene, 3, RideParams(mount_height=1.35, position="edge"))
    speeds = np.diff(ride.stations) * ride.params.frame_rate
    assert speeds.min() >= 3.0 - 1e-9 and speeds.max() <= 6.0 + 1e-9
    assert ride.stations[-1] <= scene.length - 5.0
    assert len(ride.frame_truth) == 2 * ride.n_frames
    width = 2 * scene.half_width
    for left, right in zip(ride.frame_truth[0::2], ride.frame_truth[1::2]):
        assert left["side"] == "left" and right["side"] == "right"
        assert left["curb_offset"] > 0 and right["curb_offset"] > 0
        assert left["curb_offset"] + right["curb_offset"] == pytest.approx(width)
        for r in (left, right):
            assert r["transition"] in ("step", "ramp", "none")
            assert r["sidewalk"] == (r["section"] in ("sidewalk", "ramp"))
            assert (r["transition"] == "step") <= (r["curb_height"] >= 0.06)
    heights = ride.pose_table["z"] - scene.surface_height(ride.stations, ride.offsets)
    assert np.allclose(heights, 1.35)


def test_bad_ride_parameters_are_refused(scene):
    with pytest.raises(ParameterError, match="speed_min"):
        RideParams(speed_min=7.0, speed_max=6.0)
    with pytest.raises(ParameterError, match="position"):
        RideParams(position="sidewalk")
    with pytest.raises(ParameterError, match="n_frames"):
        simulate_ride(scene, 1, n_frames=0)


def test_written_frames_read_back(tmp_path, scene):
    ride = simulate_ride(scene, 4, n_frames=3)
    ride.write(tmp_path)
    for k in range(3):
        frame = ride.frames[k]
        back = curbside.read(tmp_path / "velodyne" / f"{k:06d}.bin")
        assert len(back) == len(frame)
        assert np.allclose(back.xyz, frame.xyz, atol=1e-4)
        assert np.array_equal(back["semantic_label"], frame["classification"])
        assert np.array_equal(back["instance"], frame["instance"])
    lines = (tmp_path / "poses.csv").read_text().splitlines()
    assert lines[0] == "frame,time,x,y,z,roll,pitch,yaw" and len(lines) == 4
    assert (tmp_path / "frame_truth.csv").read_text().splitlines()[0].startswith(
        "frame,side,sidewalk,curb_offset,curb_height,transition")
    assert (tmp_path / "poses_noisy.csv").exists() and (tmp_path / "README.md").exists()


def test_street_scan_is_georeferenced_and_labelled():
    from curbside.simulate.scan import street_scan

    cloud = street_scan(2, 40.0, frame_step=8)
    assert cloud.crs is not None and cloud.crs.to_epsg() == 28992
    assert 110_000 < cloud.x.mean() < 130_000 and 480_000 < cloud.y.mean() < 495_000
    cls = set(np.unique(cloud["classification"]))
    assert {classes.ROAD, classes.BUILDING} <= cls and len(cls) >= 6
    assert (cloud["instance"] > 0).mean() > 0.2 and "rgb" in cloud
    # thinned to about one point per 5 cm voxel
    key = np.floor((cloud.xyz - cloud.xyz.min(axis=0)) / 0.05).astype(np.int64)
    assert len(np.unique(key, axis=0)) >= 0.95 * len(cloud)


def test_the_car_drives_the_carriageway_past_a_parking_lane():
    from curbside.simulate.params import DriveParams

    street = StreetParams(parking_lane_width=2.2, road_width=6.5, max_grade=0.0, curve_fraction=0.0, junctions_per_km=0.0,
                          sidewalk_sides="both", curb_height=0.12, parked_per_100m=10.0, pedestrians_per_100m=0.0,
                          cones_per_100m=0.0, moving_cars_per_100m=0.0, walkers_per_100m=0.0)
    scene = generate_street(21, 160.0, street)
    # the right traffic lane's middle, not the parking lane's; the parked cars in the lane are passed, not swerved round
    car = simulate_ride(scene, 3, DriveParams(ideal=True, noisy_poses=False), n_frames=20)
    np.testing.assert_allclose(car.offsets, -3.25 / 2, atol=1e-9)
    bike = simulate_ride(scene, 3, RideParams(ideal=True, noisy_poses=False, position="edge"), n_frames=2)
    np.testing.assert_allclose(bike.offsets, -(3.25 - 0.8), atol=1e-9)
    frame = bike.world_frame(1)
    _, d = scene.station(frame.x, frame.y)
    ground = frame["instance"] == 0
    lane = ground & (np.abs(d) > 3.3) & (np.abs(d) < 5.4)
    assert lane.sum() > 100
    assert np.all(frame["classification"][lane] == classes.GROUND)
    carriage = ground & (np.abs(d) < 3.2) & (frame["classification"] != classes.ROAD_MARKING)
    assert carriage.sum() > 100 and np.all(frame["classification"][carriage] == classes.ROAD)

