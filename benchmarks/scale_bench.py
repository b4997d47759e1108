"""City scale (issue 15): SMRF and CSF ground on a large airborne mosaic, tiled with buffers.

Data: the real AHN tile in ../shared/data/ahn (50 m x 50 m, 43,536 points, Amsterdam) replicated
into ``--sheets`` x ``--sheets`` files at 52 m offsets.  Copies are made by rewriting only the LAS
header's offsets and bounds (the compressed points are the same bytes), so every sheet is the
real tile, moved.  Per method it measures, in one run, on the same files:

* **throughput and memory**: the tiled run (``curbside.pipeline.run_tiled``, LAZ read and LAZ
  write included) on ``--workers`` local processes: points/s of wall time, points per CPU-second
  of the jobs and of every process of the run (driver and workers, their start-up included: the
  figure that does not depend on what else the shared machine runs), and peak RSS (the driver,
  the largest worker, and driver + workers together);
* **peer**: the untiled run as ``curbside ground`` does it (the whole mosaic read into memory,
  one filter, one LAZ written) on a smaller ``--agree-sheets`` mosaic: time, RSS, and the
  label agreement tiled vs untiled (all points, and the points whose tile buffer covers the
  stage's declared reach, which here is every point);
* **Dask**: the same tiled run on a ``distributed.LocalCluster`` of ``--workers`` processes
  against the local pool: the time ratio and whether the output tiles are the same bytes;
* **on paper, the whole of AHN**: the measured cost per point and per worker, scaled to
  ``--ahn-points`` (see ``--help``), as cluster size x hours.

Run (niced, the machine is shared):

    nice -n 10 python benchmarks/scale_bench.py --sheets 20 --workers 2 --work /work/data/h8/scale

Session 18 ran (load 9-20 on the 2 shared cores; the points per CPU-second of one and the same run
moved between 1.12 and 0.69 with the machine's state, so old and new code are compared back to back):

    nice -n 10 python benchmarks/scale_bench.py --sheets 68 --tile 512 --workers 2 --merged --methods smrf \
        --skip agreement,dask,simulate --work /work/data/s18/scale       # 201 M points: 0.67, 1232 MiB
    nice -n 10 python benchmarks/scale_bench.py --sheets 34 --tile 512 --workers 2 --merged --methods smrf \
        --skip agreement,dask,simulate --work /work/data/s18/scale
    nice -n 10 python benchmarks/scale_bench.py --agree-sheets 8 --dask-sheets 12 --tile 128 --methods smrf \
        --skip throughput,simulate --work /work/data/s18/scale
    nice -n 10 python benchmarks/scale_bench.py --sheets 21 --tile 512 --methods smrf \
        --skip agreement,throughput,dask,simulate --phases --work /work/data/s18/scale

Session 19 (load 13-20): ``--phases`` on 21 x 21 sheets gave 0.70 M points per CPU-second in one
process, the LAZ codec 61 % (decode 0.528, encode 0.344 us per point).  Real AHN4 tiles are
delivered as LAS 1.4 point format 1 with LASzip's point-wise items (POINT10, GPSTIME11, BYTE for
RIEGL's extra bytes; GeoTiles' lasinfo reports), like this sample, so the layered formats' selective
decompression (point formats 6-8) does not apply to them.  The Dask jobs' extra CPU was a Dask
worker's MALLOC_TRIM_THRESHOLD_ (see curbside.pipeline.usage.settle_allocator), the worker's own
threads (counted in a job's process time) and first-job imports; compared with the code before,
back to back, on the same warm numba cache:

    PYTHONPATH=TREE nice -n 10 python benchmarks/scale_bench.py --dask-sheets 8 --tile 128 --rounds 1 \
        --methods smrf --skip agreement,throughput,simulate      # jobs' CPU, Dask: 9.1, 9.0 -> 7.6, 7.0 s
    # --dask-sheets 12 --rounds 2: Dask 21.2 -> 13.9 s, local 17.1 -> 12.3 s (the fork server's preload),
    # ratio 1.241 -> 1.128, wall best-of 1.050 -> 0.829, tiles byte-identical (load 16-17)
"""
from __future__ import annotations

import argparse
import hashlib
import os
import platform
import resource
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
AHN_TILE = SHARED / "ahn" / "ahn_2386_9702.laz"
SHEET = 52.0  # m between copies (the tile spans 51.7 m)
# LAS 1.x public header: offsets at byte 155 (x, y, z doubles), then max x, min x, max y, min y, max z, min z
OFFSETS_AT, BOUNDS_AT = 155, 179

