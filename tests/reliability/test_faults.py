"""Fault injection: SIGINT, SIGTERM and SIGKILL at seeded random points of convert, ground, roads on a
folder, objects and simulate; leftovers of a killed run; two runs into one folder. After each, no
file under a final name is partial, the inputs are unchanged and a re-run succeeds."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from .conftest import digest, error_lines, listing, run_cli

SEED = 18
STARTUP = 1.5  # s a fresh interpreter takes to import curbside before a command starts
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def spawn(argv, cwd) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "curbside.cli.main", *map(str, argv)], cwd=cwd, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _final_files(folder: Path) -> dict[str, str]:
    """Files under their final names (no leftovers, no lock)."""
    from curbside.provenance import content_digest

    if not folder.exists():
        return {}
    # what a product holds, without its provenance record (that names the command line, whose OUT differs)
    return {str(p.relative_to(folder)): content_digest(p) for p in sorted(folder.rglob("*"))
            if p.is_file() and not p.name.startswith(".")}


@pytest.fixture(scope="module")
def big_tile(tmp_path_factory) -> Path:
    """A LAS tile big enough that converting it to LAZ takes a moment (400,000 points)."""
    import curbside
    from curbside.cloud import Cloud

    rng = np.random.default_rng(0)
    xyz = rng.uniform(0, 200, (400_000, 3)) + [120000.0, 480000.0, 0.0]
    path = tmp_path_factory.mktemp("big") / "big.las"
    curbside.write(Cloud(xyz, {"intensity": rng.integers(0, 65535, len(xyz)).astype(np.uint16)}, crs="EPSG:28992"), path)
    return path


def _wait_for_temp(folder: Path, proc: subprocess.Popen, timeout: float = 60.0) -> bool:
    """Wait until the run has a temporary output in ``folder`` (it is writing)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout and proc.poll() is None:
        if folder.exists() and any(p.name.startswith(".") and ".tmp" in p.name or p.name.startswith(".copc-spill")
                                   for p in folder.iterdir()):
            return True
        time.sleep(0.005)
    return False


@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
@pytest.mark.parametrize("suffix", [".laz", ".copc.laz"])
def test_signal_during_convert_is_interrupted(big_tile, tmp_path, signum, code, suffix):
    out = tmp_path / "out"
    before = digest(big_tile)
    proc = spawn(["convert", big_tile, out / f"o{suffix}"], tmp_path)
    writing = _wait_for_temp(out, proc)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    err = err.decode()
    if not writing:
        pytest.skip("the conversion ended before it could be interrupted")
    if proc.returncode == 0:
        # the signal landed after the run returned (the last chunk was being published): a finished
        # run ignores it by design, and its output must then be whole
        import curbside

        assert len(curbside.read(out / f"o{suffix}")) == 400_000
        assert not [name for name in listing(out) if name.startswith(".")]  # no temporary file left
        pytest.skip("the conversion finished before the signal landed")
    assert proc.returncode == code, err
    assert err.strip() == "curbside convert: interrupted"
    assert listing(tmp_path) == [] or listing(out) == []  # no temp file, no spill folder, no new folder
    assert digest(big_tile) == before


