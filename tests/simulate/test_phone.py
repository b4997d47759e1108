"""Smartphone LiDAR walk: density, drift, control points and transform, files, determinism."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import curbside
from curbside import classes
from curbside.errors import ParameterError
from curbside.simulate.scene import StreetParams, generate_street
from curbside.simulate.phone import PhoneParams, load_transform, simulate_phone



@pytest.fixture(scope="module")
def scene():
    return generate_street(22, length=60.0, params=StreetParams(sidewalk_sides="both"))


SMALL = dict(length=4.0, max_passes=2)


@pytest.fixture(scope="module")
def scan(scene):
    return simulate_phone(scene, seed=5, params=PhoneParams(**SMALL))


def test_density_near_the_walker_is_at_least_10k_per_m2(scan):
    assert scan.density_near_walker(radius=0.75, cell=0.25) >= 10_000


def test_points_carry_rgb_and_truth_but_no_intensity(scan):
    c = scan.cloud
    assert "rgb" in c and "intensity" not in c
    assert c["rgb"].max() > 255  # 16-bit colour
    assert {classes.ROAD, classes.ROAD_MARKING} <= set(np.unique(c["classification"]).tolist())
    marking = c["classification"] == classes.ROAD_MARKING
    assert c["rgb"][marking].mean() > c["rgb"][c["classification"] == classes.ROAD].mean()


def test_walk_speed_device_height_and_local_origin(scan):
    tr = scan.trajectory
    assert np.all((tr["height"] >= 0.8 - 1e-9) & (tr["height"] <= 1.3 + 1e-9))
    step = np.linalg.norm(np.diff(tr["true_local"][:, :2], axis=1 - 1), axis=1)
    assert np.median(step) * scan.params.frame_rate_hz * 3.6 == pytest.approx(3.0, rel=0.05)
    np.testing.assert_allclose(tr["true_local"][0], 0.0, atol=1e-12)
    np.testing.assert_allclose(tr["observed_local"][0], 0.0, atol=1e-12)


def test_vertical_drift_reaches_the_configured_magnitude(scan, scene):
    assert np.abs(scan.drift.dz).max() == pytest.approx(0.4, abs=1e-9)
    assert np.hypot(scan.drift.dx, scan.drift.dy).max() == pytest.approx(0.05, abs=1e-9)
    # the drift is in the points: observed minus true z spans the drift
    dz = scan.cloud.xyz[:, 2] - scan.true_local_xyz()[:, 2]
    assert np.abs(dz).max() == pytest.approx(np.abs(scan.drift.dz).max(), abs=0.02)
    other = simulate_phone(scene, seed=5, params=PhoneParams(**SMALL, z_drift_max=0.1, xy_drift_max=0.0), frames=30)
    assert np.abs(other.drift.dz).max() == pytest.approx(0.1, abs=1e-9)
    assert np.abs(other.drift.dx).max() == 0.0


def test_control_points_map_to_national_with_the_true_transform(scan):
    cps = scan.control_points
    assert len(cps) >= 3
    assert {cp["kind"] for cp in cps} <= {"marking_corner", "pole_foot"}
    m = scan.local_to_national
    for cp in cps:
        local = np.array([cp["local_x"], cp["local_y"], cp["local_z"], 1.0])
        national = np.array([cp["x"], cp["y"], cp["z"]])
        np.testing.assert_allclose((m @ local)[:3], national, atol=1e-3)
        observed = np.array([[cp["observed_x"], cp["observed_y"], cp["observed_z"]]])
        np.testing.assert_allclose(m[:3, :3] @ scan.drift.remove(observed, cp["time"])[0] + m[:3, 3], national, atol=1e-3)
        gnss = np.array([cp["gnss_x"], cp["gnss_y"], cp["gnss_z"]])
        assert np.linalg.norm(gnss - national) < 0.15  # RTK-grade, not exact


def test_undrifted_cloud_lies_on_the_scene_in_the_national_frame(scan, scene):
    national = scan.national_xyz()
    road = scan.cloud["classification"] == classes.ROAD
    scene_xy = national[road, :2] - scan.origin[:2]
    ground = scene.ground_height(scene_xy[:, 0], scene_xy[:, 1]) + scan.origin[2]
    error = np.abs(national[road, 2] - ground)
    # range noise only (a few points pushed across a curb line by the noise see the sidewalk height)
    assert np.median(error) < 0.01 and np.quantile(error, 0.999) < 0.06
    assert scan.params.crs == "EPSG:7415"


def test_written_scan_reads_back_and_the_transform_recovers_national(scan, tmp_path):
    paths = scan.write(tmp_path)
    assert all(p.exists() for p in paths)
    back = curbside.read(tmp_path / "phone.laz")
    assert len(back) == len(scan.cloud) and "rgb" in back and "intensity" not in back
    np.testing.assert_array_equal(back["instance"], scan.cloud["instance"])
    m, drift, crs = load_transform(tmp_path / "transform.json")
    assert crs == "EPSG:7415"
    local = drift.remove(back.xyz, back["gps_time"])
    national = local @ m[:3, :3].T + m[:3, 3]
    np.testing.assert_allclose(national, scan.national_xyz(), atol=2e-3)  # LAS stores mm
    with open(tmp_path / "control_points.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(scan.control_points)
    r = rows[0]
    local = np.array([float(r["local_x"]), float(r["local_y"]), float(r["local_z"]), 1.0])
    np.testing.assert_allclose((m @ local)[:3], [float(r["x"]), float(r["y"]), float(r["z"])], atol=1e-3)
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert meta["acquisition_date"] == scan.params.acquisition_date
    assert "transform.json" in (tmp_path / "README.md").read_text()


def test_same_seed_same_scan(scene, scan):
    again = simulate_phone(scene, seed=5, params=PhoneParams(**SMALL))
    np.testing.assert_array_equal(again.cloud.xyz, scan.cloud.xyz)
    np.testing.assert_array_equal(again.local_to_national, scan.local_to_national)
    other = simulate_phone(scene, seed=6, params=PhoneParams(**SMALL), frames=30)
    assert not np.array_equal(other.drift.dz, scan.drift.dz)


def test_bad_parameters_are_refused():
    with pytest.raises(ParameterError, match="height_min"):
        PhoneParams(height_min=1.5, height_max=1.0)
    with pytest.raises(ParameterError, match="speed_kmh"):
        PhoneParams(speed_kmh=0.0)
    with pytest.raises(ParameterError, match="RD New"):
        PhoneParams(crs="EPSG:4326")
    assert PhoneParams(crs="EPSG:28992").crs == "EPSG:28992"


def test_pole_foot_control_points_lie_on_the_post_axis(scene):
    """A lamp's box also holds its arm, so the foot is the post's axis, found here by ray casting."""
    from curbside.simulate.phone import _pole_axes

    axes = {inst: (x, y) for inst, x, y in _pole_axes(scene)}
    lamps = [o for o in scene.objects if o["kind"] == "lamp"]
    assert lamps and set(axes) == {o["instance"] for o in scene.objects if o["cls"] == classes.POLE}
    ang = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
    dirs = np.c_[np.cos(ang), np.sin(ang), np.zeros(8)]
    for o in lamps:
        x, y = axes[o["instance"]]
        assert np.hypot(x - o["box"][0], y - o["box"][1]) > 0.2  # the box centre is off the post
        z = float(scene.ground_height(np.array([x]), np.array([y]))[0]) + 0.5
        hits = scene.raycast(np.c_[x - 0.3 * dirs[:, 0], y - 0.3 * dirs[:, 1], np.full(8, z)], dirs, max_range=1.0)
        assert np.all(hits.instance == o["instance"])
        radius = 0.3 - hits.distance  # the same from every side: the point is on the axis
        assert np.ptp(radius) < 0.01 and 0.05 < radius.mean() < 0.13


def test_a_lamp_seen_by_the_phone_gets_its_control_point_on_the_post(scene, scan):
    """_control_points itself (what control_points.csv holds): a lamp whose instance the scan saw gets a
    pole_foot point whose true position lies on the post's axis, not at the lamp's box centre (which
    also holds the arm)."""
    import dataclasses

    from curbside.simulate.phone import _control_points

    lamp = next(o for o in scene.objects if o["kind"] == "lamp")
    cloud = scan.cloud.copy()
    instance = np.array(cloud["instance"], copy=True)
    instance[:5] = lamp["instance"]  # as if the phone had hit the lamp five times
    cloud["instance"] = instance
    seen = dataclasses.replace(scan, cloud=cloud)
    feet = [c for c in _control_points(scene, seen, np.random.default_rng(0))
            if c["kind"] == "pole_foot" and c["feature"] == lamp["instance"]]
    assert len(feet) == 1
    x, y = feet[0]["x"] - scan.origin[0], feet[0]["y"] - scan.origin[1]  # scene coordinates
    assert np.hypot(x - lamp["box"][0], y - lamp["box"][1]) > 0.2  # not the box centre
    ang = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
    dirs = np.c_[np.cos(ang), np.sin(ang), np.zeros(8)]
    z = float(scene.ground_height(np.array([x]), np.array([y]))[0]) + 0.5
    hits = scene.raycast(np.c_[x - 0.3 * dirs[:, 0], y - 0.3 * dirs[:, 1], np.full(8, z)], dirs, max_range=1.0)
    assert np.all(hits.instance == lamp["instance"])
    assert np.ptp(0.3 - hits.distance) < 0.01  # the same radius from every side: on the axis
