"""MarkingResult.to_geojson / write_geojson and ``curbside markings SCAN OUT.geojson``."""
from __future__ import annotations

import json

import numpy as np
import pytest

import curbside
from curbside.cli.main import main
from curbside.cloud import Cloud
from curbside.markings import Marking, MarkingResult, write_geojson

from .scenes import painted_cloud, rect, road


def _result(crs=None, origin=(0.0, 0.0)):
    corners = np.column_stack([rect(np.add([1.0, 2.0], origin), 0.3, 3.0, 0.15), np.full(4, 0.5)])
    m = Marking(corners, corners.mean(axis=0), 3.0, 0.15, 0.3, "dash", "accepted", "rgb")
    r = m.with_status("rejected", "not rectangular", kind="other")
    return MarkingResult([m, r], "rgb", "nl", "local" if crs is None else "crs", crs)


def test_geojson_polygons_carry_status_kind_and_the_local_frame(tmp_path):
    gj = _result().to_geojson()
    assert gj["type"] == "FeatureCollection" and len(gj["features"]) == 2
    f = gj["features"][0]
    ring = np.array(f["geometry"]["coordinates"][0])
    assert f["geometry"]["type"] == "Polygon" and ring.shape == (5, 3) and np.allclose(ring[0], ring[-1])
    assert f["properties"]["status"] == "accepted" and f["properties"]["kind"] == "dash"
    assert f["properties"]["length"] == 3.0 and f["properties"]["width"] == 0.15
    assert f["properties"]["frame"] == "sensor" and gj["frame"] == "sensor" and "crs" not in gj
    assert gj["features"][1]["properties"]["reason"] == "not rectangular"
    path = write_geojson(_result(), tmp_path / "m.geojson")
    assert json.loads(path.read_text()) == json.loads(json.dumps(gj))
    assert [p.name for p in tmp_path.iterdir()] == ["m.geojson"]  # no temporary left behind


def test_geojson_with_a_crs_is_rfc7946_in_wgs84(tmp_path):
    from pyproj import Transformer

    gj = _result().to_geojson(crs="EPSG:28992")  # features in the CRS's metres, for write_vector
    assert "crs" not in gj and "frame" not in gj and "frame" not in gj["features"][0]["properties"]
    placed = _result(origin=(121000.0, 487000.0))
    path = write_geojson(placed, tmp_path / "m.geojson", crs="EPSG:28992")
    doc = json.loads(path.read_text())
    assert "crs" not in doc and "frame" not in doc  # RFC 7946: WGS 84, no crs member
    lon, lat = np.array(doc["features"][0]["geometry"]["coordinates"][0])[0, :2]
    x, y = Transformer.from_crs("EPSG:4326", "EPSG:28992", always_xy=True).transform(lon, lat)
    assert np.allclose([x, y], placed.markings[0].corners[0, :2], atol=0.01)
    assert doc["features"][0]["properties"]["status"] == "accepted"


def test_cli_writes_marking_polygons_with_status(tmp_path):
    xy, z, u, v = road(length=24.0, width=1.6, heading=0.2, spacing=0.015)
    o = np.array([100.0, 50.0])
    dashes = [rect(o + s * u, 0.2, 3.0, 0.15) for s in (6.0, 18.0)]
    ang = np.linspace(0, 2 * np.pi, 20, endpoint=False)
    blob = o + 12.0 * u + 0.4 * v + np.column_stack([0.3 * np.cos(ang), 0.2 * np.sin(ang)])
    scan = tmp_path / "scan.laz"
    curbside.write(painted_cloud(xy, z, dashes + [blob]), scan)
    out = tmp_path / "out" / "markings.geojson"
    assert main(["markings", str(scan), str(out)]) == 0
    gj = json.loads(out.read_text())
    status = sorted(f["properties"]["status"] for f in gj["features"])
    assert status.count("accepted") == 2 and "rejected" in status
    assert set(status) <= {"accepted", "rejected", "missing"}


def test_cli_errors_are_one_line(tmp_path, capsys):
    rng = np.random.default_rng(0)
    bare = tmp_path / "bare.laz"
    curbside.write(Cloud(rng.uniform(0, 5, (2000, 3))), bare)
    assert main(["markings", str(bare), str(tmp_path / "a.geojson")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "needs colour (RGB) or LiDAR intensity" in err
    xy, z, _, _ = road(length=6.0, width=1.5, spacing=0.02)
    plain = tmp_path / "plain.laz"
    curbside.write(painted_cloud(xy, z, []), plain)
    assert main(["markings", str(plain), str(tmp_path / "b.geojson")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "no markings found" in err
    assert not (tmp_path / "a.geojson").exists() and not (tmp_path / "b.geojson").exists()


def test_marking_params_are_checked():
    from curbside.errors import ParameterError
    from curbside.markings import MarkingParams

    with pytest.raises(ParameterError, match="standard"):
        MarkingParams(standard="xx")
    with pytest.raises(ParameterError, match="resolution"):
        MarkingParams(resolution=0)
