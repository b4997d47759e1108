"""Speed of applying a registration (drift-corrected, per point in time) and of ICP, with peers.

    python benchmarks/registration_bench.py [--points 6000000] [--icp-points 100000] [--sim DIR --corners FILE.npy]
    python benchmarks/registration_bench.py --command DIR [--corners FILE.npy] [--work OUT] [--baseline SRC]

Applying: curbside's numba kernel (drift removed per point, then the 4x4) against NumPy doing the
same arithmetic (np.interp per component, then the rotation), and against Open3D's
``PointCloud.transform`` applying a single 4x4 (no drift: less work, the floor). ICP: curbside's
point-to-point and point-to-plane against Open3D's ``registration_icp`` on the same clouds.
Prints points per second and the ratios. Open3D is optional (skipped when absent).

``--sim`` also times ``register_scan`` end to end on a ``curbside simulate phone`` folder (its
GNSS columns as control points; marking corners from ``--corners``, as saved by
``benchmarks/registration_eval.py --corner-cache``, so the markings stage is not timed): the fit
(coarse match, ICP, drift fit on the subsample, leave-one-out) and the application to every
point, each as points of the scan per second. Reading the file is not timed.

``--command`` with ``--baseline SRC`` (the ``src`` folder of a ``git archive`` export of an earlier
commit) times that tree too, in a child process on the same files in the same run, prints the
CPU ratio per stage and overall, and checks that both wrote the same coordinates (np.array_equal).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from curbside.registration import DriftModel, apply_corrected, estimate_normals, icp_point_to_plane, icp_point_to_point


def _best(fn, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def numpy_apply(M, drift, xyz, t):
    """The same correction in plain NumPy (the peer an analyst would write)."""
    d = np.column_stack([np.interp(t, drift.times, drift.coeffs[:, k]) for k in range(4)])
    q = xyz - d[:, :3]
    c, s = np.cos(d[:, 3]), np.sin(d[:, 3])
    p = np.column_stack([c * q[:, 0] + s * q[:, 1], -s * q[:, 0] + c * q[:, 1], q[:, 2]])
    return p @ M[:3, :3].T + M[:3, 3]


def bench_apply(n: int, rng) -> None:
    xyz = rng.uniform(-20, 20, (n, 3))
    t = np.sort(rng.uniform(0, 200, n))
    drift = DriftModel(0.0, 2.0, rng.normal(0, [0.02, 0.02, 0.2, 0.002], (101, 4)))
    M = np.eye(4)
    M[:3, 3] = [121000.0, 487000.0, 2.0]
    out = np.empty_like(xyz)
    apply_corrected(M, drift, xyz[:1000], t[:1000])  # compile / load the cached kernel
    ours = _best(lambda: apply_corrected(M, drift, xyz, t, out=out))
    c0 = time.process_time()
    apply_corrected(M, drift, xyz, t, out=out)
    ours_cpu = time.process_time() - c0
    ref = numpy_apply(M, drift, xyz, t)
    assert np.allclose(out, ref, atol=1e-9)
    peer = _best(lambda: numpy_apply(M, drift, xyz, t))
    print(f"apply registration, {n:,} points: curbside {n / ours / 1e6:.1f} M points/s ({ours:.3f} s; "
          f"{n / ours_cpu / 1e6:.1f} M points per CPU second); "
          f"numpy {n / peer / 1e6:.1f} M points/s ({peer:.3f} s); ratio {peer / ours:.1f}x")
    try:
        import open3d as o3d
    except ImportError:
        print("open3d not installed: its transform is not timed")
        return
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    o3 = _best(lambda: pc.transform(M))
    print(f"open3d PointCloud.transform (one 4x4, no drift), {n:,} points: {n / o3 / 1e6:.1f} M points/s ({o3:.3f} s); "
          f"curbside with drift / open3d without: {o3 / ours:.2f}x")


def bench_icp(n: int, rng) -> None:
    x, y = rng.uniform(-10, 10, n), rng.uniform(-10, 10, n)
    dst = np.column_stack([x, y, 0.3 * np.sin(0.5 * x) + 0.2 * np.cos(0.4 * y)])
    a = 0.03
    T = np.array([[np.cos(a), -np.sin(a), 0, 0.15], [np.sin(a), np.cos(a), 0, -0.1], [0, 0, 1, 0.05], [0, 0, 0, 1]])
    src = (dst - T[:3, 3]) @ T[:3, :3]
    normals = estimate_normals(dst, k=16)
    t_pp = _best(lambda: icp_point_to_point(src, dst, max_distance=0.5, max_iterations=30), 1)
    t_pl = _best(lambda: icp_point_to_plane(src, dst, normals, max_distance=0.5, max_iterations=30), 1)
    print(f"ICP on {n:,} points: curbside point-to-point {t_pp:.3f} s, point-to-plane {t_pl:.3f} s")
    try:
        import open3d as o3d
    except ImportError:
        return
    s, d = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src)), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(dst))
    d.normals = o3d.utility.Vector3dVector(normals)
    reg = o3d.pipelines.registration
    crit = reg.ICPConvergenceCriteria(max_iteration=30)
    o_pp = _best(lambda: reg.registration_icp(s, d, 0.5, np.eye(4), reg.TransformationEstimationPointToPoint(), crit), 1)
    o_pl = _best(lambda: reg.registration_icp(s, d, 0.5, np.eye(4), reg.TransformationEstimationPointToPlane(), crit), 1)
    print(f"open3d point-to-point {o_pp:.3f} s, point-to-plane {o_pl:.3f} s; ratio curbside/open3d "
          f"{t_pp / o_pp:.2f}x and {t_pl / o_pl:.2f}x")


def bench_register(sim, corners_file) -> None:
    """register_scan end to end on a simulated walk: fit, then apply to every point."""
    import curbside
    from curbside.registration import ControlPoints, read_control_points, register_scan

    gnss = read_control_points(sim / "control_points.csv", columns=("gnss_x", "gnss_y", "gnss_z"))
    control = ControlPoints(gnss.ids, gnss.xyz, gnss.crs)
    cloud = curbside.read(sim / "phone.laz")
    corners = np.load(corners_file)
    n = len(cloud)
    reg = register_scan(cloud, control, corners=corners)     # warm: numba kernel loaded, imports done
    reg.apply(cloud.xyz[:1000], cloud["gps_time"][:1000])
    t0, c0 = time.perf_counter(), time.process_time()
    reg = register_scan(cloud, control, corners=corners)
    fit, fit_cpu = time.perf_counter() - t0, time.process_time() - c0
    t0, c0 = time.perf_counter(), time.process_time()
    reg.apply(cloud.xyz, cloud["gps_time"])
    apply, apply_cpu = time.perf_counter() - t0, time.process_time() - c0
    # on a shared machine the wall clock mostly measures the queue for a core: the CPU seconds
    # (all threads of the process) are printed beside it
    print(f"register_scan on {sim.name} ({n:,} points): fit {fit:.1f} s wall, {fit_cpu:.1f} s CPU "
          f"({n / fit / 1e6:.2f} / {n / fit_cpu / 1e6:.2f} M points/s), apply {apply:.2f} s wall, {apply_cpu:.2f} s CPU "
          f"({n / apply / 1e6:.1f} / {n / apply_cpu / 1e6:.1f} M points/s); end to end {n / (fit + apply) / 1e6:.2f} M points/s "
          f"wall, {n / (fit_cpu + apply_cpu) / 1e6:.2f} per CPU second")


def bench_command(sim, corners_file, work, formats=("laz", "las")) -> dict:
    """``curbside register`` as the command runs it, stage by stage: read the scan, find the marking
    corners (or load ``corners_file``), fit, apply to every point, write; once from LAZ to LAZ and
    once from LAS to LAS. Wall and CPU seconds (all threads) of each stage, and the load average.
    Returns {format: [(stage, wall s, CPU s), ...]}."""
    import os

    import laspy

    import curbside
    from curbside.registration import ControlPoints, read_control_points, register_scan
    from curbside.registration.core import marking_corners

    work.mkdir(parents=True, exist_ok=True)
    las_in = work / "phone.las"
    if not las_in.exists():
        laspy.read(str(sim / "phone.laz")).write(str(las_in))
    gnss = read_control_points(sim / "control_points.csv", columns=("gnss_x", "gnss_y", "gnss_z"))
    control = ControlPoints(gnss.ids, gnss.xyz, gnss.crs)
    result = {}
    for fmt, src in (("laz", sim / "phone.laz"), ("las", las_in)):
        if fmt not in formats:
            continue
        rows, load = [], os.getloadavg()[0]
        result[fmt] = rows

        def stage(name, fn, *args):
            t0, c0 = time.perf_counter(), time.process_time()
            out = fn(*args)
            rows.append((name, time.perf_counter() - t0, time.process_time() - c0))
            return out

        cloud = stage(f"read {fmt.upper()}", curbside.read, src)
        corners = stage("marking corners" if corners_file is None else "marking corners (cached)",
                        (lambda: marking_corners(cloud)) if corners_file is None else (lambda: np.load(corners_file)))
        reg = stage("fit (register_scan)", register_scan, cloud, control, None, corners)
        out = stage("apply to every point", reg.apply_cloud, cloud)
        stage(f"write {fmt.upper()}", curbside.write, out, work / f"registered.{fmt}")
        n = len(cloud)
        wall, cpu = sum(r[1] for r in rows), sum(r[2] for r in rows)
        for name, w, c in rows:
            print(f"  {name:28s} wall {w:7.2f} s  CPU {c:7.2f} s  ({n / max(c, 1e-9) / 1e6:6.1f} M points per CPU second)")
        print(f"register {fmt.upper()} -> {fmt.upper()}, {n:,} points: wall {wall:.1f} s ({n / wall / 1e6:.2f} M points/s), "
              f"CPU {cpu:.1f} s ({n / cpu / 1e6:.2f} M points per CPU second); load {load:.1f} -> {os.getloadavg()[0]:.1f}",
              flush=True)
    return result


def compare_baseline(sim, corners_file, work, baseline, formats) -> None:
    """The same stages with the tree ``baseline`` (a child process), then this tree, in one run: the
    CPU ratio per stage and overall (baseline / this), and whether the written coordinates are equal."""
    import json
    import os
    import subprocess
    import sys

    import curbside

    code = ("import json, sys; from pathlib import Path; import curbside, registration_bench as b; "
            "a = json.loads(sys.argv[1]); print('package', Path(curbside.__file__).parent); "
            "r = b.bench_command(Path(a['sim']), Path(a['corners']) if a['corners'] else None, Path(a['work']), "
            "tuple(a['formats'])); print('RESULT ' + json.dumps(r))")
    job = json.dumps({"sim": str(sim), "corners": str(corners_file) if corners_file else None,
                      "work": str(work / "baseline"), "formats": list(formats)})
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(baseline), str(Path(__file__).parent)]))
    print(f"baseline tree {baseline}:", flush=True)
    out = subprocess.run([sys.executable, "-c", code, job], env=env, capture_output=True, text=True, check=True).stdout
    print("\n".join(line for line in out.splitlines() if not line.startswith("RESULT ")), flush=True)
    old = json.loads(next(line for line in out.splitlines() if line.startswith("RESULT "))[7:])
    print(f"this tree {Path(curbside.__file__).parent.parent}:", flush=True)
    new = bench_command(sim, corners_file, work, formats)
    for fmt in formats:
        for (name, _, c_old), (_, _, c_new) in zip(old[fmt], new[fmt]):
            print(f"  {fmt.upper()} {name:28s} CPU {c_old:7.2f} -> {c_new:7.2f} s ({c_old / max(c_new, 1e-9):.2f}x)")
        total_old, total_new = sum(r[2] for r in old[fmt]), sum(r[2] for r in new[fmt])
        same = np.array_equal(curbside.read(work / "baseline" / f"registered.{fmt}").xyz,
                              curbside.read(work / f"registered.{fmt}").xyz)
        print(f"{fmt.upper()} end to end CPU {total_old:.1f} -> {total_new:.1f} s: {total_old / total_new:.2f}x; "
              f"written coordinates equal: {same}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, default=6_000_000)
    ap.add_argument("--icp-points", type=int, default=100_000)
    ap.add_argument("--sim", type=Path, help="a `curbside simulate phone` folder: time register_scan end to end")
    ap.add_argument("--corners", type=Path, help="with --sim: its marking corners (.npy, local frame)")
    ap.add_argument("--command", type=Path, metavar="SIM",
                    help="time `curbside register` stage by stage on this `curbside simulate phone` folder (read, "
                         "markings, fit, apply, write; LAZ and LAS), with --corners: the corners loaded, not found")
    ap.add_argument("--work", type=Path, default=Path("/tmp/registration_bench"), help="with --command: output folder")
    ap.add_argument("--baseline", type=Path, metavar="SRC",
                    help="with --command: also time the tree whose package folder is SRC (an earlier commit's "
                         "`git archive` export's src), in the same run, and print the ratio")
    ap.add_argument("--formats", default="laz,las", help="with --command: laz, las or both (default laz,las)")
    args = ap.parse_args()
    if args.command is not None:
        formats = tuple(f.strip() for f in args.formats.split(",") if f.strip())
        if args.baseline is not None:
            compare_baseline(args.command, args.corners, args.work, args.baseline, formats)
        else:
            bench_command(args.command, args.corners, args.work, formats)
        return
    if (args.sim is None) != (args.corners is None):
        ap.error("--sim and --corners go together")
    rng = np.random.default_rng(0)
    bench_apply(args.points, rng)
    bench_icp(args.icp_points, rng)
    if args.sim is not None:
        bench_register(args.sim, args.corners)


if __name__ == "__main__":
    main()
