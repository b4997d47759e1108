"""Determinism: the same input and seed give byte-identical outputs across runs and across worker
counts (convert, ground, roads on a folder with poses, objects, simulate)."""
from __future__ import annotations

from .conftest import product_digest, run_cli


def _drop_volatile(files: dict[str, str]) -> dict[str, str]:
    return {k: v for k, v in files.items() if not k.startswith(".")}


def test_roads_ride_same_across_runs_and_workers(capsys, ride, ride_out, tmp_path):
    """A second run, with two workers (a process pool over the 5 frames), gives the folder of the
    session's one-worker run byte for byte."""
    code, _, err = run_cli(capsys, "roads", ride / "velodyne", tmp_path / "two", "--poses", ride / "poses.csv",
                           "--workers", "2")
    assert code == 0, err
    reference = _drop_volatile(product_digest(ride_out))
    assert _drop_volatile(product_digest(tmp_path / "two")) == reference and len(reference) >= 10


def test_convert_ground_objects_simulate_same_across_runs(capsys, inputs, tmp_path):
    runs = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        for argv in (["convert", inputs / "tile.laz", out / "c.copc.laz"],
                     ["ground", inputs / "tile.laz", out / "g.laz", "--dtm", out / "g.asc"],
                     ["ground", inputs / "tile.laz", out / "p.laz", "--method", "plane", "--plane-seed", "7"],
                     ["objects", inputs / "tile.laz", out / "objects"],
                     ["simulate", "ride", "--frames", "2", "--seed", "4", "--out", out / "sim"]):
            code, _, err = run_cli(capsys, *argv)
            assert code == 0, err
        runs.append(_drop_volatile(product_digest(out)))
    assert runs[0] == runs[1]
    assert len(runs[0]) >= 8
