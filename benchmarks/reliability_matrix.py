"""Reliability matrix (issue 18): bad inputs, absurd parameters, output faults and signals over every
command; prints the cases tried, passed and failed, and each failure.

    .venv/bin/python benchmarks/reliability_matrix.py [--work DIR] [--fuzz-cases N] [--quick]

A case passes when a bad one ends in exit 2 with one error line (no traceback), leaves no output
(nor a new folder) behind and keeps its input byte for byte; a good one (a re-run, a finished run)
exits 0. Commands run in this process (``curbside.cli.main.main``) with a time limit, except the
signal cases, which run in a child. Full-disk and read-only cases need a tmpfs mount (root).
"""
from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DATA = Path(os.environ.get("CURBSIDE_SHARED_DATA", ROOT.parent / "shared" / "data"))
TIME_LIMIT = 180  # s a case may run


class _Timeout(Exception):
    pass


def _digest(path: Path) -> dict:
    if not path.exists():
        return {}
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


def _listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*")) if folder.exists() else []


def run_in_process(argv) -> tuple[int, str]:
    """(exit code, stderr) of ``curbside ARGV`` here, stopped after TIME_LIMIT seconds."""
    from curbside.cli.main import main

    err = io.StringIO()

    def alarm(signum, frame):
        raise _Timeout()

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(TIME_LIMIT)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = main([str(a) for a in argv])
    except _Timeout:
        return -1, f"no answer in {TIME_LIMIT} s"
    except BaseException as exc:  # noqa: BLE001 - a traceback is what the matrix counts
        return -2, f"Traceback: {type(exc).__name__}: {exc}"
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    return code, err.getvalue()


class Matrix:
    def __init__(self, work: Path):
        self.work = work
        self.tried = self.passed = 0
        self.failures: list[str] = []
        self.n = 0

    def case(self, name: str, argv, inputs=(), expect: str = "error", words=(), area: Path | None = None):
        """Run one case; ``area`` is the folder its outputs would go to (must hold nothing new on error)."""
        self.n += 1
        area = area or self.work / f"case{self.n:04d}"
        area.mkdir(parents=True, exist_ok=True)
        argv = [str(a).replace("{OUT}", str(area)) for a in argv]
        before_in = [_digest(Path(p)) for p in inputs]
        before_area = _listing(area)
        t0 = time.perf_counter()
        code, err = run_in_process(argv)
        took = time.perf_counter() - t0
        problems = []
        lines = [line for line in err.splitlines() if line.strip() and not line.startswith(("WARNING", "INFO", "DEBUG"))]
        if expect == "error":
            if code != 2:
                problems.append(f"exit {code}")
            if len(lines) != 1:
                problems.append(f"{len(lines)} error lines")
            if "Traceback" in err:
                problems.append("traceback")
            if _listing(area) != before_area:
                problems.append(f"left {sorted(set(_listing(area)) - set(before_area))[:3]}")
            for w in words:
                if w.lower() not in err.lower():
                    problems.append(f"does not say {w!r}")
        elif code != 0:
            problems.append(f"exit {code}")
        if [_digest(Path(p)) for p in inputs] != before_in:
            problems.append("input changed")
        self.record(f"{name} ({took:.1f} s)", problems, detail=err.strip()[:200])

    def record(self, name: str, problems: list[str], detail: str = ""):
        self.tried += 1
        if problems:
            self.failures.append(f"{name}: {', '.join(problems)}" + (f" | {detail}" if detail else ""))
        else:
            self.passed += 1
        print(f"{'ok  ' if not problems else 'FAIL'} {name}", flush=True)


# -- inputs --------------------------------------------------------------------------------------
def _put(p: dict, folder: Path, name: str, data: bytes) -> None:
    """Write ``data`` as ``folder/name`` and list it in ``p`` under its name."""
    (folder / name).write_bytes(data)
    p[name] = folder / name


