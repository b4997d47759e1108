"""Speed and memory of the smartphone workflow (seed paper 002), peers in the same run.

    .venv/bin/python benchmarks/harmonise_bench.py --phone-dir DIR --als DIR/als.laz [--points 100000000]

1. harmonise end to end: a big phone scan (a simulated scan already in EPSG:7415, replicated with
   plan offsets to ``--points``) against the ALS tile (replicated with the same offsets): read
   LAZ, vote, write COPC + DTM, in a fresh process; wall and CPU time, points/s, peak RSS. Beside
   it, in the same run, a plain laspy LAZ -> LAZ copy of the same scan (the I/O floor) and the
   harmonisation without the COPC writer (the output thrown away), so the stages can be told apart.
   The baseline writes into WORK/out_baseline, this tree into WORK/out; ``--compare WORK/out_baseline
   WORK/out`` then checks that both are the same product (points, attributes, DTM).
   ``--baseline-src DIR`` times a second curbside tree end to end in the same run (before/after a
   change), e.g. this tree with the COPC writer of an older commit::

       rm -rf /tmp/base && mkdir /tmp/base && cp -r src /tmp/base/ && git show COMMIT:src/curbside/io/copc.py > /tmp/base/src/curbside/io/copc.py
       ... --baseline-src /tmp/base/src
2. register: ``Registration.apply`` (rigid transform + the drift correction in time) over the
   scan's points, points/s; the registration is a real fit (``register_scan``) on the phone scan.
3. voxel grid 0.1 m (1 M points), statistical outlier filter (1 M points, k 20, 2 sigma),
   point-to-plane ICP (100 k points, normals given): curbside against Open3D on the same arrays.

The machine is shared: wall times swing with the load, CPU times less; both are printed.

Session 20 (tree 8552e9f, seed 901's scan replicated to 100 M points, load 12-13): 154.0 CPU-s in the
harmonising process plus 32.9 in the LAZ decoder child = 0.54 M points per CPU-second, peak RSS 1.75
GiB, 30.7 of the 188 CPU-s in the kernel (2.4 M page faults). Per thread (sampled from /proc) and per
function (thread_time): main 73.6 s, of it the COPC octree kernel 37.0 (26.5 ns per point and level, 9.5
levels per point in a 2.8 M-point spill cell), spilling 13.4, gathers 7.0, packing 6.7; the lazrs
compressor's threads 42.0; the vote thread 36.7 (push_scan 16.8, DTM 4.0, unpacking 3.6); decoder 32.9.
The codec alone, one thread on the same records (/work/data/s20/io/codec7.py): decode 0.23 + encode
0.25 us per point = 2.1 M points per CPU-second, 4.2 M points/s on 2 cores, so 2 M points/s is not held
back by the codec here: the rest costs about 1.1 us per point. Peers (``--skip harmonise no_copc
laz_copy register``, OMP_NUM_THREADS=1, load 6.3, after 83e3a2a), CPU s curbside / Open3D: voxel grid
0.053 / 0.065 (0.81; 0.129 / 0.080 in a run at load 8-10 before the grid anchor took its min/max by column),
statistical outlier filter 8.36 / 9.21 (0.91), point-to-plane ICP 0.483 / 0.413 (1.17). End to end at
01b08d5 (load 9.8 -> 5.5): 135.1 CPU-s = 0.74 M points per CPU-second, peak RSS 1.78 GiB, the product
identical to 8552e9f's (``--compare``: records in file order, DTM).
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np


def _cpu() -> float:
    """CPU seconds of this process and of its children that have ended (the LAZ decoder the
    harmonisation forks: ``curbside.io.las.iter_las_chunks(prefetch=True)``)."""
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + kids.ru_utime + kids.ru_stime


def _timed(fn, *args):
    t0, c0 = time.perf_counter(), _cpu()
    out = fn(*args)
    return out, time.perf_counter() - t0, _cpu() - c0


def _in_child(queue, name, args, src=None):
    """Run one measurement in a fresh process so its peak RSS is its own (``src``: a curbside source
    folder imported instead of the installed one)."""
    if src:
        sys.path.insert(0, src)
    fn = globals()[name]
    load = os.getloadavg()[0]
    result, wall, cpu = _timed(fn, *args)
    # the decoder child's own peak (it shares the parent's pages until it writes, so the two
    # peaks overlap and their sum is an upper bound)
    child_peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 2**20
    queue.put({"result": result, "wall_s": wall, "cpu_s": cpu, "peak_rss_gib": _peak_rss_gib(),
               "child_peak_rss_gib": child_peak, "load_start": load, "load_end": os.getloadavg()[0]})


def _peak_rss_gib() -> float:
    """This process's own peak RSS (VmHWM): getrusage's ru_maxrss survives exec, so a spawned child
    would report its parent's peak."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 2**20
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def fresh(name, *args, src=None) -> dict:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_in_child, args=(queue, name, args, src))
    proc.start()
    while True:  # a child that dies (out of disk, killed) puts nothing: do not wait for it forever
        try:
            out = queue.get(timeout=5)
            break
        except Exception:  # queue.Empty
            if not proc.is_alive():
                raise SystemExit(f"{name} failed in its child process (exit {proc.exitcode}); see its traceback above")
    proc.join()
    return out


