"""Simulator speed: one VLP-16 frame against a >= 200-object street, a whole 1 km ride, and the
airborne (ALS) survey at scale.

Peer of the frame: the same rays cast by brute force in vectorised numpy (every ray against every
primitive, no grid; the ground by the same marching kernel), so the ratio shows what the grid and
the numba kernels buy. Goals: a frame under 20 ms, a 1 km ride (2500 frames) under a minute.

ALS at scale (``--als``): ``curbside simulate als --seed 3 --length 5800`` as a user types it,
and AHN-like corridor blocks of 0.25 and 1 km2 through the API, each in a fresh process (its own
wall, CPU and peak RSS); CPU seconds per million points stay flat when the cost is linear in the
scene. There is no ALS peer installed (HELIOS++ is not in the environment); ``--before SRC`` runs
the same commands with another curbside source tree (``git archive REV src``) as the peer, e.g.
the bounding-box survey that preceded the corridor one.

    .venv/bin/python benchmarks/simulate_bench.py [--ride-length 1000] [--no-ride] [--threads N]
    .venv/bin/python benchmarks/simulate_bench.py --als [--als-only] [--before /path/to/old/src --before-lengths 800]

One model for all sensors (``--sensors``, issue 14): the packaged classifier (``curbside.semantic.classify``,
what ``curbside roads --method learned`` labels a frame with) on simulated VLP-16 (bicycle) and HDL-64E
(car) frames of seeds it was not trained on (the packaged model is trained on real scans only: its
header names them), written and read back as a user's KITTI files; road (road + marking) and
sidewalk IoU per sensor over all frames, and per seed, with each sensor's simulation and
classification time per frame. One frame per seed by default: two frames of one ride are one
scene, so more seeds say more than more frames.

    .venv/bin/python benchmarks/simulate_bench.py --sensors [--seeds 3001,...,3006] [--sim-frames 0] [--model M.joblib]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np


def brute_force_objects(pf, origins, dirs):
    """Nearest primitive hit per ray, testing all primitives (numpy, chunked over primitives).

    Parameters
    ----------
    pf : (P, 9) array
        Primitives (type, centre x y z, extents x y z, cos and sin of the yaw).
    origins, dirs : (R, 3) arrays
        Ray origins and unit directions.

    Returns
    -------
    (R,) array
        Range to the nearest hit, inf where none.
    """
    best = np.full(len(origins), np.inf)
    for p in pf:
        typ, cx, cy, cz, ex, ey, ez, c, s = p
        r = origins - [cx, cy, cz]
        px, py, pz = r[:, 0] * c + r[:, 1] * s, -r[:, 0] * s + r[:, 1] * c, r[:, 2]
        vx, vy, vz = dirs[:, 0] * c + dirs[:, 1] * s, -dirs[:, 0] * s + dirs[:, 1] * c, dirs[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            if typ == 0:
                t1 = np.stack([(-ex - px) / vx, (-ey - py) / vy, (-ez - pz) / vz])
                t2 = np.stack([(ex - px) / vx, (ey - py) / vy, (ez - pz) / vz])
                tn = np.nanmax(np.minimum(t1, t2), axis=0)
                tf = np.nanmin(np.maximum(t1, t2), axis=0)
                t = np.where((tn <= tf) & (tn > 1e-6), tn, np.inf)
            elif typ == 1:
                a = vx * vx + vy * vy
                b = px * vx + py * vy
                cc = px * px + py * py - ex * ex
                disc = b * b - a * cc
                t = (-b - np.sqrt(np.maximum(disc, 0))) / a
                z = pz + t * vz
                t = np.where((disc >= 0) & (t > 1e-6) & (np.abs(z) <= ez), t, np.inf)
                for cap in (ez, -ez):  # the flat ends
                    tc = (cap - pz) / vz
                    hx, hy = px + tc * vx, py + tc * vy
                    t = np.minimum(t, np.where((tc > 1e-6) & (hx * hx + hy * hy <= ex * ex), tc, np.inf))
            else:
                qx, qy, qz, wx, wy, wz = px / ex, py / ey, pz / ez, vx / ex, vy / ey, vz / ez
                a = wx * wx + wy * wy + wz * wz
                b = qx * wx + qy * wy + qz * wz
                cc = qx * qx + qy * qy + qz * qz - 1
                disc = b * b - a * cc
                t = (-b - np.sqrt(np.maximum(disc, 0))) / a
                t = np.where((disc >= 0) & (t > 1e-6) & (cc > 0), t, np.inf)
        best = np.minimum(best, t)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ride-length", type=float, default=1000.0, help="length of the timed ride, m (default 1000)")
    ap.add_argument("--no-ride", action="store_true", help="time the single frame only")
    ap.add_argument("--threads", type=int, default=None, help="numba threads (default: all cores)")
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--als", action="store_true", help="also time the ALS survey at scale")
    ap.add_argument("--als-only", action="store_true", help="time the ALS survey at scale only")
    ap.add_argument("--als-lengths", default="5800", help="street lengths for `curbside simulate als --seed 3`, m")
    ap.add_argument("--blocks", default="0.25,1", help="corridor blocks through the API, km2 (as wide as long: 1 km2 is 1 km of street, 500 m each side)")
    ap.add_argument("--before", default=None, help="another curbside src tree to time on --before-lengths (the peer)")
    ap.add_argument("--before-lengths", default="800", help="street lengths timed with both trees, m")
    ap.add_argument("--work", default=None, help="folder for the ALS outputs (default: a temporary one)")
    ap.add_argument("--sensors", action="store_true", help="only score the packaged classifier on simulated VLP-16 and HDL-64 frames")
    ap.add_argument("--seeds", default="3001,3002,3003,3004,3005,3006", help="street and ride seeds of --sensors")
    ap.add_argument("--sim-frames", default="0", help="frames of each ride scored by --sensors (comma list)")
    ap.add_argument("--model", default=None, help="model file scored by --sensors (default: the packaged one)")
    args = ap.parse_args()
    if args.sensors:
        one_model_all_sensors(args)
        return
    if args.als or args.als_only:
        als_at_scale(args)
        if args.als_only:
            return
    frame_and_ride(args)


def frame_and_ride(args) -> None:
    """One VLP-16 frame against the brute-force peer, and a whole ride.

    Parameters
    ----------
    args : argparse.Namespace
        The command line.
    """
    import numba

    from curbside.simulate.ride import RideParams, simulate_ride, vlp16_directions
    from curbside.simulate.scan import TRAINING_STREET
    from curbside.simulate.scene import generate_street

    if args.threads:
        numba.set_num_threads(args.threads)
    print(f"machine: {os.cpu_count()} cores, numba threads {numba.get_num_threads()}, load {os.getloadavg()[0]:.1f}")
    scene = generate_street(1, 420.0, TRAINING_STREET)
    n_obj = len(scene.objects) + len(scene.agents)
    print(f"scene: {scene.length:.0f} m, {len(scene.objects)} static objects + {len(scene.agents)} agents = {n_obj} objects, "
          f"{scene._pf.shape[0]} static primitives")
    ride = simulate_ride(scene, 1, RideParams(), n_frames=3)
    pose = ride.poses[1]
    dirs_s, _, _ = vlp16_directions(0.2)
    dirs = np.ascontiguousarray(dirs_s @ pose[:3, :3].T)
    origins = np.ascontiguousarray(np.broadcast_to(pose[:3, 3], dirs.shape))
    scene.raycast(origins, dirs, time=0.1)  # compile / load cache
    ts = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        hits = scene.raycast(origins, dirs, time=0.1)
        ts.append(time.perf_counter() - t0)
    t_frame = float(np.median(ts))
    print(f"one VLP-16 frame ({len(dirs)} rays, {hits.hit.mean() * 100:.0f} % hit): "
          f"median {t_frame * 1e3:.1f} ms, best {min(ts) * 1e3:.1f} ms wall (goal < 20 ms)")
    # CPU time on one thread is steadier than wall time on a shared machine
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    cpu = []
    for _ in range(max(5, args.repeat // 3)):
        t0 = time.process_time()
        scene.raycast(origins, dirs, time=0.1)
        cpu.append(time.process_time() - t0)
    numba.set_num_threads(threads)
    print(f"  the same on one thread: best {min(cpu) * 1e3:.1f} ms CPU time")
    ts_frame = []
    for k in range(3):
        t0 = time.perf_counter()
        ride.frame(k)
        ts_frame.append(time.perf_counter() - t0)
    print(f"one full frame (ray cast + noise + labels + Cloud): {np.median(ts_frame) * 1e3:.1f} ms")

    pf, _, _ = scene.primitives_at(0.1)
    t0 = time.perf_counter()
    ref = brute_force_objects(pf, origins, dirs)
    t_brute = time.perf_counter() - t0
    obj = hits.instance > 0
    agree = np.allclose(hits.distance[obj], ref[obj], atol=1e-6)
    print(f"peer, brute-force numpy over {len(pf)} primitives (objects only, no ground): {t_brute * 1e3:.0f} ms; "
          f"curbside is {t_brute / t_frame:.0f}x faster (object hits agree: {agree})")

    if args.no_ride:
        return
    params = RideParams(speed_min=4.0, speed_max=4.0)
    t0 = time.perf_counter()
    big = generate_street(2, args.ride_length + 10.0)
    t_scene = time.perf_counter() - t0
    ride = simulate_ride(big, 2, params)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        ride.write(tmp)
        t_ride = time.perf_counter() - t0
        size = sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(tmp) for f in fs)
    dist = ride.stations[-1] - ride.stations[0]
    print(f"ride: {ride.n_frames} frames over {dist:.0f} m at 4 m/s, 10 Hz: street generated in {t_scene:.1f} s, "
          f"frames simulated and written in {t_ride:.1f} s ({t_ride / ride.n_frames * 1e3:.1f} ms/frame, "
          f"{size / 1e6:.0f} MB) (goal: 1 km < 60 s)")



# one run in a fresh process: its own wall, CPU and peak RSS, and what the survey wrote
_RUNNER = """
import json, resource, sys, time
t0 = time.perf_counter()
{body}
use = resource.getrusage(resource.RUSAGE_SELF)
meta = json.load(open({out!r} + "/meta.json"))
print(json.dumps({{"seconds": time.perf_counter() - t0, "cpu": use.ru_utime + use.ru_stime,
                  "rss_gib": use.ru_maxrss / 2 ** 20, "points": meta["points"],
                  "km2": meta.get("surveyed_km2"), "density": meta["open_ground_density"],
                  "lines": meta["flight_lines"]}}))
