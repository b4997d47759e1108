"""Products of harmonise, tracking and objects as a user opens them: vectors with pyogrio/geopandas
(CRS, positions), JSON sidecars with json (provenance), the DTM GeoTIFF with rasterio (tags), and
the top views' map furniture (the CRS named)."""
from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from curbside import Cloud, provenance

from tests.spying import record_returns

ARGV = ["harmonise", "scan.laz", "tile.laz", "--out", "OUT"]


@pytest.fixture
def run_record():
    """A CLI run's provenance record (as main() begins it), forgotten afterwards."""
    rec = provenance.begin(ARGV, SimpleNamespace(out="OUT", weights="recency=1"))
    yield rec
    provenance.end()


def _markings(x0=121000.0, y0=487000.0):
    from curbside.markings import Marking, MarkingResult

    def dash(dx, status):
        c = np.array([[0, 0, 1.0], [3, 0, 1.0], [3, 0.15, 1.0], [0, 0.15, 1.0]]) + [x0 + dx, y0, 0]
        return Marking(c, c.mean(axis=0), 3.0, 0.15, 0.0, "dash", status, "rgb")

    return MarkingResult([dash(0, "accepted"), dash(9, "accepted"), dash(18, "rejected")], "rgb", "nl")


def test_harmonise_markings_gpkg_and_rfc7946(tmp_path, run_record):
    import geopandas as gpd

    from curbside.evaluation.harmonise import marking_corners
    from curbside.harmonise.products import write_markings

    path = write_markings(_markings(), tmp_path / "markings.gpkg", "EPSG:7415")
    frame = gpd.read_file(path)
    assert frame.crs.equals("EPSG:7415") and list(frame["status"]) == ["accepted", "accepted", "rejected"]
    first = np.asarray(frame.geometry[0].exterior.coords)
    np.testing.assert_allclose(first[0], [121000.0, 487000.0, 1.0], atol=1e-3)  # heights kept (NAP)
    import pyogrio

    meta = json.loads(pyogrio.read_info(path)["layer_metadata"]["curbside_provenance"])
    assert meta["command"] == "curbside " + " ".join(ARGV)
    # the evaluation reads the accepted corners back from the GeoPackage
    corners = marking_corners(tmp_path)
    assert corners.shape == (8, 3) and corners[:, 0].min() == pytest.approx(121000.0, abs=1e-3)
    geo = write_markings(_markings(), tmp_path / "rfc" / "markings.geojson", "EPSG:28992")
    doc = json.loads(geo.read_text())
    placed = gpd.read_file(geo)
    assert "crs" not in doc and placed.crs.to_epsg() == 4326 and list(placed["painted_corners"][0]) == [1, 1, 1, 1]
    assert "centroid" not in placed.columns  # RD New coordinates have no place in a WGS 84 file
    lon, lat = doc["features"][0]["geometry"]["coordinates"][0][0][:2]
    assert 4.85 < lon < 4.92 and 52.34 < lat < 52.40  # RD (121000, 487000): Amsterdam


def test_harmonise_markings_without_crs_are_sensor_frame(tmp_path):
    import geopandas as gpd

    from curbside.errors import CRSError
    from curbside.harmonise.products import write_markings

    frame = gpd.read_file(write_markings(_markings(0.0, 0.0), tmp_path / "m.gpkg", None))
    assert frame.crs is None and set(frame["frame"]) == {"sensor"}
    with pytest.raises(CRSError, match="RFC 7946"):
        write_markings(_markings(0.0, 0.0), tmp_path / "m.geojson", None)


def test_harmonise_report_json_carries_provenance(tmp_path, run_record):
    from curbside.harmonise.pipeline import write_report

    path = write_report({"voxels": {"contested": np.int64(3)}, "rmse": np.float32(0.25), "nan": float("nan")},
                        tmp_path / "report.json")
    doc = json.loads(path.read_text())
    assert doc["voxels"]["contested"] == 3 and doc["rmse"] == 0.25 and doc["nan"] is None
    rec = doc["provenance"]
    assert rec["software"] == "curbside" and rec["version"] == provenance.record([])["version"]
    assert rec["argv"] == ["curbside", *ARGV] and rec["parameters"]["options"]["weights"] == "recency=1"


def test_dtm_geotiff_names_its_source_and_run(tmp_path, run_record):
    import rasterio

    from curbside.harmonise.dtm import Raster, write_geotiff

    raster = Raster(np.arange(400, dtype=np.float32).reshape(20, 20), 121000.0, 487010.0, 0.5, "EPSG:7415")
    default = write_geotiff(raster, tmp_path / "harmonise.tif")
    ground = write_geotiff(raster, tmp_path / "ground.tif", source="curbside ground")
    with rasterio.open(default) as a, rasterio.open(ground) as b:
        assert a.tags()["SOURCE"] == "curbside harmonise dtm" and b.tags()["SOURCE"] == "curbside ground"
        assert b.tags()["TIFFTAG_SOFTWARE"] == provenance.software()
        assert json.loads(b.tags()["CURBSIDE_PROVENANCE"])["argv"] == ["curbside", *ARGV]
        assert b.crs.to_epsg() == 7415 and b.read(1)[0, 1] == 1.0


