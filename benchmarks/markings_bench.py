"""Speed of the Clean and Markings stages beside their peers, on one simulated phone scan.

    .venv/bin/python benchmarks/markings_bench.py [--scan /work/data/markings/seed1/phone.laz] [--copies 1]

* top-down raster (mean RGB + height per 0.02 m pixel): curbside's chunked ``np.bincount`` against
  scipy's ``binned_statistic_2d`` (same means) and an ``np.add.at`` accumulation;
* statistical outlier removal (k = 8, 2 sigma) against Open3D's ``remove_statistical_outlier``
  (when Open3D is installed), with the share of points both flag the same;
* ``road_surface`` and ``extract_markings`` end to end.
``--copies N`` lays N shifted copies of the scan side by side (a larger scan, same content) to show
how the raster scales.  Wall and CPU seconds are printed; on a shared host the CPU time is steadier.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def _add_at_raster(xyz, rgb, res):
    lo = np.floor(xyz[:, :2].min(axis=0) / res) * res
    ij = ((xyz[:, :2] - lo) / res).astype(np.int64)
    nx, ny = ij.max(axis=0) + 1
    pix = ij[:, 1] * nx + ij[:, 0]
    sums = np.zeros((nx * ny, 4))
    count = np.zeros(nx * ny)
    np.add.at(count, pix, 1)
    np.add.at(sums, pix, np.column_stack([rgb, xyz[:, 2]]))
    return sums / np.maximum(count, 1)[:, None]


def main() -> int:
    import curbside
    from curbside.clean import OutlierParams, remove_outliers, road_surface
    from curbside.markings import extract_markings
    from curbside.markings.raster import rasterize

    ap = argparse.ArgumentParser()
    ap.add_argument("--scan", default="/work/data/markings/seed1/phone.laz")
    ap.add_argument("--copies", type=int, default=1)
    ap.add_argument("--sor-points", type=int, default=1_000_000)
    args = ap.parse_args()
    cloud = curbside.read(args.scan)
    if args.copies > 1:
        width = np.ptp(cloud.xyz[:, 0]) + 1.0
        cloud = curbside.Cloud.concat([cloud.transformed(translation=[k * width, 0, 0]) for k in range(args.copies)])
    xyz, rgb = cloud.xyz, cloud["rgb"]
    n = len(xyz)
    print(f"scan {args.scan} x{args.copies}: {n:,} points")

    r, w, c = _timed(lambda: rasterize(xyz, rgb, 0.02))
    print(f"raster 0.02 m  curbside bincount : {w:6.2f} s wall {c:6.2f} s CPU  ({n / c / 1e6:.1f} M points/CPU-s), "
          f"{r.shape[1]} x {r.shape[0]} px")
    from scipy.stats import binned_statistic_2d

    ny, nx = r.shape
    span = [[r.origin[0], r.origin[0] + nx * 0.02], [r.origin[1], r.origin[1] + ny * 0.02]]
    peer, w2, c2 = _timed(lambda: binned_statistic_2d(xyz[:, 0], xyz[:, 1], [rgb[:, 0], rgb[:, 1], rgb[:, 2], xyz[:, 2]],
                                                      "mean", bins=[nx, ny], range=span))
    a, b = np.nan_to_num(peer.statistic[0].T), np.nan_to_num(r.values[..., 0])
    same = float(np.mean(np.abs(a - b) <= 1.0))  # points on a pixel edge may fall either side
    print(f"raster 0.02 m  scipy binned_statistic_2d: {w2:6.2f} s wall {c2:6.2f} s CPU  ratio {c2 / c:.1f}x "
          f"(same mean red on {same:.2%} of the pixels)")
    _, w3, c3 = _timed(lambda: _add_at_raster(xyz, rgb, 0.02))
    print(f"raster 0.02 m  np.add.at          : {w3:6.2f} s wall {c3:6.2f} s CPU  ratio {c3 / c:.1f}x")

    sub = cloud.subset(np.random.default_rng(0).choice(n, min(args.sor_points, n), replace=False))
    keep, w, c = _timed(lambda: remove_outliers(sub, OutlierParams(method="statistical", k=8, std_ratio=2.0)))
    print(f"SOR k=8 2 sigma on {len(sub):,}  curbside cKDTree: {w:6.2f} s wall {c:6.2f} s CPU, {int((~keep).sum())} flagged")
    try:
        import open3d as o3d
    except ImportError:
        print("SOR Open3D: not installed (pip install open3d to compare)")
    else:
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(sub.xyz))
        (_, idx), w2, c2 = _timed(lambda: pc.remove_statistical_outlier(nb_neighbors=8, std_ratio=2.0))
        o3d_keep = np.zeros(len(sub), dtype=bool)
        o3d_keep[np.asarray(idx)] = True
        print(f"SOR k=8 2 sigma on {len(sub):,}  Open3D          : {w2:6.2f} s wall {c2:6.2f} s CPU, "
              f"{int((~o3d_keep).sum())} flagged; wall ratio {w / w2:.2f}x, same verdict on {np.mean(keep == o3d_keep):.4%}")
    if args.copies == 1:
        mask, w, c = _timed(lambda: road_surface(cloud))
        print(f"road_surface     : {w:6.2f} s wall {c:6.2f} s CPU ({n / c / 1e6:.1f} M points/CPU-s), {mask.mean():.1%} kept")
        res, w, c = _timed(lambda: extract_markings(cloud))
        print(f"extract_markings : {w:6.2f} s wall {c:6.2f} s CPU end to end; {res.summary()}; "
              + ", ".join(f"{k} {v:.2f} s" for k, v in res.timings.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
