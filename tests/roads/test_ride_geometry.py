"""The ride's curb lines lie at the road's level below each sensor, not at the sensor's height."""
import numpy as np

from curbside.roads.fusion import FrameRecord, RideResult, SplitSummary
from curbside.roads.ride_products import curb_lines
from curbside.roads.split import SIDES, SideResult


def _pose(x, z):
    pose = np.eye(4)
    pose[:3, 3] = (x, 0.0, z)
    return pose


def test_curb_line_z_is_the_road_below_the_sensor():
    frames = []
    for i in range(6):
        fs = SplitSummary("ok", {sd: SideResult(sd, "ok") for sd in SIDES})
        # the sensor 1.8 m above a road at z 10; one frame saw too little road (NaN: the ride's median)
        frames.append(FrameRecord(f"{i:06d}", i, fs, _pose(float(i), 11.8), float(i), -1.8 if i != 3 else np.nan))
    result = RideResult(frames, fused={"left": {"sidewalk": np.ones(6, bool), "curb_offset": np.full(6, 3.0)},
                                       "right": {"sidewalk": np.zeros(6, bool), "curb_offset": np.full(6, np.nan)}})
    (line,) = curb_lines(result)["left"]
    assert np.allclose(line[:, 2], 10.0) and np.allclose(line[:, 1], 3.0) and np.allclose(line[:, 0], np.arange(6))


def test_a_geographic_ride_crs_is_refused_and_a_missing_one_is_warned(tmp_path, caplog):
    import logging

    import pytest

    from curbside.errors import CRSError
    from curbside.io.poses import poses_crs

    with pytest.raises(CRSError, match="geographic.*projected"):
        poses_crs(None, "EPSG:4326")
    assert poses_crs(None, "EPSG:25832").to_epsg() == 25832
    poses = tmp_path / "mine.csv"
    poses.write_text("frame,time,x,y,z,roll,pitch,yaw\n")
    with caplog.at_level(logging.WARNING):
        assert poses_crs(poses) is None
    assert "name no CRS" in caplog.text and "--crs" in caplog.text


def test_a_branch_step_too_fine_is_refused():
    import pytest

    from curbside.errors import ParameterError
    from curbside.roads.params import BranchParams

    with pytest.raises(ParameterError, match="branch_step_deg = 0.01 .* 0 \\(off\\) or >= 2"):
        BranchParams(branch_step_deg=0.01)
    BranchParams(branch_step_deg=0.0)


def test_ride_vectors_as_geopackage_keep_the_crs_and_the_geojson_geometry(tmp_path):
    import json

    import pyogrio
    import shapely
    from pyproj import CRS

    from curbside.roads.ride_products import ride_features, write_geojson, write_geopackages

    frames = [FrameRecord(f"{i:06d}", i, SplitSummary("ok", {sd: SideResult(sd, "ok", sidewalk_width=2.0) for sd in SIDES}),
                          _pose(155_000.0 + i, 11.8), float(i), -1.8) for i in range(6)]
    result = RideResult(frames, fused={"left": {"sidewalk": np.ones(6, bool), "curb_offset": np.full(6, 3.0)},
                                       "right": {"sidewalk": np.zeros(6, bool), "curb_offset": np.full(6, np.nan)}})
    features = ride_features(result)
    curbs_json, _ = write_geojson(result, tmp_path, CRS("EPSG:28992"), features)
    curbs, walks = write_geopackages(features, tmp_path, "EPSG:28992")
    assert (curbs.name, walks.name) == ("curbs.gpkg", "sidewalks.gpkg")
    info = pyogrio.read_info(curbs)
    assert info["crs"] == "EPSG:28992" and info["features"] == 1 and "LineString" in info["geometry_type"]
    geometry = pyogrio.raw.read(curbs)[2]
    line = shapely.from_wkb(geometry[0])
    expected = features[0][0]["geometry"]["coordinates"]  # the poses' coordinates, Z included
    assert np.allclose(np.asarray(line.coords), expected)
    placed = json.loads(curbs_json.read_text())  # RFC 7946: the same line in WGS 84, no crs member
    assert "crs" not in placed and len(placed["features"]) == 1
    lon, lat = np.asarray(placed["features"][0]["geometry"]["coordinates"])[:, :2].T
    from pyproj import Transformer

    x, y = Transformer.from_crs("EPSG:4326", "EPSG:28992", always_xy=True).transform(lon, lat)
    assert np.allclose(np.column_stack([x, y]), np.asarray(expected)[:, :2], atol=0.01)
    assert pyogrio.read_info(walks)["features"] == 1
    (tmp_path / "none").mkdir()
    # No CRS (KITTI poses): the poses' own frame, no spatial reference made up, said on each feature.
    local_curbs, _ = write_geopackages(features, tmp_path / "none", None)
    assert pyogrio.read_info(local_curbs)["crs"] is None
    assert np.allclose(np.asarray(shapely.from_wkb(pyogrio.raw.read(local_curbs)[2][0]).coords), expected)
    meta, _, _, values = pyogrio.raw.read(local_curbs)
    assert set(values[list(meta["fields"]).index("frame")]) == {"sensor"}
    local, _ = write_geojson(result, tmp_path / "none", None, features)
    doc = json.loads(local.read_text())  # no CRS: the poses' frame kept, said so, no crs member
    assert "crs" not in doc and doc["frame"] == "sensor" and doc["features"][0]["properties"]["frame"] == "sensor"
    assert np.allclose(doc["features"][0]["geometry"]["coordinates"], expected)