# -- inputs --------------------------------------------------------------------------------------
def national_phone(phone_dir: Path, dst: Path) -> Path:
    """The simulated phone scan in EPSG:7415 through the simulator's true transform (drift removed)."""
    import curbside
    from curbside.simulate.phone import load_transform

    if dst.exists():
        return dst
    ph = curbside.read(phone_dir / "phone.laz")
    m, drift, crs = load_transform(phone_dir / "transform.json")
    ph.xyz = drift.remove(ph.xyz, ph["gps_time"]) @ m[:3, :3].T + m[:3, 3]
    ph.crs = curbside.cloud._as_crs(crs)
    ph.meta.pop("las_offsets", None)
    curbside.write(ph, dst)
    return dst


def replicate(src: Path, dst: Path, copies: int, step: float, limit: int | None = None, box=None) -> Path:
    """``copies`` copies of a file side by side (x offsets of ``step`` m), streamed; at most ``limit`` points."""
    import laspy

    if dst.exists():
        return dst
    with laspy.open(str(src)) as reader:
        header = reader.header
        las = reader.read()
    if box is not None:
        keep = (las.x >= box[0]) & (las.y >= box[1]) & (las.x <= box[2]) & (las.y <= box[3])
        las.points = las.points[np.asarray(keep)]
    n = len(las.points)
    tmp = dst.with_suffix(".tmp.laz")
    written = 0
    raw_x = np.asarray(las.points.array["X"]).astype(np.int64)
    shift = int(round(step / header.scales[0]))
    with laspy.open(str(tmp), mode="w", header=header) as out:
        for k in range(copies):
            pts = las.points.copy()
            # the stored integer X: ``pts.x = ...`` on a packed record only sets a Python attribute
            # (the copies then all lay on top of each other)
            pts.array["X"] = raw_x + k * shift
            take = n if limit is None else min(n, limit - written)
            if take <= 0:
                break
            out.write_points(pts[:take])
            written += take
    os.replace(tmp, dst)
    return dst


# -- measurements (run in fresh processes) -------------------------------------------------------
def run_harmonise(scan: str, als: str, out: str, write: bool) -> dict:
    from curbside.harmonise.pipeline import FileInputs, harmonise_files

    if write:
        r = harmonise_files(FileInputs(Path(scan), [Path(als)]), out, sample_points=50_000)
        return {"points_in": sum(v["points"] for v in r.counts.values()), "written": r.extra["points_written"],
                "scan_points": r.counts[0]["points"]}
    return harmonise_no_copc(scan, als)


def harmonise_no_copc(scan: str, als: str) -> dict:
    """The same harmonisation with the output stream consumed and dropped (no COPC, no DTM)."""
    import curbside
    from curbside.harmonise import HarmoniseParams, Weights
    from curbside.harmonise.engine import Schema, VoxelHarmoniser
    from curbside.harmonise.sources import source_for
    from curbside.harmonise.voxel import VoxelGrid
    from curbside.harmonise.workflow import _run, area_box, national_in_area, peek

    p = HarmoniseParams()
    s = peek(scan)
    box = area_box(s.bounds, p.area_margin)
    nat = national_in_area(als, box, p.chunk_points)
    nat_src = source_for(nat, 1, als, "national")
    harm = VoxelHarmoniser(source_for(s.first, 0, scan, "scan"), [(nat_src, nat)], Schema([s.first, nat]), p, Weights(),
                           VoxelGrid(p.voxel_size, tuple(np.round(s.bounds[0] / p.voxel_size) * p.voxel_size)), True)
    n = 0
    for out in _run(harm, curbside.iter_chunks(scan, p.chunk_points), lambda: iter(())):
        n += len(out)
    return {"points_out": n, "scan_points": harm.counts[0]["points"]}


