"""Ray casting: exact distances on road, curb faces, primitives, markings; the grid changes nothing."""
from __future__ import annotations

import math

import numpy as np
import pytest

from curbside import classes
from curbside.simulate import geometry as g
from curbside.simulate.scene import StreetParams, generate_street

EMPTY = dict(road_width=8.0, crossfall=0.02, max_grade=0.0, curve_fraction=0.0, junctions_per_km=0.0,
             sidewalk_sides="both", curb_height=0.15, sidewalk_width=2.5, ramps_per_100m=0.0, terrain_slope=0.0,
             building_frontage=0.0, walls_per_100m=0.0, trees_per_100m=0.0, bushes_per_100m=0.0, poles_per_100m=0.0,
             parked_per_100m=0.0, pedestrians_per_100m=0.0, cones_per_100m=0.0, moving_cars_per_100m=0.0,
             walkers_per_100m=0.0, white_patches_per_100m=0.0)


@pytest.fixture(scope="module")
def bare():
    return generate_street(1, 100.0, StreetParams(**EMPTY))


def _origin(scene, s, d, height):
    xy = scene.to_world([s], [d])[0]
    return np.array([xy[0], xy[1], scene.surface_height([s], [d])[0] + height])


def test_ray_straight_down_hits_road_1_2_m_below(bare):
    o = _origin(bare, 50.0, -2.0, 1.2)
    hits = bare.raycast(o[None], np.array([[0.0, 0.0, -1.0]]))
    assert hits.hit[0]
    assert hits.distance[0] == pytest.approx(1.2, abs=1e-4)
    assert hits.classification[0] == classes.ROAD and hits.instance[0] == 0
    assert hits.point[0, 2] == pytest.approx(o[2] - 1.2, abs=1e-4)


def test_curb_is_a_step_of_its_height(bare):
    half = bare.half_width
    # vertical rays either side of the curb line
    o = np.array([_origin(bare, 50.0, -(half + dd), 1.5) for dd in (-0.02, 0.02)])
    hits = bare.raycast(o, np.tile([0.0, 0.0, -1.0], (2, 1)))
    step = hits.point[1, 2] - hits.point[0, 2]
    assert step == pytest.approx(0.15 + 0.015 * 0.02 - 0.02 * 0.02, abs=2e-4)
    assert list(hits.classification) == [classes.ROAD, classes.SIDEWALK]
    # a low ray across the road towards the curb hits its vertical face
    _, _, normal = bare.road_frame([50.0])
    start = _origin(bare, 50.0, -1.0, 0.0)
    start[2] = bare.surface_height([50.0], [-half])[0] + 0.07
    direction = np.array([-normal[0, 0], -normal[0, 1], 0.0])
    face = bare.raycast(start[None], direction[None])
    assert face.classification[0] == classes.CURB
    assert face.distance[0] == pytest.approx(half - 1.0, abs=1e-3)
    s, d = bare.station(face.point[:, 0], face.point[:, 1])
    assert d[0] == pytest.approx(-half, abs=1e-3)


def test_rays_into_the_sky_miss(bare):
    o = _origin(bare, 50.0, 0.0, 1.5)
    hits = bare.raycast(o[None], np.array([[0.0, 0.6, 0.8]]))
    assert not hits.hit[0] and math.isinf(hits.distance[0]) and hits.classification[0] == 0


def _with_objects(scene, prims):
    """The bare scene plus hand-made objects (one instance per primitive)."""
    scene.objects = [{"instance": 100 + k, "cls": cls, "kind": "test", "box": (0, 0, 0, 1, 1, 1, 0),
                      "prims": [prim]} for k, (cls, prim) in enumerate(prims)]
    scene._pack_primitives()
    return scene


def test_exact_distances_to_box_cylinder_ellipsoid():
    scene = generate_street(1, 100.0, StreetParams(**EMPTY))
    o = _origin(scene, 50.0, -2.0, 1.0)
    _, t, n = scene.road_frame([50.0])
    fwd = np.array([t[0, 0], t[0, 1], 0.0])
    yaw = math.atan2(t[0, 1], t[0, 0])
    box_c = o + 10.0 * fwd
    cyl_c = o - 6.0 * fwd
    ell_c = o + np.array([n[0, 0], n[0, 1], 0.0]) * 5.0
    scene = _with_objects(scene, [
        (classes.VEHICLE, (g.BOX, *box_c, 2.0, 1.0, 0.8, yaw, 11, (1, 2, 3))),
        (classes.POLE, (g.CYLINDER, *cyl_c, 0.1, 0.1, 3.0, 0.0, 10, (4, 5, 6))),
        (classes.BUSH, (g.ELLIPSOID, *ell_c, 1.0, 0.5, 0.7, yaw, 9, (7, 8, 9))),
    ])
    dirs = np.array([fwd, -fwd, [n[0, 0], n[0, 1], 0.0]])
    hits = scene.raycast(np.tile(o, (3, 1)), dirs)
    assert hits.distance == pytest.approx([8.0, 5.9, 4.5], abs=1e-9)
    assert list(hits.classification) == [classes.VEHICLE, classes.POLE, classes.BUSH]
    assert list(hits.instance) == [100, 101, 102]
    assert hits.color[0].tolist() == [1, 2, 3]
    assert np.allclose(hits.normal, -dirs, atol=1e-9)


