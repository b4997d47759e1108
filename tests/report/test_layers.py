"""What the report draws where: samples of clouds, frames of vector files, maps per frame and place."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from curbside.report.figures import group_layers, map_2d
from curbside.report.layers import SENSOR, CloudLayer, VectorLayer, frame_of_crs, read_cloud_sample, read_geojson


def test_cloud_sample_is_capped_and_keeps_crs_and_class_names(run_folder):
    layer = read_cloud_sample(run_folder / "scan.laz", max_points=1000, seed=3)
    assert layer.n_points == 6000 and len(layer.xyz) == 1000
    assert layer.frame.key == "EPSG:28992"
    assert layer.class_names == {6: "building", 11: "road surface"}
    # a uniform draw: both classes (half the points each) near half the sample
    assert 400 < (layer.classification == 6).sum() < 600
    again = read_cloud_sample(run_folder / "scan.laz", max_points=1000, seed=3)
    assert np.array_equal(again.xyz, layer.xyz)


def _write(path: Path, doc: dict) -> Path:
    path.write_text(json.dumps(doc), encoding="utf-8")
    return path


def test_geojson_frames(tmp_path):
    pts = [{"type": "Feature", "geometry": {"type": "Point", "coordinates": [1.0, 2.0]}, "properties": {"class": "pole"}}]
    named = _write(tmp_path / "a.geojson", {"type": "FeatureCollection", "features": pts,
                                             "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::28992"}}})
    sensor = _write(tmp_path / "b.geojson", {"type": "FeatureCollection",
                                              "features": [{**pts[0], "properties": {"frame": "sensor"}}]})
    bare = _write(tmp_path / "c.geojson", {"type": "FeatureCollection", "features": pts})
    assert read_geojson(named).frame.key == "EPSG:28992"
    assert read_geojson(sensor).frame.label == SENSOR
    layer = read_geojson(bare)  # RFC 7946: no crs member means WGS 84
    assert layer.frame.key == "EPSG:4326" and "RFC 7946" in layer.frame.label
    assert layer.labels == ["class pole"] and layer.points.tolist() == [[1.0, 2.0]]


def test_rfc7946_geojson_is_reprojected_onto_the_cloud_it_lies_on(run_folder, tmp_path):
    """curbside's GeoJSON export (io.vector, RFC 7946 WGS 84) lines up with the RD New cloud it came from."""
    from pyproj import Transformer

    from curbside.io.vector import write_vector
    from curbside.report.page import place_geographic

    curb = [[121_200.0 + x, 486_908.0] for x in (0.0, 20.0, 40.0)]  # y = 8 m along the test scan's road
    path = write_vector([{"type": "Feature", "geometry": {"type": "LineString", "coordinates": curb},
                          "properties": {"side": "left"}}], tmp_path / "curbs.geojson", crs="EPSG:28992")
    layer = read_geojson(path)
    assert layer.frame.key == "EPSG:4326"
    lon, lat = Transformer.from_crs(28992, 4326, always_xy=True).transform(121_200.0, 486_908.0)
    assert layer.lines[0][0] == pytest.approx([lon, lat], abs=1e-7)
    cloud = read_cloud_sample(run_folder / "scan.laz", max_points=500)
    (placed,) = place_geographic([layer], [cloud])
    assert placed.frame.key == "EPSG:28992" and "reprojected from WGS 84" in placed.note
    assert placed.lines[0] == pytest.approx(np.array(curb), abs=0.01)


def _cloud(path, xy, crs=None) -> CloudLayer:
    xyz = np.c_[np.asarray(xy, float), np.zeros(len(xy))]
    return CloudLayer(Path(path), frame_of_crs(crs), len(xyz), xyz)


def _vector(path, xy, crs=None) -> VectorLayer:
    return VectorLayer(Path(path), frame_of_crs(crs), [np.asarray(xy, float)], np.zeros((0, 2)), [], 1)


def test_products_without_crs_share_a_map_only_within_their_folder(tmp_path):
    from pyproj import CRS

    a = _cloud(tmp_path / "ground.laz", [[0, 0], [50, 50]])
    b = _vector(tmp_path / "objects.geojson", [[10, 10], [20, 20]])
    c = _cloud(tmp_path / "phone" / "phone.laz", [[0, 0], [10, 5]])  # overlaps a, but another frame
    groups = group_layers([a, c], [b], tmp_path)
    assert [[x.path.name for x in (*g.clouds, *g.vectors)] for g in groups] == [["ground.laz", "objects.geojson"],
                                                                                 ["phone.laz"]]
    assert all("no CRS" in g.notes[0] for g in groups)
    rd = CRS.from_epsg(28992)
    near = _cloud(tmp_path / "ride.laz", [[121_000, 487_000], [121_100, 487_100]], rd)
    far = _vector(tmp_path / "objs.geojson", [[122_400, 486_100], [122_450, 486_150]], rd)
    groups = group_layers([near], [far], tmp_path)  # boxes 1,300 m apart in x, 850 m in y
    assert len(groups) == 2 and "lies 1,553 m from ride.laz" in groups[1].notes[0]


