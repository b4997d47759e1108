"""``curbside ground`` and ``curbside evaluate ground`` end to end on small files."""
from __future__ import annotations

import json

import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.cli.main import main
from curbside.ground import DTMGrid

from .scenes import plane_with_boxes


@pytest.fixture()
def scene_files(tmp_path):
    xyz, truth = plane_with_boxes(boxes=((10.0, 10.0, 3.0, 2.0), (28.0, 25.0, 4.0, 6.0)))
    xyz = xyz + np.array([121000.0, 487000.0, 0.0])
    labels = np.where(truth, 2, 0).astype(np.uint8)
    src = tmp_path / "scene.laz"
    curbside.write(Cloud(xyz, crs="EPSG:28992"), src)
    reference = tmp_path / "truth.laz"
    curbside.write(Cloud(xyz, classification=labels, crs="EPSG:28992"), reference)
    return src, reference, truth


@pytest.mark.parametrize("method", ["csf", "smrf", "plane", "histogram"])
def test_ground_command_writes_classes_and_dtm(scene_files, tmp_path, method, capsys):
    src, _, truth = scene_files
    out = tmp_path / f"out_{method}.laz"
    dtm = tmp_path / f"dtm_{method}.asc"
    assert main(["ground", str(src), str(out), "--method", method, "--dtm", str(dtm)]) == 0
    result = curbside.read(out)
    assert len(result) == len(truth)
    assert np.array_equal(result.xyz.round(2), curbside.read(src).xyz.round(2))
    labels = result["classification"]
    assert set(np.unique(labels)) <= {1, 2}
    assert np.mean((labels == 2) == truth) > 0.9
    assert np.isfinite(DTMGrid.read(dtm).heights).any()
    assert "wrote" in capsys.readouterr().out


def test_ground_parameters_from_the_command_line(scene_files, tmp_path):
    src, _, _ = scene_files
    out = tmp_path / "out.laz"
    assert main(["ground", str(src), str(out), "--csf-cloth-resolution", "0.5", "--no-csf-slope-smooth",
                 "--dtm", str(tmp_path / "d.npz")]) == 0
    assert DTMGrid.read(tmp_path / "d.npz").resolution == 0.5


