"""What a cloud is (curbside.datakind): known scenes in, the kind and its evidence out."""
from __future__ import annotations

import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.cli.demo_ground import synthetic_street_frame, synthetic_terrain
from curbside.datakind import (AIRBORNE_TILE, GROUND_SCAN, STREET_FRAME, UNKNOWN, DataKindError, describe,
                               require, require_metres, resolve)
from curbside.errors import CRSError, ParameterError

from .conftest import shared_file

WORLD = np.array([400000.0, 5700000.0, 0.0])


def test_a_spinning_sensor_frame_is_a_street_frame():
    xyz, _, _ = synthetic_street_frame(0)
    kind = describe(xyz)
    assert kind.kind == STREET_FRAME
    assert "36 of 36" in kind.summary() and kind.measures["density_falloff"] > 10


def test_the_same_frame_moved_into_world_coordinates_has_no_sensor_at_the_origin():
    xyz, _, _ = synthetic_street_frame(0)
    kind = describe(xyz + WORLD)
    assert kind.kind == GROUND_SCAN
    assert "no sensor at (0, 0, 0)" in kind.summary()
    with pytest.raises(DataKindError, match=r"roads expects a frame from a sensor at \(0, 0, 0\).*--poses") as err:
        require(xyz + WORLD, "street_frame", "roads", path="moved.laz")
    assert "\n" not in str(err.value)
    with pytest.raises(DataKindError) as err:  # a command without the option is not told to use it
        require(xyz + WORLD, "street_frame", "roads", option=None)
    assert "--data-kind" not in str(err.value) and "--poses" in str(err.value)


@pytest.mark.parametrize("offset", [WORLD, np.zeros(3)])  # a tile whose corner is at (0, 0) is still a tile
def test_terrain_seen_from_above_is_an_airborne_tile(offset):
    xyz, _ = synthetic_terrain(0)
    kind = describe(xyz + offset)
    assert kind.kind == AIRBORNE_TILE, kind.measures
    assert kind.measures["wall_fraction"] < 0.05
    with pytest.raises(DataKindError, match="airborne tile.*curbside ground"):
        require(xyz + offset, "street_frame", "roads")


def test_tiny_clouds_are_unknown_and_pass_require():
    xyz = np.random.default_rng(0).uniform(0, 10, (50, 3))
    assert describe(xyz).kind == UNKNOWN
    assert require(xyz, "street_frame", "roads").kind == UNKNOWN


def test_the_user_may_name_the_kind():
    xyz, _ = synthetic_terrain(0)
    assert resolve(xyz, "ground_scan").kind == GROUND_SCAN
    assert require(xyz, GROUND_SCAN, "objects", given="ground_scan").evidence == ("named with --data-kind",)
    with pytest.raises(ParameterError, match="--data-kind"):
        resolve(xyz, "satellite")


def test_feet_and_degrees_are_refused_with_a_metric_crs_of_the_area():
    rng = np.random.default_rng(1)
    xyz = np.column_stack([rng.uniform(0, 300, 500), rng.uniform(0, 300, 500), rng.normal(0, 0.1, 500)])
    feet = Cloud(xyz + [2_100_000.0, 800_000.0, 0.0], crs="EPSG:2992")  # Oregon Lambert, feet
    with pytest.raises(CRSError, match=r"unit of .* is the foot.*--crs EPSG:3261\d.*feet need scaling by 0.3048"):
        require_metres(feet, "objects")
    degrees = Cloud(np.column_stack([4.9 + xyz[:, 0] * 1e-6, 52.3 + xyz[:, 1] * 1e-6, xyz[:, 2]]), crs="EPSG:4326")
    with pytest.raises(CRSError, match="degrees.*--crs EPSG:32631"):
        require_metres(degrees, "ground")
    require_metres(Cloud(xyz, crs="EPSG:32610"), "ground")  # metres: no error
    require_metres(Cloud(xyz), "ground")  # no CRS: nothing to check


@pytest.mark.parametrize("relative, expected", [
    ("isprs/samp21-utm.laz", AIRBORNE_TILE),
    ("ahn/ahn_2386_9702.laz", AIRBORNE_TILE),
    ("semantickitti/sequences/02/velodyne/000000.bin", STREET_FRAME),
])
def test_real_samples(relative, expected):
    assert describe(curbside.read(shared_file(relative))).kind == expected
