"""A ride placed by KITTI poses (poses.txt in the camera's frame + Tr from calib.txt): known poses
in, known frame placement and curb lines out; and the learned method's curbs read off its labels."""
from __future__ import annotations

import csv

import numpy as np
import pytest

import curbside
from curbside import classes
from curbside.transforms import rotation_rpy

from .synthetic import vlp16_frame

N_FRAMES = 4
HEADING = np.deg2rad(30.0)
# velodyne -> camera: KITTI's axis swap (x_cam = -y, y_cam = -z, z_cam = x), shifted
TR = np.array([[0.0, -1.0, 0.0, -0.01], [0.0, 0.0, -1.0, -0.05], [1.0, 0.0, 0.0, -0.29], [0, 0, 0, 1.0]])


def _velo_pose(i: int) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = rotation_rpy(0.0, 0.0, HEADING)
    pose[:3, 3] = (i * np.cos(HEADING), i * np.sin(HEADING), 0.4)
    return pose


@pytest.fixture(scope="module")
def kitti_ride(tmp_path_factory):
    """A straight street ridden 1 m per frame heading 30 degrees, KITTI layout: velodyne/, poses.txt, calib.txt."""
    root = tmp_path_factory.mktemp("kitti_ride")
    (root / "velodyne").mkdir()
    cam = []
    for i in range(N_FRAMES):
        cloud, _, ground = vlp16_frame(seed=20 + i, left=3.0, right=None, n_azimuth=900)
        cloud["classification"] = np.where(ground, classes.GROUND, classes.BUILDING).astype(np.uint8)
        curbside.write(cloud, root / "velodyne" / f"{i:06d}.laz")
        cam.append((TR @ _velo_pose(i) @ np.linalg.inv(TR))[:3, :].ravel())
    np.savetxt(root / "poses.txt", np.array(cam), fmt="%.12e")
    (root / "calib.txt").write_text("P0: " + " ".join(["1.0"] + ["0.0"] * 11) + "\nTr: "
                                    + " ".join(f"{v:.12e}" for v in TR[:3, :].ravel()) + "\n")
    return root


def test_kitti_poses_place_each_frame_and_the_curb_where_they_say(kitti_ride, tmp_path):
    import pyogrio
    import shapely

    from curbside.roads.ride import run_ride

    out = tmp_path / "out"
    info = run_ride(kitti_ride / "velodyne", out, kitti_ride / "poses.txt", ground="column", workers=1)
    for i in (0, N_FRAMES - 1):
        placed = curbside.read(out / f"{i:06d}.laz").xyz
        own = curbside.read(kitti_ride / "velodyne" / f"{i:06d}.laz").xyz
        pose = _velo_pose(i)
        assert np.allclose(placed, own @ pose[:3, :3].T + pose[:3, 3], atol=2e-3)
    assert len(curbside.read(out / "ride.laz")) == sum(
        len(curbside.read(kitti_ride / "velodyne" / f"{i:06d}.laz")) for i in range(N_FRAMES))
    # The left curb 3 m left of the path, along it from the first frame to the last; none on the right.
    assert pyogrio.read_info(info["curbs_gpkg"])["crs"] is None  # KITTI poses: their own frame, no CRS made up
    meta, _, geoms, values = pyogrio.raw.read(info["curbs_gpkg"])
    sides = list(values[list(meta["fields"]).index("side")])
    assert sides == ["left"]
    xy = np.asarray(shapely.from_wkb(geoms[0]).coords)[:, :2]
    along = xy @ np.array([np.cos(HEADING), np.sin(HEADING)])
    lateral = xy @ np.array([-np.sin(HEADING), np.cos(HEADING)])
    assert np.all(np.abs(lateral - 3.0) < 0.15)
    assert along.min() < 0.1 and along.max() > N_FRAMES - 1.1
    with open(out / "frames.csv") as fh:
        rows = [r for r in csv.DictReader(fh) if r["side"] == "left"]
    assert len(rows) == N_FRAMES and all(r["sidewalk"] == "1" for r in rows)


