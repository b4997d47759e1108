"""Smartphone LiDAR walk: density, drift, control points and transform, files, determinism."""
from __future__ import annotations

import csv
import json
from types import SimpleNamespace

import numpy as np
import pytest

import curbside
from curbside import classes
from curbside.errors import ParameterError
from curbside.simulate.phone import PhoneParams, load_transform, simulate_phone

# --- stand-in scene (until curbside.simulate.scene lands): flat ground, road |y| < 3.5 m, boxes ---
class _Agent:
    def __init__(self, track_id, cls, box0, vel):
        self.track_id, self.cls, self.box0, self.vel = track_id, cls, np.array(box0, float), np.array(vel, float)

    def box_at(self, t):
        b = self.box0.copy()
        b[:2] += self.vel * t
        return tuple(b)


class StandInScene:
    """Implements the contract's scene interface on a flat plane with a few boxes."""

    def __init__(self, length=60.0):
        self.centerline = np.column_stack([np.linspace(0, length, 7), np.zeros(7), np.zeros(7)])
        self.static = [  # cx cy cz l w h yaw cls instance colour
            (length / 2, 14.0, 6.0, 30.0, 8.0, 12.0, 0.0, classes.BUILDING, 1, (180, 90, 70)),
            (10.0, -9.0, 5.0, 4.0, 4.0, 4.0, 0.0, classes.TREE, 2, (40, 120, 40)),
            (20.0, 4.5, 2.0, 0.2, 0.2, 4.0, 0.0, classes.POLE, 3, (90, 90, 90)),
            (30.0, -2.0, 0.75, 4.5, 1.8, 1.5, 0.1, classes.VEHICLE, 4, (200, 30, 30)),
        ]
        self.agents = [_Agent(101, classes.VEHICLE, (15.0, 1.8, 0.75, 4.4, 1.8, 1.5, 0.0), (5.0, 0.0)),
                       _Agent(102, classes.PEDESTRIAN, (35.0, 5.0, 0.9, 0.5, 0.5, 1.8, np.pi / 2), (0.0, -1.2))]
        self.markings = [{"id": k, "corners": np.array([[x0, -0.075], [x0 + 3, -0.075], [x0 + 3, 0.075], [x0, 0.075]]),
                          "kind": "dash", "is_marking": True, "worn": False}
                         for k, x0 in enumerate(np.arange(2.0, length - 3, 12.0))]

    def ground_height(self, x, y):
        return np.zeros(np.asarray(x).shape)

    def objects_truth(self):
        return [dict(instance=b[8], cls=b[7], cx=b[0], cy=b[1], cz=b[2], length=b[3], width=b[4], height=b[5], yaw=b[6])
                for b in self.static]

    def raycast(self, origins, directions, max_range=100.0, time=0.0):
        o, d = np.asarray(origins, float), np.asarray(directions, float)
        n = len(o)
        with np.errstate(divide="ignore", invalid="ignore"):
            best = np.where(d[:, 2] < 0, -o[:, 2] / d[:, 2], np.inf)
        best = np.where(best > 0, best, np.inf)
        cls, inst, col = np.zeros(n, np.uint8), np.zeros(n, np.int32), np.zeros((n, 3), np.uint8)
        boxes = list(self.static) + [tuple(a.box_at(time)) + (a.cls, a.track_id, (30, 30, 200)) for a in self.agents]
        for cx, cy, cz, length, width, height, yaw, c, i, rgb in boxes:
            cs, sn = np.cos(yaw), np.sin(yaw)
            p = o - [cx, cy, cz]
            axes = ((p[:, 0] * cs + p[:, 1] * sn, d[:, 0] * cs + d[:, 1] * sn, length / 2),
                    (-p[:, 0] * sn + p[:, 1] * cs, -d[:, 0] * sn + d[:, 1] * cs, width / 2), (p[:, 2], d[:, 2], height / 2))
            lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
            with np.errstate(divide="ignore", invalid="ignore"):
                for pp, vv, e in axes:
                    t1, t2 = (-e - pp) / vv, (e - pp) / vv
                    inside = np.abs(pp) <= e
                    flat = np.abs(vv) < 1e-12
                    lo = np.maximum(lo, np.where(flat, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2)))
                    hi = np.minimum(hi, np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2)))
            t = np.where((lo <= hi) & (lo > 1e-6), lo, np.inf)  # a ray starting inside a box ignores it
            better = t < best
            best[better], cls[better], inst[better], col[better] = t[better], c, i, rgb
        point = o + np.where(np.isfinite(best), best, 0.0)[:, None] * d
        ground = np.isfinite(best) & (cls == 0)
        x, y = point[:, 0], point[:, 1]
        gc = np.where(np.abs(y) < 3.5, classes.ROAD, np.where(np.abs(y) < 6.0, classes.SIDEWALK, classes.GROUND)).astype(np.uint8)
        for m in self.markings:
            c = m["corners"]
            on = (x >= c[:, 0].min()) & (x <= c[:, 0].max()) & (y >= c[:, 1].min()) & (y <= c[:, 1].max())
            gc[on] = classes.ROAD_MARKING
        cls[ground] = gc[ground]
        col[ground] = np.where((gc == classes.ROAD_MARKING)[:, None], 250, 80)[ground]
        hit = best <= max_range
        return SimpleNamespace(distance=np.where(hit, best, np.inf), point=np.where(hit[:, None], point, np.nan),
                               classification=cls, instance=inst, material=np.zeros(n, np.uint8), color=col, hit=hit)


@pytest.fixture(scope="module")
def scene():
    return StandInScene(60.0)


SMALL = dict(length=6.0, max_passes=2)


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
    other = simulate_phone(scene, seed=5, params=PhoneParams(**SMALL, z_drift_max=0.1, xy_drift_max=0.0))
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
    assert np.abs(national[road, 2] - ground).max() < 0.06  # range noise only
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
    other = simulate_phone(scene, seed=6, params=PhoneParams(**SMALL))
    assert not np.array_equal(other.drift.dz, scan.drift.dz)


def test_bad_parameters_are_refused():
    with pytest.raises(ParameterError, match="height_min"):
        PhoneParams(height_min=1.5, height_max=1.0)
    with pytest.raises(ParameterError, match="speed_kmh"):
        PhoneParams(speed_kmh=0.0)
