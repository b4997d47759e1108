"""Street generator: determinism, parameters, cross-section geometry, objects, agents, markings."""
from __future__ import annotations

import math

import numpy as np
import pytest

from curbside import classes
from curbside.errors import ParameterError
from curbside.simulate.scene import StreetParams, generate_street

FLAT = dict(road_width=8.0, crossfall=0.02, max_grade=0.0, curve_fraction=0.0, junctions_per_km=0.0,
            sidewalk_sides="both", curb_height=0.15, sidewalk_width=2.5, ramps_per_100m=0.0, terrain_slope=0.0)


@pytest.fixture(scope="module")
def street():
    return generate_street(11, 150.0)


def test_same_seed_same_street():
    a, b = generate_street(5, 80.0), generate_street(5, 80.0)
    assert np.array_equal(a.centerline, b.centerline)
    assert a.objects_truth() == b.objects_truth()
    assert [m["s0"] for m in a.markings] == [m["s0"] for m in b.markings]
    assert np.array_equal(a.agents[0].x, b.agents[0].x) if a.agents else True
    c = generate_street(6, 80.0)
    assert not np.array_equal(a.centerline, c.centerline)


def test_parameters_are_drawn_in_range_and_validated():
    scene = generate_street(3, 60.0)
    assert 5.0 <= scene.params.road_width <= 12.0
    assert 0.0 <= scene.params.max_grade <= 0.04
    with pytest.raises(ParameterError, match="road_width"):
        StreetParams(road_width=100.0)
    with pytest.raises(ParameterError, match="sidewalk_sides"):
        StreetParams(sidewalk_sides="sometimes")
    with pytest.raises(ParameterError, match="length"):
        generate_street(1, 2.0)


def test_cross_section_crossfall_curb_and_sidewalk():
    scene = generate_street(2, 80.0, StreetParams(**FLAT))
    s = np.full(5, 40.0)
    d = np.array([0.0, -3.9, -4.01, -5.0, 3.9])
    z = scene.surface_height(s, d)
    z0 = z[0]
    assert z[1] == pytest.approx(z0 - 0.02 * 3.9, abs=1e-9)  # 2 % crossfall from the crown
    assert z[2] - (z0 - 0.02 * 4.0) == pytest.approx(0.15 + 0.015 * 0.01, abs=1e-6)  # curb step then sidewalk
    assert z[3] - z[2] == pytest.approx(0.015 * 0.99, abs=1e-6)  # sidewalk rises 1.5 % away from the road
    assert z[4] == pytest.approx(z[1], abs=1e-9)
    cls = scene.surface_class(s, d)
    assert list(cls) == [classes.ROAD, classes.ROAD, classes.SIDEWALK, classes.SIDEWALK, classes.ROAD]
    # ground_height in plan agrees with the (s, d) profile
    xy = scene.to_world(s, d)
    assert np.allclose(scene.ground_height(xy[:, 0], xy[:, 1]), z, atol=1e-6)
    s_back, d_back = scene.station(xy[:, 0], xy[:, 1])
    assert np.allclose(s_back, s, atol=1e-6) and np.allclose(d_back, d, atol=1e-6)


def test_ramps_rise_smoothly_without_a_step():
    params = StreetParams(**{**FLAT, "ramps_per_100m": 8.0})
    scene = generate_street(4, 150.0, params)
    ramps = [sec for side in scene.sections for sec in side if sec["section"] == "ramp"]
    assert ramps, "expected driveways or curb ramps"
    sec = ramps[0]
    side = -1.0 if any(sec is r for r in scene.sections[1]) else 1.0
    mid = 0.5 * (sec["s0"] + sec["s1"])
    if sec["s1"] - sec["s0"] > 2.0:  # away from the tapered ends there is no step at all
        half = scene.half_width
        z = scene.surface_height(np.full(2, mid), side * np.array([half - 1e-4, half + 1e-4]))
        assert abs(z[1] - z[0]) < 1e-3
        u = sec["ramp_width"] + 0.01  # past the ramp: full curb height plus the sidewalk's slope
        assert scene.surface_height([mid], [side * (half + u)])[0] - z[0] == pytest.approx(0.15 + 0.015 * u, abs=1e-3)


def test_objects_have_unique_instances_and_many_classes(street):
    truth = street.objects_truth()
    ids = [o["instance"] for o in truth] + [a.track_id for a in street.agents]
    assert len(ids) == len(set(ids)) and min(ids) >= 1
    kinds = {o["cls"] for o in truth}
    assert {classes.BUILDING, classes.TREE, classes.POLE} <= kinds
    for o in truth:
        assert o["length"] > 0 and o["width"] > 0 and o["height"] > 0


