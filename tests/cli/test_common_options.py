"""Options every command takes before or after its name, one --json object for every command,
--config files, --report, and info on several files, glob patterns and standard input."""
import json
import logging
import subprocess
import sys

import numpy as np
import pytest

import curbside
from curbside import Cloud
from curbside.cli import main as cli_main
from curbside.cli.args import emit_summary, merge_common
from curbside.cli.main import main


@pytest.fixture
def two_laz(tmp_path):
    rng = np.random.default_rng(3)
    paths = []
    for k, n in enumerate((300, 500)):
        c = Cloud(rng.uniform(0, 10, (n, 3)) + [121000, 487000, 0], classification=np.full(n, 2 + 4 * k))
        paths.append(curbside.write(c, tmp_path / f"tile_{k}.laz"))
    return paths


def parse(*argv):
    args = cli_main.build_parser().parse_args(list(argv))
    merge_common(args)
    return args


def parse_with_config(*argv):
    """Parse as main() does: once, then again with the --config file's values as defaults."""
    parser = cli_main.build_parser()
    args = parser.parse_args(list(argv))
    merge_common(args)
    return cli_main._with_config(parser, args, list(argv))


def test_common_options_before_or_after_the_command():
    assert parse("info", "-v", "f.laz").verbose == 1
    assert parse("info", "f.laz", "-vv").verbose == 2
    assert parse("-v", "info", "f.laz", "-v").verbose == 2  # both places add up
    assert parse("-vv", "info", "f.laz").verbose == 2  # not clobbered by the command's default
    args = parse("info", "f.laz", "--quiet", "--json")
    assert args.quiet and args.json and not args.report
    assert parse("--json", "info", "f.laz").json  # before the command too
    nested = parse("evaluate", "ground", "pred.laz", "truth.laz", "-q", "-v")
    assert nested.quiet and nested.verbose == 1 and nested._cli_command == "evaluate ground"


def test_quiet_silences_progress_lines_and_verbose_shows_them(monkeypatch):
    progress_log = logging.getLogger("curbside.progress")
    monkeypatch.setattr(progress_log, "level", progress_log.level)  # put back after the test
    cli_main._configure_logging(parse("info", "f.laz"))
    assert progress_log.getEffectiveLevel() == logging.INFO
    cli_main._configure_logging(parse("info", "f.laz", "-q"))
    assert progress_log.getEffectiveLevel() == logging.ERROR


def test_info_several_files_and_a_glob_pattern(two_laz, tmp_path, capsys):
    assert main(["info", str(two_laz[0]), str(two_laz[1])]) == 0
    text = capsys.readouterr().out
    assert text.count("(las)") == 2 and "300" in text and "500" in text
    assert main(["info", str(tmp_path / "tile_*.laz"), "--json"]) == 0  # a pattern the shell left alone
    result = json.loads(capsys.readouterr().out)
    assert [f["points"] for f in result["files"]] == [300, 500]
    assert result["files"][1]["classes"] == {"6": {"name": "building", "count": 500}}


def test_info_pattern_matching_nothing_and_one_bad_file_among_several(two_laz, tmp_path, capsys):
    assert main(["info", str(tmp_path / "none_*.laz")]) == 2
    assert "no file matches this pattern" in capsys.readouterr().err
    (tmp_path / "broken.laz").write_bytes(b"not a las file")
    assert main(["info", str(two_laz[0]), str(tmp_path / "broken.laz"), "--json"]) == 2
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    assert result["exit_code"] == 2 and [f["points"] for f in result["files"]] == [300]
    assert result["errors"][0]["file"].endswith("broken.laz") and "broken.laz" in captured.err


def test_info_reads_standard_input_with_format(two_laz):
    p = subprocess.run([sys.executable, "-m", "curbside.cli.main", "info", "-", "--format", "laz", "--json"],
                       input=two_laz[1].read_bytes(), capture_output=True)
    assert p.returncode == 0, p.stderr
    result = json.loads(p.stdout)
    assert result["file"] == "-" and result["points"] == 500 and result["format"] == "las"


@pytest.mark.parametrize("extra, data, message", [
    ([], b"x", "needs its format: add --format"),
    (["--format", "laz"], b"", "standard input is empty"),
    (["--format", "bogus"], b"x", "format 'bogus' is not one curbside reads"),
])
def test_info_standard_input_errors(monkeypatch, capsys, extra, data, message):
    import io
    import types

    monkeypatch.setattr(sys, "stdin", types.SimpleNamespace(buffer=io.BytesIO(data)))
    assert main(["info", "-", *extra]) == 2
    assert message in capsys.readouterr().err


def test_info_names_classes_as_asprs_and_the_producer(tmp_path, capsys):
    import laspy

    las = laspy.LasData(laspy.LasHeader(point_format=6, version="1.4"))
    las.x, las.y, las.z = np.arange(4.0), np.arange(4.0), np.zeros(4)
    las.classification = np.array([4, 5, 14, 65])
    las.write(tmp_path / "producer.las")  # not written by curbside, no classification lookup
    assert main(["info", str(tmp_path / "producer.las"), "--json"]) == 0
    names = {code: entry["name"] for code, entry in json.loads(capsys.readouterr().out)["classes"].items()}
    assert names == {"4": "medium vegetation", "5": "high vegetation", "14": "wire conductor (phase)",
                     "65": "user class 65"}


