"""Streamed LAZ -> COPC: peak memory and time of curbside's writer on a large synthetic street file.

    python benchmarks/copc_bench.py                     # 50 M points
    python benchmarks/copc_bench.py --points 5000000    # quicker
    python benchmarks/copc_bench.py --baseline-src /tmp/base/src   # also time another curbside tree

``--baseline-src``: a curbside ``src`` folder (e.g. this tree with an older ``io/copc.py``:
``cp -r src /tmp/base/ && git show COMMIT:src/curbside/io/copc.py > /tmp/base/src/curbside/io/copc.py``)
whose writer runs on the same input in the same run, so before/after figures share the load.

Generates a street-like LAZ (a 5 km corridor: road, sidewalks, facades, trees) in --tmp, then in
separate child processes (so each peak RSS is that step's alone):
  1. curbside: ``write_copc_streaming(curbside.iter_chunks(src), dst, bounds=header bounds)``;
  2. the peer baseline: laspy streaming the same LAZ into a plain LAZ (``chunk_iterator`` +
     ``write_points``), i.e. the cost of touching every point once, without an octree.
Prints time, peak RSS and the ratio, then checks the COPC (point count, and a bounds query
against a brute-force count over the source). Files are deleted afterwards unless --keep.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

CHUNK = 2_000_000

CURBSIDE = """
import sys, json, laspy
import curbside
from curbside.io.copc import write_copc_streaming
src, dst = sys.argv[1], sys.argv[2]
h = laspy.open(src).header
n = write_copc_streaming(curbside.iter_chunks(src, 1_000_000), dst, bounds=(h.mins, h.maxs), point_count=h.point_count)
print(json.dumps({"points": n}))
"""

PEER = """
import sys, laspy
src, dst = sys.argv[1], sys.argv[2]
with laspy.open(src) as r, laspy.open(dst, mode="w", header=r.header) as w:
    for pts in r.chunk_iterator(1_000_000):
        w.write_points(pts)
