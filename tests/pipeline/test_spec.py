"""Pipeline files: readers/writers from file names, stage options from the dataclasses, validated first."""
from __future__ import annotations

import argparse
import json

import pytest

import curbside
from curbside.errors import ParameterError
from curbside.pipeline.merge import merge_features
from curbside.pipeline.spec import load_pipeline, parse_pipeline


def _cli(argv):
    from curbside.cli import pipeline

    parser = argparse.ArgumentParser()
    pipeline.add_parser(parser.add_subparsers())
    args = parser.parse_args(argv)
    return args.run(args)


def test_a_pdal_style_list_names_inputs_stages_and_output(tmp_path):
    spec = parse_pipeline(["in/*.laz", {"type": "filters.smrf", "slope": 0.2}, {"type": "ground.csf"}, "out.laz"], base=tmp_path)
    assert spec.inputs == (str(tmp_path / "in/*.laz"),) and spec.output == str(tmp_path / "out.laz")
    assert [s.name for s in spec.stages.stages] == ["ground.smrf", "ground.csf"]
    assert spec.stages.stages[0].params.slope == 0.2
    assert spec.stages.required_buffer() == pytest.approx(2 * 18 + 3 + 128 + 20)  # reaches add up along a chain (SMRF: + max_hole)


@pytest.mark.parametrize("doc, message", [
    (["a.laz", {"type": "filters.outlier"}, "b.laz"], r"item 2: unknown stage 'filters.outlier'; tiled stages are ground.csf, ground.smrf"),
    (["a.laz", {"type": "ground.smrf", "slop": 0.1}, "b.laz"], r"item 2: stage ground.smrf has no option 'slop'; its options are cell, "),
    (["a.laz", {"type": "ground.smrf", "slope": -1}, "b.laz"], r"item 2: SMRFParams.slope = -1 is out of range"),
    (["a.laz", {"type": "ground.smrf", "slope": 0.05, "terrain_slope": 0.3}, "b.laz"],
     r"item 2: stage ground.smrf: option 'terrain_slope' cannot run tile by tile"),
    (["a.laz", {"type": "ground.smrf", "slope_steepness": 0.35}, "b.laz"],
     r"item 2: stage ground.smrf: option 'slope_steepness' cannot run tile by tile"),
    (["a.laz", {"type": "ground.smrf"}], r"needs exactly one output after its last stage; got 0"),
    ([{"type": "ground.smrf"}, "b.laz"], r"names no input file before its first stage"),
    (["a.laz", "b.laz"], r"the pipeline has no stage"),
    ({"pipeline": ["a.laz", {"type": "ground.smrf"}, "b.laz"], "tiles": 3}, r"unknown key 'tiles'"),
    ({"pipeline": ["a.laz", {"type": "ground.smrf"}, "b.laz"], "workers": 0}, r"workers = 0 must be >= 1"),
])
def test_bad_pipelines_are_refused_before_anything_runs(doc, message):
    with pytest.raises(ParameterError, match=message):
        parse_pipeline(doc, source="p.json")


def test_show_and_dry_run_print_the_plan_and_write_nothing(sheets, tmp_path, capsys):
    folder, whole = sheets
    path = tmp_path / "p.yaml"
    path.write_text(f"pipeline:\n  - {folder}\n  - type: ground.smrf\n    cell: 0.5\n    window: 3\n    max_hole: 0\n  - out.laz\n"
                    "tile_size: 64\n")
    spec = load_pipeline(path)
    assert spec.tile_size == 64 and spec.stages.stages[0].params.window == 3
    assert _cli(["pipeline", "show", str(path)]) == 0
    shown = capsys.readouterr().out
    assert f"6 files, {len(whole):,} points (headers only), CRS Amersfoort / RD New" in shown
    assert "stage  ground.smrf (buffer 7.5 m): cell=0.5" in shown and "tiles  6 of 64 m with a 32 m buffer" in shown
    assert _cli(["pipeline", "run", str(path), "--dry-run"]) == 0
    assert "dry run: nothing read or written" in capsys.readouterr().out
    assert list(tmp_path.iterdir()) == [path]


def test_pipeline_run_writes_the_merged_file_with_provenance(sheets, tmp_path, capsys):
    folder, whole = sheets
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"pipeline": [str(folder), {"type": "ground.smrf", "cell": 0.5, "window": 3}, "g.laz"],
                                "tile_size": 64}))
    assert _cli(["pipeline", "run", str(path), "--workers", "1"]) == 0
    out = curbside.read(tmp_path / "g.laz")
    assert len(out) == len(whole) and set(out["classification"]) <= {1, 2}
    side = json.loads((tmp_path / "g.laz.provenance.json").read_text())
    assert side["stage"]["params"]["window"] == 3 and side["tiles"] == 6 and side["provenance"]["software"] == "curbside"
    assert "6 tiles (6 run, 0 already done)" in capsys.readouterr().out


def test_vector_features_on_tile_borders_are_kept_once(sheets):
    from curbside.pipeline import index_inputs, plan_tiles

    plan = plan_tiles(index_inputs(sheets[0]), 64.0, 10.0)
    x0, y0 = plan.origin
    border_line = {"geometry": {"type": "LineString", "coordinates": [[x0 + 60, y0 + 5], [x0 + 70, y0 + 5]]}, "id": 1}
    inside = {"geometry": {"type": "Point", "coordinates": [x0 + 10, y0 + 10]}, "id": 2}
    found = {"tile_0000_0000": [border_line, inside], "tile_0001_0000": [border_line]}  # both saw the line
    merged = merge_features(plan, found)
    assert sorted((f["id"], f["properties"]["tile"]) for f in merged) == [(1, "tile_0001_0000"), (2, "tile_0000_0000")]