def test_json_for_a_command_that_passes_no_summary(two_laz, tmp_path, capsys):
    out = tmp_path / "copy.laz"
    assert main(["convert", str(two_laz[0]), str(out), "--json"]) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)  # stdout holds the JSON object alone
    assert result["command"] == "convert" and result["exit_code"] == 0 and result["outputs"] == [str(out)]
    assert main(["convert", str(two_laz[0]), str(two_laz[0]), "--json"]) == 2
    result = json.loads(capsys.readouterr().out)
    assert result["exit_code"] == 2 and "never overwrites its input" in result["error"] and result["outputs"] == []


def test_emit_summary_prints_text_or_keeps_data():
    args = parse("info", "f.laz")
    emit_summary(args, {"points": 3}, "3 points")
    assert not hasattr(args, "_summary")
    args = parse("info", "f.laz", "--json")
    emit_summary(args, {"points": 3}, "3 points")
    emit_summary(args, {"area": 2.0})
    assert args._summary == {"points": 3, "area": 2.0}


def test_config_file_gives_defaults_the_command_line_overrides(tmp_path):
    yaml_file = tmp_path / "ground.yaml"
    yaml_file.write_text("method: smrf\nsmrf:\n  cell: 2.5\ncsf_cloth_resolution: 0.25\n")
    argv = ["ground", "in.laz", "out.laz", "--config", str(yaml_file)]
    args = parse_with_config(*argv)
    assert args.method == "smrf" and args.smrf_cell == 2.5 and args.csf_cloth_resolution == 0.25
    assert parse_with_config(*argv, "--method", "csf", "--smrf-cell", "4").method == "csf"
    assert parse_with_config(*argv, "--smrf-cell", "4").smrf_cell == 4.0
    json_file = tmp_path / "ground.json"
    json_file.write_text(json.dumps({"--smrf-cell": "3"}))
    assert parse_with_config("ground", "in.laz", "out.laz", "--config", str(json_file)).smrf_cell == 3.0


@pytest.mark.parametrize("text, message", [
    ("smrf_cel: 2\n", "'smrf_cel' is not an option of curbside ground; did you mean smrf_cell?"),
    ("method: bogus\n", "method = 'bogus': choose from "),
    ("smrf_cell: [1\n", "not valid YAML"),
    ("- 1\n", "must hold a mapping"),
])
def test_bad_config_files_are_one_line_errors(tmp_path, capsys, text, message):
    config = tmp_path / "bad.yaml"
    config.write_text(text)
    assert main(["ground", str(tmp_path / "in.laz"), str(tmp_path / "out.laz"), "--config", str(config)]) == 2
    assert message in capsys.readouterr().err


def test_report_builds_from_the_output_or_says_why_not(two_laz, tmp_path, capsys, monkeypatch):
    import curbside.report as report

    built = []
    monkeypatch.setattr(report, "build_report", lambda path: built.append(path) or tmp_path / "report.html",
                        raising=False)
    out = tmp_path / "copy.laz"
    assert main(["convert", str(two_laz[0]), str(out), "--report", "--json"]) == 0
    assert built == [str(out)] and json.loads(capsys.readouterr().out)["report_html"] == str(tmp_path / "report.html")
    monkeypatch.delattr(report, "build_report")
    assert main(["convert", str(two_laz[0]), str(tmp_path / "again.laz"), "--report"]) == 2
    assert "no report builder yet" in capsys.readouterr().err and (tmp_path / "again.laz").exists()


def test_json_carries_an_adopted_command_s_figures(tmp_path, capsys):
    rng = np.random.default_rng(5)
    xyz = np.column_stack([rng.uniform(0, 20, 2000), rng.uniform(0, 10, 2000), np.zeros(2000)]) + [121000, 487000, 1]
    tile = curbside.write(Cloud(xyz, classification=np.full(2000, 2), crs="EPSG:28992"), tmp_path / "flat.laz")
    out = tmp_path / "dtm.tif"
    assert main(["dtm", str(tile), str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["outputs"] == [str(out)] and result["ground_points"] == result["points"] == 2000
    assert result["width"] >= 20 / result["resolution_m"] and "lines" not in result


def test_every_command_lists_the_common_options_in_its_help():
    import argparse

    def commands(parser, path=()):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, child in action.choices.items():
                    yield " ".join(path + (name,)), child
                    yield from commands(child, path + (name,))

    found = dict(commands(cli_main.build_parser()))
    assert {"info", "ground", "evaluate objects", "evaluate tracking"} <= set(found)
    for name, parser in found.items():
        text = parser.format_help()
        assert "common options (before or after the command)" in text and "--json" in text, name
        assert parser.get_default("_cli_command") == name


def test_roads_train_is_reached_under_roads(tmp_path, capsys):
    missing = tmp_path / "none.bin"
    assert main(["-q", "roads", "train", str(missing), "--out", str(tmp_path / "m.joblib"), "--json"]) == 2
    result = json.loads(capsys.readouterr().out)
    assert result["command"] == "roads train" and "none.bin" in result["error"]
    assert parse("roads", "in.laz", "out.laz")._cli_command == "roads"  # roads IN OUT as before
