"""``curbside ground`` on the tile engine: several files, folders, globs, COPC; merged or per tile.

One small file keeps the untiled path (its output equals the library's, header and points); every
tiled run is compared point for point (by ``gps_time``, a unique number per point) with the
untiled run of the same points."""
from __future__ import annotations

import contextlib
import io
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
    """samp51 (17,845 points, 8 tiles of 128 m): with the hole term in SMRF's buffer every point agrees
    (without it, at 64 m tiles, 2 points differed: the fill under a building block reaches across all of it)."""
    from ..conftest import shared_file

    src = shared_file("isprs/samp51-utm.laz")
    untiled, tiled = tmp_path / "untiled.laz", tmp_path / "tiled.laz"
    assert main(["ground", str(src), str(untiled), "--method", "smrf", "-q"]) == 0
    assert main(["ground", str(src), str(tiled), "--method", "smrf", "--tile", "128", "-q"]) == 0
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


@pytest.fixture(scope="module")
def embankment(tmp_path_factory):
    """(a 320 m x 128 m file at 0.5 points/m2 with a 3 m embankment across x = 256 m, the border of 256 m tiles and
    of the segment test's 256 m blocks; its untiled --preset airborne labels by key and summary)."""
    root = tmp_path_factory.mktemp("embankment")
    cloud = terrain(n_per_m2=0.5, size=(320.0, 128.0), seed=5)
    x, y = cloud.xyz[:, 0] - cloud.xyz[:, 0].min(), cloud.xyz[:, 1] - cloud.xyz[:, 1].min()
    cloud.xyz[:, 2] += np.clip(3.0 - 0.5 * np.abs(0.8 * (x - 256.0) - 0.6 * (y - 64.0)), 0.0, None)
    src = curbside.write(cloud, root / "embankment.laz")
    untiled, text = root / "untiled.laz", io.StringIO()
    with contextlib.redirect_stdout(text):
        assert main(["ground", str(src), str(untiled), "--preset", "airborne", "--json"]) == 0
    return src, by_key(curbside.read(untiled)), root, json.loads(text.getvalue())