def make_inputs(folder: Path) -> dict[str, Path]:
    import curbside
    from tests.reliability.conftest import tile_cloud
    from tests.reliability.fuzzing import without_crs

    folder.mkdir(parents=True, exist_ok=True)
    p = {}
    tile = tile_cloud()
    for name in ("tile.laz", "tile.las", "tile.ply", "tile.pcd", "tile.xyz", "tile.copc.laz"):
        curbside.write(tile if name.endswith(("las", "laz")) else without_crs(tile), folder / name)
        p[name] = folder / name
    deg = tile_cloud(crs="EPSG:4326")
    deg.xyz[:, :2] = deg.xyz[:, :2] / 1e5 * 0.01 + [4.9, 52.3]
    curbside.write(deg, folder / "deg4326.laz")
    p["deg4326.laz"] = folder / "deg4326.laz"
    curbside.write(tile_cloud(crs="EPSG:2994"), folder / "feet.laz")
    p["feet.laz"] = folder / "feet.laz"
    _put(p, folder, "empty.laz", b"")
    _put(p, folder, "random.laz", np.random.default_rng(0).bytes(5000))
    data = p["tile.laz"].read_bytes()
    _put(p, folder, "trunc50.laz", data[: len(data) // 2])
    lie = bytearray(p["tile.las"].read_bytes())
    lie[247:255] = (10 ** 7).to_bytes(8, "little")  # a header that claims 10 M points
    _put(p, folder, "lies.las", bytes(lie))
    rows = np.random.default_rng(0).random((1000, 4)).astype(np.float32)
    rows[5:100] = np.nan
    _put(p, folder, "nan.bin", rows.tobytes())
    _put(p, folder, "odd.bin", b"\x01" * 17)
    _put(p, folder, "tile.unknown", b"x" * 10)
    return p


def make_ride(folder: Path) -> Path:
    from curbside.cli.main import main

    ride = folder / "ride"
    if not (ride / "poses.csv").exists():
        assert main(["simulate", "ride", "--frames", "5", "--seed", "3", "--out", str(ride)]) == 0
    out = folder / "ride_out"
    if not (out / "frames.csv").exists():
        assert main(["roads", str(ride / "velodyne"), str(out), "--poses", str(ride / "poses.csv"), "--workers", "1"]) == 0
    return ride


# -- the cases -----------------------------------------------------------------------------------
def bad_inputs(m: Matrix, p: dict, ride: Path):
    bad = ["empty.laz", "random.laz", "trunc50.laz", "lies.las", "nan.bin", "odd.bin", "tile.unknown", "missing.laz"]
    for name in bad:
        src = p.get(name, p["tile.laz"].parent / name)
        inputs = [src] if src.exists() else []
        # info describes a file with NaN rows (it counts them as nonfinite_points) instead of refusing it
        m.case(f"info {name}", ["info", src], inputs, "ok" if name == "nan.bin" else "error")
        m.case(f"convert {name}", ["convert", src, "{OUT}/new/deeper/o.laz"], inputs)
        m.case(f"ground {name}", ["ground", src, "{OUT}/new/o.laz"], inputs)
        m.case(f"roads {name}", ["roads", src, "{OUT}/o.laz"], inputs)
        m.case(f"objects {name}", ["objects", src, "{OUT}/objects"], inputs)
    for name in ("deg4326.laz", "feet.laz"):
        for cmd in ("ground", "objects"):
            out = "{OUT}/o.laz" if cmd == "ground" else "{OUT}/objects"
            m.case(f"{cmd} {name}", [cmd, p[name], out], [p[name]])
        m.case(f"roads {name}", ["roads", p[name], "{OUT}/o.laz"], [p[name]])
    m.case("convert folder as input", ["convert", p["tile.laz"].parent, "{OUT}/o.laz"])
    m.case("convert onto itself", ["convert", p["tile.laz"], p["tile.laz"]], [p["tile.laz"]], area=m.work / "self")
    m.case("convert to a folder", ["convert", p["tile.laz"], "{OUT}"], [p["tile.laz"]])
    m.case("convert under a file", ["convert", p["tile.laz"], str(p["tile.las"]) + "/o.laz"], [p["tile.las"]])
    m.case("convert --crs bogus", ["convert", p["tile.laz"], "{OUT}/o.laz", "--crs", "EPSG:99999999"], [p["tile.laz"]])
    m.case("convert --assign-crs over a CRS", ["convert", p["tile.laz"], "{OUT}/o.laz", "--assign-crs", "EPSG:4326"], [p["tile.laz"]])
    frames = ride / "velodyne"
    m.case("roads folder into an existing file", ["roads", frames, p["tile.xyz"]], [ride, p["tile.xyz"]])
    m.case("simulate into an existing file", ["simulate", "ride", "--frames", "2", "--out", p["tile.xyz"]], [p["tile.xyz"]])
    m.case("roads --poses on one frame", ["roads", frames / "000000.bin", "{OUT}/o.laz", "--poses", ride / "poses.csv"], [ride])
    m.case("roads --poses missing", ["roads", frames, "{OUT}/r", "--poses", "{OUT}/none.csv"], [ride])
    m.case("evaluate roads missing truth", ["evaluate", "roads", ride.parent / "ride_out", "{OUT}/nothing"], [ride])


def poses_cases(m: Matrix, ride: Path):
    import csv

    frames = ride / "velodyne"
    with open(ride / "poses.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    header = list(rows[0])
    variants = {
        "missing frames": (rows[:2], "error"),
        "shuffled rows": (list(np.random.default_rng(1).permutation(np.array(rows, dtype=object))), "ok"),
        "times backwards": ([{**r, "time": str(-float(r["time"]))} for r in rows], "error"),
        "a NaN": ([{**r, "x": "nan"} if k == 1 else r for k, r in enumerate(rows)], "error"),
        "a word": ([{**r, "y": "north"} if k == 1 else r for k, r in enumerate(rows)], "error"),
    }
    for name, (variant, expect) in variants.items():
        path = m.work / f"poses_{name.replace(' ', '_')}.csv"
        with open(path, "w", newline="") as fh:
            w = csv.DictWriter(fh, header)
            w.writeheader()
            w.writerows(variant)
        m.case(f"roads poses {name}", ["roads", frames, "{OUT}/r", "--poses", path, "--workers", "1"], [ride, path], expect)
    (m.work / "p_empty.csv").write_text("")
    m.case("roads poses empty", ["roads", frames, "{OUT}/r", "--poses", m.work / "p_empty.csv"], [ride])


ABSURD = ["0", "-1", "nan", "inf", "1e-9", "1e12"]


def parameter_cases(m: Matrix, p: dict, ride: Path):
    import dataclasses

    from curbside.ground import METHODS
    from curbside.objects.segment import SegmentParams
    from curbside.roads.params import PARTS as ROAD_PARAMS

    tile = p["tile.laz"]
    for method in ("csf", "histogram", "plane", "smrf"):
        cls = METHODS[method][0]
        for f in dataclasses.fields(cls):
            if f.type not in ("float", "int", float, int) or "range" not in f.metadata:
                continue
            for value in _refused_values(f):
                m.case(f"ground --{method}-{f.name} {value}", ["ground", tile, "{OUT}/o.laz", "--method", method,
                                                               f"--{method}-{f.name.replace('_', '-')}={value}"], [tile])
    frame = ride / "velodyne" / "000000.bin"
    for f in (f for part in ROAD_PARAMS for f in dataclasses.fields(part)):
        if "range" in f.metadata and f.type in ("float", "int", float, int):
            for value in _refused_values(f)[:3]:
                m.case(f"roads --{f.name} {value}", ["roads", frame, "{OUT}/o.laz", f"--{f.name.replace('_', '-')}={value}"], [ride])
    for f in dataclasses.fields(SegmentParams):
        if "range" in f.metadata and f.type in ("float", "int", float, int):
            for value in _refused_values(f)[:2]:
                m.case(f"objects --{f.name} {value}", ["objects", tile, "{OUT}/objects", f"--{f.name.replace('_', '-')}={value}"], [tile])
    for value in ("0", "-3", "1000000000", "two"):
        m.case(f"roads --workers {value}", ["roads", ride / "velodyne", "{OUT}/r", "--workers", value], [ride])
    for value in ("0", "-1", "lots"):
        m.case(f"ground --max-memory {value}", ["ground", tile, "{OUT}/o.laz", "--max-memory", value], [tile])
    m.case("ground histogram estimate past --max-memory", ["ground", tile, "{OUT}/o.laz", "--method", "histogram",
                                                          "--histogram-bin-size", "0.001", "--max-memory", "20K"], [tile])
    m.case("roads strip grid past --max-memory", ["roads", frame, "{OUT}/o.laz", "--strip-width", "0.01",
                                                  "--segment-length", "0.1", "--max-along", "500", "--max-lateral", "100"], [ride])
    for argv in (["--frames", "0"], ["--frames", "-2"], ["--length", "nan"], ["--length", "5"], ["--length", "1e9"],
                 ["--seed", "-1"], ["--seed", str(2 ** 40)], ["--speed-max", "0"], ["--frame-rate", "1e6"]):
        m.case(f"simulate ride {' '.join(argv)}", ["simulate", "ride", "--out", "{OUT}/s", *argv])
    m.case("simulate als past --max-memory", ["simulate", "als", "--length", "300", "--out", "{OUT}/s", "--max-memory", "10M"])
    m.case("ground plane iterations 1e9", ["ground", tile, "{OUT}/o.laz", "--method", "plane", "--plane-iterations=1000000000"], [tile])


def _refused_values(f) -> list[str]:
    lo, hi = f.metadata["range"]
    values = []
    for v in ABSURD:
        x = float(v)
        out = not np.isfinite(x) or (lo is not None and (x < lo or (x == lo and f.metadata.get("strict_lower", lo == 0)))) \
            or (hi is not None and x > hi)
        if out and not (f.type in ("int", int) and v in ("nan", "inf", "1e-9", "1e12")):
            values.append(v)
    if f.type in ("int", int):
        values.append("2.5")  # not a whole number
    return values


@contextlib.contextmanager
def tmpfs(folder: Path, options: str):
    folder.mkdir(parents=True, exist_ok=True)
    ok = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)], capture_output=True).returncode == 0
    try:
        yield ok
    finally:
        if ok:
            subprocess.run(["umount", "-l", str(folder)], check=False)


