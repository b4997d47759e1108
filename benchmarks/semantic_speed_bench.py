"""Speed of the learned per-point classifier (``curbside.semantic``, issue 14) on one HDL-64 scan,
against scikit-learn's forest inference, in one run on the same input:

* the forests: curbside's compiled evaluator (``semantic.model.CompiledForest``) against
  ``RandomForestClassifier.predict_proba`` on both stages' rows of the scan, with the check that
  the probabilities are bit-identical to scikit-learn's (n_jobs=1: trees summed in order);
* end to end (``semantic.classify``: read, features, both stages, its default smoothing, codes): curbside as shipped
  against the same chain with scikit-learn's ``predict_proba`` for the forests, with the check
  that both give the same labels, and the CPU time of each stage;
* the ground-connectivity search of the opt-in reach columns (``semantic.reach``, off in the
  packaged model): curbside's ``_kernels.grid_reach`` (one Dijkstra carrying cost, steps, length,
  climb and starting cell) against ``scipy.sparse.csgraph.dijkstra`` on the same 8-neighbour grid
  of the scan, which gives the cost alone (its time includes assembling the sparse graph, as the
  search needs it), with the check that both give the same costs.

Wall and CPU seconds (all threads of the process) are medians of ``--repeat`` runs; the load
average is printed, since the machine may be shared. numba kernels are compiled (and warmed)
before timing. Run:

    python benchmarks/semantic_speed_bench.py [--scan PATH.bin] [--repeat 7] [--workers 2] [--reach-only]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from curbside.io.kitti import read_bin
from curbside.semantic import _intensity, classify, load_model
from curbside.semantic import model as semantic_model
from curbside.semantic.context import stage_two_inputs
from curbside.semantic.features import compute_features
from curbside.semantic.labels import to_curbside_codes

SCAN = Path(__file__).resolve().parents[2] / "shared" / "data" / "semantickitti" / "sequences" / "00" / "velodyne" / "000000.bin"


def timed(fn, repeat: int) -> tuple[float, float, object]:
    """(median wall s, median CPU s, last result) of ``repeat`` calls of ``fn``.

    Parameters
    ----------
    fn : callable
        Called with no arguments.
    repeat : int
        Calls.

    Returns
    -------
    tuple of (float, float, object)
    """
    walls, cpus, result = [], [], None
    for _ in range(repeat):
        wall, cpu = time.perf_counter(), time.process_time()
        result = fn()
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
    return statistics.median(walls), statistics.median(cpus), result


class sklearn_forests:
    """Context in which ``estimator_proba`` uses scikit-learn's ``predict_proba`` (the peer)."""

    def __enter__(self):
        self.saved = semantic_model.compiled_forest
        semantic_model.compiled_forest = lambda estimator: None

    def __exit__(self, *exc):
        semantic_model.compiled_forest = self.saved


def forest_rows(model, scan, workers):
    """Both stages' float32 rows of ``scan`` (NaN as -1, as ``estimator_proba`` gives them).

    Parameters
    ----------
    model : SemanticModel
        A two-stage model.
    scan : Path
        A KITTI scan.
    workers : int
        Threads.

    Returns
    -------
    list of two (n, F) float32 arrays
    """
    cloud = read_bin(scan, labels=False)
    feats = compute_features(cloud.xyz, _intensity(cloud), model.feature_params, workers)
    proba = semantic_model.estimator_proba(model.estimator, feats.X, "rf", workers)
    rows2 = stage_two_inputs(feats.X, feats.centroids, proba, model.context_params)
    return [np.nan_to_num(np.asarray(r, dtype=np.float32), nan=-1.0) for r in (feats.X, rows2)]