def laz_copy(src: str, dst: str) -> dict:
    import laspy

    n = 0
    with laspy.open(src) as reader, laspy.open(dst, mode="w", header=reader.header) as writer:
        for chunk in reader.chunk_iterator(2_000_000):
            writer.write_points(chunk)
            n += len(chunk)
    return {"points": n}


def register_apply(registration_json: str, scan: str) -> dict:
    """Registration.apply over every point of ``scan`` (read first; only the apply is timed)."""
    import curbside
    from curbside.registration import Registration

    reg = Registration.from_json(json.loads(Path(registration_json).read_text())["registration"])
    cloud = curbside.read(scan)
    t = cloud["gps_time"]
    _, wall, cpu = _timed(lambda: [reg.apply(cloud.xyz[a:a + 2_000_000], t[a:a + 2_000_000])
                                   for a in range(0, len(cloud), 2_000_000)])
    return {"points": len(cloud), "apply_wall_s": wall, "apply_cpu_s": cpu}


COMPARE_CHUNK = 1_000_000


def _record_hashes(array: np.ndarray) -> np.ndarray:
    """A 64-bit polynomial hash of each packed record's bytes (uint64 arithmetic wraps)."""
    raw = array.view(np.uint8).reshape(len(array), array.dtype.itemsize)
    h = np.zeros(len(array), np.uint64)
    prime = np.uint64(1099511628211)
    for j in range(raw.shape[1]):
        h = h * prime + raw[:, j].astype(np.uint64) + np.uint64(1)
    return h


def compare_copc(a, b) -> dict:
    """Stream both files: byte-identity in file order, and an order-free fingerprint of the records
    (count, sum and sum of squares of their hashes), so 100 M points need no sort in memory."""
    import laspy

    out = {"points": [0, 0], "same_layout": None, "in_order": True}
    prints = [np.zeros(2, np.uint64), np.zeros(2, np.uint64)]
    with laspy.open(f"{a}/harmonised.copc.laz") as ra, laspy.open(f"{b}/harmonised.copc.laz") as rb:
        out["same_layout"] = ra.header.point_format.dtype() == rb.header.point_format.dtype()
        for k, (ca, cb) in enumerate(zip(ra.chunk_iterator(COMPARE_CHUNK), rb.chunk_iterator(COMPARE_CHUNK))):
            xa, xb = ca.array, cb.array
            out["in_order"] &= bool(out["same_layout"] and xa.tobytes() == xb.tobytes())
            for side, arr in enumerate((xa, xb)):
                h = _record_hashes(arr)
                prints[side] += np.array([h.sum(dtype=np.uint64), (h * h).sum(dtype=np.uint64)], np.uint64)
                out["points"][side] += len(arr)
        out["points"] = [int(ra.header.point_count), int(rb.header.point_count)]
    out["same_records"] = bool(out["points"][0] == out["points"][1] and out["same_layout"]
                               and np.array_equal(prints[0], prints[1]))
    out["in_order"] &= out["points"][0] == out["points"][1]
    return out


def compare_outputs(a, b) -> bool:
    """Print whether two harmonise output folders hold the same product (``--compare``); True when
    the points and the DTM are the same (the files' provenance VLRs may differ: they name the run)."""
    import rasterio

    c = compare_copc(a, b)
    with rasterio.open(f"{a}/dtm.tif") as x, rasterio.open(f"{b}/dtm.tif") as y:
        dtm = bool(np.array_equal(x.read(1), y.read(1))) and x.transform == y.transform and x.crs == y.crs
    print(f"compare {a} / {b}: points {c['points'][0]:,} vs {c['points'][1]:,}; record layout same: {c['same_layout']}")
    print(f"  records byte-identical in file (octree node) order: {c['in_order']}")
    print(f"  same records in any order (fingerprint of record hashes): {c['same_records']}")
    print(f"  DTM heights, transform and CRS identical: {dtm}")
    return c["same_records"] and dtm


# -- against Open3D --------------------------------------------------------------------------------
def _has_open3d() -> bool:
    import importlib.util

    return importlib.util.find_spec("open3d") is not None


