"""Vector products: GeoPackage with the CRS, RFC 7946 GeoJSON in WGS 84, sensor-frame products."""
import json
import logging

import numpy as np
import pytest

pyogrio = pytest.importorskip("pyogrio")

from curbside import provenance  # noqa: E402
from curbside.errors import CRSError, FormatError  # noqa: E402
from curbside.io.vector import write_vector  # noqa: E402

# The origin of RD New, Amersfoort's Onze Lieve Vrouwetoren: (155000, 463000) lies at about 5.387204 E,
# 52.155172 N in ETRS89 / WGS 84 (52 09' 22.178", 5 23' 15.500" on the Bessel datum, ~100 m away).
_RD_ORIGIN = (155_000.0, 463_000.0)
_LONLAT = (5.387204, 52.155172)


def _curb(x0=_RD_ORIGIN[0], y0=_RD_ORIGIN[1], z=0.8):
    return {"type": "Feature", "id": 7, "properties": {"side": "left", "length": 10.0, "n_frames": 12, "times": [1.5, 2.5]},
            "geometry": {"type": "LineString", "coordinates": [[x0, y0, z], [x0 + 10.0, y0, z + 0.1]]}}


def _square(x0, y0, size=10.0):
    ring = [[x0, y0], [x0, y0 + size], [x0 + size, y0 + size], [x0 + size, y0], [x0, y0]]  # clockwise
    return {"type": "Feature", "properties": {"class": "tree", "probability": 0.9}, "geometry": {"type": "Polygon", "coordinates": [ring]}}


def test_geopackage_keeps_the_crs_geometry_and_attributes(tmp_path):
    path = write_vector([_curb()], tmp_path / "curbs.gpkg", crs="EPSG:7415", layer="curbs")
    info = pyogrio.read_info(path)
    assert info["crs"] == "EPSG:7415" and info["geometry_type"] == "LineString Z" and info["layer_name"] == "curbs"
    gpd = pytest.importorskip("geopandas")
    df = gpd.read_file(path)
    assert df.crs.to_epsg() == 7415
    line = np.array(df.geometry[0].coords)
    assert np.allclose(line, [[155_000, 463_000, 0.8], [155_010, 463_000, 0.9]])
    assert df["side"][0] == "left" and df["n_frames"][0] == 12 and df["id"][0] == 7
    assert json.loads(df["times"][0]) == [1.5, 2.5]  # nested values stored as JSON text
    assert "frame" not in df.columns


def test_rfc7946_geojson_is_wgs84_without_a_crs_member(tmp_path):
    path = write_vector([_curb(), _square(155_100, 463_100)], tmp_path / "curbs.geojson", crs="EPSG:28992")
    doc = json.loads(path.read_text())
    assert "crs" not in doc
    first = np.array(doc["features"][0]["geometry"]["coordinates"][0])
    assert first.shape == (2,)  # 28992 has no vertical datum: 2D (RFC 7946 heights are ellipsoidal)
    assert np.allclose(first, _LONLAT, rtol=0, atol=2e-5)  # ~1.5 m: PROJ's ballpark 28992 -> 4326
    ring = np.array(doc["features"][1]["geometry"]["coordinates"][0])
    signed_area = 0.5 * np.sum(ring[:-1, 0] * ring[1:, 1] - ring[1:, 0] * ring[:-1, 1])
    assert signed_area > 0  # RFC 7946: exterior rings counter-clockwise
    df = pytest.importorskip("geopandas").read_file(path)
    assert df.crs.to_epsg() == 4326


def test_rfc7946_heights_from_an_ellipsoidal_3d_crs(tmp_path):
    from pyproj import CRS

    utm3d = CRS.from_epsg(25832).to_3d()  # ETRS89 / UTM 32N with ellipsoidal heights
    path = write_vector([_curb(500_000.0, 5_500_000.0, 120.0)], tmp_path / "c.geojson", crs=utm3d)
    pos = json.loads(path.read_text())["features"][0]["geometry"]["coordinates"][0]
    assert len(pos) == 3 and abs(pos[0] - 9.0) < 1e-9 and abs(pos[2] - 120.0) < 0.01


def test_sensor_frame_product_says_so_and_names_crs(tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="curbside.io.vector"):
        path = write_vector([_square(1.0, 2.0)], tmp_path / "objects.gpkg", crs=None)
    assert "--crs" in caplog.text
    info = pyogrio.read_info(path)
    assert info["crs"] is None
    _, _, _, fields = pyogrio.raw.read(path)
    assert list(fields[list(info["fields"]).index("frame")]) == ["sensor"]
    with pytest.raises(CRSError, match="--crs"):
        write_vector([_square(1.0, 2.0)], tmp_path / "objects.geojson", crs=None)
    assert not (tmp_path / "objects.geojson").exists()


def test_provenance_in_geopackage_metadata(tmp_path):
    provenance.begin(["objects", "scan.bin", "OUT"], {"model": "default"})
    try:
        path = write_vector([_curb()], tmp_path / "c.gpkg", crs="EPSG:28992")
    finally:
        provenance.end()
    meta = json.loads(pyogrio.read_info(path)["layer_metadata"]["curbside_provenance"])
    assert meta["software"] == "curbside" and meta["command"] == "curbside objects scan.bin OUT"
    assert meta["parameters"]["options"]["model"] == "default"
    pyogrio.raw.read(path)  # opening the product (as QGIS or geopandas would) leaves no .aux.xml beside it
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.gpkg"]


def test_bad_extension_and_bad_feature(tmp_path):
    with pytest.raises(FormatError, match="gpkg"):
        write_vector([_curb()], tmp_path / "c.shp", crs="EPSG:28992")
    with pytest.raises(FormatError, match="Feature"):
        write_vector([[1, 2]], tmp_path / "c.gpkg", crs="EPSG:28992")


def test_objects_on_a_kitti_scan_writes_a_sensor_frame_geopackage(tmp_path, caplog):
    """The issue's command: `curbside objects .../velodyne/000000.bin OUT` (a scan with no CRS)."""
    from curbside.cli.main import main
    from tests.conftest import shared_file

    scan = shared_file("semantickitti/sequences/00/velodyne/000000.bin")
    with caplog.at_level(logging.WARNING):
        assert main(["objects", str(scan), str(tmp_path)]) == 0
    assert "sensor-frame metres" in caplog.text and "--crs" in caplog.text
    gpd = pytest.importorskip("geopandas")
    df = gpd.read_file(tmp_path / "000000_objects.gpkg")
    rows = (tmp_path / "000000_objects.csv").read_text().strip().splitlines()
    assert df.crs is None and len(df) == len(rows) - 1 > 0 and set(df["frame"]) == {"sensor"}
    centre = np.array(df.geometry[0].exterior.coords)[:4].mean(axis=0)
    first = rows[1].split(",")
    assert np.allclose(centre, [float(first[4]), float(first[5])], atol=0.01)  # footprint around the box centre
    assert not (tmp_path / "000000_objects.geojson").exists()
