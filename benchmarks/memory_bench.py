"""Peak memory (RSS) against input size for info, convert, ground, roads and objects (issue 18).

    nice -n 10 .venv/bin/python benchmarks/memory_bench.py [--sizes 100000 400000 1600000] [--frames 4 8 16]

Each run is a fresh ``curbside`` process; its peak RSS comes from the kernel (``wait4``, from a
small launcher process). Inputs are
generated tiles (a ground plane with boxes, EPSG:28992) of growing point counts, and simulated
VLP-16 rides of growing frame counts for ``roads`` on a folder. The peer for reading and writing is
laspy itself (``laspy.read`` + ``write``, what a script without streaming does). Prints one row per
command and size, and the growth in bytes per point (or MB per frame) between the smallest and the
largest input: near 0 means flat.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def peak_rss(argv: list[str]) -> tuple[float, float, int]:
    """(peak RSS in MB, wall seconds, exit code) of a child process.

    The command runs under a small launcher (a fresh ``python -c``) that forks it: Linux counts a
    forked child's pre-exec pages (a copy of its parent) in its peak, so a child forked straight
    from this process, which holds the generated tiles, would read as big as this process."""
    launcher = ("import os, subprocess, sys; p = subprocess.Popen(sys.argv[1:], stdout=subprocess.DEVNULL); "
                "_, st, ru = os.wait4(p.pid, 0); print(ru.ru_maxrss); sys.exit(os.waitstatus_to_exitcode(st))")
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", launcher, *argv], capture_output=True, text=True)
    if done.returncode:
        print("   ", done.stderr.strip()[-200:], file=sys.stderr)
    kb = float(done.stdout.strip().splitlines()[-1]) if done.stdout.strip() else float("nan")
    return kb / 1024.0, time.perf_counter() - t0, done.returncode


def make_tile(path: Path, n: int) -> None:
    import curbside
    from curbside.cloud import Cloud

    rng = np.random.default_rng(0)
    side = float(np.sqrt(n / 20.0))  # 20 points / m2, like a mobile-mapping tile
    xy = rng.uniform(0, side, (n, 2))
    z = 0.01 * xy[:, 0] + rng.normal(0, 0.02, n)
    box = (np.floor(xy / 10) % 3 == 0).all(axis=1)  # box "buildings" on a 10 m pattern
    z[box] += 5.0
    xyz = np.column_stack([xy, z]) + [120000.0, 480000.0, 0.0]
    curbside.write(Cloud(xyz, {"intensity": rng.integers(0, 4000, n).astype(np.uint16)}, crs="EPSG:28992"), path)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100_000, 400_000, 1_600_000])
    parser.add_argument("--frames", type=int, nargs="+", default=[4, 8, 16])
    parser.add_argument("--commands", nargs="+", default=None,
                        help="only these (info convert peer ground objects roads); default all")
    parser.add_argument("--work", default=None)
    args = parser.parse_args()
    work = Path(args.work or tempfile.mkdtemp(prefix="curbside_memory_"))
    work.mkdir(parents=True, exist_ok=True)
    cli = [sys.executable, "-m", "curbside.cli.main"]
    peer = [sys.executable, "-c", "import laspy, sys; laspy.read(sys.argv[1]).write(sys.argv[2])"]
    rows = []
    for n in args.sizes:
        tile = work / f"tile_{n}.laz"
        if not tile.exists():
            make_tile(tile, n)  # generated in memory here (this process), then written once
        runs = {
            "info": cli + ["info", str(tile)],
            "convert": cli + ["convert", str(tile), str(work / f"c_{n}.laz")],
            "laspy read+write (peer)": peer + [str(tile), str(work / f"p_{n}.laz")],
            "ground": cli + ["ground", str(tile), str(work / f"g_{n}.laz")],
            "objects": cli + ["objects", str(tile), str(work / f"o_{n}")],
        }
        for name, argv in runs.items():
            if args.commands and name.split()[0] not in args.commands and not ("peer" in name and "peer" in args.commands):
                continue
            mb, s, code = peak_rss(argv)
            rows.append((name, n, mb, s, code))
            print(f"{name:26s} {n:>10,d} points  {mb:8.0f} MB  {s:6.1f} s  exit {code}", flush=True)
    for frames in (args.frames if not args.commands or "roads" in args.commands else []):
        ride = work / f"ride_{frames}"
        if not (ride / "poses.csv").exists():
            subprocess.run(cli + ["simulate", "ride", "--frames", str(frames), "--seed", "2", "--out", str(ride)],
                           check=True, stdout=subprocess.DEVNULL)
        mb, s, code = peak_rss(cli + ["roads", str(ride / "velodyne"), str(work / f"r_{frames}"), "--poses",
                                      str(ride / "poses.csv"), "--workers", "1"])
        rows.append(("roads (frames)", frames, mb, s, code))
        print(f"{'roads ride':26s} {frames:>10,d} frames  {mb:8.0f} MB  {s:6.1f} s  exit {code}", flush=True)
    print("\ngrowth from the smallest to the largest input:")
    for name in dict.fromkeys(r[0] for r in rows):
        mine = [r for r in rows if r[0] == name]
        (_, n0, m0, _, _), (_, n1, m1, _, _) = mine[0], mine[-1]
        unit = "MB per frame" if "frames" in name else "bytes per point"
        slope = (m1 - m0) / (n1 - n0) if "frames" in name else (m1 - m0) * 2 ** 20 / (n1 - n0)
        print(f"  {name:26s} {m0:6.0f} -> {m1:6.0f} MB: {slope:7.1f} {unit}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