# The filters' settings.  CSF: curbside.ground.params.AIRBORNE_PARAMS["csf"] (slope_scalar 1.0).  SMRF:
# slope 0.1 and otherwise the paper's filter (no plane refinement, no terrain-segment test), the
# setting every earlier figure of this benchmark used; it is NOT the airborne preset:
# AIRBORNE_PARAMS["smrf"] is slope 0.05 with refine_neighbours 12 and the segment test
# (terrain_slope 0.2, untiled only), and a tiled airborne run falls back to AIRBORNE_TILED_SMRF
# (slope 0.125, refine_neighbours 12).  --smrf-preset airborne-tiled measures that one.
METHODS = {"smrf": {"slope": 0.1}, "csf": {"slope_scalar": 1.0}}


def replicate(source: Path, folder: Path, n: int) -> list[Path]:
    """``n`` x ``n`` copies of ``source`` moved by whole multiples of SHEET metres (header-only edits)."""
    folder.mkdir(parents=True, exist_ok=True)
    data = bytearray(source.read_bytes())
    ox, oy, oz = struct.unpack_from("<3d", data, OFFSETS_AT)
    bounds = struct.unpack_from("<6d", data, BOUNDS_AT)
    paths = []
    for i in range(n):
        for j in range(n):
            path = folder / f"ahn_{i:03d}_{j:03d}.laz"
            paths.append(path)
            if path.exists() and path.stat().st_size == len(data):
                continue
            dx, dy = i * SHEET, j * SHEET
            copy = bytearray(data)
            struct.pack_into("<3d", copy, OFFSETS_AT, ox + dx, oy + dy, oz)
            mx, nx_, my, ny_, mz, nz = bounds
            struct.pack_into("<6d", copy, BOUNDS_AT, mx + dx, nx_ + dx, my + dy, ny_ + dy, mz, nz)
            path.write_bytes(bytes(copy))
    return paths


def rss_mib() -> tuple[float, float]:
    """Peak RSS of this process and of its largest finished child, MiB."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return own, child


def tiled(folder, method: str, out: Path, tile: float, workers: int, scheduler=None, provenance=None):
    from curbside.pipeline import make_stage, run_tiled

    stage = make_stage(f"ground.{method}", METHODS[method])
    import shutil

    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    report = run_tiled(folder, stage, out, tile_size=tile, workers=workers, scheduler=scheduler, provenance=provenance)
    # report.cpu_seconds: the jobs' CPU time in their workers; on a shared machine the points per
    # CPU-second say what a core does, whatever else runs
    return report, time.perf_counter() - t0


def untiled_in_child(paths, method: str, out: Path) -> dict:
    """``curbside ground`` on the whole mosaic in a fresh process (its own peak RSS), as one file."""
    code = f"""
