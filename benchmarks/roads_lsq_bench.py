"""The road-surface fit's least squares: curbside.roads.lsq (normal equations in one compiled pass)
against numpy.linalg.lstsq (LAPACK gelsd on the kept rows), on the fits a junction's frames make.

    .venv/bin/python benchmarks/roads_lsq_bench.py [--unique 8] [--repeat 5]

Both run the same trimmed fit (curbside.roads.split.fit_road_surface: envelope fit, robust refits,
three residual bands) on the same inputs; the script prints the time per fit of each, the ratio
and the largest coefficient difference.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))


def lstsq_rows(A, z, rows):
    """``fit_rows`` by numpy.linalg.lstsq on the copied rows (the code lsq replaced)."""
    return np.linalg.lstsq(A[rows], z[rows], rcond=None)[0]


def lstsq_band(A, z, coef, lo, hi):
    """``fit_band`` by numpy.linalg.lstsq on the rows whose residual lies in the band."""
    r = z - A @ coef
    keep = (r > lo) & (r < hi)
    if keep.sum() < 4:
        return coef.copy(), int(keep.sum())
    return np.linalg.lstsq(np.compress(keep, A, axis=0), z[keep], rcond=None)[0], int(keep.sum())


def numpy_fit(s, d, z, seed_band):
    """fit_road_surface with numpy.linalg.lstsq for every solve: the same trimmed fit, other solver."""
    from curbside.roads.surface import fit_road_surface

    return fit_road_surface(s, d, z, seed_band, solver=(lstsq_rows, lstsq_band))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--unique", type=int, default=8, help="frames of the simulated ride's junction")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    from roads_bench import make_frames

    from curbside.roads import split
    from curbside.roads.ride import ground_function

    calls = []
    original = split.fit_road_surface

    def record(s, d, z, seed_band):
        calls.append((s.copy(), d.copy(), z.copy(), seed_band))
        return original(s, d, z, seed_band)

    frames, source = make_frames(args.unique)
    ground = ground_function("csf")
    split.fit_road_surface = record
    try:
        for cloud in frames:
            split.split_frame(cloud, ground(cloud))
    finally:
        split.fit_road_surface = original
    print(f"{len(calls)} road-surface fits from {len(frames)} frames ({source}), "
          f"{np.mean([c[0].size for c in calls]):.0f} points each")
    worst = max(float(np.max(np.abs(original(*c) - numpy_fit(*c)))) for c in calls)

    def best_time(fn):
        for c in calls[:3]:
            fn(*c)
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            for c in calls:
                fn(*c)
            times.append((time.perf_counter() - t0) / len(calls))
        return min(times)

    t_ours, t_numpy = best_time(original), best_time(numpy_fit)
    print(f"curbside.roads.lsq: {1e6 * t_ours:.0f} us per fit; numpy.linalg.lstsq: {1e6 * t_numpy:.0f} us per fit; "
          f"ratio {t_numpy / t_ours:.2f}x; largest coefficient difference {worst:.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