def test_killed_convert_leftovers_cleaned_by_next_run(capsys, big_tile, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    proc = spawn(["convert", big_tile, out / "o.laz"], tmp_path)
    writing = _wait_for_temp(out, proc)
    proc.kill()
    proc.communicate(timeout=60)
    if not writing:
        pytest.skip("the conversion ended before it could be killed")
    assert not (out / "o.laz").exists()  # nothing under the final name
    assert any(".tmp" in name for name in listing(out))  # the killed run's leftover
    code, _, err = run_cli(capsys, "convert", big_tile, out / "o.laz")
    assert code == 0, err
    assert listing(out) == ["o.laz"]


def test_leftover_of_a_live_run_is_kept(tmp_path):
    """Only leftovers whose process is gone are removed: a run still writing keeps its temporary file."""
    from curbside.io.registry import clean_leftovers

    live = tmp_path / f".o.p{os.getpid()}_abc123.tmp.laz"
    dead = tmp_path / ".o.p999999999_abc123.tmp.laz"
    spill = tmp_path / ".copc-spill-p999999999_x1"
    for p in (live, dead):
        p.write_bytes(b"x")
    spill.mkdir()
    (spill / "cell").write_bytes(b"x")
    removed = clean_leftovers(tmp_path)
    assert sorted(p.name for p in removed) == sorted([dead.name, spill.name])
    assert live.exists() and not dead.exists() and not spill.exists()


def test_second_run_into_a_locked_folder_is_refused(capsys, ride, tmp_path):
    from curbside.io.registry import folder_lock

    out = tmp_path / "OUT"
    out.mkdir()
    with folder_lock(out):
        code, _, err = run_cli(capsys, "roads", ride / "velodyne", out, "--workers", "1")
    assert code == 2 and "another curbside run" in err and len(error_lines(err)) == 1
    assert listing(out) == []


def test_two_concurrent_roads_runs_into_one_folder(capsys, ride, tmp_path):
    """Both started together: one is refused, the other's folder is whole (equal to a run alone)."""
    frames = tmp_path / "frames"
    frames.mkdir()
    for name in ("000000.bin", "000001.bin"):
        (frames / name).write_bytes((ride / "velodyne" / name).read_bytes())
    out = tmp_path / "OUT"
    procs = [spawn(["roads", frames, out, "--workers", "1"], tmp_path) for _ in range(2)]
    results = [(p.wait(timeout=300), p.stderr.read().decode()) for p in procs]
    codes = sorted(c for c, _ in results)
    assert codes in ([0, 0], [0, 2]), results
    if codes == [0, 2]:
        assert "another curbside run" in [e for c, e in results if c == 2][0]
    alone = tmp_path / "alone"
    assert run_cli(capsys, "roads", frames, alone, "--workers", "1")[0] == 0
    assert _final_files(out) == _final_files(alone)


def _fault_cases(inputs, ride, tmp: Path):
    """(name, argv, outputs) of the commands the faults hit; the inputs lie outside ``tmp``."""
    frames = ride / "velodyne"
    return {
        "convert": (["convert", inputs / "tile.las", tmp / "c" / "o.laz"], tmp / "c"),
        "ground": (["ground", inputs / "tile.laz", tmp / "g" / "o.laz", "--dtm", tmp / "g" / "o.asc"], tmp / "g"),
        "roads": (["roads", frames, tmp / "r", "--poses", ride / "poses.csv", "--workers", "1"], tmp / "r"),
        "objects": (["objects", inputs / "tile.laz", tmp / "o"], tmp / "o"),
        "simulate": (["simulate", "ride", "--frames", "2", "--seed", "5", "--out", tmp / "s"], tmp / "s"),
    }


@pytest.mark.parametrize("name", ["convert", "ground", "roads", "objects", "simulate"])
def test_random_sigint_and_sigkill(capsys, inputs, ride, tmp_path, name):
    """The reference run gives the outputs and their time; a SIGINT and a SIGKILL land at seeded random
    points of it; whatever is under a final name afterwards equals the reference; a re-run succeeds."""
    rng = np.random.default_rng([SEED, ["convert", "ground", "roads", "objects", "simulate"].index(name)])
    before = digest(inputs), digest(ride)
    ref_dir, run_dir = tmp_path / "ref", tmp_path / "run"
    argv, out = _fault_cases(inputs, ride, ref_dir)[name]
    t0 = time.monotonic()
    code, _, err = run_cli(capsys, *argv)
    took = time.monotonic() - t0 + STARTUP
    assert code == 0, err
    reference = _final_files(out)
    argv, out = _fault_cases(inputs, ride, run_dir)[name]
    for signum in (signal.SIGINT, signal.SIGKILL):
        proc = spawn(argv, tmp_path)
        time.sleep(rng.uniform(0.3, 1.0) * took)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=300)
        err = err.decode()
        if signum == signal.SIGINT and proc.returncode == -signal.SIGINT:
            # Python's own handling of the signal: it came while the interpreter imported curbside,
            # before main() could take it (nothing written yet), or after the run had ended, while
            # the interpreter shut down and had put the default handler back (the outputs are whole)
            assert not run_dir.exists() or _final_files(out) == reference, (err, listing(run_dir))
        elif signum == signal.SIGINT:
            assert proc.returncode in (0, 130), err
            assert "Traceback" not in err
            if proc.returncode == 130:
                assert err.strip().endswith("interrupted") and _final_files(out) == {}, (err, listing(run_dir))
        files = _final_files(out)
        assert all(reference.get(k) == v for k, v in files.items()), sorted(k for k in files if reference.get(k) != files[k])
        assert (digest(inputs), digest(ride)) == before
    code, _, err = run_cli(capsys, *argv)
    assert code == 0, err
    assert _final_files(out) == reference
    assert [n for n in listing(out) if Path(n).name.startswith(".")] == []  # the killed run's leftovers are gone


def test_ride_frames_wait_under_temporary_names_between_passes(ride, tmp_path, monkeypatch):
    """A ride with poses keeps its first-pass frames under temporary names (a SIGKILL between the passes
    must leave no first-pass frame under a final name); a failure in the second pass removes them."""
    from curbside.roads import ride as ride_module

    seen = {}

    def second_pass_fails(result, out_dir, *args, **kwargs):
        seen["final"] = sorted(p.name for p in out_dir.glob("[!.]*.laz"))
        seen["waiting"] = sorted(p.name for p in out_dir.glob(".*firstpass.tmp.laz"))
        raise RuntimeError("second pass failed")

    monkeypatch.setattr(ride_module, "relabel_frames", second_pass_fails)
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="second pass failed"):
        ride_module.run_ride(ride / "velodyne", out, ride / "poses.csv", workers=1)
    assert seen["final"] == [] and len(seen["waiting"]) > 0
    assert not out.exists() or [p.name for p in out.iterdir() if "firstpass" in p.name] == []
