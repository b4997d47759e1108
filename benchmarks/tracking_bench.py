"""Tracker speed: curbside's batched trackers (UKF, EKF, KF) against the AB3DMOT-style per-track
loop (one filterpy KalmanFilter object per track, AB3DMOT's own code shape), on the same input:
25 objects per frame moving on curved paths, detections with the issue's noise, 1,000 frames.

    .venv/bin/python benchmarks/tracking_bench.py [--frames 1000] [--objects 25 3] [--kitti LABEL_DIR]

Prints frames per second of each and the ratio to the peer, for each object count (25: the issue's
target of >= 1,000 frames/s; 3: about what a KITTI tracking frame holds, where per-frame overheads
weigh most). With ``--kitti`` also on the KITTI tracking sequences' noisy detections (the issue's
protocol, noise seed 10), the trackers as ``curbside evaluate tracking --kitti`` runs them.
"""
from __future__ import annotations

import argparse
import time

import numpy as np


def synthetic_frames(n_frames: int, n_objects: int, seed: int = 0):
    """Detections of ``n_objects`` cars and pedestrians on smooth curved paths, 0.1 s apart."""
    rng = np.random.default_rng(seed)
    start = rng.uniform([-40, -40], [40, 40], (n_objects, 2))
    speed = rng.uniform(1, 12, n_objects)
    heading0 = rng.uniform(-np.pi, np.pi, n_objects)
    turn = rng.normal(0, 0.1, n_objects)
    size = np.where(rng.random(n_objects)[:, None] < 0.6, [4.0, 1.8, 1.5], [0.8, 0.7, 1.75])
    classes = ["Car" if s[0] > 2 else "Pedestrian" for s in size]
    frames = []
    t = np.arange(n_frames) * 0.1
    for k in range(n_frames):
        head = heading0 + turn * t[k]
        # position: integral of speed along the turning heading
        x = start[:, 0] + np.where(np.abs(turn) > 1e-6, speed / np.where(turn == 0, 1, turn) * (np.sin(head) - np.sin(heading0)), speed * np.cos(head) * t[k])
        y = start[:, 1] + np.where(np.abs(turn) > 1e-6, -speed / np.where(turn == 0, 1, turn) * (np.cos(head) - np.cos(heading0)), speed * np.sin(head) * t[k])
        boxes = np.column_stack([x, y, np.full(n_objects, 0.8), head, size])
        boxes[:, :2] += rng.normal(0, 0.2, (n_objects, 2))
        boxes[:, 3] += rng.normal(0, 0.1, n_objects)
        frames.append((k, boxes, classes, rng.uniform(0.4, 1.0, n_objects)))
    return frames


def time_run(fn, frames, repeat: int = 3) -> tuple[float, float]:
    """(frames/s of wall time, frames/s of this process's CPU time), best of ``repeat`` runs: on a
    shared host the CPU time is the steadier figure."""
    wall = cpu = np.inf
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn(frames)
        wall, cpu = min(wall, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    return len(frames) / wall, len(frames) / cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--objects", type=int, nargs="+", default=[25, 3])
    parser.add_argument("--kitti", metavar="LABEL_DIR", help="KITTI tracking label_02 folder: time on its noisy detections too")
    args = parser.parse_args()
    for n_objects in args.objects:
        bench(args.frames, n_objects)
    if args.kitti:
        bench_kitti(args.kitti)


def bench_kitti(label_dir) -> None:
    """Time the declared tracker and the AB3DMOT-style baseline (both costs) on KITTI's noisy detections."""
    from curbside.evaluation.tracking import noisy_detections, read_kitti_sequences
    from curbside.tracking.baseline import run_ab3dmot
    from curbside.tracking.tracker import track_frames

    sequences = [list(noisy_detections(t, 10).frames()) for t in read_kitti_sequences(label_dir).values()]
    track_frames(sequences[0][:20])  # load the compiled kernels before timing

    def each(run):
        return lambda _: [run(f) for f in sequences]

    n = sum(len(f) for f in sequences)
    results = {"curbside ukf (declared, KITTI-tuned)": time_run(each(track_frames), [None] * n),
               "AB3DMOT-style per-track numpy KF (3D IoU)": time_run(each(run_ab3dmot), [None] * n),
               "AB3DMOT-style per-track numpy KF (distance)": time_run(each(lambda f: run_ab3dmot(f, cost="distance")), [None] * n)}
    peer = "AB3DMOT-style per-track numpy KF (3D IoU)"
    print(f"KITTI tracking {label_dir}: {n} frames of noisy detections (noise seed 10)")
    for name, (fps, cpu_fps) in results.items():
        print(f"  {name:48s} {fps:8.0f} frames/s ({cpu_fps:6.0f} CPU)   x{fps / results[peer][0]:.1f} vs peer "
              f"(x{cpu_fps / results[peer][1]:.1f} CPU)")


def bench(n_frames: int, n_objects: int) -> None:
    """Time every tracker on ``n_frames`` frames of ``n_objects`` objects and print the table."""
    from curbside.tracking.baseline import run_ab3dmot
    from curbside.tracking.filters import FilterParams
    from curbside.tracking.tracker import TrackerParams, preset_params, track_frames

    frames = synthetic_frames(n_frames, n_objects)
    for name in ("ukf", "ekf", "kf"):
        track_frames(frames[:20], TrackerParams(filter=name))  # load the compiled kernels before timing
    results = {}
    for name in ("ukf", "ekf", "kf"):
        results[f"curbside {name} (batched)"] = time_run(lambda f, n=name: track_frames(f, TrackerParams(filter=n)), frames)
    # the UAV preset: tracks live 100 frames unseen, two-stage association, offline stitching and gap filling
    results["curbside ukf (--preset uav)"] = time_run(lambda f: track_frames(f, *preset_params("uav")), frames)
    # the 11-D constant turn rate and acceleration model (--f-motion ctra) in both nonlinear filters
    for name in ("ukf", "ekf"):
        ctra = (TrackerParams(filter=name), FilterParams(motion="ctra"))
        track_frames(frames[:20], *ctra)
        results[f"curbside {name} (batched, --f-motion ctra)"] = time_run(lambda f, c=ctra: track_frames(f, *c), frames)
    # the KITTI protocol's baseline (numpy KF per track) and, where installed, AB3DMOT's own filterpy one: the peer
    peer = "AB3DMOT-style per-track numpy KF (3D IoU)"
    results[peer] = time_run(lambda f: run_ab3dmot(f), frames, repeat=1)
    try:
        import filterpy  # noqa: F401

        peer = "AB3DMOT-style per-track filterpy KF (3D IoU)"
        results[peer] = time_run(lambda f: run_ab3dmot(f, use_filterpy=True), frames, repeat=1)
    except ImportError:
        pass
    print(f"{n_frames} frames, {n_objects} objects per frame (wall time; CPU time of this process)")
    for name, (fps, cpu_fps) in results.items():
        print(f"  {name:48s} {fps:8.0f} frames/s ({cpu_fps:6.0f} CPU)   x{fps / results[peer][0]:.1f} vs peer "
              f"(x{cpu_fps / results[peer][1]:.1f} CPU)")


if __name__ == "__main__":
    main()
