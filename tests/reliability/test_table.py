"""Issue 18's table, row by row: exit 2, one line naming the problem and the fix, nothing left
behind (new parent folders included) and the input intact."""
from __future__ import annotations

import csv
import shutil

import numpy as np
import pytest

from .conftest import assert_clean_error, digest, error_lines, listing, run_cli


def test_roads_folder_into_an_existing_file(capsys, ride, tmp_path):
    target = tmp_path / "outfile"
    target.write_text("mine")
    before = digest(ride)
    code, _, err = run_cli(capsys, "roads", ride / "velodyne", target)
    assert_clean_error(code, err, "outfile", "is a file", "folder")
    assert target.read_text() == "mine" and digest(ride) == before


def test_simulate_into_an_existing_file(capsys, tmp_path):
    target = tmp_path / "s"
    target.write_text("mine")
    code, _, err = run_cli(capsys, "simulate", "ride", "--frames", "2", "--out", target)
    assert_clean_error(code, err, "is a file", "folder")
    assert target.read_text() == "mine" and listing(tmp_path) == ["s"]


@pytest.mark.parametrize("options, words", [
    (["--method", "plane", "--plane-seed=-1"], ["--plane-seed", ">= 0"]),
    (["--method", "histogram", "--histogram-bin-size=1e-9"], ["--histogram-bin-size", ">= 0.001"]),
    (["--method", "plane", "--plane-iterations=1000000000"], ["--plane-iterations", "<= 100000"]),
])
def test_ground_absurd_parameters(capsys, inputs, tmp_path, options, words):
    before = digest(inputs / "tile.laz")
    code, _, err = run_cli(capsys, "ground", inputs / "tile.laz", tmp_path / "new" / "o.laz", *options)
    assert_clean_error(code, err, *words)
    assert listing(tmp_path) == [] and digest(inputs / "tile.laz") == before


def test_histogram_bin_estimate_passes_the_memory_limit(capsys, inputs, tmp_path):
    """In range, but the histogram's bins would not fit the limit: the estimate is refused before numpy allocates."""
    import curbside

    from .conftest import tile_cloud

    tall = tile_cloud()
    tall.xyz[-1, 2] += 10_000.0  # one return 10 km up: 1e7 bins of 1 mm, 80 MB of counts
    src = tmp_path / "tall.laz"
    curbside.write(tall, src)
    code, _, err = run_cli(capsys, "ground", src, tmp_path / "o.laz", "--method", "histogram",
                           "--histogram-bin-size", "0.001", "--max-memory", "10M")
    assert_clean_error(code, err, "bins", "memory limit", "--max-memory", "--histogram-bin-size")
    assert listing(tmp_path) == ["tall.laz"]


def test_plane_work_is_bounded(capsys, inputs, tmp_path):
    """The largest iteration count in range on more points than it can take in a run: refused with a time estimate."""
    from curbside.errors import RunBudgetError
    from curbside.ground.plane import PlaneParams, local_plane
    from curbside.params import MAX_WORK

    n = int(MAX_WORK / 100_000) + 1
    xyz = np.random.default_rng(0).uniform(0, 100, (n, 3))
    with pytest.raises(RunBudgetError, match="minutes|hours"):
        local_plane(xyz, PlaneParams(iterations=100_000))


@pytest.mark.parametrize("option, words", [
    ("--strip-width=1e-6", ["--strip-width", ">= 0.01"]),
    ("--segment-length=1e-6", ["--segment-length", ">= 0.1"]),
])
def test_roads_absurd_strips(capsys, ride, tmp_path, option, words):
    code, _, err = run_cli(capsys, "roads", ride / "velodyne" / "000000.bin", tmp_path / "o.laz", option)
    assert_clean_error(code, err, *words)
    assert listing(tmp_path) == []