@pytest.mark.parametrize("extra, message", [
    (["--csf-rigidness", "4"], "rigidness"),
    (["--csf-cloth-resolution", "-1"], "--csf-cloth-resolution -1.0 is out of range"),
    (["--method", "csf", "--smrf-window", "5"], "--method smrf"),
    (["--smrf-window", "5", "--csf-rigidness", "2"], "several methods"),
    (["--dtm", "x.png"], ".tif (GeoTIFF)"),
])
def test_bad_options_give_one_line_errors(scene_files, tmp_path, extra, message, capsys):
    src, _, _ = scene_files
    extra = [str(tmp_path / e) if e.endswith(".png") else e for e in extra]
    assert main(["ground", str(src), str(tmp_path / "o.laz"), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_dtm_is_a_cloud_optimized_geotiff(scene_files, tmp_path):
    import rasterio

    src, _, _ = scene_files
    tif, npz = tmp_path / "dtm.tif", tmp_path / "dtm.npz"
    assert main(["ground", str(src), str(tmp_path / "o.laz"), "--method", "smrf", "--dtm", str(tif)]) == 0
    assert main(["ground", str(src), str(tmp_path / "o2.laz"), "--method", "smrf", "--dtm", str(npz)]) == 0
    grid = DTMGrid.read(npz)  # the same surface, node-registered, row 0 south
    ny, nx = grid.shape
    with rasterio.open(tif) as ds:
        assert ds.crs.to_epsg() == 28992
        assert ds.nodata == -9999.0 and ds.dtypes[0] == "float32"
        assert ds.block_shapes[0] == (256, 256) or (ds.width < 256 and ds.height < 256)
        assert ds.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG" or ds.profile.get("tiled")
        r = grid.resolution
        # pixel centres on the grid's nodes: the top-left pixel's centre is the north-west node
        assert ds.transform.a == r and ds.transform.e == -r
        assert ds.transform.c == pytest.approx(grid.origin[0] - r / 2)
        assert ds.transform.f == pytest.approx(grid.origin[1] + (ny - 1) * r + r / 2)
        band = ds.read(1)
        for j, i in ((0, 0), (ny // 2, nx // 3), (ny - 1, nx - 1)):
            x, y = grid.origin[0] + i * r, grid.origin[1] + j * r
            row, col = ds.index(x, y)
            assert band[row, col] == pytest.approx(grid.heights[j, i], abs=1e-4)
    back = DTMGrid.read(tif)
    assert back.origin == pytest.approx(grid.origin) and np.allclose(back.heights, grid.heights, atol=1e-4)
    assert back.crs.to_epsg() == 28992


def test_frame_with_no_ground_is_an_error(tmp_path, capsys):
    rng = np.random.default_rng(0)
    wall = np.column_stack([rng.uniform(0, 20, 400), np.zeros(400), rng.uniform(0, 10, 400)])
    src = tmp_path / "wall.laz"
    curbside.write(Cloud(wall), src)
    assert main(["ground", str(src), str(tmp_path / "o.laz"), "--method", "plane"]) == 2
    assert "no ground" in capsys.readouterr().err


def test_output_may_not_overwrite_input(scene_files):
    src, _, _ = scene_files
    assert main(["ground", str(src), str(src)]) == 2


def test_evaluate_ground_writes_json_and_png(scene_files, tmp_path, capsys):
    src, reference, truth = scene_files
    out = tmp_path / "out.laz"
    assert main(["ground", str(src), str(out)]) == 0
    prefix = tmp_path / "report"
    assert main(["evaluate", "ground", str(out), str(reference), "--out", str(prefix)]) == 0
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["points"] == len(truth) and report["ground_points"] == int(truth.sum())
    assert report["total_error"] < 10.0
    assert (tmp_path / "report.png").read_bytes()[:4] == b"\x89PNG"
    assert "type I" in capsys.readouterr().out
    # The truth must describe the same points.
    short = tmp_path / "short.laz"
    curbside.write(curbside.read(reference).subset(np.arange(10)), short)
    assert main(["evaluate", "ground", str(out), str(short)]) == 2


def test_preset_sets_parameters_and_explicit_options_win(scene_files, tmp_path):
    from curbside.cli import ground as cli
    from curbside.cli.main import build_parser

    src, _, _ = scene_files
    args = build_parser().parse_args(["ground", str(src), "o.laz", "--preset", "street-frame"])
    assert cli.method_params(args).cloth_resolution == 2.0
    args = build_parser().parse_args(["ground", str(src), "o.laz", "--preset", "street-frame",
                                      "--csf-class-threshold", "0.2"])
    p = cli.method_params(args)
    assert (p.cloth_resolution, p.class_threshold) == (2.0, 0.2)
    assert main(["ground", str(src), str(tmp_path / "o.laz"), "--preset", "street-frame",
                 "--method", "plane"]) == 2


def test_an_option_given_at_its_default_value_still_beats_the_preset():
    from curbside.cli.ground import method_params
    from curbside.cli.main import build_parser

    args = build_parser().parse_args(["ground", "in.laz", "out.laz", "--preset", "street-frame",
                                      "--csf-cloth-resolution", "1.0"])
    chosen = method_params(args)
    assert chosen.cloth_resolution == 1.0 and chosen.class_threshold == 0.3  # the rest from the preset
    args = build_parser().parse_args(["ground", "in.laz", "out.laz", "--preset", "street-frame"])
    assert method_params(args).cloth_resolution == 2.0


def test_evaluate_ground_scores_against_a_semantickitti_label_file(tmp_path, capsys):
    import json

    from curbside.cli.main import main

    from ..conftest import shared_file

    scan = shared_file("semantickitti/sequences/00/velodyne/000000.bin")
    label = shared_file("semantickitti/sequences/00/labels/000000.label")
    out = tmp_path / "g.laz"
    assert main(["ground", str(scan), str(out), "--preset", "street-frame"]) == 0
    assert main(["evaluate", "ground", str(out), str(label), "--out", str(tmp_path / "ev")]) == 0
    report = json.loads((tmp_path / "ev.json").read_text())
    assert report["truth_ground_codes"] == [40, 44, 48, 49, 60, 72]
    assert report["ground_points"] == 67873 and report["type_i_error"] < 2.0 and report["total_error"] < 15.0
    assert main(["evaluate", "ground", str(out), str(label), "--truth-column", "x"]) == 2


def test_json_summary_names_the_method_and_why(scene_files, tmp_path, capsys):
    src, _, _ = scene_files
    assert main(["ground", str(src), str(tmp_path / "o.laz"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["method"] in ("smrf", "csf") and "->" in doc["why"] and doc["ground_points"] > 0
    assert doc["params"] and doc["points"] == len(curbside.read(src))


def test_text_output_states_the_method_and_every_parameter_and_they_repeat_the_run(scene_files, tmp_path, capsys):
    """On an airborne tile --method auto says it picked the airborne SMRF and spells its parameters as options;
    running those options again gives the same labels."""
    src, _, _ = scene_files
    auto, again = tmp_path / "auto.laz", tmp_path / "again.laz"
    assert main(["ground", str(src), str(auto), "--data-kind", "airborne_tile"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert any(line.startswith("method: airborne tile -> SMRF with the airborne settings") for line in lines)
    spelled = [line for line in lines if line.startswith("parameters: ")]
    assert len(spelled) == 1
    method = next(line for line in lines if line.startswith("method: "))
    assert "x the measured terrain steepness" in method
    # the slope and the point spacing measured are printed plain, the factor as 0: the line repeats the run
    assert "--method smrf --smrf-cell 1 --smrf-slope " in spelled[0]
    assert ("--smrf-window 18 --smrf-threshold 0.5 --smrf-scalar 1.25 --smrf-low-outlier-depth 1 "
            "--smrf-refine-neighbours 12 --smrf-slope-steepness 0 --smrf-steepness-slope 0.15 "
            "--smrf-min-measured-slope 0.005 --smrf-terrain-slope 0.4 --smrf-terrain-gradient 0.6 "
            "--smrf-terrain-link 4 --smrf-terrain-edge 4 --smrf-terrain-spacing 0.4") in spelled[0]
    assert spelled[0].endswith("--smrf-terrain-block 256 --smrf-terrain-search 16")
    assert main(["ground", str(src), str(again), *spelled[0].split()[1:], "-q"]) == 0
    assert np.array_equal(curbside.read(again)["classification"], curbside.read(auto)["classification"])


def test_a_street_frame_named_for_points_far_from_the_origin_is_refused(scene_files, tmp_path, capsys):
    """--data-kind street_frame on points 500 km from (0, 0): the street-frame settings need the sensor at the
    origin, so one line says where the origin lies and how to go on, exit 2, nothing written."""
    src, _, _ = scene_files
    out = tmp_path / "o.laz"
    assert main(["ground", str(src), str(out), "--data-kind", "street_frame"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--data-kind street_frame names a frame from a sensor at (0, 0, 0)" in err
    assert "from these points" in err and "leave --data-kind out" in err and not out.exists()
