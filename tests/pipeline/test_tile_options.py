"""The tile engine's options at their edges: an absurd tile or buffer (too small, too large, NaN,
infinite, negative) is refused in one line naming the option and its range, by ``ground``, ``objects``
and ``pipeline run`` alike; options that only size a tiled run's buffer (--max-hole,
--max-object-size) say so on a file read whole."""
from __future__ import annotations

import json

import numpy as np
import pytest

import curbside
from curbside.cli.main import main
from curbside.errors import ParameterError
from curbside.pipeline.spec import parse_pipeline

from .conftest import terrain

GROUND_TILE = "a tile is 64 to 100000 m (ground.smrf lays its grid in 64 m blocks"
BUFFER = "a buffer is 0 to 100000 m"


def _one_line_refusal(capsys, message: str) -> None:
    err = capsys.readouterr().err
    assert message in err, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("option, value, message", [
    ("--tile", "0.001", f"--tile 0.001: {GROUND_TILE}"),   # was run as 64 m tiles without a word
    ("--tile", "1e300", f"--tile 1e+300: {GROUND_TILE}"),  # was run as one tile
    ("--buffer", "nan", f"--buffer nan: {BUFFER}"),        # was a ValueError traceback
    ("--buffer", "inf", f"--buffer inf: {BUFFER}"),        # was an OverflowError traceback
    ("--buffer", "-5", f"--buffer -5: {BUFFER}"),
])
def test_ground_refuses_an_absurd_tile_or_buffer(sheets, tmp_path, option, value, message, capsys):
    folder, _ = sheets
    out = tmp_path / "g.laz"
    assert main(["ground", str(folder), str(out), "--method", "smrf", option, value]) == 2
    _one_line_refusal(capsys, message)
    assert not out.exists() and not (tmp_path / "g.laz.tiles").exists()


@pytest.mark.parametrize("option, value, message", [
    ("--tile", "0.001", "--tile 0.001: a tile is 1 to 100000 m"),  # was 'gives 191995 x 127999 tiles'
    ("--buffer", "nan", f"--buffer nan: {BUFFER}"),                 # was 'the nan m buffer alone holds more points'
])
def test_objects_refuses_an_absurd_tile_or_buffer(sheets, tmp_path, option, value, message, capsys):
    folder, _ = sheets
    assert main(["objects", str(folder), str(tmp_path / "o"), "--data-kind", "ground_scan", option, value]) == 2
    _one_line_refusal(capsys, message)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("run, message", [
    ({"tile_size": 0.001}, f"p.json: tile_size 0.001: {GROUND_TILE}"),  # was planned as 64 m tiles
    ({"tile_size": float("inf")}, f"p.json: tile_size inf: {GROUND_TILE}"),
    ({"buffer": float("nan")}, f"p.json: buffer nan: {BUFFER}"),
    ({"buffer": -1}, f"p.json: buffer -1: {BUFFER}"),
])
def test_a_pipeline_file_with_an_absurd_tile_or_buffer_is_refused(run, message):
    with pytest.raises(ParameterError) as err:
        parse_pipeline({"pipeline": ["a.laz", {"type": "ground.smrf"}, "b.laz"], **run}, source="p.json")
    assert message in str(err.value)


@pytest.mark.parametrize("option, value, message", [
    ("--tile-size", "0.001", f"--tile-size 0.001: {GROUND_TILE}"),  # the command line overrides the file's
    ("--buffer", "inf", f"--buffer inf: {BUFFER}"),
])
def test_pipeline_run_refuses_an_absurd_tile_or_buffer_given_on_the_command_line(sheets, tmp_path, option, value,
                                                                                message, capsys):
    folder, _ = sheets
    spec = tmp_path / "p.json"
    spec.write_text(json.dumps([str(folder), {"type": "ground.smrf"}, str(tmp_path / "out.laz")]))
    assert main(["pipeline", "run", str(spec), "--dry-run", option, value]) == 2
    _one_line_refusal(capsys, message)


@pytest.fixture(scope="module")
def small_file(tmp_path_factory):
    root = tmp_path_factory.mktemp("small")
    return curbside.write(terrain(size=(48.0, 32.0)), root / "small.laz")


def test_max_hole_on_a_file_read_whole_warns_that_it_has_no_effect(small_file, tmp_path, capsys, caplog):
    """SMRF untiled fills every hole from its whole rim: the reference a tiled run equals where --max-hole
    covers the widest hole.  --max-hole is not applied (a bounded fill could not be the tiles' cut), it is said."""
    plain, given = tmp_path / "plain.laz", tmp_path / "given.laz"
    assert main(["ground", str(small_file), str(plain), "--method", "smrf", "-q"]) == 0
    with caplog.at_level("WARNING"):
        assert main(["ground", str(small_file), str(given), "--method", "smrf", "--max-hole", "5", "-q"]) == 0
    assert any("--max-hole 5 only sizes a tiled SMRF run's buffer" in r.getMessage() for r in caplog.records)
    assert np.array_equal(curbside.read(plain)["classification"], curbside.read(given)["classification"])
    assert not (tmp_path / "given.laz.tiles").exists()  # still read whole


@pytest.mark.parametrize("extra, message", [
    (["--method", "csf", "--max-hole", "5"], "--max-hole applies to a tiled --method smrf, not csf"),  # was exit 0
    (["--method", "smrf", "--max-hole", "nan"], "--max-hole nan: must be a finite number"),  # named the field
])
def test_max_hole_untiled_is_checked_before_the_file_is_read(small_file, tmp_path, extra, message, capsys):
    out = tmp_path / "o.laz"
    assert main(["ground", str(small_file), str(out), *extra]) == 2
    _one_line_refusal(capsys, message)
    assert not out.exists()


def test_max_object_size_on_a_scene_read_whole_is_checked(small_file, tmp_path, capsys):
    """Out of range it is an error as on a tiled run (it was ignored); in range, a warning (see the next test)."""
    assert main(["objects", str(small_file), str(tmp_path / "o"), "--data-kind", "ground_scan",
                 "--max-object-size", "-5"]) == 2
    _one_line_refusal(capsys, "--max-object-size -5.0 is out of range")
    assert not (tmp_path / "o").exists()


def test_max_object_size_on_a_scene_read_whole_warns(small_file, tmp_path, caplog):
    with caplog.at_level("WARNING"):
        assert main(["objects", str(small_file), str(tmp_path / "o"), "--data-kind", "ground_scan",
                     "--max-object-size", "5", "-q"]) == 0
    assert any("--max-object-size 5 only sizes a tiled run's buffer" in r.getMessage() for r in caplog.records)