def peers(xyz: np.ndarray) -> list[dict]:
    import open3d as o3d

    from curbside.clean import OutlierParams, remove_outliers
    from curbside.harmonise.voxel import voxel_downsample
    from curbside.registration import apply_transform, estimate_normals, icp_point_to_plane

    rng = np.random.default_rng(0)
    rows = []
    one_m = xyz[rng.choice(len(xyz), 1_000_000, replace=False)]
    local = one_m - one_m.mean(axis=0)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(local))
    voxel_downsample(local[:1000], 0.1)  # compile the numba kernels outside the timing
    ours, w_ours, c_ours = _timed(voxel_downsample, local, 0.1)
    theirs, w_o3d, c_o3d = _timed(pc.voxel_down_sample, 0.1)
    rows.append(_row("voxel grid 0.1 m, 1 M points", w_ours, c_ours, w_o3d, c_o3d, f"{len(ours)} vs {len(theirs.points)} voxels"))
    params = OutlierParams(method="statistical", k=20, std_ratio=2.0)
    keep, w_ours, c_ours = _timed(remove_outliers, local, params)
    (_, idx), w_o3d, c_o3d = _timed(pc.remove_statistical_outlier, 20, 2.0)
    rows.append(_row("statistical outlier filter k 20, 2 sigma, 1 M points", w_ours, c_ours, w_o3d, c_o3d,
                     f"{int((~keep).sum())} vs {len(local) - len(idx)} removed"))
    dst = local[rng.choice(len(local), 100_000, replace=False)]
    normals = estimate_normals(dst)
    angle = np.radians(1.0)
    T_true = np.array([[np.cos(angle), -np.sin(angle), 0, 0.05], [np.sin(angle), np.cos(angle), 0, -0.03],
                       [0, 0, 1, 0.02], [0, 0, 0, 1]])
    src = apply_transform(np.linalg.inv(T_true), dst) + rng.normal(0, 0.003, dst.shape)
    (T_ours, _), w_ours, c_ours = _timed(icp_point_to_plane, src, dst, normals, None, 0.2, 30)
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(dst))
    target.normals = o3d.utility.Vector3dVector(normals)
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
    est = o3d.pipelines.registration.TransformationEstimationPointToPlane()
    crit = o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=30)
    res, w_o3d, c_o3d = _timed(o3d.pipelines.registration.registration_icp, source, target, 0.2, np.eye(4), est, crit)
    err_ours = np.abs(T_ours[:3, 3] - T_true[:3, 3]).max()
    err_o3d = np.abs(np.asarray(res.transformation)[:3, 3] - T_true[:3, 3]).max()
    rows.append(_row("point-to-plane ICP, 100 k points (normals given)", w_ours, c_ours, w_o3d, c_o3d,
                     f"translation error {err_ours * 1000:.2f} vs {err_o3d * 1000:.2f} mm"))
    return rows


