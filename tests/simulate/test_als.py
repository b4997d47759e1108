"""ALS (AHN-like) sensor model: density, flight-line pattern, classes, dates, files, determinism."""
from __future__ import annotations

import datetime as dt
import json

import numpy as np
import pytest

import curbside
from curbside import classes
from curbside.errors import ParameterError
from curbside.simulate import platforms_common as pc
from curbside.simulate.als import ALSParams, simulate_als
from curbside.simulate.scene import StreetParams, generate_street



@pytest.fixture(scope="module")
def scene():
    # trees and buildings so that the class mapping and the crown returns are exercised
    return generate_street(21, length=80.0, params=StreetParams(trees_per_100m=10.0, building_frontage=0.7))


@pytest.fixture(scope="module")
def survey(scene):
    return simulate_als(scene, seed=11)


def test_open_ground_density_is_in_the_ahn_range(survey, scene):
    density = survey.open_ground_density(cell=2.0)
    assert 10.0 <= density <= 14.0
    # a thinner survey is thinner: the density follows the parameter, not a constant
    thin = simulate_als(scene, seed=11, params=ALSParams(points_per_m2=4.0))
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


def test_written_files_are_byte_identical_for_the_same_seed(scene, survey, tmp_path):
    from curbside import provenance

    provenance.begin(["simulate", "als", "--seed", "11"])  # one run's record: its creation time is in the bytes
    try:
        survey.write(tmp_path / "a")  # written from the cloud in memory
        simulate_als(scene, seed=11).write(tmp_path / "b")  # flown while it is written
    finally:
        provenance.end()
    for name in ("als.laz", "flight_lines.csv", "meta.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def test_length_limits_the_surveyed_stretch(scene):
    short = simulate_als(scene, seed=11, length=30.0)
    s_lo, s_hi = short.area["stations"]
    assert s_hi - s_lo == pytest.approx(30.0)
    xy = short.cloud.xyz[:, :2] - short.plan.origin[:2]
    s, _ = scene.station(xy[:, 0], xy[:, 1])
    assert s.min() > s_lo - 15.0 and s.max() < s_hi + 15.0  # tall objects lean a little beyond


@pytest.fixture(scope="module")
def winding():
    """A street that is all curves (radius 60-240 m), surveyed as a narrow corridor in short legs."""
    scene = generate_street(6, length=300.0, params=StreetParams(curve_fraction=1.0, trees_per_100m=0.0))
    return scene, simulate_als(scene, seed=6, params=ALSParams(margin=6.0, leg_band=12.0, points_per_m2=6.0))


def test_a_winding_street_is_flown_along_its_corridor_not_its_bounding_box(winding):
    scene, survey = winding
    assert survey.area["legs"] >= 3  # straight legs that follow the street
    box = (survey.area["xmax"] - survey.area["xmin"]) * (survey.area["ymax"] - survey.area["ymin"]) / 1e6
    assert survey.area["corridor_km2"] < 0.3 * box
    xy = survey.cloud.xyz[:, :2] - survey.plan.origin[:2]
    s, d = scene.station(xy[:, 0], xy[:, 1])
    ground = np.isin(survey.cloud["truth_class"], [classes.ROAD, classes.SIDEWALK, classes.GROUND])
    assert np.abs(d[ground]).max() < 6.0 + 3.0  # nothing flown beyond the corridor (2 m slack + noise)
    # the corridor is covered: the cells holding points fill its area, and the point count is the
    # corridor's, not the bounding box's
    assert survey.surveyed_km2() == pytest.approx(survey.area["corridor_km2"], rel=0.1)
    from curbside.simulate.als import estimated_points

    assert 0.7 < len(survey.cloud) / estimated_points(survey.params, 300.0, 12.0) < 1.2


def test_legs_meet_without_gaps_or_double_strips(winding):
    """Where one leg's lines hand over to the next, open ground has the density of anywhere else:
    each spot is flown by the lines of exactly one leg."""
    scene, survey = winding
    c = survey.cloud
    xy = c.xyz[:, :2] - survey.plan.origin[:2]
    s, d = scene.station(xy[:, 0], xy[:, 1])
    road = (c["truth_class"] == classes.ROAD) & (np.abs(d) < 2.5)
    seams = np.array([leg.keep[0] for leg in survey.plan.legs[1:]])
    near = np.min(np.abs(s[:, None] - seams[None]), axis=1) < 2.0
    far = np.min(np.abs(s[:, None] - seams[None]), axis=1) > 6.0
    # points per m of street on the road's middle 5 m, by the seams and away from them
    per_m_near = np.count_nonzero(road & near) / (4.0 * len(seams))
    per_m_far = np.count_nonzero(road & far) / np.ptp(s[road & far]) / (1 - 12.0 * len(seams) / np.ptp(s[road & far]))
    assert per_m_near == pytest.approx(per_m_far, rel=0.25)


def test_bad_parameters_are_refused():
    with pytest.raises(ParameterError, match="points_per_m2"):
        ALSParams(points_per_m2=0.0)
    with pytest.raises(ParameterError, match="class_scheme"):
        ALSParams(class_scheme="ahn4")
    with pytest.raises(ParameterError, match="ISO"):
        ALSParams(acquisition_date="14/03/2023")


def test_a_survey_streams_to_disk_in_segments_with_its_figures(scene, tmp_path, monkeypatch):
    """Lines longer than a segment are flown piece by piece into als.laz; the summary's figures are
    gathered on the way, and the points are those of the in-memory survey up to the random stream."""
    from curbside.simulate import als

    monkeypatch.setattr(als, "SEGMENT_PULSES", 20_000)  # a line of this street is ~6 segments
    streamed = simulate_als(scene, seed=11)
    streamed.write(tmp_path)
    assert streamed._cloud is None  # never held in memory
    back = curbside.read(tmp_path / "als.laz")
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert meta["points"] == len(back) == sum(fl["points"] for fl in streamed.flight_lines)
    assert 10.0 <= meta["open_ground_density"] <= 14.0
    assert np.all(np.diff(back["gps_time"][back["point_source_id"] == 1]) >= 0)  # segments in pulse order
    whole = simulate_als(scene, seed=11).cloud
    assert abs(len(back) - len(whole)) < 0.01 * len(whole)