def bench_forests(model, scan, repeat, workers) -> None:
    """Print the compiled forests against scikit-learn's predict_proba on both stages' rows of ``scan``.

    Parameters
    ----------
    model : SemanticModel
        A two-stage random-forest model.
    scan : Path
        A KITTI scan.
    repeat : int
        Runs per timing.
    workers : int
        Threads.
    """
    rows = forest_rows(model, scan, workers)
    print(f"forests: 2 stages x {len(model.estimator.estimators_)} trees, {len(rows[0]):,} voxel rows "
          f"({rows[0].shape[1]} and {rows[1].shape[1]} features)")
    for stage, (forest, X) in enumerate(zip((model.estimator, model.context_estimator), rows), start=1):
        compiled = semantic_model.CompiledForest.from_sklearn(forest)
        forest.n_jobs = 1
        exact = np.array_equal(compiled.predict_proba(X, workers), forest.predict_proba(X))
        lines = {}
        for jobs in sorted({1, workers}):
            forest.n_jobs = jobs
            lines[f"scikit-learn predict_proba, n_jobs={jobs}"] = timed(lambda: forest.predict_proba(X), repeat)[:2]
        for threads in sorted({1, workers}):
            lines[f"curbside CompiledForest, {threads} thread(s)"] = timed(lambda: compiled.predict_proba(X, threads), repeat)[:2]
        forest.n_jobs = 1
        print(f"  stage {stage}: probabilities bit-identical to scikit-learn's: {exact}")
        for name, (wall, cpu) in lines.items():
            print(f"    {name:42s} wall {wall:.3f} s  cpu {cpu:.3f} s")
        peer = lines[f"scikit-learn predict_proba, n_jobs={workers}"]
        ours = lines[f"curbside CompiledForest, {workers} thread(s)"]
        print(f"    ratio ({workers} workers) wall {peer[0] / ours[0]:.2f}x, cpu {peer[1] / ours[1]:.2f}x")


def stage_times(model, scan, repeat, workers) -> dict[str, tuple[float, float]]:
    """Median (wall, CPU) of each stage of classify on ``scan``.

    Parameters
    ----------
    model : SemanticModel
        A two-stage model.
    scan : Path
        A KITTI scan.
    repeat : int
        Runs per timing.
    workers : int
        Threads.

    Returns
    -------
    dict of str to (float, float)
        Stage name to (wall s, CPU s).
    """
    from curbside.semantic.smooth import SmoothParams, smooth_labels

    cloud = read_bin(scan, labels=False)
    graph = SmoothParams().knn  # classify() takes the smoothing's graph from the features' neighbour search
    feats = compute_features(cloud.xyz, _intensity(cloud), model.feature_params, workers, graph)
    p1 = semantic_model.estimator_proba(model.estimator, feats.X, "rf", workers)
    X2 = stage_two_inputs(feats.X, feats.centroids, p1, model.context_params)
    p2 = semantic_model.estimator_proba(model.context_estimator, X2, "rf", workers)
    labels = np.argmax(p2, axis=1).astype(np.uint8)
    times = {
        "read": timed(lambda: read_bin(scan, labels=False), repeat)[:2],
        "features": timed(lambda: compute_features(cloud.xyz, _intensity(cloud), model.feature_params, workers, graph), repeat)[:2],
        "stage 1 forest": timed(lambda: semantic_model.estimator_proba(model.estimator, feats.X, "rf", workers), repeat)[:2],
        "context": timed(lambda: stage_two_inputs(feats.X, feats.centroids, p1, model.context_params), repeat)[:2],
        "stage 2 forest": timed(lambda: semantic_model.estimator_proba(model.context_estimator, X2, "rf", workers), repeat)[:2],
        # classify's default smoothing of the voxel probabilities (curbside.semantic.smooth)
        "smoothing": timed(lambda: smooth_labels(feats.centroids, p2, SmoothParams(), workers, feats.neighbours), repeat)[:2],
    }
    times["codes"] = timed(lambda: to_curbside_codes(labels[feats.point_voxel], feats.height_above_ground[feats.point_voxel]), repeat)[:2]
    return times


