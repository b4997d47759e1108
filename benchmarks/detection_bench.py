"""Detection speed, side by side with peers, in one run:

* exact rotated IoU: ``curbside.detection.boxes.iou_bev`` / ``iou_3d`` (numba polygon clipping)
  against shapely 2 (GEOS, vectorised) on the same random boxes; prints both times, the ratio and
  the largest difference;
* the training-free baseline: frames per second on 38k-point UAV frames (wall and CPU time; the
  issue asks >= 30 frames/s), against the same pipeline with scikit-learn's DBSCAN as the
  clustering step (the usual training-free choice) instead of curbside's grid labelling.

Frames come from the data set's test split (``--data``, default /work/data/uav) or, when absent,
from ``curbside simulate uav`` run here. Run:

    python benchmarks/detection_bench.py [--data /work/data/uav] [--frames 50] [--boxes 400]
"""
from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np

from curbside.detection.baseline import BaselineDetector, BaselineParams, fit_rectangle, ground_height
from curbside.detection.boxes import bev_corners, iou_3d, iou_bev


def random_boxes(n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    a = np.column_stack([rng.uniform(-20, 20, (n, 2)), rng.uniform(-1, 1, n), rng.uniform(0.4, 5, (n, 2)),
                         rng.uniform(0.5, 2, n), rng.uniform(-np.pi, np.pi, n)])
    b = a + np.column_stack([rng.normal(0, 1.0, (n, 3)), rng.normal(0, 0.2, (n, 3)).clip(-0.3, 0.3), rng.normal(0, 0.5, n)])
    return a, b


def shapely_iou_bev(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    import shapely

    pa = shapely.polygons(bev_corners(a))
    pb = shapely.polygons(bev_corners(b))
    inter = shapely.area(shapely.intersection(pa[:, None], pb[None, :]))
    union = shapely.area(pa)[:, None] + shapely.area(pb)[None, :] - inter
    return inter / union


def best_of(fn, repeat: int):
    """(result, shortest wall time of ``repeat`` runs): the least disturbed run on a shared host."""
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def bench_iou(n: int) -> None:
    rng = np.random.default_rng(0)
    a, b = random_boxes(n, rng)
    iou_bev(a[:2], b[:2])  # compile (or load numba's cache)
    mine, t_mine = best_of(lambda: iou_bev(a, b), 7)
    peer, t_peer = best_of(lambda: shapely_iou_bev(a, b), 3)
    _, t_3d = best_of(lambda: iou_3d(a, b), 7)
    print(f"rotated BEV IoU, {n} x {n} boxes: curbside {t_mine * 1e3:.1f} ms, shapely {t_peer * 1e3:.1f} ms, "
          f"ratio {t_peer / t_mine:.1f}x; largest difference {np.abs(mine - peer).max():.2e}; "
          f"3D IoU {t_3d * 1e3:.1f} ms (best of 7 / 3 runs)")


def load_frames(data: Path, count: int) -> list[np.ndarray]:
    if (data / "index.csv").is_file():
        from curbside.detection.dataset import load_frame, load_index

        return [load_frame(r)[0] for r in load_index(data, "test")[:count]]
    from curbside.simulate.scene import generate_street
    from curbside.simulate.uav import simulate_uav

    print(f"{data}: no data set; simulating {min(count, 5)} frames (seed 7)")
    flight = simulate_uav(generate_street(7, 200.0), 7, frames=min(count, 5))
    return [np.column_stack([f.cloud.xyz, f.cloud["reflectance"]]) for f in flight.frames]


def dbscan_pipeline(points: np.ndarray, p: BaselineParams) -> int:
    """The baseline's ground step, then scikit-learn DBSCAN clusters and the same rectangle fit per cluster."""
    from sklearn.cluster import DBSCAN

    pts = points[np.hypot(points[:, 0], points[:, 1]) <= p.max_range + 10.0]
    h = pts[:, 2] - ground_height(pts, p.ground_cell, p.ground_window)
    obj = pts[h > p.min_height]
    labels = DBSCAN(eps=2 * p.cluster_cell, min_samples=1).fit_predict(obj[:, :2])
    n = 0
    for k in np.unique(labels):
        members = obj[labels == k, :2]
        if 8 <= len(members) <= 2000:
            fit_rectangle(members, p.headings)
            n += 1
    return n


def time_frames(fn, frames) -> tuple[float, float]:
    fn(frames[0])  # warm
    w0, c0 = time.perf_counter(), time.process_time()
    for f in frames:
        fn(f)
    return (time.perf_counter() - w0) / len(frames), (time.process_time() - c0) / len(frames)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=Path("/work/data/uav"))
    parser.add_argument("--frames", type=int, default=50)
    parser.add_argument("--boxes", type=int, default=400)
    args = parser.parse_args()
    print(f"{platform.processor() or platform.machine()}, python {platform.python_version()}")
    bench_iou(args.boxes)
    frames = load_frames(args.data, args.frames)
    det = BaselineDetector()
    wall, cpu = time_frames(det.predict, frames)
    peer_wall, peer_cpu = time_frames(lambda f: dbscan_pipeline(f, det.params), frames)
    n_pts = np.mean([len(f) for f in frames])
    print(f"baseline detector, {len(frames)} frames of {n_pts:,.0f} points: {1 / wall:.1f} frames/s wall, "
          f"{1 / cpu:.1f} frames/s CPU ({cpu * 1e3:.1f} ms CPU per frame)")
    print(f"same pipeline with sklearn DBSCAN clustering: {1 / peer_wall:.1f} frames/s wall, {1 / peer_cpu:.1f} frames/s CPU; "
          f"ratio (CPU) {peer_cpu / cpu:.1f}x")


if __name__ == "__main__":
    main()