def test_map_axes_span_the_cloud_not_only_the_vectors(tmp_path):
    a = _cloud(tmp_path / "scan.laz", [[0, 0], [200, 100]])
    b = _vector(tmp_path / "curb.geojson", [[10, 10], [20, 10]])
    (group,) = group_layers([a], [b], tmp_path)
    layout = map_2d(group, tmp_path)["layout"]
    lo, hi = layout["xaxis"]["range"]
    assert lo < 0 and hi > 200
    assert layout["images"] and layout["images"][0]["sizex"] >= 200


def test_track_csv_becomes_one_line_per_track_in_the_folders_crs(tmp_path):
    from curbside.report.layers import read_csv_layer

    (tmp_path / "meta.json").write_text(json.dumps({"crs": "EPSG:28992"}), encoding="utf-8")
    csv_path = tmp_path / "tracks.csv"
    csv_path.write_text("frame,track_id,x,y\n1,7,10,0\n0,7,0,0\n2,7,20,0\n0,9,5,5\n", encoding="utf-8")
    layer = read_csv_layer(csv_path)
    assert layer.frame.key == "EPSG:28992" and layer.n_features == 2
    assert layer.lines[0][:, 0].tolist() == [0.0, 10.0, 20.0]  # in frame order
    assert layer.labels == ["track 7", "track 9"]
    # a folder that says its coordinates are a local frame gives its CSVs no CRS
    (tmp_path / "meta.json").write_text(json.dumps({"crs": "EPSG:28992", "local_frame": "walker"}), encoding="utf-8")
    assert not read_csv_layer(csv_path).frame.has_crs
    inventory = tmp_path / "objects.csv"
    inventory.write_text("id,class,cx,cy\n1,pole,3,4\n", encoding="utf-8")
    assert read_csv_layer(inventory) is None


def test_map_picture_fills_only_empty_neighbours_without_wrapping():
    from curbside.report.figures import _grow_into_empty

    img = np.zeros((3, 4, 4), np.uint8)
    img[0, 0] = [10, 20, 30, 255]
    img[2, 2] = [1, 2, 3, 255]
    out = _grow_into_empty(img)
    assert out[0, 1].tolist() == [10, 20, 30, 255] and out[1, 0].tolist() == [10, 20, 30, 255]
    assert out[0, 3, 3] == 0 and out[2, 0, 3] == 0  # the far edges stay empty: no wrap-around
    assert out[2, 2].tolist() == [1, 2, 3, 255] and out[1, 1, 3] == 0


def test_a_map_in_degrees_says_so_and_keeps_ground_proportions(tmp_path):
    from pyproj import CRS

    v = VectorLayer(tmp_path / "t.geojson", frame_of_crs(CRS.from_epsg(4326)), [np.array([[5.0, 52.0], [5.01, 52.01]])],
                    np.zeros((0, 2)), [], 1)
    layout = map_2d(group_layers([], [v], tmp_path)[0], tmp_path)["layout"]
    assert layout["xaxis"]["title"]["text"] == "longitude (°)"
    assert layout["yaxis"]["scaleratio"] == pytest.approx(1 / np.cos(np.radians(52.005)), rel=1e-6)


def test_geopackage_layers_keep_their_crs_and_sensor_frame(tmp_path):
    pytest.importorskip("pyogrio")
    from curbside.io.vector import write_vector
    from curbside.report.layers import read_vectors

    box = [[[1.0, 1.0], [3.0, 1.0], [3.0, 2.0], [1.0, 1.0]]]
    feature = {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": box}, "properties": {"class": "vehicle"}}
    (placed,) = read_vectors(write_vector([feature], tmp_path / "rd.gpkg", crs="EPSG:28992"))
    assert placed.frame.key == "EPSG:28992" and placed.lines[0].tolist() == box[0]
    assert placed.labels == ["class vehicle"]
    (sensor,) = read_vectors(write_vector([feature], tmp_path / "sensor.gpkg", crs=None))
    assert sensor.frame.label == SENSOR


def test_rgb_mode_from_16_bit_colour_and_none_from_unfilled_fields(tmp_path):
    import base64

    from curbside.cloud import Cloud
    from curbside.io import write
    from curbside.report.figures import cloud_3d

    xyz = np.c_[np.arange(4.0), np.zeros(4), np.zeros(4)]
    rgb = np.array([[65535, 0, 0], [0, 65535, 0], [0, 0, 65535], [257, 514, 771]], dtype=np.uint16)
    write(Cloud(xyz, classification=np.full(4, 2, np.uint8), rgb=rgb), tmp_path / "c.laz")
    fig = cloud_3d(read_cloud_sample(tmp_path / "c.laz"), max_points=10)
    (colours,) = fig["colours"]["rgb"]
    assert np.frombuffer(base64.b64decode(colours["b64"]), np.uint8).reshape(-1, 3).tolist() == \
        [[255, 0, 0], [0, 255, 0], [0, 0, 255], [1, 2, 3]]
    write(Cloud(xyz, classification=np.full(4, 2, np.uint8), rgb=np.zeros((4, 3), np.uint16)), tmp_path / "d.laz")
    assert "rgb" not in cloud_3d(read_cloud_sample(tmp_path / "d.laz"), max_points=10)["colours"]
