"""E57 through pye57: several scans with poses, colour, intensity, precision far from the origin, bad input."""
from __future__ import annotations

import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.errors import DataError, FormatError

from tests.io.clouds import assert_columns_equal


def _cloud(n=600, seed=0):
    rng = np.random.default_rng(seed)
    return Cloud(
        rng.normal(size=(n, 3)) * 20 + [485000.0, 5710000.0, 35.0],  # UTM-sized coordinates
        intensity=rng.integers(0, 65535, n), rgb=rng.integers(0, 256, (n, 3)) * 257,
        scan=np.repeat([0, 1, 2], n // 3).astype(np.uint16),
    )


def test_round_trip_several_scans(tmp_path):
    cloud = _cloud()
    back = curbside.read(curbside.write(cloud, tmp_path / "a.e57"))
    assert len(back.meta["e57_scans"]) == 3 and [s["points"] for s in back.meta["e57_scans"]] == [200, 200, 200]
    # pye57 stores float32; centring each scan in its pose keeps UTM coordinates to the micrometre
    np.testing.assert_allclose(back.xyz, cloud.xyz, atol=1e-5, rtol=0)
    assert_columns_equal(back, cloud, ("intensity", "rgb", "scan"))


def test_single_cloud_is_one_scan(tmp_path):
    cloud = Cloud(np.random.default_rng(1).random((50, 3)))
    back = curbside.read(curbside.write(cloud, tmp_path / "one.e57"))
    assert len(back.meta["e57_scans"]) == 1
    np.testing.assert_array_equal(back["scan"], np.zeros(50))
    np.testing.assert_allclose(back.xyz, cloud.xyz, atol=1e-6)


def test_poses_bring_scans_into_one_frame(tmp_path):
    """Two scans of the same wall corner from two stations: with their poses they coincide."""
    import pye57

    world = np.array([[10.0, 0.0, 0.0], [10.0, 5.0, 0.0], [10.0, 5.0, 3.0], [2.0, 5.0, 1.0]])
    yaw = np.pi / 2
    q = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])  # w x y z: 90 degrees about +z
    station = np.array([100.0, 200.0, 1.5])
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    local = (world - station) @ R  # world = R @ local + station
    path = tmp_path / "poses.e57"
    e57 = pye57.E57(str(path), mode="w")
    for pts, rot, tr in [((world - [0, 0, 0]), np.array([1.0, 0, 0, 0]), np.zeros(3)), (local, q, station)]:
        e57.write_scan_raw({"cartesianX": pts[:, 0], "cartesianY": pts[:, 1], "cartesianZ": pts[:, 2],
                            "intensity": np.array([0.0, 0.25, 0.5, 1.0])}, rotation=rot, translation=tr)
    e57.close()
    cloud = curbside.read(path)
    np.testing.assert_array_equal(cloud["scan"], [0, 0, 0, 0, 1, 1, 1, 1])
    np.testing.assert_allclose(cloud.xyz[4:], world, atol=1e-4)
    np.testing.assert_allclose(cloud.xyz[:4], world, atol=1e-5)
    # an intensity in 0..1 fills the uint16 range and keeps its float values
    np.testing.assert_array_equal(cloud["intensity"][:4], [0, 16384, 32768, 65535])
    np.testing.assert_allclose(cloud["reflectance"][:4], [0, 0.25, 0.5, 1.0])


def test_nan_refused(tmp_path):
    cloud = Cloud([[0.0, 0.0, 0.0], [np.nan, 1.0, 1.0]])
    with pytest.raises(DataError, match="NaN"):
        curbside.write(cloud, tmp_path / "n.e57")
    assert not (tmp_path / "n.e57").exists()


def test_corrupt_and_truncated(tmp_path):
    (tmp_path / "junk.e57").write_bytes(np.random.default_rng(0).bytes(5000))
    with pytest.raises(FormatError, match=r"junk\.e57: not a readable E57 file") as info:
        curbside.read(tmp_path / "junk.e57")
    assert "\n" not in str(info.value)
    good = curbside.write(_cloud(300), tmp_path / "good.e57").read_bytes()
    (tmp_path / "cut.e57").write_bytes(good[: len(good) // 2])
    with pytest.raises(FormatError, match=r"cut\.e57"):
        curbside.read(tmp_path / "cut.e57")