print("{}")
"""


def generate(path: Path, n: int, seed: int = 0) -> None:
    """A street-like LAS 1.4 / point format 6 LAZ, written chunk by chunk."""
    import laspy

    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.array([431_000.0, 5_411_000.0, 0.0])
    header.add_crs(__import__("pyproj").CRS.from_epsg(32632))
    rng = np.random.default_rng(seed)
    with laspy.open(path, mode="w", header=header) as writer:
        for start in range(0, n, CHUNK):
            m = min(CHUNK, n - start)
            s = (start + np.sort(rng.uniform(0, m, m))) / n * 5000.0  # along-track, scan order
            kind = rng.choice(4, m, p=[0.55, 0.15, 0.2, 0.1])  # road, sidewalk, facade, tree
            lateral = np.where(kind == 0, rng.uniform(-5, 5, m),
                       np.where(kind == 1, rng.choice([-1, 1], m) * rng.uniform(5, 8, m),
                        np.where(kind == 2, rng.choice([-1, 1], m) * rng.normal(9, 0.05, m),
                                 rng.choice([-1, 1], m) * rng.normal(6.5, 1.0, m))))
            z = np.where(kind == 0, rng.normal(0, 0.01, m),
                 np.where(kind == 1, 0.15 + rng.normal(0, 0.01, m),
                  np.where(kind == 2, rng.uniform(0, 15, m), rng.uniform(2, 9, m))))
            heading = 0.3 * np.sin(s / 800.0)  # a gently curving street
            x = 431_000.0 + s * np.cos(heading) - lateral * np.sin(heading)
            y = 5_411_000.0 + s * np.sin(heading) + lateral * np.cos(heading)
            pts = laspy.ScaleAwarePointRecord.zeros(m, header=header)
            pts.x, pts.y, pts.z = x, y, z + 40.0
            pts.intensity = rng.integers(0, 4000, m)
            pts.classification = np.array([11, 64, 6, 5], np.uint8)[kind]
            pts.gps_time = start / 300_000.0 + np.arange(m) / 300_000.0
            pts.return_number = np.ones(m, np.uint8)
            pts.number_of_returns = np.ones(m, np.uint8)
            writer.write_points(pts)


def run_child(code: str, src: Path, dst: Path, tree: Path | None = None) -> dict:
    """Run one step in a fresh interpreter (importing curbside from ``tree`` when given); its wall time,
    CPU time and peak RSS (from wait4)."""
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = str(Path(tree).resolve()) + os.pathsep + env.get("PYTHONPATH", "")
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", code, str(src), str(dst)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=env)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    out, err = proc.stdout.read().decode(), proc.stderr.read().decode()
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"child failed:\n{err}")
    return {"seconds": wall, "cpu_seconds": usage.ru_utime + usage.ru_stime, "peak_rss_mib": usage.ru_maxrss / 1024,
            "out": json.loads(out.strip().splitlines()[-1])}


def check(src: Path, dst: Path, n: int) -> str:
    import laspy

    with laspy.CopcReader.open(str(dst)) as reader:
        assert reader.header.point_count == n, (reader.header.point_count, n)
        entries = list(reader.root_page.entries.values())
    s0 = 2000.0  # a 60 m x 30 m box on the street, 2 km along it
    heading = 0.3 * np.sin(s0 / 800.0)
    cx, cy = 431_000.0 + s0 * np.cos(heading), 5_411_000.0 + s0 * np.sin(heading)
    box = (cx - 30.0, cy - 15.0, cx + 30.0, cy + 15.0)
    import curbside

    t0 = time.perf_counter()
    got = len(curbside.read(dst, bounds=box))
    query_s = time.perf_counter() - t0
    want = 0
    with laspy.open(src) as reader:
        for pts in reader.chunk_iterator(CHUNK):
            x, y = np.asarray(pts.x), np.asarray(pts.y)
            want += int(((x >= box[0]) & (x <= box[2]) & (y >= box[1]) & (y <= box[3])).sum())
    assert got == want, (got, want)
    return (f"check: {n} points in the COPC, {len(entries)} nodes, deepest level {max(e.key.level for e in entries)}, "
            f"largest node {max(e.point_count for e in entries)} points; a 60 m x 30 m bounds query returns {got} points "
            f"(= brute force over the source) in {query_s:.2f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=50_000_000)
    ap.add_argument("--tmp", type=Path, default=Path("/tmp"))
    ap.add_argument("--keep", action="store_true", help="keep the generated files")
    ap.add_argument("--no-check", action="store_true")
    ap.add_argument("--baseline-src", type=Path, help="another curbside src folder whose writer is timed in the same run")
    args = ap.parse_args()
    stem = f"copc_bench_{args.points}_{os.getpid()}"  # two runs never share files
    src = args.tmp / f"{stem}.laz"
    dst = args.tmp / f"{stem}.copc.laz"
    peer = args.tmp / f"{stem}.peer.laz"
    try:
        t0 = time.perf_counter()
        generate(src, args.points)
        print(f"generated {args.points:,} points, {src.stat().st_size / 2**20:.0f} MiB LAZ in {time.perf_counter() - t0:.0f} s")
        if args.baseline_src:
            small = args.tmp / f"{stem}.warm.laz"  # both trees' numba caches filled outside the timing
            generate(small, 20_000)
            for tree in (args.baseline_src, None):
                run_child(CURBSIDE, small, args.tmp / f"{stem}.warm.copc.laz", tree)
            small.unlink()
            (args.tmp / f"{stem}.warm.copc.laz").unlink(missing_ok=True)
            old = run_child(CURBSIDE, src, dst, args.baseline_src)
            print(f"baseline ({args.baseline_src}) LAZ -> COPC: {old['seconds']:.1f} s wall, {old['cpu_seconds']:.1f} s CPU, "
                  f"peak RSS {old['peak_rss_mib']:.0f} MiB", flush=True)
        ours = run_child(CURBSIDE, src, dst)
        base = run_child(PEER, src, peer)
        print(f"curbside LAZ -> COPC (streamed): {ours['seconds']:.1f} s wall, {ours['cpu_seconds']:.1f} s CPU, peak RSS {ours['peak_rss_mib']:.0f} MiB, "
              f"{dst.stat().st_size / 2**20:.0f} MiB, {ours['out']}")
        print(f"laspy LAZ -> LAZ copy (peer baseline): {base['seconds']:.1f} s wall, {base['cpu_seconds']:.1f} s CPU, peak RSS {base['peak_rss_mib']:.0f} MiB")
        print(f"ratio curbside / baseline: wall {ours['seconds'] / base['seconds']:.2f}x, "
              f"CPU {ours['cpu_seconds'] / base['cpu_seconds']:.2f}x, "
              f"memory {ours['peak_rss_mib'] / base['peak_rss_mib']:.2f}x")
        if args.baseline_src:
            print(f"curbside / baseline: wall {ours['seconds'] / old['seconds']:.2f}x, CPU {ours['cpu_seconds'] / old['cpu_seconds']:.2f}x, "
                  f"memory {ours['peak_rss_mib'] / old['peak_rss_mib']:.2f}x")
        print(f"throughput: {args.points / ours['seconds'] / 1e6:.2f} M points/s wall, "
              f"{args.points / ours['cpu_seconds'] / 1e6:.2f} M points per CPU-second; cpu cores {os.cpu_count()}, "
              f"load {os.getloadavg()[0]:.1f}")
        if not args.no_check:
            print(check(src, dst, args.points))
    finally:
        if not args.keep:
            for p in (src, dst, peer):
                p.unlink(missing_ok=True)


if __name__ == "__main__":
    main()