def test_agents_move_keep_ids_and_drive_5_to_15_m_s():
    scene = generate_street(8, 200.0, StreetParams(moving_cars_per_100m=2.0, walkers_per_100m=2.0))
    cars = [a for a in scene.agents if a.cls == classes.VEHICLE]
    walkers = [a for a in scene.agents if a.cls == classes.PEDESTRIAN]
    assert cars and walkers
    for car in cars:
        speeds = [car.speed_at(t) for t in np.arange(1.0, 60.0, 1.0)]
        assert 4.5 <= min(speeds) and max(speeds) <= 15.5
        box = car.box_at(3.0)
        assert len(box) == 7 and box[3] >= 3.8
    yaw = np.array([c.box_at(t)[6] for c in cars for t in (0.0, 30.0)])
    assert np.ptp(np.cos(yaw)) > 0.1 or len(cars) == 1  # they turn
    w = walkers[0]
    assert 0.9 <= w.speed_at(5.0) <= 1.7


def test_markings_follow_dutch_dash_pattern():
    scene = generate_street(9, 200.0, StreetParams(**{**FLAT, "marking_missing": 0.0}))
    dashes = sorted((m for m in scene.markings if m["kind"] == "dash"), key=lambda m: m["s0"])
    assert len(dashes) >= 10
    assert all(math.isclose(m["s1"] - m["s0"], 3.0) and math.isclose(m["d1"] - m["d0"], 0.15) for m in dashes)
    gaps = np.diff([m["s0"] for m in dashes])
    assert np.allclose(gaps, 12.0)
    edges = [m for m in scene.markings if m["kind"] == "edge"]
    assert edges and all(math.isclose(m["d1"] - m["d0"], 0.15) for m in edges)
    assert all(np.asarray(m["corners"]).shape == (4, 2) for m in scene.markings)


PARKING = dict(FLAT, road_width=6.5, parked_per_100m=10.0, pedestrians_per_100m=0.0, cones_per_100m=0.0)


@pytest.fixture(scope="module")
def parking_street():
    return generate_street(21, 120.0, StreetParams(parking_lane_width=2.2, **PARKING))


def test_a_parking_lane_is_other_ground_at_road_height_behind_the_carriageway(parking_street):
    scene = parking_street
    assert scene.carriage_half_width == pytest.approx(3.25)
    assert scene.half_width == pytest.approx(3.25 + 2.2)
    s = np.full(7, 60.0)
    d = np.array([-3.0, -3.5, -5.3, -5.6, 3.0, 3.5, 5.3])
    # the crown's 2 % runs on over the parking lane: no step at the carriageway's edge, the kerb beyond it
    np.testing.assert_allclose(scene._profile(s, d)[1], [-0.06, -0.07, -0.106, -0.109 + 0.15 + 0.015 * 0.15,
                                                         -0.06, -0.07, -0.106], atol=1e-9)
    assert scene.surface_class(s, d).tolist() == [classes.ROAD, classes.GROUND, classes.GROUND, classes.SIDEWALK,
                                                  classes.ROAD, classes.GROUND, classes.GROUND]
    xy = scene.to_world(s, d)
    assert scene.ground_class(xy[:, 0], xy[:, 1]).tolist() == scene.surface_class(s, d).tolist()
    # rays straight down: the labels of the hits are those classes
    origins = np.column_stack([xy, scene.surface_height(s, d) + 5.0])
    hits = scene.raycast(origins, np.tile([0.0, 0.0, -1.0], (7, 1)), max_range=10.0)
    on_ground = hits.instance == 0
    assert on_ground.sum() >= 5
    assert hits.classification[on_ground].tolist() == scene.surface_class(s, d)[on_ground].tolist()
    # most parked cars stand in the lanes, along the kerbs
    _, dd = scene.station(*np.array([[o["cx"], o["cy"]] for o in scene.objects_truth() if o["kind"] in ("car", "van")]).T)
    assert len(dd) >= 5
    assert np.mean((np.abs(dd) > 3.25) & (np.abs(dd) < 5.45)) >= 0.8
    assert scene.to_json()["params"]["parking_lane_width"] == 2.2


def test_a_street_without_a_parking_lane_keeps_its_scene_json():
    scene = generate_street(11, 60.0, StreetParams(**FLAT))
    assert scene.parking_width == 0.0 and scene.carriage_half_width == scene.half_width == 4.0
    assert "parking_lane_width" not in scene.to_json()["params"]  # scene.json as before the field
    with pytest.raises(ParameterError, match="parking_lane_width"):
        StreetParams(parking_lane_width=0.2)