def output_cases(m: Matrix, p: dict, ride: Path):
    tile = p["tile.laz"]
    writing = [
        ("convert las", ["convert", tile, "{OUT}/o.las"]), ("convert laz", ["convert", p["tile.las"], "{OUT}/o.laz"]),
        ("convert copc", ["convert", tile, "{OUT}/o.copc.laz"]), ("convert ply", ["convert", tile, "{OUT}/o.ply"]),
        ("ground", ["ground", tile, "{OUT}/g.laz"]), ("ground --dtm", ["ground", tile, "{OUT}/g.laz", "--dtm", "{OUT}/g.asc"]),
        ("roads frame", ["roads", ride / "velodyne" / "000000.bin", "{OUT}/r.laz"]),
        ("roads ride", ["roads", ride / "velodyne", "{OUT}/r", "--poses", ride / "poses.csv", "--workers", "1"]),
        ("objects", ["objects", tile, "{OUT}/objects"]), ("simulate", ["simulate", "ride", "--frames", "1", "--out", "{OUT}/s"]),
        ("evaluate roads", ["evaluate", "roads", ride.parent / "ride_out", ride, "--out", "{OUT}/e/roads"]),
    ]
    disk = m.work / "full_disk"
    with tmpfs(disk, "size=1m") as ok:
        if not ok:
            print("(no tmpfs: full-disk cases skipped)")
        else:
            with open(disk / "filler", "wb") as fh, contextlib.suppress(OSError):
                fh.write(b"\0" * (2 << 20))
            for name, argv in writing:
                m.case(f"full disk: {name}", argv, [p["tile.laz"], ride], words=["no space left on device"], area=disk)
    ro = m.work / "read_only"
    with tmpfs(ro, "ro,size=1m") as ok:
        if ok:
            for name, argv in writing:
                m.case(f"read-only folder: {name}", argv, [p["tile.laz"], ride], words=["read-only"], area=ro)


