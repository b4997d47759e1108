"""``curbside ground`` on the tile engine: several files, folders, globs, COPC; merged or per tile.

One small file keeps the untiled path (its output equals the library's, header and points); every
tiled run is compared point for point (by ``gps_time``, a unique number per point) with the
untiled run of the same points."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import curbside
from curbside.cli.main import main
from curbside.provenance import content_digest

from ..pipeline.conftest import by_key, terrain, write_sheets


@pytest.fixture(scope="module")
def mosaic(tmp_path_factory):
    """(folder of 3 x 2 LAZ sheets of 64 m, the whole cloud in one file, its untiled SMRF labels by key)."""
    root = tmp_path_factory.mktemp("mosaic")
    cloud = terrain()
    write_sheets(cloud, root / "sheets")
    whole = curbside.write(cloud, root / "whole.laz")
    untiled = root / "untiled.laz"
    assert main(["ground", str(whole), str(untiled), "--method", "smrf", "-q"]) == 0
    return root / "sheets", whole, by_key(curbside.read(untiled))


def test_one_small_file_is_read_whole_and_written_as_before(tmp_path):
    """The untiled path: same points in the same order, same header and VLRs as the library call."""
    from curbside.ground import SMRFParams, apply_ground, classify_ground

    cloud = terrain(size=(64.0, 48.0))
    src = curbside.write(cloud, tmp_path / "small.laz")
    out = tmp_path / "out.laz"
    assert main(["ground", str(src), str(out), "--method", "smrf", "-q"]) == 0
    read = curbside.read(src)
    expected = curbside.write(apply_ground(read, classify_ground(read, "smrf", SMRFParams())), tmp_path / "lib.laz")
    assert content_digest(out) == content_digest(expected)
    assert np.array_equal(curbside.read(out)["gps_time"], cloud["gps_time"])  # the file's own order
    assert not (tmp_path / "out.laz.tiles").exists()  # nothing of the engine's


def test_a_folder_of_sheets_merges_into_one_laz_equal_to_the_untiled_run(mosaic, tmp_path, capsys):
    sheets, _, untiled = mosaic
    out = tmp_path / "ground.laz"
    assert main(["ground", str(sheets), str(out), "--method", "smrf", "--tile", "64", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["tiles"] == 6 and summary["tiles_run"] == 6 and summary["buffer_m"] >= 2 * 18 + 3
    merged = curbside.read(out)
    assert len(merged) == len(untiled) == summary["points"]
    assert np.array_equal(by_key(merged), untiled)  # point for point
    assert summary["ground_points"] == int((untiled == 2).sum())
    assert (out.parent / "ground.laz.provenance.json").exists()


def test_a_glob_writes_one_file_per_tile_and_a_rerun_skips_them(mosaic, tmp_path, capsys):
    sheets, _, untiled = mosaic
    out = tmp_path / "tiles"
    args = ["ground", str(sheets / "sheet_*.laz"), str(out), "--method", "smrf", "--tile", "64", "--json"]
    assert main(args) == 0
    first = json.loads(capsys.readouterr().out)
    parts = sorted(out.glob("tile_*.laz"))
    assert len(parts) == first["tiles"] == 6
    together = curbside.Cloud.concat([curbside.read(p) for p in parts])
    assert np.array_equal(by_key(together), untiled)
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out)["skipped"] == 6  # resumed: every tile was done


def test_several_files_to_copc_with_the_local_pool(mosaic, tmp_path, capsys):
    sheets, _, untiled = mosaic
    files = sorted(str(p) for p in sheets.glob("*.laz"))
    out = tmp_path / "ground.copc.laz"
    assert main(["ground", *files, str(out), "--method", "smrf", "--workers", "2", "-q"]) == 0
    assert "local pool of 2" in capsys.readouterr().out
    from curbside.io.copc import read_copc

    merged = read_copc(out)
    assert np.array_equal(by_key(merged), untiled)


def test_a_file_larger_than_the_memory_limit_is_tiled(mosaic, tmp_path, capsys):
    """--max-memory below what the file needs whole (49k points x 250 B): the engine runs it in tiles
    small enough for the limit, with the same labels as the untiled run."""
    _, whole, _ = mosaic
    # 32 m grid blocks, 15 m reach + 16 m holes (the buffer must stay below the file's size for tiles to save memory)
    fine = ["--method", "smrf", "--smrf-cell", "0.5", "--smrf-window", "6", "--max-hole", "16"]
    untiled, out = tmp_path / "untiled.laz", tmp_path / "bounded.laz"
    assert main(["ground", str(whole), str(untiled), *fine, "-q"]) == 0
    capsys.readouterr()
    assert main(["ground", str(whole), str(out), *fine, "--max-memory", "8M", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert "larger than the memory limit" in summary["tiled"]
    side = summary["tile_size_m"] + 2 * summary["buffer_m"]
    assert summary["tiles"] > 1 and side * side * 2.0 * 250 <= 8 * 2 ** 20  # 2 points/m2, 250 B a point
    assert np.array_equal(by_key(curbside.read(out)), by_key(curbside.read(untiled)))


@pytest.mark.parametrize("extra, message", [
    (["--dtm", "d.tif"], "--dtm is written by an untiled run only"),
    (["--method", "plane"], "--method plane has no declared buffer"),
    (["--buffer", "5"], "smaller than ground.smrf needs"),
    (["--tile", "0"], "--tile 0: the tile size must be a positive number of metres"),  # not the default
])
def test_tiled_runs_refuse_what_they_cannot_do(mosaic, tmp_path, extra, message, capsys):
    sheets, _, _ = mosaic
    args = ["ground", str(sheets), str(tmp_path / "o.laz"), "--tile", "64"] + extra
    if "--method" not in extra:
        args += ["--method", "smrf"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "o.laz").exists()


def test_a_tiled_output_in_another_format_is_refused(mosaic, tmp_path, capsys):
    sheets, _, _ = mosaic
    assert main(["ground", str(sheets), str(tmp_path / "o.ply"), "--method", "smrf"]) == 2
    assert "a tiled run writes one merged .las, .laz or .copc.laz" in capsys.readouterr().err


def test_a_copc_input_is_read_by_bounds_queries_tile_by_tile(mosaic, tmp_path, capsys):
    _, whole, untiled = mosaic
    copc = curbside.write(curbside.read(whole), tmp_path / "whole.copc.laz")
    out = tmp_path / "from_copc"
    assert main(["ground", str(copc), str(out), "--method", "smrf", "--tile", "64", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["tiles"] == 6 and not (out / ".spill").exists()
    together = curbside.Cloud.concat([curbside.read(p) for p in sorted(out.glob("tile_*.laz"))])
    assert np.array_equal(by_key(together), untiled)


def _xyz_order(cloud):
    return np.lexsort(cloud.xyz.T[::-1])


def test_tiled_smrf_equals_untiled_on_a_real_isprs_sample(tmp_path):
    """samp51 (17,845 points, 28 tiles of 64 m): with the hole term in SMRF's buffer every point agrees
    (without it, 2 points differed: the fill under a building block reaches across all of it)."""
    from ..conftest import shared_file

    src = shared_file("isprs/samp51-utm.laz")
    untiled, tiled = tmp_path / "untiled.laz", tmp_path / "tiled.laz"
    assert main(["ground", str(src), str(untiled), "--method", "smrf", "-q"]) == 0
    assert main(["ground", str(src), str(tiled), "--method", "smrf", "--tile", "64", "-q"]) == 0
    a, b = curbside.read(untiled), curbside.read(tiled)
    oa, ob = _xyz_order(a), _xyz_order(b)
    assert np.array_equal(a.xyz[oa], b.xyz[ob])
    assert np.array_equal(a["classification"][oa], b["classification"][ob])


def test_a_100_m_building_across_tile_borders_is_labelled_as_untiled(tmp_path, capsys):
    """A 100 m x 100 m roof (wider than SMRF's window, so SMRF itself takes it for ground) cut by three tile
    borders; a buffer below the stage's reach is refused naming max_hole; --max-hole with CSF is an error."""
    cloud = terrain(size=(384.0, 192.0), n_per_m2=0.5, seed=3)
    x, y = cloud.xyz[:, 0] - 120_000.0, cloud.xyz[:, 1] - 485_000.0
    roof = (np.abs(x - 192.0) < 50) & (np.abs(y - 96.0) < 50)
    cloud.xyz[roof, 2] += 12.0
    src = curbside.write(cloud, tmp_path / "block.laz")
    untiled, tiled = tmp_path / "untiled.laz", tmp_path / "tiled.laz"
    assert main(["ground", str(src), str(untiled), "--method", "smrf", "-q"]) == 0
    capsys.readouterr()
    assert main(["ground", str(src), str(tiled), "--method", "smrf", "--tile", "128", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["tiles"] == 6 and summary["buffer_m"] == 192  # 2 x 18 + 3 + 128, rounded to 64 m blocks
    assert np.array_equal(by_key(curbside.read(tiled)), by_key(curbside.read(untiled)))
    assert main(["ground", str(src), str(tiled), "--method", "smrf", "--tile", "128", "--buffer", "64"]) == 2
    assert "max_hole (128 m)" in capsys.readouterr().err
    assert main(["ground", str(src), str(tiled), "--method", "csf", "--tile", "128", "--max-hole", "50"]) == 2
    assert "--max-hole applies to a tiled --method smrf" in capsys.readouterr().err


def test_a_rerun_with_other_tiles_into_the_same_folder_replaces_the_earlier_tiles(mosaic, tmp_path, capsys):
    """Another --tile into a folder of tiles: the earlier run's tiles (named by its manifest) are removed,
    so the folder holds every input point once; a file the manifest does not name is left alone."""
    sheets, _, untiled = mosaic
    out = tmp_path / "tiles"
    base = ["ground", str(sheets), str(out), "--method", "smrf", "-q"]
    assert main(base + ["--tile", "64"]) == 0
    assert len(list(out.glob("tile_*.laz"))) == 6
    foreign = out / "tile_9999_9999.laz"  # a user's file the manifest does not list
    foreign.write_bytes(b"not ours")
    assert main(base + ["--tile", "128"]) == 0
    parts = sorted(p for p in out.glob("tile_*.laz") if p != foreign)
    assert len(parts) == 2
    together = curbside.Cloud.concat([curbside.read(p) for p in parts])
    assert len(together) == len(untiled)
    assert np.array_equal(by_key(together), untiled)
    assert foreign.read_bytes() == b"not ours"


def test_a_buffer_no_tile_fits_beside_names_the_option_that_sets_it(mosaic, tmp_path, capsys):
    sheets, _, _ = mosaic
    assert main(["ground", str(sheets), str(tmp_path / "g.laz"), "--method", "smrf", "--max-hole", "1e9"]) == 2
    err = capsys.readouterr().err
    assert "no tile fits the memory limit" in err and "lower --max-hole" in err and "--tile-size" not in err
    assert main(["ground", str(sheets), str(tmp_path / "g.laz"), "--method", "smrf", "--buffer", "1e7"]) == 2
    assert "lower --buffer" in capsys.readouterr().err
    assert not (tmp_path / "g.laz").exists() and not (tmp_path / "g.laz.tiles").exists()


def test_a_tiled_airborne_run_falls_back_to_the_previous_airborne_smrf_as_a_whole(mosaic, tmp_path, capsys, caplog):
    """SMRF's terrain-segment test judges whole segments, and the airborne slope factor was tuned with it: a
    tiled run of the airborne settings runs the airborne SMRF from before the test as a whole (slope 0.125,
    plane refinement 12), says so in a warning and in its summary, and equals that setting's untiled run;
    an option given still wins; a terrain slope given is refused."""
    import logging

    from curbside.ground import AIRBORNE_PARAMS
    from curbside.ground.params import AIRBORNE_TILED_SMRF

    assert AIRBORNE_PARAMS["smrf"].terrain_slope > 0 and AIRBORNE_PARAMS["smrf"].slope_steepness > 0  # untiled default
    sheets, whole, _ = mosaic
    plain = tmp_path / "plain.laz"
    previous = ["--method", "smrf", "--smrf-slope", "0.125", "--smrf-refine-neighbours", "12"]
    assert main(["ground", str(whole), str(plain), *previous, "-q"]) == 0
    capsys.readouterr()
    out = tmp_path / "tiled.laz"
    with caplog.at_level(logging.WARNING, logger="curbside.cli.ground"):
        assert main(["ground", str(sheets), str(out), "--preset", "airborne", "--tile", "64", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    used = summary["params"]
    assert (used["slope"], used["refine_neighbours"], used["terrain_slope"]) == (0.125, 12, 0.0)
    assert used == dataclasses.asdict(AIRBORNE_TILED_SMRF)
    assert "tiled run: the previous airborne SMRF (slope 0.125" in summary["why"]
    warned = " ".join(r.getMessage() for r in caplog.records)
    assert "the tiles get the previous airborne SMRF as a whole (slope 0.125" in warned
    assert np.array_equal(by_key(curbside.read(out)), by_key(curbside.read(plain)))
    # --method auto on an airborne tile picks the airborne settings and falls back the same way
    auto = tmp_path / "auto.laz"
    assert main(["ground", str(sheets), str(auto), "--data-kind", "airborne_tile", "--tile", "64", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["params"] == dataclasses.asdict(AIRBORNE_TILED_SMRF) and "airborne tile -> SMRF" in summary["why"]
    assert np.array_equal(by_key(curbside.read(auto)), by_key(curbside.read(plain)))
    # an option given is kept on top of the fallback, and the text output spells the parameters used
    assert main(["ground", str(sheets), str(tmp_path / "t.laz"), "--preset", "airborne", "--smrf-threshold", "0.4",
                 "--tile", "64"]) == 0
    text = capsys.readouterr().out
    assert "with the options given (--smrf-threshold 0.4)" in text
    assert "parameters: --method smrf --smrf-cell 1 --smrf-slope 0.125 --smrf-window 18 --smrf-threshold 0.4" in text
    given = ["ground", str(sheets), str(tmp_path / "g.laz"), "--method", "smrf", "--smrf-terrain-slope", "0.3", "--tile", "64"]
    assert main(given) == 2
    assert "--smrf-terrain-slope 0.3: the terrain-segment test judges whole segments" in capsys.readouterr().err


def test_a_slope_steeper_than_the_presets_terrain_slope_is_named_as_the_users_option(mosaic, tmp_path, capsys):
    _, whole, _ = mosaic
    out = tmp_path / "o.laz"
    assert main(["ground", str(whole), str(out), "--preset", "airborne", "--smrf-slope", "0.5"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--smrf-slope 0.5 is not below the terrain-segment slope 0.4 of preset 'airborne'" in err
    assert "SMRFParams" not in err and not out.exists()
    # the fix the message names works
    assert main(["ground", str(whole), str(out), "--preset", "airborne", "--smrf-slope", "0.5",
                 "--smrf-terrain-slope", "0", "-q"]) == 0


def test_a_slope_given_wins_over_the_presets_measured_slope(mosaic, tmp_path, capsys):
    _, whole, _ = mosaic
    assert main(["ground", str(whole), str(tmp_path / "o.laz"), "--preset", "airborne", "--smrf-slope", "0.2",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["params"]["slope"], summary["params"]["slope_steepness"], summary["params"]["terrain_slope"]) == \
        (0.2, 0.0, 0.4)
    assert "measured terrain steepness" not in summary["why"]


def test_a_slope_and_a_slope_steepness_given_together_are_refused(mosaic, tmp_path, capsys):
    _, whole, _ = mosaic
    out = tmp_path / "o.laz"
    assert main(["ground", str(whole), str(out), "--smrf-slope-steepness", "0.35", "--smrf-slope", "0.1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--smrf-slope and --smrf-slope-steepness both set the slope" in err
    assert not out.exists()


def test_a_tiled_run_does_not_refuse_a_slope_steeper_than_the_terrain_slope_it_drops(mosaic, tmp_path, capsys, caplog):
    """A tiled run drops the preset's terrain-segment test, so --smrf-slope above the preset's terrain slope
    is no conflict there: the tiles run the fallback with that slope, and say so."""
    import logging

    sheets, whole, _ = mosaic
    out, plain = tmp_path / "t.laz", tmp_path / "plain.laz"
    with caplog.at_level(logging.WARNING, logger="curbside.cli.ground"):
        assert main(["ground", str(sheets), str(out), "--preset", "airborne", "--smrf-slope", "0.5", "--tile", "64",
                     "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["params"]["slope"], summary["params"]["terrain_slope"], summary["params"]["refine_neighbours"]) == \
        (0.5, 0.0, 12)
    assert "with the options given (--smrf-slope 0.5)" in summary["why"]
    assert "the tiles get the previous airborne SMRF as a whole" in " ".join(r.getMessage() for r in caplog.records)
    assert main(["ground", str(whole), str(plain), "--method", "smrf", "--smrf-slope", "0.5",
                 "--smrf-refine-neighbours", "12", "-q"]) == 0
    assert np.array_equal(by_key(curbside.read(out)), by_key(curbside.read(plain)))


def test_the_slope_from_the_measured_steepness_is_measured_once_for_every_tile(mosaic, tmp_path, capsys):
    """--smrf-slope-steepness on a tiled run: the first file's steepness gives one slope for every tile, which
    the summary states; the tiles then equal the untiled run of that slope."""
    from curbside.ground.smrf import terrain_steepness

    import re

    sheets, whole, _ = mosaic
    out, plain = tmp_path / "t.laz", tmp_path / "plain.laz"
    assert main(["ground", str(sheets), str(out), "--method", "smrf", "--smrf-slope-steepness", "0.5", "--tile", "64",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    first = re.search(r"measured on (\S+) for every tile", summary["why"]).group(1)
    expected = float(f"{0.5 * terrain_steepness(curbside.read(first).xyz):.4g}")
    assert summary["params"]["slope"] == expected and summary["params"]["slope_steepness"] == 0.0
    assert f"slope {expected:.4g} = 0.5 x the measured terrain steepness" in summary["why"]
    assert main(["ground", str(whole), str(plain), "--method", "smrf", "--smrf-slope", f"{expected:g}", "-q"]) == 0
    assert np.array_equal(by_key(curbside.read(out)), by_key(curbside.read(plain)))
