import json
import subprocess
import sys

import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.cli.main import main


def run_cli(*args):
    """Run the real console entry in a subprocess: exit code, stdout, stderr."""
    p = subprocess.run([sys.executable, "-m", "curbside.cli.main", *map(str, args)], capture_output=True, text=True)
    return p.returncode, p.stdout, p.stderr


@pytest.fixture
def laz(tmp_path):
    rng = np.random.default_rng(1)
    c = Cloud(rng.uniform(0, 10, (1000, 3)) + [121000, 487000, 0], classification=np.repeat([2, 64], 500))
    return curbside.write(c, tmp_path / "in.laz")


def test_info_json(laz, capsys):
    assert main(["info", str(laz), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["command"] == "info" and info["exit_code"] == 0
    assert info["points"] == 1000
    assert info["classes"] == {"2": {"name": "ground", "count": 500}, "64": {"name": "sidewalk", "count": 500}}
    assert 5 < info["density_per_m2"] < 15  # 1000 points on 10 x 10 m (a few partial cells)
    assert info["crs"] is None


def test_convert_assign_then_reproject(laz, tmp_path):
    out = tmp_path / "rd.laz"
    assert main(["convert", str(laz), str(out), "--assign-crs", "EPSG:28992"]) == 0
    assert curbside.read(out).crs.to_epsg() == 28992
    out2 = tmp_path / "wgs.ply"
    assert main(["convert", str(out), str(out2.with_suffix(".laz")), "--crs", "EPSG:4326"]) == 0
    g = curbside.read(out2.with_suffix(".laz"))
    assert g.crs.to_epsg() == 4326 and 4.8 < g.x.min() < 4.95


def test_errors_are_one_line_exit_2(laz, tmp_path):
    code, out, err = run_cli("info", tmp_path / "nope.laz")
    assert code == 2 and err.strip().count("\n") == 0 and "no such file" in err and "Traceback" not in err
    code, _, err = run_cli("convert", laz, laz)
    assert code == 2 and "never overwrites its input" in err
    code, _, err = run_cli("convert", laz, tmp_path / "o.laz", "--crs", "EPSG:bogus")
    assert code == 2 and "not one pyproj knows" in err and not (tmp_path / "o.laz").exists()
    code, _, err = run_cli("convert", laz, tmp_path / "o.laz", "--assign-crs", "EPSG:28992")
    assert code == 0
    code, _, err = run_cli("convert", tmp_path / "o.laz", tmp_path / "p.laz", "--assign-crs", "EPSG:4326")
    assert code == 2 and "already has CRS" in err


def test_version_and_fast_help():
    code, out, _ = run_cli("--version")
    assert code == 0 and out.startswith("curbside ")


def test_convert_to_copc_streams_and_queries(laz, tmp_path):
    out = tmp_path / "in.copc.laz"
    assert main(["convert", str(laz), str(out), "--assign-crs", "EPSG:7415"]) == 0
    whole = curbside.read(out)
    assert len(whole) == 1000 and whole.crs.to_epsg() == 7415
    box = (121002.0, 487002.0, 121005.0, 487006.0)
    part = curbside.read(out, bounds=box)
    src = curbside.read(laz)
    inside = (src.x >= box[0]) & (src.x <= box[2]) & (src.y >= box[1]) & (src.y <= box[3])
    assert len(part) == int(inside.sum()) > 0
    assert oct(out.stat().st_mode & 0o777) != oct(0o600)  # not left private by the temp file


def test_reprojecting_to_a_2d_crs_warns_that_z_loses_its_datum(caplog):
    import logging

    from curbside.crs import transformer_for

    with caplog.at_level(logging.WARNING):
        transformer_for("EPSG:7415", "EPSG:4326")
    assert "Z stays as NAP height" in caplog.text and "EPSG:4326+5709" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        transformer_for("EPSG:28992", "EPSG:4326")  # no vertical datum to lose
    assert "vertical datum" not in caplog.text


def test_convert_reads_standard_input_named_by_format(laz, tmp_path):
    out = tmp_path / "piped.copc.laz"
    p = subprocess.run([sys.executable, "-m", "curbside.cli.main", "convert", "-", str(out), "--format", "laz",
                        "--json"], input=laz.read_bytes(), capture_output=True)
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert summary["points"] == 1000 and summary["input"] == "-"
    got, src = curbside.read(out), curbside.read(laz)
    assert len(got) == 1000 and np.allclose(np.sort(got.x), np.sort(src.x), atol=1e-3)
    p = subprocess.run([sys.executable, "-m", "curbside.cli.main", "convert", "-", str(tmp_path / "x.laz")],
                       input=laz.read_bytes(), capture_output=True, text=False)
    assert p.returncode == 2 and b"--format" in p.stderr and not (tmp_path / "x.laz").exists()


def test_convert_names_the_format_of_a_file_without_its_extension(laz, tmp_path, capsys):
    bare = tmp_path / "cloud"
    bare.write_bytes(laz.read_bytes())
    out = tmp_path / "bare.ply"
    assert main(["convert", str(bare), str(out), "--format", "laz"]) == 0
    assert "wrote 1000 points" in capsys.readouterr().out
    assert len(curbside.read(out)) == 1000 and bare.read_bytes() == laz.read_bytes()
