"""Tile sizes and worker counts out of range are refused in one line whose fix fits the mistake:
a too large tile is told the upper bound (not 'or more'), a fractional worker count is not cut down."""
from __future__ import annotations

import math

import pytest

from curbside.cli.main import main
from curbside.errors import ParameterError
from curbside.pipeline.spec import parse_pipeline
from curbside.pipeline.tiles import check_tile_size

PIPELINE = ["a.laz", {"type": "ground.smrf"}, "b.laz"]


@pytest.mark.parametrize("value, fix", [
    (1e6, "give --tile 100000 or less"),       # was 'give --tile 64 or more'
    (math.inf, "give --tile 100000 or less"),
    (0.5, "give --tile 64 or more"),
    (math.nan, "give --tile 64 to 100000"),
    ("big", "give --tile 64 to 100000"),
])
def test_the_tile_size_fix_names_the_side_of_the_range_missed(value, fix):
    with pytest.raises(ParameterError) as err:
        check_tile_size(value, 64.0, "--tile", "ground.smrf")
    message = str(err.value)
    assert "a tile is 64 to 100000 m" in message and message.endswith(fix)


def test_ground_with_a_huge_tile_says_the_upper_bound(sheets, tmp_path, capsys):
    folder, _ = sheets
    assert main(["ground", str(folder), str(tmp_path / "g.laz"), "--method", "smrf", "--tile", "1e6"]) == 2
    err = capsys.readouterr().err
    assert "--tile 1e+06: a tile is 64 to 100000 m" in err and err.strip().endswith("give --tile 100000 or less")
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "g.laz").exists()


def test_a_pipeline_file_with_a_huge_tile_size_says_the_upper_bound():
    with pytest.raises(ParameterError, match=r"p\.json: tile_size 1e\+06: .*give tile_size 100000 or less$"):
        parse_pipeline({"pipeline": PIPELINE, "tile_size": 1e6}, source="p.json")


@pytest.mark.parametrize("workers, message", [
    (2.7, r"p\.json: workers = 2\.7 is not a whole number: give workers as an integer \(e\.g\. 2\)$"),  # was run with 2
    ("2.5", r"workers = '2\.5' is not a whole number"),
    (True, r"workers = True is not a number"),                            # was 1
    (float("inf"), r"workers = inf is not a whole number"),
])
def test_a_fractional_worker_count_is_refused(workers, message):
    with pytest.raises(ParameterError, match=message) as err:
        parse_pipeline({"pipeline": PIPELINE, "workers": workers}, source="p.json")
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("workers", [2, 2.0, "2"])
def test_a_whole_worker_count_is_taken(workers):
    assert parse_pipeline({"pipeline": PIPELINE, "workers": workers}, source="p.json").workers == 2


def test_the_cli_refuses_a_fractional_worker_count_in_one_line(tmp_path, capsys):
    spec = tmp_path / "p.json"
    spec.write_text('{"pipeline": ["a.laz", {"type": "ground.smrf"}, "b.laz"], "workers": 2.7}')
    assert main(["pipeline", "show", str(spec)]) == 2
    err = capsys.readouterr().err
    assert "workers = 2.7 is not a whole number" in err and len(err.strip().splitlines()) == 1
