"""Ride level on real data: SemanticKITTI 00 with its KITTI poses (skipped without ../shared/data).

The shared calib.txt holds P0-P3 only; the velodyne -> camera Tr of KITTI odometry sequences 00-02
is given here, as a user would add it (benchmarks/real_ride.py does the same)."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from ..conftest import shared_file

TR_00 = ("4.276802385584e-04 -9.999672484946e-01 -8.084491683471e-03 -1.198459927713e-02 "
         "-7.210626507497e-03 8.081198471645e-03 -9.999413164504e-01 -5.403984729748e-02 "
         "9.999738645903e-01 4.859485810390e-04 -7.206933692422e-03 -2.921968648686e-01")


@pytest.fixture(scope="module")
def sequence_00(tmp_path_factory):
    """(sequence folder, a calib.txt with Tr) of SemanticKITTI 00."""
    poses = shared_file("semantickitti/sequences/00/poses.txt")
    seq = poses.parent
    calib = tmp_path_factory.mktemp("calib") / "calib.txt"
    calib.write_text((seq / "calib.txt").read_text().rstrip("\n") + f"\nTr: {TR_00}\n")
    return seq, calib


def _walls(seq, i, pose):
    from curbside.io.kitti import read_bin

    cloud = read_bin(seq / "velodyne" / f"{i:06d}.bin")
    wall = (np.asarray(cloud["semantic_label"]) & 0xFFFF) == 50  # building
    return cloud.xyz[wall] @ pose[:3, :3].T + pose[:3, 3]


def test_the_shared_calib_without_tr_is_refused_in_one_line(sequence_00):
    from curbside.errors import DataError
    from curbside.io.poses import read_poses

    seq, _ = sequence_00
    with pytest.raises(DataError, match=r"calib.txt: no Tr \(velodyne -> camera\)"):
        read_poses(seq / "poses.txt")


def test_kitti_poses_lay_frame_9s_buildings_on_frame_0s(sequence_00):
    from scipy.spatial import cKDTree

    from curbside.io.poses import read_poses

    seq, calib = sequence_00
    poses = read_poses(seq / "poses.txt", calib)
    assert list(poses.frame) == list(range(10)) and 6.0 < poses.matrices[9, 0, 3] < 7.5  # about 6.7 m ahead
    first = cKDTree(_walls(seq, 0, poses.matrices[0]))
    d = first.query(_walls(seq, 9, poses.matrices[9]))[0]
    assert np.median(d) < 0.1  # the camera's pose used as the velodyne's (no Tr) gives 0.19 m


def test_a_learned_ride_over_two_real_frames_gives_the_gis_products_from_the_cli(sequence_00, tmp_path):
    import pyogrio

    import curbside
    from curbside.cli.main import main

    seq, calib = sequence_00
    frames = tmp_path / "velodyne"
    frames.mkdir()
    for i in (0, 1):
        (frames / f"{i:06d}.bin").symlink_to(seq / "velodyne" / f"{i:06d}.bin")
    out = tmp_path / "out"
    # through the CLI, as a user runs it
    assert main(["roads", str(frames), str(out), "--poses", str(seq / "poses.txt"), "--calib", str(calib),
                 "--method", "learned", "--workers", "1"]) == 0
    with open(out / "frames.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    # Sidewalks on both sides of this street, their curbs 2-6 m from the car's path.
    assert {r["side"] for r in rows if r["sidewalk"] == "1"} == {"left", "right"}
    assert all(2.0 < float(r["curb_offset"]) < 6.0 for r in rows if r["sidewalk"] == "1")
    curbs = json.loads((out / "curbs.geojson").read_text())
    assert curbs["frame"] == "sensor" and {f["properties"]["side"] for f in curbs["features"]} == {"left", "right"}
    assert pyogrio.read_info(out / "sidewalks.gpkg")["features"] >= 2
    ride = curbside.read(out / "ride.laz")
    assert set(np.unique(ride["point_source_id"])) == {0, 1}
    assert (np.asarray(ride["classification"]) == curbside.classes.SIDEWALK).mean() > 0.01