def test_a_tiled_airborne_run_gives_the_untiled_labels_segment_test_and_all(embankment, tmp_path, capsys):
    """The airborne default tiled: the slope and the point spacing measured once (the first file, here the
    whole), the segment test's segments kept in 256 m blocks (whole blocks per tile) and its ground searched
    within 16 m (in the buffer): every point as untiled, for --preset airborne, --method auto and a pipeline
    given the printed settings; the embankment across the tile border is taken back on both sides."""
    from curbside.ground import AIRBORNE_PARAMS, classify_ground

    src, untiled, root, whole = embankment
    run = classify_ground(curbside.read(src), "smrf", AIRBORNE_PARAMS["smrf"])
    assert run.info["terrain_points"] > 300 and run.params.terrain_slope == 0.4  # the test runs and takes points
    assert main(["ground", str(src), str(tmp_path / "t.laz"), "--preset", "airborne", "--tile", "256", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["tiles"] == 2 and summary["buffer_m"] == 256  # 2 x 18 + 3 + 128 + 16 + 1, in 256 m blocks
    assert summary["params"] == whole["params"] and summary["params"]["terrain_spacing"] > 0
    assert "for every tile" in summary["why"]
    assert np.array_equal(by_key(curbside.read(tmp_path / "t.laz")), untiled)
    assert main(["ground", str(src), str(tmp_path / "a.laz"), "--data-kind", "airborne_tile", "--tile", "256", "-q"]) == 0
    assert np.array_equal(by_key(curbside.read(tmp_path / "a.laz")), untiled)
    spec = tmp_path / "p.json"
    spec.write_text(json.dumps({"pipeline": [str(src), {"type": "ground.smrf", **whole["params"]}, str(tmp_path / "p.laz")],
                                "tile_size": 256}))
    assert main(["pipeline", "run", str(spec), "-q"]) == 0
    assert np.array_equal(by_key(curbside.read(tmp_path / "p.laz")), untiled)


def test_a_mosaic_tiled_with_the_segment_test_repeats_as_the_untiled_run_of_its_printed_settings(embankment, tmp_path,
                                                                                                capsys):
    """Three sheets, 128 m blocks and tiles: the tiles run the slope and spacing measured on the first sheet, and
    the whole cloud run untiled with the parameters line printed gives every point the same class."""
    src, _, root, _ = embankment
    sheets = root / "sheets"
    if not sheets.exists():
        write_sheets(curbside.read(src), sheets, sheet=128.0, origin=tuple(curbside.read(src).xyz[:, :2].min(axis=0)))
    capsys.readouterr()
    out = tmp_path / "t.laz"
    assert main(["ground", str(sheets), str(out), "--preset", "airborne", "--smrf-terrain-block", "128", "--tile",
                 "128"]) == 0
    line = [t for t in capsys.readouterr().out.splitlines() if t.startswith("parameters: ")][0]
    assert "--smrf-terrain-block 128" in line and "--smrf-terrain-spacing 0 " not in line
    plain = tmp_path / "plain.laz"
    assert main(["ground", str(src), str(plain), *line.split()[1:], "-q"]) == 0
    assert np.array_equal(by_key(curbside.read(out)), by_key(curbside.read(plain)))


@pytest.mark.parametrize("extra, message", [
    (["--smrf-terrain-block", "0"], "give terrain_block (--smrf-terrain-block) > 0, or terrain_slope 0"),
    (["--smrf-terrain-search", "0"], "give terrain_search (--smrf-terrain-search) > 0"),
    (["--smrf-terrain-block", "100"], "terrain_block 100 m is not a whole number of 64 cells (64 m)"),
    (["--smrf-slope", "0.5"], "--smrf-slope 0.5 is not below the terrain-segment slope 0.4 of preset 'airborne'"),
    (["--smrf-terrain-block", "1e12"], "terrain_block 1e+12 m is larger than the largest tile (100000 m)"),
])
def test_a_tiled_run_refuses_an_unbounded_segment_test_in_one_line(embankment, tmp_path, extra, message, capsys):
    src = embankment[0]
    out = tmp_path / "o.laz"
    assert main(["ground", str(src), str(out), "--preset", "airborne", "--tile", "256", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and err.count("\n") == 0 and not out.exists()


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


def test_the_slope_from_the_measured_steepness_is_measured_once_for_every_tile(mosaic, tmp_path, capsys):
    """--smrf-slope-steepness on a tiled run: one slope for every tile, from the median slope over the DTM cells of
    every sheet (6 sheets of 64 m: all of them, each whole), which the summary states; the tiles then equal the
    untiled run of that slope."""
    from curbside.ground.smrf import steepness_cells

    sheets, whole, _ = mosaic
    out, plain = tmp_path / "t.laz", tmp_path / "plain.laz"
    assert main(["ground", str(sheets), str(out), "--method", "smrf", "--smrf-slope-steepness", "0.5", "--tile", "64",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    cells = np.concatenate([steepness_cells(curbside.read(p).xyz) for p in sorted(sheets.glob("*.laz"))])
    expected = float(f"{0.5 * np.median(cells):.4g}")
    assert summary["params"]["slope"] == expected and summary["params"]["slope_steepness"] == 0.0
    assert f"slope {expected:.4g} = 0.5 x the measured terrain steepness" in summary["why"]
    assert "measured on 6 of the 6 files spread over the mosaic" in summary["why"]
    assert main(["ground", str(whole), str(plain), "--method", "smrf", "--smrf-slope", f"{expected:g}", "-q"]) == 0
    assert np.array_equal(by_key(curbside.read(out)), by_key(curbside.read(plain)))


def test_a_mosaic_of_flat_and_steep_files_is_measured_on_both(tmp_path, capsys):
    """Two files of different relief (a flat one, then one climbing 0.3 m a metre): the airborne default tiled measures
    the slope and the point spacing on both, pooled (the median over both files' DTM cells and points), not on the
    first file alone, and says on which files."""
    from curbside.ground.segments import nearest_distances
    from curbside.ground.smrf import rounded_spacing, steepness_cells

    flat = terrain(n_per_m2=0.5, size=(128.0, 128.0), seed=1)
    steep = terrain(n_per_m2=1.0, size=(128.0, 128.0), seed=2, origin=(120_128.0, 485_000.0))
    steep.xyz[:, 2] += 0.3 * (steep.xyz[:, 0] - 120_128.0)
    folder = tmp_path / "mosaic"
    folder.mkdir()
    paths = [curbside.write(flat, folder / "a_flat.laz"), curbside.write(steep, folder / "b_steep.laz")]
    assert main(["ground", str(folder), str(tmp_path / "t.laz"), "--preset", "airborne", "--tile", "256",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    clouds = [curbside.read(p).xyz for p in paths]
    cells = [steepness_cells(xyz) for xyz in clouds]
    pooled = float(f"{0.3536 * np.median(np.concatenate(cells)):.4g}")
    first_only = float(f"{0.3536 * np.median(cells[0]):.4g}")
    assert summary["params"]["slope"] == pooled and pooled > 1.5 * first_only  # 0.0453 against 0.0231
    assert summary["params"]["terrain_spacing"] == rounded_spacing(np.concatenate([nearest_distances(x) for x in clouds]))
    assert "measured on 2 of the 2 files spread over the mosaic (a_flat.laz, b_steep.laz;" in summary["why"]


def test_an_absurd_segment_link_is_refused_in_one_line(embankment, tmp_path, capsys):
    """--smrf-terrain-link 1e9 would link every candidate with every other: one line naming the range, exit 2."""
    out = tmp_path / "o.laz"
    assert main(["ground", str(embankment[0]), str(out), "--preset", "airborne", "--smrf-terrain-link", "1e9"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--smrf-terrain-link 1000000000.0 is out of range: must be > 0 and <= 64" in err and not out.exists()


def test_the_segment_links_are_counted_before_they_are_held():
    """A link radius whose pairs would pass the memory limit is refused before query_pairs holds them."""
    from curbside.errors import RunBudgetError
    from curbside.ground.segments import _segments
    from curbside.params import set_memory_limit

    xy = np.random.default_rng(0).uniform(0, 100, (3000, 2))
    assert _segments(xy, 2.0).max() > 0  # a sensible radius runs
    set_memory_limit(2 ** 20)
    try:
        with pytest.raises(RunBudgetError, match="the terrain-segment test: linking 3,000 points within 500 m"):
            _segments(xy, 500.0)
    finally:
        set_memory_limit(None)  # the limit is the process's: later tests in this worker get the default again


def _corner_sheet(seed: int, origin, points: int):
    """A 600 m sheet whose points lie in one 48 m corner (a sheet flown at its edge only), plus one point at the
    far corner that stretches its footprint: its central 256 m window is empty."""
    from curbside.cloud import Cloud

    patch = terrain(n_per_m2=points / 48.0 ** 2, size=(48.0, 48.0), seed=seed, origin=origin)
    far = np.array([[origin[0] + 600.0, origin[1] + 600.0, 0.0]])
    n = len(patch.xyz) + 1
    return Cloud(np.vstack([patch.xyz, far]), {"classification": np.zeros(n, np.uint8),
                                               "gps_time": np.arange(n, dtype=np.float64)}, crs=patch.crs), patch.xyz


def test_sheets_covered_at_their_edge_only_are_measured_on_their_points_not_on_the_empty_centre(tmp_path, capsys):
    """Review MEDIUM (c2acc65): two sheets whose central windows hold no point measured steepness 0 and a 1 m
    spacing and labelled everything ground; the window is laid again on the points, and a mosaic with nothing to
    measure is one line, exit 2."""
    from curbside.ground.segments import nearest_distances
    from curbside.ground.smrf import rounded_spacing

    folder = tmp_path / "edge"
    folder.mkdir()
    patches = []
    for k, origin in enumerate([(120_000.0, 485_000.0), (120_700.0, 485_000.0)]):
        sheet, patch = _corner_sheet(k, origin, 6000)
        curbside.write(sheet, folder / f"s{k}.laz")
        patches.append(patch)
    assert main(["ground", str(folder), str(tmp_path / "t.laz"), "--method", "smrf", "--preset", "airborne", "--tile", "512",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["params"]["terrain_spacing"] == rounded_spacing(np.concatenate([nearest_distances(p) for p in patches]))
    assert summary["params"]["terrain_spacing"] < 1.0 and summary["params"]["slope"] > 0.005

    sparse = tmp_path / "sparse"
    sparse.mkdir()
    for k in range(2):
        sheet, _ = _corner_sheet(k, (120_000.0 + 700 * k, 485_000.0), 1)
        curbside.write(sheet, sparse / f"s{k}.laz")
    out = tmp_path / "s.laz"
    assert main(["ground", str(sparse), str(out), "--method", "smrf", "--preset", "airborne", "--tile", "512"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "too few to measure: give --smrf-slope and --smrf-terrain-spacing" in err
    assert not out.exists()