import json, resource, time, sys
import curbside
from curbside.cloud import Cloud
from curbside.ground import classify_ground, apply_ground, METHODS
paths = {[str(p) for p in paths]!r}
t0 = time.perf_counter()
whole = Cloud.concat([curbside.read(p) for p in paths])
params = METHODS[{method!r}][0](**{METHODS[method]!r})
labelled = apply_ground(whole, classify_ground(whole, {method!r}, params))
curbside.write(labelled, {str(out)!r})
print(json.dumps({{"seconds": time.perf_counter() - t0, "points": len(whole),
                  "rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}}))
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    import json

    return json.loads(done.stdout.strip().splitlines()[-1])


def labels_by_position(paths) -> tuple[np.ndarray, np.ndarray]:
    """(sorted position keys, classification in that order) over files: every point, matched by x, y, z, time."""
    import curbside

    clouds = [curbside.read(p) for p in paths]
    xyz = np.concatenate([c.xyz for c in clouds])
    t = np.concatenate([c["gps_time"] for c in clouds])
    cls = np.concatenate([c["classification"] for c in clouds])
    key = np.round(xyz * 1000).astype(np.int64)
    order = np.lexsort((t, key[:, 2], key[:, 1], key[:, 0]))
    return np.column_stack([key[order], t[order]]), cls[order]


def agreement(method: str, args, work: Path) -> None:
    paths = replicate(AHN_TILE, work / f"mosaic_{args.agree_sheets}", args.agree_sheets)
    peer = untiled_in_child(paths, method, work / f"untiled_{method}.laz")
    report, seconds = tiled(paths[0].parent, method, work / f"tiled_{method}_small.laz", args.tile, args.workers)
    ka, la = labels_by_position([work / f"untiled_{method}.laz"])
    kb, lb = labels_by_position([work / f"tiled_{method}_small.laz"])
    assert np.array_equal(ka, kb), "tiled and untiled outputs hold different points"
    same = la == lb
    print(f"  agreement ({args.agree_sheets}x{args.agree_sheets} sheets, {len(la):,} points; tile {report.tile_size:g} m, "
          f"buffer {report.buffer:g} m): {100 * same.mean():.4f} % of all points, {int((~same).sum())} differ "
          f"(every point lies inside a buffer that covers the declared reach)")
    print(f"  peer: untiled curbside ground (whole mosaic in memory): {peer['seconds']:.1f} s, "
          f"{peer['points'] / peer['seconds'] / 1e6:.2f} M pts/s, peak RSS {peer['rss_mib']:.0f} MiB; "
          f"tiled on {args.workers} workers: {seconds:.1f} s ({peer['seconds'] / seconds:.2f}x the untiled speed)")


def throughput(method: str, args, work: Path) -> dict:
    paths = replicate(AHN_TILE, work / f"mosaic_{args.sheets}", args.sheets)
    out = work / (f"tiled_{method}.laz" if args.merged else f"tiled_{method}")
    if args.merged:
        import shutil

        shutil.rmtree(out.with_name(out.name + ".tiles"), ignore_errors=True)  # no resume: every tile runs
    cpu0 = time.process_time()
    report, seconds = tiled(paths[0].parent, method, out, args.tile, args.workers)
    driver_cpu = time.process_time() - cpu0
    own, child = rss_mib()
    peaks = sorted(report.worker_peaks.values(), reverse=True)[:args.workers]
    worker_peak = (peaks[0] if peaks else report.peak_rss) / 2 ** 20
    together = own + sum(peaks) / 2 ** 20  # the driver and the tile workers' peaks: a bound on the run's RSS at any moment
    process_cpu = report.process_cpu_seconds or report.cpu_seconds
    print(f"  throughput ({args.sheets}x{args.sheets} sheets, {report.points:,} points, {report.tiles} tiles of "
          f"{report.tile_size:g} m + {report.buffer:g} m buffer, {args.workers} workers): {seconds:.1f} s = "
          f"{report.points / seconds / 1e6:.2f} M pts/s wall; {report.points / report.cpu_seconds / 1e6:.2f} M pts per "
          f"CPU-second of the jobs ({report.cpu_seconds:.1f} CPU s), {report.points / process_cpu / 1e6:.2f} M pts per "
          f"CPU-second of every process ({process_cpu:.1f} CPU s: driver and workers, start-up included); LAZ read + "
          f"LAZ write; bucket {report.seconds['bucket']:.1f} s, tiles {report.seconds['tiles']:.1f} s; peak RSS driver "
          f"{own:.0f} MiB, largest worker {max(worker_peak, child):.0f} MiB, driver + workers {together:.0f} MiB; "
          f"failed tiles {len(report.failed)}")
    if args.merged:
        print(f"  merged into one LAZ ({out}): merge {report.seconds['merge']:.1f} s wall; the driver (planning and "
              f"merging) used {driver_cpu:.1f} CPU s of the {process_cpu:.1f}")
    load = os.getloadavg()[0]
    print(f"  (load average {load:.1f} on {os.cpu_count()} cores while it ran: wall figures are shared-machine figures)")
    return {"seconds": seconds, "points": report.points, "workers": args.workers, "cpu_seconds": process_cpu}


def phases(method: str, args, work: Path) -> None:
    """CPU seconds per phase of one tiled run in this process (no profiler: each phase's function is
    wrapped with a process-time clock): how much is the LAZ codec (the ceiling) and how much the rest."""
    import collections
    import functools

    from laspy._compression import lazrsbackend

    from curbside.ground import smrf
    from curbside.pipeline import spill, stages, tileio, worker

    spent = collections.Counter()

    def clock(owner, name, label):
        inner = getattr(owner, name)

        @functools.wraps(inner)
        def timed(*a, **k):
            c0 = time.process_time()
            try:
                return inner(*a, **k)
            finally:
                spent[label] += time.process_time() - c0
        setattr(owner, name, timed)

    clock(lazrsbackend.LazrsPointReader, "read_n_points", "LAZ decompression")
    clock(lazrsbackend.LazrsPointWriter, "write_points", "LAZ compression")
    clock(spill, "bucket_file", "bucketing, whole (decompression included)")
    clock(worker, "_process_tile", "tile, whole (read, label, write, compression)")
    clock(spill, "reduce_ring", "bucketing: reduced ring")
    clock(tileio, "read_tile_records", "tile: read spilled records")
    clock(tileio, "write_core", "tile: write core (compression included)")
    clock(stages.GroundStage, "label", "tile: stage label (filter included)")
    clock(smrf, "_largest_slopes", "SMRF openings")
    paths = replicate(AHN_TILE, work / f"mosaic_{args.sheets}", args.sheets)
    tiled(replicate(AHN_TILE, work / "mosaic_2", 2)[0].parent, method, work / "phases_warm", args.tile, 1)  # numba caches
    spent.clear()
    c0 = time.process_time()
    report, seconds = tiled(paths[0].parent, method, work / f"phases_{method}", args.tile, 1)
    cpu = time.process_time() - c0
    codec = spent["LAZ decompression"] + spent["LAZ compression"]
    print(f"  phases ({args.sheets}x{args.sheets} sheets, {report.points:,} points, in this process): {cpu:.2f} CPU s = "
          f"{report.points / cpu / 1e6:.2f} M pts per CPU-second; LAZ codec {codec:.2f} s ({100 * codec / cpu:.0f} %: "
          f"the ceiling is {report.points / codec / 1e6:.2f} M pts per CPU-second with nothing else)")
    for label, value in sorted(spent.items(), key=lambda kv: -kv[1]):
        print(f"    {label:42s} {value:6.2f} CPU s  {value / report.points * 1e6:.3f} us per point")


def dask_vs_local(method: str, args, work: Path) -> None:
    """Local pool and Dask LocalCluster, alternated ``--rounds`` times (the machine's load changes by
    the minute): the best wall time of each, and the CPU seconds of the jobs (load-independent)."""
    import distributed

    from curbside import provenance

    paths = replicate(AHN_TILE, work / f"mosaic_{args.dask_sheets}", args.dask_sheets)
    record = provenance.record(["scale_bench"], None)
    times = {"local": [], "dask": []}
    cpu = {"local": [], "dask": []}
    with distributed.LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        for _ in range(args.rounds):
            r, s = tiled(paths[0].parent, method, work / "dask_local", args.tile, args.workers, provenance=record)
            times["local"].append(s)
            cpu["local"].append(r.cpu_seconds)
            r, s = tiled(paths[0].parent, method, work / "dask_cluster", args.tile, 1, cluster.scheduler_address,
                         provenance=record)
            times["dask"].append(s)
            cpu["dask"].append(r.cpu_seconds)

    def digests(folder):
        return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.glob("tile_*.laz"))}

    same = digests(work / "dask_local") == digests(work / "dask_cluster")
    print(f"  Dask LocalCluster ({args.workers} worker processes) vs local pool on {args.dask_sheets}x{args.dask_sheets} "
          f"sheets, {args.rounds} alternated rounds: wall dask {', '.join(f'{t:.1f}' for t in times['dask'])} s, local "
          f"{', '.join(f'{t:.1f}' for t in times['local'])} s; best-of ratio {min(times['dask']) / min(times['local']):.3f} "
          f"(target <= 1.15); jobs' CPU dask {min(cpu['dask']):.1f} s vs local {min(cpu['local']):.1f} s "
          f"(ratio {min(cpu['dask']) / min(cpu['local']):.3f}); output tiles byte-identical: {same}")


def simulate_blocks(args, work: Path) -> None:
    """The ALS simulator at scale: AHN-like blocks of growing area, streamed to disk, each in a fresh
    process (its own peak RSS and CPU time): the CPU seconds per million points stay flat if the cost
    is linear in the scene."""
    import json

    for length, margin in ((500.0, 230.0), (1000.0, 480.0)):
        code = f"""
import json, resource, time
from curbside.simulate.als import ALSParams, simulate_als
from curbside.simulate.scene import generate_street
t0 = time.perf_counter()
survey = simulate_als(generate_street(3, {length}), 3, ALSParams(margin={margin}))
survey.write({str(work / f"als_{int(length)}")!r})
use = resource.getrusage(resource.RUSAGE_SELF)
a = survey.area
print(json.dumps({{"seconds": time.perf_counter() - t0, "cpu": use.ru_utime + use.ru_stime, "rss_gib": use.ru_maxrss / 2 ** 20,
                  "points": survey.meta()["points"], "km2": (a["along"][1] - a["along"][0]) * (a["across"][1] - a["across"][0]) / 1e6}}))
"""
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        r = json.loads(done.stdout.strip().splitlines()[-1])
        print(f"  ALS block {r['km2']:.3f} km2 (seed 3, street {length:g} m, margin {margin:g} m): {r['points']:,} points in "
              f"{r['seconds']:.0f} s wall, {r['cpu']:.0f} CPU s = {r['cpu'] / r['points'] * 1e6:.1f} CPU s per M points, "
              f"peak RSS {r['rss_gib']:.2f} GiB")


def on_paper(rates: dict, args) -> None:
    """Whole-of-AHN extrapolation from the measured per-worker throughput."""
    print("on paper, the whole of AHN:")
    for method, r in rates.items():
        # per worker: the measured points per CPU-second (what one dedicated core does), and the wall rate
        # per worker on this shared machine as the pessimistic bound
        for label, per_worker in (("per CPU-second", r["points"] / r["cpu_seconds"]),
                                  ("per worker, shared-machine wall", r["points"] / r["seconds"] / r["workers"])):
            core_hours = args.ahn_points / per_worker / 3600
            hours = ", ".join(f"{core_hours / cores:,.1f} h on {cores}" for cores in (64, 256, 1024))
            print(f"  {method}: {per_worker / 1e6:.3f} M pts {label} -> {args.ahn_points:.2e} points = "
                  f"{core_hours:,.0f} core-hours: {hours} Dask workers")
    print("  the cluster run is the same command: curbside pipeline run ahn.json --scheduler tcp://HOST:8786 "
          "(or DASK_SCHEDULER_ADDRESS), with the AHN sheets on a file system every worker sees")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sheets", type=int, default=20, help="throughput mosaic: N x N AHN copies (43,536 points each)")
    parser.add_argument("--agree-sheets", type=int, default=8, help="agreement / untiled-peer mosaic: N x N copies")
    parser.add_argument("--dask-sheets", type=int, default=12, help="Dask vs local mosaic: N x N copies")
    parser.add_argument("--tile", type=float, default=512.0,
                        help="tile size, m (512, the engine's default: its buffered grid is 3.1 x the core's area, "
                             "256 m's is 6.3 x, and the openings' cost follows the grid)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=2, help="alternated local/Dask rounds")
    parser.add_argument("--methods", default="smrf,csf")
    parser.add_argument("--phases", action="store_true", help="also time the run's phases (LAZ codec vs the rest) "
                        "in this process, on the --sheets mosaic")
    parser.add_argument("--merged", action="store_true", help="throughput: write one merged LAZ (the tiles streamed "
                        "into it) instead of a folder of tiles, and report the merge's share")
    parser.add_argument("--skip", default="", help="comma list of parts to skip: agreement,throughput,dask,simulate")
    parser.add_argument("--ahn-points", type=float, default=6.4e11,
                        help="points of the national AHN: AHN4 covers the ~33,900 km2 of Dutch land at 10-14 "
                             "first returns/m2 specified and about 19 points/m2 delivered with all returns "
                             "(an assumption, stated here; pass your own)")
    parser.add_argument("--smrf-preset", choices=("bench", "airborne-tiled"), default="bench",
                        help="SMRF settings: bench (slope 0.1, the paper's filter otherwise; every earlier figure) or "
                             "airborne-tiled (curbside.ground.params.AIRBORNE_TILED_SMRF, what a tiled --preset airborne runs)")
    parser.add_argument("--work", type=Path, default=Path(os.environ.get("TMPDIR", "/tmp")) / "curbside_scale")
    args = parser.parse_args()
    if not AHN_TILE.exists():
        print(f"the AHN sample is not at {AHN_TILE}; nothing to measure")
        return 1
    args.work.mkdir(parents=True, exist_ok=True)
    if args.smrf_preset == "airborne-tiled":
        import dataclasses

        from curbside.ground.params import AIRBORNE_TILED_SMRF, SMRFParams

        METHODS["smrf"] = {f.name: getattr(AIRBORNE_TILED_SMRF, f.name) for f in dataclasses.fields(SMRFParams)
                           if getattr(AIRBORNE_TILED_SMRF, f.name) != f.default}
    print(f"machine: {platform.node()}, {os.cpu_count()} cores, python {platform.python_version()}")
    skip = set(filter(None, args.skip.split(",")))
    rates = {}
    for method in args.methods.split(","):
        print(f"{method} (parameters {METHODS[method]}):")
        if "agreement" not in skip:
            agreement(method, args, args.work)
        if "throughput" not in skip:
            rates[method] = throughput(method, args, args.work)
        if "dask" not in skip:
            dask_vs_local(method, args, args.work)
        if args.phases:
            phases(method, args, args.work)
    if rates:
        on_paper(rates, args)
    if "simulate" not in skip:
        print("simulator:")
        simulate_blocks(args, args.work)
    return 0


if __name__ == "__main__":
    sys.exit(main())
