import json
import struct

import numpy as np
import pytest

import curbside
from curbside.cli.main import main

from tests.io.copc_rules import check_copc_file

from .synthetic import national_cloud, scan_cloud


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("harm")
    scan, nat = d / "scan.laz", d / "ahn.laz"
    curbside.write(scan_cloud(), scan)
    curbside.write(national_cloud(), nat)
    return d, scan, nat


def test_harmonise_writes_copc_dtm_and_report(files, capsys):
    d, scan, nat = files
    out = d / "out"
    assert main(["harmonise", str(scan), str(nat), "--out", str(out), "--no-pictures"]) == 0
    cloud = curbside.read(out / "harmonised.copc.laz")
    assert cloud.crs.to_epsg() == 7415
    # as PDAL's readers.copc takes it: the 549 first bytes, WKT and extra-bytes records, the hierarchy walk
    facts = check_copc_file(out / "harmonised.copc.laz", epsg=7415)
    assert facts["count"] == len(cloud) and facts["legacy_count"] == 0
    for dim in ("source_id", "harmonise_decision", "source_index"):
        assert dim in cloud
    report = json.loads((out / "report.json").read_text())
    n_scan = len(curbside.read(scan))
    assert int((cloud["source_id"] == 0).sum()) == report["points"]["0"]["kept"] == n_scan
    assert len(cloud) == report["points_written"] == sum(v["kept"] for v in report["points"].values())
    assert report["voxels"]["contested"] > 0 and report["weights"] == "recency=0.4,rgb=0.2,resolution=0.2,metadata=0.2"
    assert [row["points"] for row in report["table3"]][0] == n_scan
    from curbside.harmonise.dtm import read_geotiff

    dtm = read_geotiff(out / "dtm.tif")
    import rasterio

    with rasterio.open(out / "dtm.tif") as ds:  # what a GIS sees
        assert ds.crs.to_epsg() == 7415 and ds.nodata == -9999.0 and ds.profile["tiled"]
    assert dtm.crs.to_epsg() == 7415 and dtm.resolution == 0.5
    dev = np.abs(dtm.heights[dtm.valid()] - 0.5)  # the street is flat at 0.5 m; the ALS noise is 2 cm
    assert np.median(dev) < 0.02 and dev.max() < 0.2
    assert "harmonised" in capsys.readouterr().out


def test_dtm_command(files, tmp_path):
    _, _, nat = files
    assert main(["dtm", str(nat), str(tmp_path / "d.tif"), "--resolution", "1.0"]) == 0
    from curbside.harmonise.dtm import read_geotiff

    assert read_geotiff(tmp_path / "d.tif").resolution == 1.0


def _undated(path, dst):
    dst.write_bytes(path.read_bytes())
    with open(dst, "r+b") as fh:  # LAS header: file creation day of year and year
        fh.seek(90)
        fh.write(struct.pack("<HH", 0, 0))
    return dst


@pytest.mark.parametrize("case, message", [
    ("far", "does not overlap"),
    ("undated", "--national-date"),
    ("weights", "sum to 1.2"),
    ("unknown", "unknown criterion 'age'"),
])
def test_bad_input_is_one_line_and_writes_nothing(files, tmp_path, capsys, case, message):
    d, scan, nat = files
    args = [str(scan), str(nat)]
    if case == "far":
        far = national_cloud()
        far.xyz[:, 1] += 3000
        curbside.write(far, tmp_path / "far.laz")
        args = [str(scan), str(tmp_path / "far.laz")]
    elif case == "undated":
        args = [str(scan), str(_undated(nat, tmp_path / "undated.laz"))]
    extra = {"weights": ["--weights", "recency=0.6,rgb=0.2,resolution=0.2,metadata=0.2"],
             "unknown": ["--weights", "age=1"]}.get(case, [])
    out = tmp_path / "out"
    assert main(["harmonise", *args, "--out", str(out), "--no-pictures", *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (out / "harmonised.copc.laz").exists()


def test_national_date_option_rescues_an_undated_tile(files, tmp_path):
    d, scan, nat = files
    undated = _undated(nat, tmp_path / "undated.laz")
    out = tmp_path / "out"
    assert main(["harmonise", str(scan), str(undated), "--out", str(out), "--no-pictures",
                 "--national-date", "2023-03-14"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["sources"][1]["date"] == "2023-03-14"
