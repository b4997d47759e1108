"""Read/write throughput of curbside against plain laspy, and peak memory of a streamed convert.

    python benchmarks/io_bench.py [--points 10000000] [--convert-points 50000000]

Both sides do the same work: laspy reads the file and materialises scaled x, y, z and every
dimension as an array (what a Cloud holds); curbside.read builds a full Cloud. Writing: laspy writes a LasData built from arrays;
curbside.write writes a Cloud (LAS 1.4, point format 6). Prints points/s and the ratio.
"""
from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import laspy
import numpy as np

import curbside
from curbside import Cloud


def best_of(fn, repeat=3):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def synthetic_cloud(n: int, seed: int = 0) -> Cloud:
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(0, 1000, (n, 3)) + [121000.0, 487000.0, 0.0]
    return Cloud(xyz, classification=rng.integers(1, 70, n).astype(np.uint8), intensity=rng.integers(0, 65535, n),
                 gps_time=np.sort(rng.uniform(0, 3600, n)), crs="EPSG:28992")


def laspy_write(cloud: Cloud, path: Path):
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = [0.001] * 3
    header.offsets = np.floor(cloud.xyz.min(axis=0))
    las = laspy.LasData(header)
    las.x, las.y, las.z = cloud.xyz[:, 0], cloud.xyz[:, 1], cloud.xyz[:, 2]
    las.classification = cloud["classification"]
    las.intensity = cloud["intensity"]
    las.gps_time = cloud["gps_time"]
    las.write(str(path))


def laspy_read(path: Path):
    """Equal work to curbside.read: scaled xyz plus every dimension as its own numpy array."""
    las = laspy.read(str(path))
    xyz = np.column_stack([las.x, las.y, las.z])
    dims = {name: np.asarray(las[name]) for name in las.point_format.dimension_names if name not in ("X", "Y", "Z")}
    return xyz, dims


def throughput(n: int, tmp: Path):
    cloud = synthetic_cloud(n)
    rows = []
    for ext in (".las", ".laz"):
        p_lp, p_cs = tmp / f"laspy{ext}", tmp / f"curbside{ext}"
        repeat = 3
        w_lp = best_of(lambda: laspy_write(cloud, p_lp), repeat)
        w_cs = best_of(lambda: curbside.write(cloud, p_cs), repeat)
        r_lp = best_of(lambda: laspy_read(p_cs), repeat)
        r_cs = best_of(lambda: curbside.read(p_cs), repeat)
        rows.append((ext, "write", n / w_lp, n / w_cs))
        rows.append((ext, "read", n / r_lp, n / r_cs))
    print(f"\n{n:,} points; points/s (higher is better); ratio = curbside / laspy")
    print(f"{'format':<7}{'op':<7}{'laspy':>14}{'curbside':>14}{'ratio':>8}")
    for ext, op, lp, cs in rows:
        print(f"{ext:<7}{op:<7}{lp:>14,.0f}{cs:>14,.0f}{cs / lp:>8.2f}")


def make_big_laz(n: int, path: Path, chunk: int = 5_000_000):
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = [0.001] * 3
    header.offsets = [121000.0, 487000.0, 0.0]
    rng = np.random.default_rng(1)
    with laspy.open(str(path), mode="w", header=header) as w:
        for start in range(0, n, chunk):
            m = min(chunk, n - start)
            rec = laspy.ScaleAwarePointRecord.zeros(m, header=header)
            rec.x = rng.uniform(0, 2000, m) + 121000.0
            rec.y = rng.uniform(0, 2000, m) + 487000.0
            rec.z = rng.uniform(0, 30, m)
            rec.classification = rng.integers(1, 70, m)
            w.write_points(rec)


def streamed_convert_memory(n: int, tmp: Path):
    src = tmp / "big.laz"
    t0 = time.perf_counter()
    make_big_laz(n, src)
    print(f"\nmade a {n:,}-point LAZ ({src.stat().st_size / 2**20:.0f} MiB) in {time.perf_counter() - t0:.0f} s")
    dst = tmp / "big_out.laz"
    # VmHWM of the child's own address space: ru_maxrss of a forked child starts at the parent's peak
    code = ("import time,re; from curbside.io.convert import convert; t=time.perf_counter(); "
            f"r=convert({str(src)!r}, {str(dst)!r}); "
            "hwm=re.search(r'VmHWM:\\s+(\\d+)', open('/proc/self/status').read()).group(1); "
            "print(r['points'], time.perf_counter()-t, hwm)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    points, seconds, rss_kib = int(out[0]), float(out[1]), int(out[2])
    print(f"streamed LAZ -> LAZ convert: {points:,} points in {seconds:.0f} s, peak RSS {rss_kib / 2**20:.2f} GiB (goal < 1 GiB)")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=10_000_000)
    ap.add_argument("--convert-points", type=int, default=50_000_000, help="0 skips the memory test")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(dir=".") as d:
        throughput(args.points, Path(d))
    if args.convert_points:
        with tempfile.TemporaryDirectory(dir=".") as d:
            streamed_convert_memory(args.convert_points, Path(d))
    print(f"(peak RSS of this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.2f} GiB)")


if __name__ == "__main__":
    main()
