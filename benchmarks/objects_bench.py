"""Object stage speed: segmentation + features + classification of a full scan, and features alone.

    .venv/bin/python benchmarks/objects_bench.py [--threads 2]

Peers timed on the same input in the same run: scikit-learn's DBSCAN clustering of the non-ground
points (the usual Euclidean-clustering alternative to raster segmentation), and a per-object loop
of numpy eigen-decompositions (what feature code usually looks like) against curbside's
vectorised features. Targets: the whole scan under 0.3 s on 2 cores; 1,000 objects' features
under 50 ms.
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

SCAN = Path(__file__).resolve().parents[2] / "shared" / "data" / "semantickitti" / "sequences" / "00" / "velodyne" / "000000.bin"


CPU = {}


def best_of(fn, repeat=5):
    """Best wall time of ``repeat`` runs (and, in CPU[fn], its process CPU time: on a busy machine
    the wall time also counts other programs' turns).

    Parameters
    ----------
    fn : callable
        Called with no arguments.
    repeat : int, optional
        Runs.

    Returns
    -------
    tuple of (float, object)
        The best wall seconds and the last run's result.
    """
    times, cpus = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    CPU[fn.__name__ if fn.__name__ != "<lambda>" else id(fn)] = min(cpus)
    return min(times), out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--scan", default=str(SCAN))
    args = ap.parse_args()
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ.setdefault(var, str(args.threads))

    import numpy as np

    from curbside.objects.classify import classify_cloud, load_model
    from curbside.objects.features import object_features
    from curbside.objects.segment import SegmentParams, segment_objects

    params = SegmentParams()
    if Path(args.scan).is_file():
        xyz = np.fromfile(args.scan, dtype=np.float32).reshape(-1, 4)[:, :3].astype(np.float64)
        source = args.scan
    else:  # a synthetic scan of the same size, so the script runs without the shared data
        rng = np.random.default_rng(0)
        xyz = np.column_stack([rng.uniform(-40, 40, 124_668), rng.uniform(-40, 40, 124_668), rng.normal(-1.7, 0.03, 124_668)])
        source = "synthetic plane"
    model = load_model()
    classify_cloud(xyz, model, params)  # warm-up: imports, numba caches
    def whole():
        return classify_cloud(xyz, model, params)

    t_all, result = best_of(whole)
    t_seg, seg = best_of(lambda: segment_objects(xyz, params))
    t_feat, feats = best_of(lambda: object_features(xyz, seg.instance, seg.n_objects, params.cell_size, seg.height_above_ground))
    print(f"scan {source}: {len(xyz):,} points, {result.n_objects} objects, {args.threads} threads, "
          f"load average {os.getloadavg()[0]:.1f}")
    print(f"  curbside segmentation + features + classification: {1000 * t_all:7.1f} ms wall, "
          f"{1000 * CPU['whole']:.1f} ms CPU (target < 300 ms)")
    print(f"    segmentation {1000 * t_seg:.1f} ms, features {1000 * t_feat:.1f} ms")

    from sklearn.cluster import DBSCAN

    non_ground = xyz[seg.instance > 0]
    t_db, _ = best_of(lambda: DBSCAN(eps=0.3, min_samples=5, n_jobs=args.threads).fit(non_ground[:, :2]), repeat=2)
    print(f"  peer: sklearn DBSCAN (eps 0.3 m, plan) on the same {len(non_ground):,} non-ground points: "
          f"{1000 * t_db:7.1f} ms; curbside segmentation is {t_db / t_seg:.1f}x faster (ground filter included)")

    # 1,000 objects: replicate the scan's objects with offsets until there are 1,000.
    rng = np.random.default_rng(1)
    ids = np.unique(seg.instance[seg.instance > 0])
    pieces, inst = [], []
    k = 0
    while k < 1000:
        for i in ids:
            if k >= 1000:
                break
            p = xyz[seg.instance == i]
            pieces.append(p + np.array([rng.uniform(-1e3, 1e3), rng.uniform(-1e3, 1e3), 0]))
            inst.append(np.full(len(p), k + 1))
            k += 1
    P = np.vstack(pieces)
    I = np.concatenate(inst)
    def features_1000():
        return object_features(P, I, 1000, params.cell_size)

    t_f, f = best_of(features_1000)

    def loop():
        out = []
        order = np.argsort(I, kind="stable")
        bounds = np.r_[0, np.cumsum(np.bincount(I)[1:])]
        Ps = P[order]
        for a, b in zip(bounds[:-1], bounds[1:]):
            q = Ps[a:b]
            out.append(np.linalg.eigvalsh(np.cov(q.T)))
        return out

    t_loop, _ = best_of(loop, repeat=3)
    print(f"  features of 1,000 objects ({len(P):,} points): curbside {1000 * t_f:.1f} ms wall, "
          f"{1000 * CPU['features_1000']:.1f} ms CPU (target < 50 ms, "
          f"{len(f.names)} features); per-object numpy loop (eigenvalues only) {1000 * t_loop:.1f} ms, "
          f"ratio {t_loop / t_f:.1f}x")


if __name__ == "__main__":
    main()