def test_a_kitti_ride_without_tr_is_refused_before_any_frame_is_written(kitti_ride, tmp_path):
    from curbside.errors import DataError
    from curbside.roads.ride import run_ride

    bare = tmp_path / "calib.txt"
    bare.write_text("P0: " + " ".join(["1.0"] + ["0.0"] * 11) + "\n")
    with pytest.raises(DataError, match="no Tr"):
        run_ride(kitti_ride / "velodyne", tmp_path / "out", kitti_ride / "poses.txt", ground="column", workers=1,
                 calib=bare)
    assert not (tmp_path / "out").exists()


def _street_codes(n=40000, seed=0, curb=3.5, walk=2.5):
    """Points of a straight street as the learned model would label them: road to ``curb`` m on the
    left with a sidewalk ``walk`` m wide behind a 0.12 m kerb; road to 6 m on the right, no sidewalk."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-30, 30, n)
    y = rng.uniform(-6, curb + walk, n)
    walk_pts = y >= curb
    z = np.where(walk_pts, -1.6, -1.72)
    codes = np.where(walk_pts, classes.SIDEWALK, classes.ROAD).astype(np.uint8)
    return np.column_stack([x, y, z]), codes


def test_learned_labels_give_the_curb_at_the_sidewalks_inner_edge():
    from curbside.roads.fusion import learned_summary
    from curbside.roads.params import SplitParams

    xyz, codes = _street_codes()
    summary = learned_summary(xyz, codes, np.array([[-40.0, 0.0], [40.0, 0.0]]), SplitParams())
    left, right = summary.sides["left"], summary.sides["right"]
    assert summary.status == "ok" and left.sidewalk and not right.sidewalk
    assert abs(left.curb_offset - 3.5) < 0.2 and abs(left.curb_height - 0.12) < 0.01
    assert abs(left.sidewalk_width - 2.5) < 0.4
    seen = summary.segment_observed["left"]
    inside = np.abs(summary.segment_centers) < 28
    assert np.all(summary.segment_present["left"][seen & inside] == 1.0)
    # the road's end: its points' 95th percentile out (a few stray road labels do not stretch it)
    assert np.all(summary.segment_present["right"] == 0.0) and 5.4 < right.road_width <= 6.0
    # The axis turned by 90 degrees: the sidewalk lies ahead, not beside, and is not taken for one.
    turned = learned_summary(xyz, codes, np.array([[0.0, -40.0], [0.0, 40.0]]), SplitParams())
    assert not turned.sides["left"].sidewalk or abs(turned.sides["left"].curb_offset - 3.5) > 1.0


def test_learned_summaries_fuse_into_the_ride_curb():
    from curbside.roads.fusion import FrameRecord, fuse_curbs, learned_summary
    from curbside.roads.params import RoadParams

    params = RoadParams()
    records = []
    for i in range(5):
        xyz, codes = _street_codes(seed=i)
        s = learned_summary(xyz, codes, np.array([[-40.0, 0.0], [40.0, 0.0]]), params.split)
        pose = np.eye(4)
        pose[0, 3] = float(i)
        records.append(FrameRecord(f"{i:06d}", i, s, pose, arc=float(i)))
    fused = fuse_curbs(records, np.arange(5.0), params)
    assert fused["left"]["sidewalk"].all() and not fused["right"]["sidewalk"].any()
    assert np.all(np.abs(fused["left"]["curb_offset"] - 3.5) < 0.2)


def test_an_unknown_ride_method_is_refused(tmp_path, kitti_ride):
    from curbside.errors import DataError
    from curbside.roads.ride import run_ride

    with pytest.raises(DataError, match="unknown ride method 'deep'"):
        run_ride(kitti_ride / "velodyne", tmp_path / "o", method="deep")
