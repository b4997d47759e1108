"""Inference speed of the learned detectors (PV-RCNN style; pointrcnn: cluster proposals + learned canonical
refinement) on 38k-point UAV frames.

    python benchmarks/learned_detector_bench.py          # packaged weights, session 17's test frames, 2 threads
    python benchmarks/learned_detector_bench.py --frames DIR --threads 2 --weights-pvrcnn w.pt
    python benchmarks/learned_detector_bench.py --threads 1,2 --rounds 3 --only baseline,pointrcnn   # 1 vs 2 threads

Runs each detector over the same frames (a warm-up frame first), with ``torch.set_num_threads``
= --threads (a list is timed in turn per detector and round, so that each count sees the same load),
and prints per detector: wall time per frame, frames/s, and CPU seconds per frame (process time; on a shared machine wall time also counts other people's jobs, CPU time does not:
CPU seconds / threads is the wall time on idle cores when the threads are kept busy). The peer in
the same run is curbside's training-free baseline; the ratio is learned / baseline wall time.
The issue's target: >= 5 frames/s on 2 CPU cores.
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np


def frame_paths(folder: Path, count: int) -> list[Path]:
    paths = sorted(folder.rglob("velodyne/*.bin"))
    if not paths:
        raise SystemExit(f"{folder}: no velodyne/*.bin below it")
    return paths[:count]


def time_detector(det, frames: list[np.ndarray]) -> dict:
    det.predict(frames[0])  # warm-up: allocator, oneDNN kernels
    wall, cpu, found = [], [], 0
    for pts in frames:
        t, c = time.perf_counter(), time.process_time()
        found += len(det.predict(pts))
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return {"wall": float(np.mean(wall)), "cpu": float(np.mean(cpu)), "boxes": found / len(frames)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=Path, default=Path("/work/data/s17/uav/test"), help="folder with velodyne/*.bin below it")
    ap.add_argument("--count", type=int, default=20, help="frames timed")
    ap.add_argument("--threads", default="2", help="torch threads, or a comma list (1,2): each detector is timed with "
                                                   "each count in turn, so that all see the same load")
    ap.add_argument("--rounds", type=int, default=1, help="times over the list (the figures are the mean of the rounds)")
    ap.add_argument("--only", default=None, help="comma list of the labels timed (e.g. baseline,pointrcnn)")
    ap.add_argument("--weights-pvrcnn", default=None, help="weights file (default: packaged)")
    ap.add_argument("--weights-pointrcnn", default=None, help="weights file (default: packaged)")
    args = ap.parse_args()

    import torch

    from curbside.detection import get_detector

    counts = [int(t) for t in args.threads.split(",")]
    frames = [np.fromfile(p, dtype=np.float32).reshape(-1, 4).astype(np.float64) for p in frame_paths(args.frames, args.count)]
    print(f"{len(frames)} frames from {args.frames}, {np.mean([len(f) for f in frames]):,.0f} points each; "
          f"torch threads {counts}, {args.rounds} round(s); load average at the start {os.getloadavg()[0]:.1f}")
    # pointrcnn with its default test-time views, with one view (as it ran before the views), and with the
    # optional third proposal pass for cars
    detectors = {"baseline": lambda t: get_detector("baseline")}
    for name, weights, options in (("pvrcnn", args.weights_pvrcnn, {}), ("pointrcnn", args.weights_pointrcnn, {}),
                                   ("pointrcnn", args.weights_pointrcnn, {"views": 1}),
                                   ("pointrcnn", args.weights_pointrcnn, {"car_cell": 0.25})):
        label = name + "".join(f" {k}={v}" for k, v in options.items())
        detectors[label] = lambda t, name=name, weights=weights, options=options: get_detector(name, weights=weights, threads=t, **options)
    if args.only:
        detectors = {k: v for k, v in detectors.items() if k in args.only.split(",")}
    results: dict = {}
    for _ in range(args.rounds):
        for label, make in detectors.items():
            for t in counts:
                torch.set_num_threads(t)
                try:
                    det = make(t)
                except Exception as exc:  # no packaged weights yet: say so and time the others
                    print(f"{label}: skipped ({exc})")
                    break
                results.setdefault((label, t), []).append(time_detector(det, frames))
    print(f"load average at the end {os.getloadavg()[0]:.1f}")
    for (label, t), runs in results.items():
        r = {k: float(np.mean([run[k] for run in runs])) for k in runs[0]}
        base = np.mean([run["wall"] for run in results[("baseline", t)]]) if ("baseline", t) in results else float("nan")
        print(f"{label:24s} threads {t}  {1000 * r['wall']:7.1f} ms/frame  {1 / r['wall']:6.2f} frames/s  CPU {1000 * r['cpu']:7.1f} "
              f"ms/frame ({1 / r['cpu']:6.2f} frames per CPU-s)  {r['boxes']:.1f} boxes/frame  wall ratio vs baseline "
              f"{r['wall'] / base:5.2f}")


if __name__ == "__main__":
    main()