def bench_end_to_end(model, scan, repeat, workers) -> None:
    """Print classify end to end, curbside's forests against scikit-learn's (interleaved), and by stage.

    Parameters
    ----------
    model : SemanticModel
        A two-stage model.
    scan : Path
        A KITTI scan.
    repeat : int
        Runs per timing.
    workers : int
        Threads.
    """
    def run():
        return classify(read_bin(scan, labels=False), model, workers)

    walls, cpus = {"curbside": [], "sklearn": []}, {"curbside": [], "sklearn": []}
    for _ in range(repeat):  # interleaved, so that both see the same load
        for name in walls:
            if name == "sklearn":
                with sklearn_forests():
                    wall, cpu, _ = timed(run, 1)
            else:
                wall, cpu, codes = timed(run, 1)
            walls[name].append(wall)
            cpus[name].append(cpu)
    with sklearn_forests():
        # scikit-learn on one thread sums the trees in order; on two, in the order its threads finish
        # (a few points a scan differ from run to run), so the labels are compared on one
        peer_codes = classify(read_bin(scan, labels=False), model, 1)
        peer_stages = stage_times(model, scan, repeat, workers)
    our_stages = stage_times(model, scan, repeat, workers)
    ours = statistics.median(walls["curbside"]), statistics.median(cpus["curbside"])
    peer = statistics.median(walls["sklearn"]), statistics.median(cpus["sklearn"])
    print(f"\nclassify end to end (read, features, two forests, smoothing, codes), {len(codes):,} points, {workers} workers")
    print(f"  same codes as with scikit-learn's forests (n_jobs=1): {np.array_equal(codes, peer_codes)}")
    print(f"  {'stage':16s} {'curbside wall':>14s} {'cpu':>8s} {'with sklearn wall':>18s} {'cpu':>8s}")
    for name in our_stages:
        (w, c), (pw, pc) = our_stages[name], peer_stages[name]
        print(f"  {name:16s} {w:12.3f} s {c:6.3f} s {pw:16.3f} s {pc:6.3f} s")
    print(f"  {'end to end':16s} {ours[0]:12.3f} s {ours[1]:6.3f} s {peer[0]:16.3f} s {peer[1]:6.3f} s")
    print(f"  ratio wall {peer[0] / ours[0]:.2f}x, cpu {peer[1] / ours[1]:.2f}x; "
          f"target <= 0.5 s wall on 2 cores: {'met' if ours[0] <= 0.5 else 'not met'} at this load")


def reach_grid(scan):
    """(flat heights, row length, start cells, FeatureParams) of ``scan``'s connectivity grid, as
    ``semantic.reach.reach_features`` builds it.

    Parameters
    ----------
    scan : Path
        A KITTI scan.

    Returns
    -------
    tuple of ((H*W,) array, int, (s,) int array, FeatureParams)
    """
    from curbside.semantic import reach
    from curbside.semantic.features import FeatureParams

    fp = FeatureParams(reach=True)
    xyz = np.asarray(read_bin(scan, labels=False).xyz, dtype=np.float64)
    grid, lo = reach.lowest_grid(xyz, fp.reach_cell, fp.reach_max_range)
    start, _ = reach.source_cells(grid, lo, fp.reach_cell, fp)
    grid = reach.fill_gaps(grid, int(round(fp.reach_fill / fp.reach_cell)))
    return np.ascontiguousarray(grid.ravel()), grid.shape[1], start, fp


