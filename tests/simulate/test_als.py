"""ALS (AHN-like) sensor model: density, flight-line pattern, classes, dates, files, determinism."""
from __future__ import annotations

import datetime as dt
import json
from types import SimpleNamespace

import numpy as np
import pytest

import curbside
from curbside import classes
from curbside.errors import ParameterError
from curbside.simulate import platforms_common as pc
from curbside.simulate.als import ALSParams, simulate_als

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


@pytest.fixture(scope="module")
def survey(scene):
    return simulate_als(scene, seed=11)


def test_open_ground_density_is_in_the_ahn_range(survey):
    density = survey.open_ground_density(cell=2.0)
    assert 10.0 <= density <= 14.0
    # a thinner survey is thinner: the density follows the parameter, not a constant
    thin = simulate_als(StandInScene(60.0), seed=11, params=ALSParams(points_per_m2=4.0))
    assert 3.0 <= thin.open_ground_density(cell=2.0) <= 5.0


def test_parallel_strips_overlap_so_every_spot_is_seen_twice(survey):
    c = survey.cloud
    lines = np.unique(c["point_source_id"])
    assert len(lines) == len(survey.flight_lines) >= 2
    assert [fl["direction"] for fl in survey.flight_lines[:2]] == ["+u", "-u"]  # flown back and forth
    ground = c["truth_class"] == classes.ROAD
    cells = np.floor(c.xyz[ground, :2] / 5.0).astype(np.int64)
    key = cells[:, 0] * 100000 + cells[:, 1]
    pairs = np.unique(np.column_stack([key, c["point_source_id"][ground]]), axis=0)
    strips_per_cell = np.unique(pairs[:, 0], return_counts=True)[1]
    assert np.mean(strips_per_cell >= 2) > 0.95


def test_mirror_sweeps_a_zigzag_across_track(survey):
    c = survey.cloud
    one = c.subset(c["point_source_id"] == 1)
    one = one.subset(np.argsort(one["gps_time"], kind="stable"))
    angle = one["scan_angle_rank"] if "scan_angle_rank" in one else one["scan_angle"] * 0.006
    assert np.abs(angle).max() <= survey.params.scan_angle_deg + 1.0
    # the scan direction flips many times along the strip (a zig-zag), not once
    flips = np.count_nonzero(np.diff(one["scan_direction_flag"].astype(int)) != 0)
    assert flips > 20
    # points advance along track with time at the aircraft speed
    assert np.all(np.diff(one["gps_time"]) >= 0)


def test_classes_follow_ahn_codes_and_keep_the_truth(survey, scene):
    c = survey.cloud
    truth, cls = c["truth_class"], c["classification"]
    for code in (classes.ROAD, classes.SIDEWALK, classes.ROAD_MARKING, classes.GROUND):
        assert np.all(cls[truth == code] == 2)
    assert np.any(truth == classes.BUILDING) and np.all(cls[truth == classes.BUILDING] == 6)
    assert np.any(truth == classes.TREE) and np.all(cls[truth == classes.TREE] == 1)
    asprs = simulate_als(scene, seed=11, params=ALSParams(class_scheme="asprs"))
    assert np.all(asprs.cloud["classification"][asprs.cloud["truth_class"] == classes.TREE] == 5)


def test_pulses_through_crowns_give_a_last_return_below(survey):
    c = survey.cloud
    last = c["return_number"] == 2
    assert last.any()
    assert np.all(c["number_of_returns"][last] == 2)
    assert not np.isin(c["truth_class"][last], [classes.TREE, classes.BUSH]).any()
    # every last return follows its first return of the same pulse (same time, same line)
    first_of_two = (c["return_number"] == 1) & (c["number_of_returns"] == 2)
    assert first_of_two.sum() == last.sum()
    idx = np.flatnonzero(last)
    assert np.all(c["gps_time"][idx - 1] == c["gps_time"][idx])


def test_written_survey_reads_back_with_crs_date_and_columns(survey, tmp_path):
    paths = survey.write(tmp_path)
    assert all(p.exists() for p in paths)
    back = curbside.read(tmp_path / "als.laz")
    assert len(back) == len(survey.cloud)
    assert back.crs is not None and back.crs.to_epsg() == 7415
    np.testing.assert_allclose(back.xyz, survey.cloud.xyz, atol=6e-4)
    for name in ("classification", "truth_class", "instance", "point_source_id", "return_number"):
        np.testing.assert_array_equal(back[name], survey.cloud[name])
    assert "intensity" in back and back["intensity"].max() > 0
    import laspy

    header = laspy.read(tmp_path / "als.laz").header
    assert header.creation_date == dt.date(2023, 3, 14)
    assert header.global_encoding.gps_time_type == laspy.header.GpsTimeType.STANDARD
    # adjusted standard GPS time decodes to the acquisition date
    gps = pc.GPS_EPOCH + dt.timedelta(seconds=float(back["gps_time"][0]) + 1e9 - pc.GPS_LEAP_SECONDS)
    assert gps.date() == dt.date(2023, 3, 14)
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert meta["acquisition_date"] == "2023-03-14" and meta["crs"] == "EPSG:7415"
    assert survey.cloud.meta["acquisition_date"] == "2023-03-14"
    assert (tmp_path / "flight_lines.csv").read_text().count("\n") == len(survey.flight_lines) + 1
    assert "als.laz" in (tmp_path / "README.md").read_text()


def test_same_seed_same_survey_other_seed_other_survey(scene, survey):
    again = simulate_als(scene, seed=11)
    np.testing.assert_array_equal(again.cloud.xyz, survey.cloud.xyz)
    np.testing.assert_array_equal(again.cloud["gps_time"], survey.cloud["gps_time"])
    other = simulate_als(scene, seed=12)
    assert len(other.cloud) != len(survey.cloud) or not np.array_equal(other.cloud.xyz, survey.cloud.xyz)


def test_bad_parameters_are_refused():
    with pytest.raises(ParameterError, match="points_per_m2"):
        ALSParams(points_per_m2=0.0)
    with pytest.raises(ParameterError, match="class_scheme"):
        ALSParams(class_scheme="ahn4")
    with pytest.raises(ParameterError, match="ISO"):
        ALSParams(acquisition_date="14/03/2023")