def _tracks():
    records = [SimpleNamespace(track_id=t, cls=c, frame=f) for t, c in ((1, "Car"), (2, "Pedestrian"))
               for f in range(3)]
    xy = [(121000.0 + 5 * f, 487000.0 + 10 * (t - 1)) for t, _ in ((1, 0), (2, 0)) for f in range(3)]
    summaries = [{"track_id": 1, "class": "Car"}, {"track_id": 2, "class": "Pedestrian"}]
    return records, xy, summaries


def test_trajectories_gpkg_geojson_and_the_no_crs_fallback(tmp_path, caplog):
    import geopandas as gpd

    from curbside.tracking.products import write_trajectories

    records, xy, rows = _tracks()
    frame = gpd.read_file(write_trajectories(records, xy, rows, tmp_path / "trajectories.gpkg", "EPSG:7415"))
    assert frame.crs.equals("EPSG:7415") and list(frame["class"]) == ["Car", "Pedestrian"]
    assert frame.geometry[0].coords[-1] == (121010.0, 487000.0)
    geo = write_trajectories(records, xy, rows, tmp_path / "w" / "trajectories.geojson", "EPSG:28992")
    assert gpd.read_file(geo).crs.to_epsg() == 4326 and "crs" not in json.loads(geo.read_text())
    # poses without a CRS: RFC 7946 cannot hold world metres, so the GeoPackage is written and said
    fallback = write_trajectories(records, xy, rows, tmp_path / "n" / "trajectories.geojson", None)
    assert fallback.name == "trajectories.gpkg" and not (tmp_path / "n" / "trajectories.geojson").exists()
    assert set(gpd.read_file(fallback)["frame"]) == {"sensor"}
    assert "trajectories.gpkg instead" in caplog.text


def test_tracking_summary_and_evaluation_json_carry_provenance(tmp_path, run_record):
    from curbside.evaluation.tracking import write_results
    from curbside.tracking.products import write_summary

    summary = json.loads(write_summary({"frames": 4}, tmp_path / "summary.json").read_text())
    assert summary["frames"] == 4 and summary["provenance"]["command"].startswith("curbside harmonise")
    res = json.loads(write_results({"Car": {"MOTA": np.float64(0.5), "IDSW": np.int64(2), "MOTP": np.nan}},
                                   tmp_path / "ev.json").read_text())
    assert res["Car"] == {"MOTA": 0.5, "IDSW": 2, "MOTP": None}  # numbers stay numbers
    assert res["provenance"]["software"] == "curbside"


def _furniture_labels(monkeypatch):
    from curbside.report import furniture

    return record_returns(monkeypatch, furniture, "add_map_furniture")


def test_objects_top_view_names_the_crs_or_the_sensor_frame(tmp_path, monkeypatch):
    from curbside.objects.inventory import plot_top_view

    seen = _furniture_labels(monkeypatch)
    rng = np.random.default_rng(0)
    xyz = np.column_stack([rng.uniform(0, 30, 2000), rng.uniform(0, 20, 2000), rng.uniform(0, 3, 2000)])
    codes = np.where(xyz[:, 2] < 0.3, 2, 70)
    result = SimpleNamespace(features=SimpleNamespace(box=[(10.0, 10.0, 1.0, 4.0, 2.0, 1.5, 0.3)]), object_class=[70])
    plot_top_view(xyz + [121000.0, 487000.0, 0.0], codes, result, tmp_path / "rd.png", title="t", crs="EPSG:28992")
    plot_top_view(xyz, codes, result, tmp_path / "sensor.png", title="t")
    (rd, sensor) = seen
    assert rd["crs_label"] == "Amersfoort / RD New (EPSG:28992)" and rd["north_deg"] is not None
    assert sensor["crs_label"] == "sensor frame, no CRS" and sensor["north_deg"] is None
    assert (tmp_path / "rd.png").read_bytes()[:4] == b"\x89PNG"


def test_plane_deviation_figure_names_the_scan_crs(tmp_path, monkeypatch):
    from curbside.harmonise.pipeline import quality_figures

    seen = _furniture_labels(monkeypatch)
    rng = np.random.default_rng(1)
    xy = np.column_stack([rng.uniform(0, 20, 3000), rng.uniform(0, 8, 3000)]) + [121000.0, 487000.0]
    cloud = Cloud(np.column_stack([xy, rng.normal(1.0, 0.01, len(xy))]))  # no classes: every point ground-like
    corners = np.array([[121002.0, 487001.0, 1.0], [121015.0, 487001.0, 1.0], [121008.0, 487007.0, 1.0]])
    result = SimpleNamespace(extra={"samples": {"scan": cloud, "national": []}})
    figures = quality_figures(result, tmp_path, corners, pictures=True, crs="EPSG:7415")
    assert figures["plane_deviation"]["rmse"] < 0.05 and (tmp_path / "plane_deviation.png").is_file()
    assert seen[0]["crs_label"] == "Amersfoort / RD New + NAP height (EPSG:7415)"