def csgraph_reach(z, width, start, fp):
    """The peer: the same edge costs as a sparse graph (numpy), searched by scipy's Dijkstra (cost only).

    Parameters
    ----------
    z : (H*W,) array
        Cell heights, NaN where empty.
    width : int
        Cells per grid row.
    start : (s,) int array
        Start cells.
    fp : FeatureParams
        Its reach cell and tolerance.

    Returns
    -------
    (H*W,) array
        Cheapest cost to each cell (inf where unreached).
    """
    from scipy import sparse
    from scipy.sparse.csgraph import dijkstra

    from curbside.semantic.reach import LENGTH_COST

    h = len(z) // width
    ii, jj = np.divmod(np.arange(len(z)), width)
    rows, cols, weights = [], [], []
    for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):  # each undirected edge once, both ways below
        inside = (ii + di < h) & (jj + dj >= 0) & (jj + dj < width)
        a = np.flatnonzero(inside)
        b = a + di * width + dj
        ok = ~(np.isnan(z[a]) | np.isnan(z[b]))
        a, b = a[ok], b[ok]
        w = np.maximum(0.0, np.abs(z[a] - z[b]) - fp.reach_tolerance) + LENGTH_COST * np.hypot(di, dj) * fp.reach_cell
        rows += [a, b]
        cols += [b, a]
        weights += [w, w]
    graph = sparse.csr_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(len(z), len(z)))
    return dijkstra(graph, indices=start, min_only=True)


def bench_reach(scan, repeat) -> None:
    """Print curbside's grid_reach against scipy's csgraph Dijkstra on ``scan``'s grid, and whether they agree.

    Parameters
    ----------
    scan : Path
        A KITTI scan.
    repeat : int
        Runs per timing.
    """
    from curbside.semantic._kernels import grid_reach
    from curbside.semantic.reach import LENGTH_COST

    z, width, start, fp = reach_grid(scan)

    def ours():
        return grid_reach(z, width, start, fp.reach_cell, fp.reach_tolerance, fp.reach_step, LENGTH_COST)

    ours()  # compile / load the cache
    wall, cpu, (climb, _, length, _, origin) = timed(ours, repeat)
    pwall, pcpu, dist = timed(lambda: csgraph_reach(z, width, start, fp), repeat)
    reached = origin >= 0
    same = bool(np.array_equal(reached, np.isfinite(dist))
                and np.allclose(climb[reached] + LENGTH_COST * length[reached], dist[reached], rtol=0, atol=1e-9))
    print(f"\nreach search (opt-in columns): {len(z):,} cells ({len(z) // width} x {width}, {fp.reach_cell:g} m), "
          f"{int((~np.isnan(z)).sum()):,} occupied, {len(start)} start cells")
    print(f"  same costs as scipy's csgraph Dijkstra: {same}")
    print(f"  curbside grid_reach (cost, steps, length, climb, origin) wall {wall:.4f} s  cpu {cpu:.4f} s")
    print(f"  scipy csgraph.dijkstra (graph assembly + search, cost only) wall {pwall:.4f} s  cpu {pcpu:.4f} s")
    print(f"  ratio wall {pwall / wall:.1f}x, cpu {pcpu / cpu:.1f}x")


def main(argv=None) -> int:
    """Run the benchmark.

    Parameters
    ----------
    argv : list of str, optional
        The command line; None: ``sys.argv``.

    Returns
    -------
    int
        Exit status.
    """
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scan", type=Path, default=SCAN, help="a KITTI .bin scan (default: SemanticKITTI 00/000000)")
    ap.add_argument("--repeat", type=int, default=7, help="runs per timing (median)")
    ap.add_argument("--workers", type=int, default=2, help="threads (as classify's workers)")
    ap.add_argument("--reach-only", action="store_true", help="only the reach search against scipy's csgraph")
    args = ap.parse_args(argv)
    if not args.scan.is_file():
        print(f"{args.scan}: no such scan (the shared SemanticKITTI data); give --scan", file=sys.stderr)
        return 2
    if args.reach_only:
        bench_reach(args.scan, args.repeat)
        return 0
    model = load_model()
    classify(read_bin(args.scan, labels=False), model, args.workers)  # compile / load the numba caches, pack the forests
    print(f"{args.scan}; {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}; medians of {args.repeat}\n")
    bench_forests(model, args.scan, args.repeat, args.workers)
    bench_end_to_end(model, args.scan, args.repeat, args.workers)
    bench_reach(args.scan, args.repeat)
    print(f"\nload average at the end {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
