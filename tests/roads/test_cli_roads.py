"""``curbside roads`` and ``curbside evaluate roads`` on small folders of synthetic frames."""
from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest

import curbside
from curbside import classes
from curbside.cli.main import main
from curbside.io.kitti import write_label

from .synthetic import vlp16_frame

N_FRAMES = 4


@pytest.fixture(scope="module")
def ride(tmp_path_factory):
    """A straight street ridden 1 m per frame: frames (LAZ with a ground/building class), labels, truth, poses."""
    root = tmp_path_factory.mktemp("ride")
    (root / "velodyne").mkdir()
    (root / "labels").mkdir()
    truth_rows, pose_rows = [], []
    for i in range(N_FRAMES):
        cloud, truth, ground = vlp16_frame(seed=10 + i, left=3.0, right=None, n_azimuth=900)
        cloud["classification"] = np.where(ground, classes.GROUND, classes.BUILDING).astype(np.uint8)
        curbside.write(cloud, root / "velodyne" / f"{i:06d}.laz")
        write_label(root / "labels" / f"{i:06d}.label", truth.astype(np.uint32))
        truth_rows += [dict(frame=i, side="left", sidewalk=1, curb_offset=3.0, curb_height=0.12, transition="step"),
                       dict(frame=i, side="right", sidewalk=0, curb_offset="", curb_height="", transition="none")]
        pose_rows.append(dict(frame=i, time=0.1 * i, x=121000.0 + i, y=487000.0, z=0.0, roll=0.0, pitch=0.0, yaw=0.0))
    for name, rows in (("frame_truth.csv", truth_rows), ("poses.csv", pose_rows)):
        with open(root / name, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    (root / "scene.json").write_text(json.dumps({"seed": 0, "crs": "EPSG:28992"}))
    return root


def test_folder_without_poses(ride, tmp_path):
    out = tmp_path / "out"
    assert main(["roads", str(ride), str(out), "--ground", "column"]) == 0
    assert sorted(p.name for p in out.glob("*.laz")) == [f"{i:06d}.laz" for i in range(N_FRAMES)]
    with open(out / "frames.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 * N_FRAMES
    left = [r for r in rows if r["side"] == "left"]
    assert all(r["status"] == "ok" and r["sidewalk"] == "1" for r in left)
    assert all(abs(float(r["curb_offset"]) - 3.0) < 0.1 for r in left)
    cloud = curbside.read(out / "000000.laz")
    assert (cloud["classification"] == classes.SIDEWALK).any()


def test_folder_with_poses_and_evaluation(ride, tmp_path):
    out = tmp_path / "ride_out"
    assert main(["roads", str(ride), str(out), "--ground", "column", "--poses", str(ride / "poses.csv")]) == 0
    for name in ("ride.laz", "curbs.geojson", "sidewalks.geojson", "top_view.png", "sidewalk_width.png", "frames.csv"):
        assert (out / name).is_file(), name
    merged = curbside.read(out / "ride.laz")
    assert merged.crs is not None and merged.crs.to_epsg() == 28992
    assert merged.xyz[:, 0].min() > 120900
    from pyproj import Transformer

    curbs = json.loads((out / "curbs.geojson").read_text())
    assert "crs" not in curbs  # RFC 7946: WGS 84 longitude/latitude, no 2008 crs member
    left = [f for f in curbs["features"] if f["properties"]["side"] == "left"]
    assert left, "a left curb line"
    lon, lat = np.array(left[0]["geometry"]["coordinates"])[:, :2].T
    _, ys = Transformer.from_crs("EPSG:4326", "EPSG:28992", always_xy=True).transform(lon, lat)
    assert np.all(np.abs(ys - (487000.0 + 3.0)) < 0.1)
    # The curb line lies at the road's level (z 0 in these frames and poses), not the sensor's:
    # the GeoPackage keeps the poses' CRS and Z (EPSG:28992 has no height for RFC 7946 to carry).
    import pyogrio
    import shapely

    gpkg_lines = shapely.from_wkb(pyogrio.raw.read(out / "curbs.gpkg")[2])
    assert np.all(np.abs(np.asarray(gpkg_lines[0].coords)[:, 2]) < 0.1)
    walks = json.loads((out / "sidewalks.geojson").read_text())
    props = walks["features"][0]["properties"]
    assert walks["features"] and props["width_mean"] > 1.0
    widths = props["widths"]  # a list property stays a JSON list in the RFC 7946 file
    assert props["frames_measured"] == sum(w is not None for w in widths) <= props["frames"]
    for feature in walks["features"]:  # exterior rings counter-clockwise (RFC 7946)
        ring = np.array(feature["geometry"]["coordinates"][0])
        assert np.sum(ring[:-1, 0] * ring[1:, 1] - ring[1:, 0] * ring[:-1, 1]) > 0

    assert main(["evaluate", "roads", str(out), str(ride)]) == 0
    report = json.loads((out / "roads_eval.json").read_text())
    assert report["frames"]["left"]["tp"] == N_FRAMES and report["frames"]["right"]["tn"] == N_FRAMES
    assert report["frames"]["left"]["curb_offset_error"]["median"] < 0.1
    assert report["points"]["road"]["iou"] > 0.65
    assert report["points"]["sidewalk"]["iou"] > 0.5
    assert (out / "roads_eval.png").is_file()


def test_poses_that_do_not_match_are_an_error(ride, tmp_path, capsys):
    bad = tmp_path / "poses.csv"
    bad.write_text("frame,time,x,y,z,roll,pitch,yaw\n100,0,0,0,0,0,0,0\n101,0.1,1,0,0,0,0,0\n")
    assert main(["roads", str(ride), str(tmp_path / "o"), "--ground", "column", "--poses", str(bad)]) == 2
    assert "do not belong" in capsys.readouterr().err
    broken = tmp_path / "broken.csv"
    broken.write_text("a,b\n1,2\n")
    assert main(["roads", str(ride), str(tmp_path / "o2"), "--ground", "column", "--poses", str(broken)]) == 2
    assert "lacks column" in capsys.readouterr().err


def test_single_frame_and_missing_input(ride, tmp_path, capsys):
    out = tmp_path / "one.laz"
    assert main(["roads", str(ride / "velodyne" / "000000.laz"), str(out), "--ground", "column"]) == 0
    assert len(curbside.read(out)) == len(curbside.read(ride / "velodyne" / "000000.laz"))
    assert main(["roads", str(tmp_path / "nope.bin"), str(out)]) == 2
    assert "no such" in capsys.readouterr().err


def test_pooled_evaluation_sums_the_rides(ride, tmp_path, capsys):
    out = tmp_path / "pooled_out"
    assert main(["roads", str(ride), str(out), "--ground", "column", "--poses", str(ride / "poses.csv")]) == 0
    assert main(["evaluate", "roads", str(out), str(ride), "--out", str(tmp_path / "one")]) == 0
    one = json.loads((tmp_path / "one.json").read_text())
    assert main(["evaluate", "roads", "--pair", str(out), str(ride), "--pair", str(out), str(ride),
                 "--out", str(tmp_path / "two")]) == 0
    two = json.loads((tmp_path / "two.json").read_text())
    assert two["rides"] == 2 and len(two["per_ride"]) == 2
    for side in ("left", "right"):
        for k in ("tp", "fp", "fn", "tn"):
            assert two["frames"][side][k] == 2 * one["frames"][side][k]
    assert two["points"]["road"]["tp"] == 2 * one["points"]["road"]["tp"]
    assert abs(two["points"]["road"]["iou"] - one["points"]["road"]["iou"]) < 1e-12
    capsys.readouterr()
    assert main(["evaluate", "roads", "--pair", str(out), str(ride)]) == 2
    assert "--out" in capsys.readouterr().err


def test_output_folder_over_the_input_frames_is_refused(ride, tmp_path, capsys):
    # OUT/<frame>.laz would overwrite the input frames (written, and with poses rewritten, there).
    frames = tmp_path / "frames"
    frames.mkdir()
    for p in (ride / "velodyne").glob("00000[01].laz"):
        shutil.copy(p, frames / p.name)
    before = {p.name: p.read_bytes() for p in frames.iterdir()}
    assert main(["roads", str(frames), str(frames), "--ground", "column"]) == 2
    assert "never overwrites its input" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in frames.iterdir()} == before


def test_a_rerun_into_the_same_folder_leaves_no_stale_products(ride, tmp_path):
    out = tmp_path / "again"
    assert main(["roads", str(ride), str(out), "--ground", "column", "--poses", str(ride / "poses.csv")]) == 0
    merged = curbside.read(out / "ride.laz")
    assert sorted(set(merged["point_source_id"].tolist())) == list(range(N_FRAMES))  # the frame of each point
    fewer = tmp_path / "fewer"
    (fewer / "velodyne").mkdir(parents=True)
    for name in ("000000.laz", "000001.laz"):
        shutil.copy(ride / "velodyne" / name, fewer / "velodyne" / name)
    notes = out / "my_notes.txt"
    notes.write_text("the user's own file")
    assert main(["roads", str(fewer), str(out), "--ground", "column"]) == 0
    left = sorted(p.name for p in out.iterdir())
    assert left == ["000000.laz", "000001.laz", "curbside_roads.json", "frames.csv", "my_notes.txt"]


def test_ground_column_without_ground_classes_is_a_clear_error(tmp_path, capsys):
    cloud = curbside.Cloud(np.random.default_rng(0).random((500, 3)), classification=np.ones(500, np.uint8))
    curbside.write(cloud, tmp_path / "c.laz")
    assert main(["roads", str(tmp_path / "c.laz"), str(tmp_path / "o.laz"), "--ground", "column"]) == 2
    assert "found no ground classes" in capsys.readouterr().err and not (tmp_path / "o.laz").exists()


def test_single_frame_options_reach_the_split(ride, tmp_path):
    # The renamed options (units in their names) drive the same split as the Python call.
    from curbside.roads import BranchParams, SplitParams, split_frame

    src = ride / "velodyne" / "000001.laz"
    out = tmp_path / "opts.laz"
    assert main(["roads", str(src), str(out), "--ground", "column", "--branch-step-deg", "0",
                 "--angle-threshold-deg", "20", "--min-step", "0.06"]) == 0
    cloud = curbside.read(src)
    ground = np.isin(cloud["classification"], classes.GROUND_FAMILY)
    want = split_frame(cloud, ground, SplitParams(angle_threshold_deg=20.0, min_step=0.06),
                       branch=BranchParams(branch_step_deg=0.0)).classification
    assert np.array_equal(np.asarray(curbside.read(out)["classification"]), want)
    assert main(["roads", str(src), str(tmp_path / "x.laz"), "--branch-step-deg", "0.5"]) == 2


def test_an_airborne_tile_is_refused_naming_what_it_is(tmp_path, capsys):
    """roads on an airborne tile said 'too_few_points' and exit 0: now exit 2, one line that says the data
    is an airborne tile and what roads expects, and nothing written; --data-kind overrides the reading."""
    from tests.conftest import shared_file

    tile = shared_file("ahn/ahn_2386_9702.laz")
    out = tmp_path / "o.laz"
    assert main(["roads", str(tile), str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "airborne tile" in err[0] and "sensor at (0, 0, 0)" in err[0], err
    assert not out.exists()
    folder = tmp_path / "frames"
    folder.mkdir()
    shutil.copy(tile, folder / "000000.laz")
    assert main(["roads", str(folder), str(tmp_path / "OUT")]) == 2
    assert "airborne tile" in capsys.readouterr().err and not (tmp_path / "OUT").exists()


def test_method_learned_classifies_every_point_of_a_real_frame(tmp_path, capsys):
    """--method learned writes the packaged per-point model's classes, every point kept; --model without
    it is a one-line error (a learned ride: tests/roads/test_real_ride.py)."""
    from tests.conftest import shared_file

    frame = shared_file("semantickitti/sequences/00/velodyne/000000.bin")
    out = tmp_path / "learned.laz"
    assert main(["roads", str(frame), str(out), "--method", "learned"]) == 0, capsys.readouterr().err
    cls = np.asarray(curbside.read(out)["classification"])
    assert len(cls) == len(np.fromfile(frame, np.float32)) // 4
    assert {classes.ROAD, classes.SIDEWALK} <= set(np.unique(cls).tolist())
    assert main(["roads", str(frame), str(tmp_path / "x.laz"), "--model", "m.joblib"]) == 2
    assert "--method learned" in capsys.readouterr().err
    assert main(["roads", str(frame), str(tmp_path / "y.laz"), "--calib", "calib.txt"]) == 2
    assert "add --poses" in capsys.readouterr().err and not (tmp_path / "y.laz").exists()


def test_json_summary_of_a_frame_carries_the_sides(ride, tmp_path, capsys):
    src = ride / "velodyne" / "000000.laz"
    out = tmp_path / "one.laz"
    assert main(["roads", str(src), str(out), "--ground", "column", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)  # stdout holds the one JSON object
    assert doc["command"] == "roads" and doc["exit_code"] == 0 and doc["mode"] == "frame"
    assert doc["points"] == len(curbside.read(src)) and doc["output"] == str(out)
    n_ground = int((curbside.read(src)["classification"] == classes.GROUND).sum())
    assert 0 < doc["ground_points"] <= n_ground
    left = doc["sides"]["left"]
    assert left["sidewalk"] is True and abs(left["curb_offset_m"] - 3.0) < 0.3  # the frame's curb is 3 m left