def signal_cases(m: Matrix, p: dict, ride: Path, seed: int = 18):
    """SIGINT, SIGTERM and SIGKILL at seeded random moments of a child's convert, ground, roads,
    objects, simulate: nothing partial under a final name, input intact, a re-run succeeds."""
    import curbside
    from curbside.cloud import Cloud

    big = m.work / "big.las"
    if not big.exists():
        rng = np.random.default_rng(0)
        curbside.write(Cloud(rng.uniform(0, 200, (400_000, 3)) + [120000.0, 480000.0, 0.0], crs="EPSG:28992"), big)
    commands = {
        "convert laz": ["convert", big, "{OUT}/o.laz"], "convert copc": ["convert", big, "{OUT}/o.copc.laz"],
        "ground": ["ground", p["tile.laz"], "{OUT}/o.laz", "--dtm", "{OUT}/o.asc"],
        "roads": ["roads", ride / "velodyne", "{OUT}/r", "--poses", ride / "poses.csv", "--workers", "1"],
        "objects": ["objects", p["tile.laz"], "{OUT}/objects"],
        "simulate": ["simulate", "ride", "--frames", "2", "--out", "{OUT}/s"],
    }
    rng = np.random.default_rng(seed)
    env = {**os.environ, "PYTHONPATH": str(Path(curbside.__file__).resolve().parents[1])}  # the curbside this runs
    for name, argv in commands.items():
        ref = m.work / f"sig_ref_{name.replace(' ', '_')}"
        t0 = time.perf_counter()
        code, _ = run_in_process([str(a).replace("{OUT}", str(ref)) for a in argv])
        took = time.perf_counter() - t0 + 1.5
        reference = {Path(k).relative_to(ref).as_posix(): v for k, v in _digest(ref).items() if "/." not in k}
        for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            area = m.work / f"sig_{name.replace(' ', '_')}_{signum}"
            before = _digest(big), _digest(ride), _digest(p["tile.laz"])
            child = subprocess.Popen([sys.executable, "-m", "curbside.cli.main",
                                      *[str(a).replace("{OUT}", str(area)) for a in argv]],
                                     env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            time.sleep(rng.uniform(0.3, 1.0) * took)
            child.send_signal(signum)
            err = child.communicate(timeout=300)[1].decode()
            problems = []
            if code != 0:
                problems.append("reference run failed")
            if signum != signal.SIGKILL and child.returncode not in (0, 128 + signum, -signum):
                problems.append(f"exit {child.returncode}")
            if signum != signal.SIGKILL and child.returncode == 128 + signum and not err.strip().endswith("interrupted"):
                problems.append(f"says {err.strip()[-80:]!r}")
            after = {Path(k).relative_to(area).as_posix(): v for k, v in _digest(area).items() if "/." not in k}
            if any(reference.get(k) != v for k, v in after.items()):
                problems.append("a partial or foreign file under a final name")
            if (_digest(big), _digest(ride), _digest(p["tile.laz"])) != before:
                problems.append("input changed")
            code2, err2 = run_in_process([str(a).replace("{OUT}", str(area)) for a in argv])
            if code2 != 0:
                problems.append(f"re-run exit {code2}: {err2.strip()[:100]}")
            m.record(f"{signal.Signals(signum).name} during {name} (exit {child.returncode})", problems)


def fuzz_cases(m: Matrix, cases: int):
    from tests.reliability.fuzzing import fuzz_isolated

    tried, failures = fuzz_isolated(m.work / "fuzz_samples", cases, 18, m.work / "fuzz_work", timeout=3000,
                                    shared_data=DATA if DATA.is_dir() else None)
    m.tried += tried
    m.passed += tried - len(failures)
    m.failures += [f"fuzz {f}" for f in failures]
    print(f"fuzz: {tried} cases, {len(failures)} failures", flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", default="/tmp/curbside_reliability_matrix", help="scratch folder (emptied first)")
    parser.add_argument("--fuzz-cases", type=int, default=100, help="mutated files per reader sample (0: none)")
    parser.add_argument("--quick", action="store_true", help="skip the signal cases")
    args = parser.parse_args()
    import logging
    import shutil

    logging.basicConfig(level=logging.ERROR)
    work = Path(args.work)
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    m = Matrix(work / "cases")
    p = make_inputs(work / "inputs")
    ride = make_ride(work / "ride")
    t0 = time.perf_counter()
    bad_inputs(m, p, ride)
    poses_cases(m, ride)
    parameter_cases(m, p, ride)
    output_cases(m, p, ride)
    if not args.quick:
        signal_cases(m, p, ride)
    if args.fuzz_cases:
        fuzz_cases(m, args.fuzz_cases)
    print(f"\nreliability matrix: {m.tried} cases tried, {m.passed} passed, {len(m.failures)} failed "
          f"({time.perf_counter() - t0:.0f} s)")
    for line in m.failures:
        print("  FAILED", line)
    return 0 if not m.failures else 1


if __name__ == "__main__":
    sys.exit(main())