def _row(name, w_ours, c_ours, w_o3d, c_o3d, note) -> dict:
    # the CPU ratio is the figure a shared machine does not move much (the wall ratio is mostly queueing there)
    return {"task": name, "curbside_wall_s": w_ours, "curbside_cpu_s": c_ours, "open3d_wall_s": w_o3d,
            "open3d_cpu_s": c_o3d, "ratio_wall": w_ours / w_o3d, "ratio_cpu": c_ours / c_o3d, "note": note}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--phone-dir", type=Path, required=True, help="a `curbside simulate phone` folder")
    ap.add_argument("--als", type=Path, required=True, help="the ALS tile of the same seed (`curbside simulate als`)")
    ap.add_argument("--registration", type=Path, help="a harmonise report.json with a registration (for the apply rate)")
    ap.add_argument("--points", type=int, default=20_000_000, help="scan points to harmonise (default 20 M)")
    ap.add_argument("--work", type=Path, default=Path("/tmp/harmonise_bench"), help="folder for the big inputs")
    ap.add_argument("--baseline-src", type=Path,
                    help="another curbside src folder (e.g. this tree with an older io/copc.py) whose end-to-end run is "
                         "timed in the same run, as 'baseline'; both trees are warmed on 1 M points first (numba caches)")
    ap.add_argument("--skip", nargs="*", default=[], choices=["harmonise", "no_copc", "laz_copy", "register", "peers"],
                    help="parts to leave out (no_copc, laz_copy: the two reference runs beside the end-to-end one)")
    ap.add_argument("--compare", nargs=2, type=Path, metavar=("DIR_A", "DIR_B"),
                    help="only compare two output folders (e.g. WORK/out_baseline WORK/out after a --baseline-src run): "
                         "the same points and attributes (in file order and in any order) and the same DTM")
    if argv is None and "--compare" in sys.argv:  # --compare needs none of the inputs
        for req in ap._actions:
            req.required = False
    args = ap.parse_args(argv)
    if args.compare:
        return 0 if compare_outputs(*args.compare) else 1
    args.work.mkdir(parents=True, exist_ok=True)
    import curbside

    base = national_phone(args.phone_dir, args.work / "phone_national.laz")
    import laspy

    with laspy.open(str(base)) as r:
        n0, lo, hi = r.header.point_count, r.header.mins, r.header.maxs
    copies = int(np.ceil(args.points / n0))
    step = float(np.ceil(hi[0] - lo[0]) + 10.0)
    scan = replicate(base, args.work / f"phone_{args.points}.laz", copies, step, args.points)
    box = (lo[0] - 5, lo[1] - 5, hi[0] + 5, hi[1] + 5)
    als = replicate(args.als, args.work / f"als_x{copies}.laz", copies, step, box=box)
    report = {"machine": f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}", "points": args.points}
    end_to_end = (str(scan), str(als), str(args.work / "out"), True)
    runs = [("end_to_end", "harmonise end to end (COPC + DTM)", "run_harmonise", end_to_end, None),
            ("no_copc", "harmonise, output dropped", "run_harmonise", (str(scan), str(als), "", False), None),
            ("laz_copy", "laspy LAZ -> LAZ copy (I/O floor)", "laz_copy", (str(scan), str(args.work / "copy.laz")), None)]
    if args.baseline_src and "harmonise" not in args.skip:
        src = str(args.baseline_src.resolve())
        # its own output folder, so the two products can be compared afterwards (--compare)
        base_out = (str(scan), str(als), str(args.work / "out_baseline"), True)
        runs.insert(0, ("baseline", f"baseline ({src}) end to end (COPC + DTM)", "run_harmonise", base_out, src))
        warm = replicate(base, args.work / "phone_warm_1000000.laz", 1, step, 1_000_000)
        for tree in (src, None):
            fresh("run_harmonise", str(warm), str(als), str(args.work / "out_warm"), True, src=tree)
    report["harmonise"] = {}
    for key, name, fn, fn_args, src in runs:
        if key in args.skip or (key != "laz_copy" and "harmonise" in args.skip):
            continue
        r = fresh(fn, *fn_args, src=src)
        n = copies * n0 if args.points is None else min(args.points, copies * n0)
        print(f"{name}: {n:,} scan points, wall {r['wall_s']:.1f} s ({n / r['wall_s'] / 1e6:.2f} M points/s), "
              f"CPU {r['cpu_s']:.1f} s ({n / r['cpu_s'] / 1e6:.2f} M points/s), peak RSS {r['peak_rss_gib']:.2f} GiB "
              f"(decoder child {r['child_peak_rss_gib']:.2f} GiB), load {r['load_start']:.1f} -> {r['load_end']:.1f}",
              flush=True)
        report["harmonise"][key] = r
        (args.work / "harmonise_bench.json").write_text(json.dumps(report, indent=1, default=str))
    if "register" not in args.skip and args.registration:
        r = fresh("register_apply", str(args.registration), str(scan))
        res = r["result"]
        print(f"register (Registration.apply, drift in time): {res['points']:,} points, "
              f"{res['points'] / res['apply_wall_s'] / 1e6:.1f} M points/s wall, "
              f"{res['points'] / res['apply_cpu_s'] / 1e6:.1f} M points/s CPU")
        report["register"] = r
    if "peers" not in args.skip and not _has_open3d():
        print("peers skipped: Open3D is not installed (pip install open3d, the bench extra)")
    elif "peers" not in args.skip:
        rows = peers(curbside.read(base).xyz)
        for row in rows:
            print(f"{row['task']}: curbside {row['curbside_wall_s']:.3f} s (CPU {row['curbside_cpu_s']:.3f}), Open3D "
                  f"{row['open3d_wall_s']:.3f} s (CPU {row['open3d_cpu_s']:.3f}), ratio curbside/Open3D wall {row['ratio_wall']:.2f}, "
                  f"CPU {row['ratio_cpu']:.2f}; {row['note']}")
        report["peers"] = rows
    (args.work / "harmonise_bench.json").write_text(json.dumps(report, indent=1, default=str))
    print(f"machine: {report['machine']}; report {args.work / 'harmonise_bench.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