"""
_CLI = "from curbside.cli.main import main\nassert main({argv!r}) == 0"
_BLOCK = """from curbside.simulate.als import ALSParams, simulate_als
from curbside.simulate.scene import generate_street
simulate_als(generate_street(3, {length}), 3, ALSParams(margin={margin})).write({out!r})"""


def _run(body: str, out: str, src: str | None = None) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    if src:
        env["PYTHONPATH"] = src
    code = _RUNNER.format(body=body, out=out)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    if done.returncode:
        raise SystemExit(f"ALS run failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _line(label: str, r: dict) -> str:
    km2 = f", {r['km2']:.3f} km2 surveyed" if r.get("km2") is not None else ""
    return (f"  {label}: {r['points']:,} points in {r['lines']} lines{km2}, density {r['density']:.1f}/m2; "
            f"{r['seconds']:.0f} s wall, {r['cpu']:.0f} s CPU = {r['cpu'] / r['points'] * 1e6:.2f} CPU s per M points, "
            f"peak RSS {r['rss_gib']:.2f} GiB")


def als_at_scale(args) -> None:
    """The 5.8 km street as a user simulates it, corridor blocks of growing area, and the peer tree.

    Parameters
    ----------
    args : argparse.Namespace
        The command line.
    """
    work = args.work or tempfile.mkdtemp(prefix="curbside_als_")
    print(f"ALS at scale (load {os.getloadavg()[0]:.1f}; outputs in {work}):")
    lengths = [float(x) for x in args.als_lengths.split(",") if x]
    for length in lengths:
        out = os.path.join(work, f"cli_{length:g}")
        argv = ["simulate", "als", "--seed", "3", "--length", f"{length:g}", "--out", out]
        print(_line(f"curbside {' '.join(argv[:-2])}", _run(_CLI.format(argv=argv), out)), flush=True)
    rates = []
    for km2 in (float(x) for x in args.blocks.split(",") if x):
        length = 1000.0 * km2 ** 0.5  # a corridor as wide as it is long: 500 m of street for 0.25 km2, 1 km for 1 km2
        out = os.path.join(work, f"block_{km2:g}")
        r = _run(_BLOCK.format(length=length, margin=length / 2, out=out), out)
        rates.append(r["cpu"] / r["points"])
        print(_line(f"block {km2:g} km2 (street {length:g} m, margin {length / 2:g} m)", r), flush=True)
    if len(rates) > 1:
        print(f"  CPU per M points, largest block / smallest: {rates[-1] / rates[0]:.2f} (1.00 = linear)")
    if args.before:
        for length in (float(x) for x in args.before_lengths.split(",") if x):
            runs = {}
            for tag, src in (("before", args.before), ("now", None)):
                out = os.path.join(work, f"{tag}_{length:g}")
                argv = ["simulate", "als", "--seed", "3", "--length", f"{length:g}", "--out", out]
                runs[tag] = _run(_CLI.format(argv=argv), out, src)
                print(_line(f"{tag}: curbside {' '.join(argv[:-2])}", runs[tag]), flush=True)
            print(f"  peer ({args.before}) / now on {length:g} m: wall {runs['before']['seconds'] / runs['now']['seconds']:.1f}x, "
                  f"CPU {runs['before']['cpu'] / runs['now']['cpu']:.1f}x, points {runs['before']['points'] / runs['now']['points']:.1f}x")


def one_model_all_sensors(args) -> None:
    """Road and sidewalk IoU of the packaged classifier on simulated frames of each sensor.

    Parameters
    ----------
    args : argparse.Namespace
        The command line.
    """
    from pathlib import Path

    import curbside
    from curbside.cli.simulate import ride_length
    from curbside.evaluation.roads import PointCounts
    from curbside.semantic import classify, load_model
    from curbside.simulate.params import SENSORS
    from curbside.simulate.ride import simulate_ride
    from curbside.simulate.scene import generate_street

    seeds = [int(v) for v in args.seeds.split(",")]
    frames = [int(v) for v in args.sim_frames.split(",")]
    model = load_model(args.model)
    scans = model.training.get("scans", [])
    print(f"{args.model or 'packaged model'}: trained on {len(scans)} scans ({', '.join(sorted(set(scans)))}), "
          f"{model.training.get('samples', '?')} voxels")
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="curbside_sensors_"))
    print(f"{'sensor':>6s} | {'seed':>5s} | {'points':>8s} | road IoU | sidewalk IoU | sim s/frame | classify s/frame")
    for sensor, params_cls in SENSORS.items():
        params = params_cls()
        total = PointCounts("curbside")
        sim_s = cls_s = 0.0
        for seed in seeds:
            t0 = time.perf_counter()
            scene = generate_street(seed, ride_length(max(frames) + 1, params))
            ride = simulate_ride(scene, seed, params, n_frames=max(frames) + 1)
            out = work / f"{sensor}_s{seed}"
            ride.write(out, frames=frames)
            sim_s += time.perf_counter() - t0
            counts, n = PointCounts("curbside"), 0
            for k in frames:
                cloud = curbside.read(out / "velodyne" / f"{k:06d}.bin")
                truth = np.fromfile(out / "labels" / f"{k:06d}.label", dtype="<u4") & 0xFFFF
                t0 = time.perf_counter()
                codes = classify(cloud, model)
                cls_s += time.perf_counter() - t0
                counts.add(codes, truth)
                total.add(codes, truth)
                n += len(cloud)
            r = counts.result()
            print(f"{sensor:>6s} | {seed:>5d} | {n:>8d} | {r['road']['iou']:8.3f} | {r['sidewalk']['iou']:12.3f} |", flush=True)
        r = total.result()
        n_frames = len(seeds) * len(frames)
        print(f"{sensor:>6s} | {'all':>5s} | {'':>8s} | {r['road']['iou']:8.3f} | {r['sidewalk']['iou']:12.3f} | "
              f"{sim_s / n_frames:11.2f} | {cls_s / n_frames:16.2f}", flush=True)
    print(f"frames under {work}")


if __name__ == "__main__":
    main()