def test_roads_strip_grid_passes_the_memory_limit(capsys, ride, tmp_path):
    code, _, err = run_cli(capsys, "roads", ride / "velodyne" / "000000.bin", tmp_path / "o.laz",
                           "--strip-width", "0.01", "--segment-length", "0.1", "--max-along", "500", "--max-lateral", "100")
    assert_clean_error(code, err, "strips", "memory limit", "--strip-width")


@pytest.mark.parametrize("name, words", [("deg4326.laz", ["degrees", "reproject"]), ("feet.laz", ["foot", "reproject"])])
def test_objects_refuses_degrees_and_feet(capsys, inputs, tmp_path, name, words):
    code, _, err = run_cli(capsys, "objects", inputs / name, tmp_path / "OUT")
    assert_clean_error(code, err, *words)
    assert listing(tmp_path) == []


@pytest.mark.parametrize("command", ["convert", "ground"])
def test_truncated_laz_leaves_no_new_folders(capsys, inputs, tmp_path, command):
    data = (inputs / "tile.laz").read_bytes()
    trunc = tmp_path / "trunc50.laz"
    trunc.write_bytes(data[: len(data) // 2])
    code, _, err = run_cli(capsys, command, trunc, tmp_path / "new" / "deeper" / "o.laz")
    assert_clean_error(code, err, "trunc50.laz", "truncated")
    assert listing(tmp_path) == ["trunc50.laz"]


@pytest.mark.parametrize("command", ["convert", "ground"])
def test_nan_rows_in_a_bin_one_line(capsys, tmp_path, command):
    rows = np.random.default_rng(0).random((1000, 4)).astype(np.float32)
    rows[5:100] = np.nan
    src = tmp_path / "rand.bin"
    rows.tofile(src)
    code, _, err = run_cli(capsys, command, src, tmp_path / "o.laz")
    assert_clean_error(code, err, "NaN")
    assert listing(tmp_path) == ["rand.bin"]


def _poses(ride):
    with open(ride / "poses.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return list(rows[0].keys()), rows


def _write_poses(path, header, rows):
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, header)
        w.writeheader()
        w.writerows(rows)


def test_poses_missing_frames_one_line(capsys, ride, tmp_path):
    header, rows = _poses(ride)
    _write_poses(tmp_path / "p.csv", header, rows[:2])
    code, _, err = run_cli(capsys, "roads", ride / "velodyne", tmp_path / "OUT", "--poses", tmp_path / "p.csv")
    assert_clean_error(code, err, "no pose for frame")
    assert listing(tmp_path) == ["p.csv"]


def test_shuffled_poses_give_the_sorted_ride(capsys, ride, ride_out, tmp_path):
    header, rows = _poses(ride)
    shuffled = list(rows)
    np.random.default_rng(1).shuffle(shuffled)
    assert shuffled != rows
    _write_poses(tmp_path / "p.csv", header, shuffled)
    code, _, err = run_cli(capsys, "roads", ride / "velodyne", tmp_path / "OUT", "--poses", tmp_path / "p.csv", "--workers", "1")
    assert code == 0, err
    assert (tmp_path / "OUT" / "frames.csv").read_bytes() == (ride_out / "frames.csv").read_bytes()


def test_times_that_run_backwards_are_refused(capsys, ride, tmp_path):
    header, rows = _poses(ride)
    rows = [dict(r) for r in rows]
    rows[2]["time"], rows[3]["time"] = rows[3]["time"], rows[2]["time"]
    _write_poses(tmp_path / "p.csv", header, rows)
    code, _, err = run_cli(capsys, "roads", ride / "velodyne", tmp_path / "OUT", "--poses", tmp_path / "p.csv")
    assert_clean_error(code, err, "time does not increase", "frame 3")
    assert listing(tmp_path) == ["p.csv"]


def test_trajectory_rows_are_sorted_by_time(tmp_path):
    from curbside.io.poses import read_poses

    lines = ["time,x,y,z,roll,pitch,yaw", "0.2,2,0,0,0,0,0", "0.0,0,0,0,0,0,0", "0.1,1,0,0,0,0,0"]
    (tmp_path / "t.csv").write_text("\n".join(lines) + "\n")
    poses = read_poses(tmp_path / "t.csv")
    assert list(poses.time) == [0.0, 0.1, 0.2] and list(poses.matrices[:, 0, 3]) == [0, 1, 2]


def test_evaluate_roads_truth_lacking_a_label(capsys, ride, ride_out, tmp_path):
    truth = tmp_path / "truth"
    shutil.copytree(ride, truth)
    (truth / "labels" / "000004.label").unlink()
    pred = tmp_path / "pred"
    shutil.copytree(ride_out, pred)
    before = digest(pred)
    code, _, err = run_cli(capsys, "evaluate", "roads", pred, truth)
    assert_clean_error(code, err, "000004", "no truth label", "--max-frames")
    assert digest(pred) == before  # no roads_eval.json written


def test_garbage_frame_leaves_out_as_it_was(capsys, ride, tmp_path):
    frames = tmp_path / "frames"
    shutil.copytree(ride / "velodyne", frames)
    (frames / "000003.bin").write_bytes(b"\x00garbage!" * 3)  # not a multiple of 16 bytes
    before = digest(frames)
    code, _, err = run_cli(capsys, "roads", frames, tmp_path / "OUT", "--workers", "1")
    assert_clean_error(code, err, "000003.bin")
    assert not (tmp_path / "OUT").exists() and digest(frames) == before


def test_garbage_frame_restores_an_earlier_run(capsys, ride, ride_out, tmp_path):
    """A failed re-run into a folder an earlier run filled leaves the earlier run's files as they were."""
    frames = tmp_path / "frames"
    shutil.copytree(ride / "velodyne", frames)
    (frames / "000004.bin").write_bytes(b"\x01" * 17)
    out = tmp_path / "OUT"
    shutil.copytree(ride_out, out)
    before = digest(out)
    code, _, err = run_cli(capsys, "roads", frames, out, "--poses", ride / "poses.csv", "--workers", "1")
    assert_clean_error(code, err, "000004.bin")
    assert digest(out) == before and listing(out) == sorted(before)


def test_workers_bounded(capsys, ride, tmp_path):
    code, _, err = run_cli(capsys, "roads", ride / "velodyne", tmp_path / "OUT", "--workers", "1000000000")
    assert code == 2 and "--workers" in err and "1 to 256" in err and len(error_lines(err)) == 1
    assert listing(tmp_path) == []


def test_pool_never_exceeds_the_cores(monkeypatch):
    """Even a library call with a huge worker count starts at most one process a core."""
    import os

    from curbside.roads import pool

    asked = []
    monkeypatch.setattr(pool, "process_pool", lambda w: asked.append(w) or (_ for _ in ()).throw(RuntimeError))
    with pytest.raises(RuntimeError):
        list(pool.in_order(lambda j: j, iter([(0, 0)]), workers=10 ** 9))
    assert asked and asked[0] <= (os.cpu_count() or 1)


def test_simulate_als_long_street_refused_before_work(capsys, tmp_path, monkeypatch):
    """An ALS survey whose estimated points pass the memory limit is refused before a pulse is cast,
    with the estimate; the folder it would have made is gone."""
    code, _, err = run_cli(capsys, "simulate", "als", "--length", "300", "--out", tmp_path / "als", "--max-memory", "10M")
    assert_clean_error(code, err, "points", "memory limit", "--length")
    assert listing(tmp_path) == []


def test_simulate_length_out_of_range(capsys, tmp_path):
    for value in ("nan", "1e9"):
        code, _, err = run_cli(capsys, "simulate", "als", "--length", value, "--out", tmp_path / "als")
        assert_clean_error(code, err, "--length", "out of range")
    assert listing(tmp_path) == []