def test_grid_gives_the_same_hits_as_one_big_cell():
    scene = generate_street(21, 120.0)
    rng = np.random.default_rng(0)
    o = _origin(scene, 60.0, -2.0, 1.4)
    v = rng.normal(size=(4000, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    a = scene.raycast(np.tile(o, (len(v), 1)), v, time=3.0)
    b = scene.raycast(np.tile(o, (len(v), 1)), v, time=3.0, cell=1000.0)
    assert np.array_equal(a.hit, b.hit)
    assert np.allclose(a.distance[a.hit], b.distance[b.hit])
    assert np.array_equal(a.instance, b.instance) and np.array_equal(a.classification, b.classification)
    assert (a.instance > 0).sum() > 100


def test_markings_are_painted_and_bright():
    scene = generate_street(9, 120.0, StreetParams(**{**EMPTY, "marking_worn": 0.0, "marking_missing": 0.0}))
    dash = next(m for m in scene.markings if m["kind"] == "dash")
    s_mid = 0.5 * (dash["s0"] + dash["s1"])
    o = np.array([_origin(scene, s_mid, d, 1.3) for d in (0.0, 0.5)])
    hits = scene.raycast(o, np.tile([0.0, 0.0, -1.0], (2, 1)))
    assert list(hits.classification) == [classes.ROAD_MARKING, classes.ROAD]
    assert hits.reflectance[0] > 4 * hits.reflectance[1]
    assert hits.marking[0] == dash["id"] and hits.marking[1] == -1
    assert hits.color[0].min() > 200


def test_ray_from_above_meets_the_tree_crown_first():
    scene = generate_street(5, 120.0, StreetParams(trees_per_100m=10.0))
    tree = next(o for o in scene.objects_truth() if o["cls"] == classes.TREE)
    o = np.array([[tree["cx"], tree["cy"], tree["cz"] + 50.0]])
    hits = scene.raycast(o, np.array([[0.0, 0.0, -1.0]]), max_range=200.0)
    assert hits.classification[0] == classes.TREE and hits.instance[0] == tree["instance"]
    assert hits.point[0, 2] == pytest.approx(tree["cz"] + tree["height"] / 2, abs=1e-6)


def test_station_hints_near_the_landing_spot_give_the_same_hits():
    """A caller that knows where its rays land (the ALS) may hand each ray its centerline vertex;
    on a curving street the hits are those of the scene's own nearest-vertex search."""
    from curbside.errors import ParameterError

    scene = generate_street(4, 150.0, StreetParams(curve_fraction=1.0))
    rng = np.random.default_rng(0)
    s, d = rng.uniform(5.0, 145.0, 2000), rng.uniform(-20.0, 20.0, 2000)
    ground = scene.to_world(s, d)
    origins = np.column_stack([ground, scene.ground_height(ground[:, 0], ground[:, 1]) + 60.0])
    dirs = np.tile([0.0, 0.0, -1.0], (2000, 1))
    s_own, d_own, segment = scene.station(ground[:, 0], ground[:, 1], segments=True)
    np.testing.assert_allclose(s_own, s, atol=0.1)  # to_world's offset along a kinked polyline: near its inverse
    s_back, d_back = scene.station(ground[:, 0], ground[:, 1], hints=segment)
    np.testing.assert_array_equal(s_back, s_own)
    np.testing.assert_array_equal(d_back, d_own)
    own, given = scene.raycast(origins, dirs), scene.raycast(origins, dirs, hints=segment)
    np.testing.assert_array_equal(own.distance, given.distance)
    np.testing.assert_array_equal(own.classification, given.classification)
    with pytest.raises(ParameterError, match="hints"):
        scene.raycast(origins, dirs, hints=segment[:10])
