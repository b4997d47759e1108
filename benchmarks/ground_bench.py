"""curbside's Cloth Simulation Filter against the ``CSF`` package (cloth-simulation-filter, C++
with OpenMP) on the same inputs, in one run:

* a VLP-16-like street frame (16 rings x 1800 azimuths, about 28k points, exact truth);
* an airborne tile of about 1 M points (synthetic terrain, buildings, trees; exact truth);
* with ``--isprs``: the five ISPRS reference samples in ../shared/data/isprs with one
  parameter set for all (curbside CSF, the CSF package, curbside SMRF);
* with ``--tiled N``: the airborne SMRF default through the tile engine on N x N copies of the AHN tile
  (benchmarks/scale_bench.py's mosaic), run by this tree and by ``--against REV`` (an export of that
  commit, the old code) in one run, each in its own process, with plain SMRF (scale_bench's slope 0.1,
  no refinement, no segment test) through the same engine beside them: M points per CPU-second of every
  process, the ratio new / old, peak RSS, and whether old and new label every point the same.

Prints both times, the ratio, the label agreement and the ISPRS errors (type I, II, total).
numba kernels are compiled (and warmed) before timing.  Run:

    python benchmarks/ground_bench.py [--isprs] [--tile-size 500] [--repeat 20]
    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/ground_bench.py --tiled 21 --against REV --work DIR --skip-frames

Session 20 (``--tiled 21 --against 8552e9f``, 19,199,376 points, 9 tiles of 512 m, 2 workers, load 9.6-11):
old 109.0 CPU-s = 0.176 M points per CPU-second of every process, new (the plane refinement's and the
segment test's neighbours on a grid, ground/neighbours.py) 54.3 CPU-s = 0.354, 2.01 x; plain SMRF
(slope 0.1, no refinement, no segment test, 192 m buffer) 24.1 CPU-s = 0.795, 2.25 x the new default;
old and new labels identical on every point.  Rerun on 90614fc (the grid read through indices; load 5.5-6.4):
old 77.1 CPU-s = 0.249, new 42.0 = 0.457, 1.84 x; plain 17.3 = 1.108, 2.42 x the new default; peak driver +
workers old 1835 MiB, new 1663; labels identical on every point.  ``--tiled 34 --runs new`` (50,327,616 points,
16 tiles): 104.9 CPU-s = 0.480, peak 1760 MiB (driver 205, workers 781, 774).
"""
from __future__ import annotations

import argparse
import contextlib
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from curbside.cli.demo_ground import simulated_frame, synthetic_street_frame, synthetic_terrain
from curbside.evaluation.ground import ground_errors
from curbside.ground import AIRBORNE_PARAMS, STREET_FRAME_PARAMS, CSFParams, SMRFParams, classify_ground

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


@contextlib.contextmanager
def quiet_stdout():
    """The CSF package prints progress from C++; silence file descriptor 1 while it runs."""
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)


def peer_csf(xyz: np.ndarray, p: CSFParams) -> np.ndarray:
    """The CSF package's ground mask with the same parameters.

    Parameters
    ----------
    xyz : (n, 3) array
        Points.
    p : CSFParams
        The settings, given to the package as its own parameters.

    Returns
    -------
    (n,) bool array
        The package's ground points.
    """
    import CSF

    f = CSF.CSF()
    f.params.bSloopSmooth = bool(p.slope_smooth)
    f.params.cloth_resolution = float(p.cloth_resolution)
    f.params.rigidness = int(p.rigidness)
    f.params.time_step = float(p.time_step)
    f.params.class_threshold = float(p.class_threshold)
    f.params.interations = int(p.iterations)
    with quiet_stdout():
        f.setPointCloud(xyz)
        ground, off = CSF.VecInt(), CSF.VecInt()
        f.do_filtering(ground, off, False)
    mask = np.zeros(len(xyz), dtype=bool)
    mask[np.asarray(ground, dtype=np.int64)] = True
    return mask


def ours_csf(xyz: np.ndarray, p: CSFParams) -> np.ndarray:
    """curbside's CSF ground mask.

    Parameters
    ----------
    xyz : (n, 3) array
        Points.
    p : CSFParams
        The settings.

    Returns
    -------
    (n,) bool array
        curbside's CSF ground points.
    """
    return classify_ground(xyz, "csf", p).mask


def timed(fn, repeat: int):
    """Run ``fn`` ``repeat`` times; its last result and the median wall time.

    Parameters
    ----------
    fn : callable
        Run with no arguments.
    repeat : int
        Timed runs.

    Returns
    -------
    (object, float)
        The last run's result and the median time, s.
    """
    times = []
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return out, statistics.median(times)


def compare(name: str, xyz: np.ndarray, truth, p: CSFParams, repeat: int, peer_repeat: int | None = None) -> None:
    """Time curbside's CSF and the package on the same points and parameters; print the ratio, the
    label agreement and, with ``truth``, both errors.

    Parameters
    ----------
    name : str
        The data's name, printed.
    xyz : (n, 3) array
        Points.
    truth : (n,) bool array or None
        Ground points, where known.
    p : CSFParams
        The settings both run with.
    repeat : int
        Timed runs of curbside's CSF.
    peer_repeat : int, optional
        Timed runs of the package (default ``repeat``).
    """
    ours_csf(xyz, p)  # compile + warm
    peer_repeat = repeat if peer_repeat is None else peer_repeat
    if peer_repeat > 1:
        peer_csf(xyz, p)  # warm
    ours, t_ours = timed(lambda: ours_csf(xyz, p), repeat)
    peer, t_peer = timed(lambda: peer_csf(xyz, p), peer_repeat)
    print(f"\n{name}: {len(xyz)} points, CSF cloth_resolution={p.cloth_resolution} rigidness={p.rigidness} "
          f"class_threshold={p.class_threshold} slope_smooth={p.slope_smooth}, median of {repeat} (package: {peer_repeat})")
    print(f"  curbside CSF   {1000 * t_ours:9.1f} ms (one thread)")
    print(f"  CSF package    {1000 * t_peer:9.1f} ms (OpenMP, all cores)")
    print(f"  ratio          {t_peer / t_ours:9.2f} x faster" if t_ours < t_peer else
          f"  ratio          {t_ours / t_peer:9.2f} x slower")
    print(f"  label agreement {100 * np.mean(ours == peer):8.2f} %")
    if truth is not None:
        for label, mask in (("curbside", ours), ("package", peer)):
            e = ground_errors(mask, truth)
            print(f"  {label:9s} total {e['total_error']:6.2f} %  type I {e['type_i_error']:6.2f} %  "
                  f"type II {e['type_ii_error']:6.2f} %")


def isprs(csf_params: CSFParams, csf_airborne: CSFParams, smrf_params: SMRFParams) -> None:
    """Paper-default CSF (curbside and the package, same parameters), curbside's airborne CSF
    (adds the slope-scaled threshold) and SMRF, each with one parameter set for all samples.

    Parameters
    ----------
    csf_params : CSFParams
        The paper's CSF (both implementations).
    csf_airborne : CSFParams
        curbside's airborne CSF.
    smrf_params : SMRFParams
        The airborne SMRF.
    """
    import curbside

    folder = SHARED / "isprs"
    files = sorted(folder.glob("samp*-utm.laz"))
    if not files:
        print(f"\nISPRS: no samples under {folder}")
        return
    print(f"\nISPRS samples, one parameter set for all:\n  CSF: {csf_params}\n  airborne CSF: {csf_airborne}"
          f"\n  SMRF: {smrf_params}")
    labels = ["curbside CSF", "CSF package", "airborne CSF", "curbside SMRF"]
    print(f"  {'sample':8s} " + " ".join(f"{k:>22s}" for k in labels) + "   (total / I / II %, ms)")
    rows = {k: [] for k in labels}
    for path in files:
        cloud = curbside.read(path)
        truth = cloud["classification"]
        cells = []
        for label, fn in (("curbside CSF", lambda: ours_csf(cloud.xyz, csf_params)),
                          ("CSF package", lambda: peer_csf(cloud.xyz, csf_params)),
                          ("airborne CSF", lambda: ours_csf(cloud.xyz, csf_airborne)),
                          ("curbside SMRF", lambda: classify_ground(cloud, "smrf", smrf_params).mask)):
            fn()
            mask, t = timed(fn, 1)
            e = ground_errors(mask, truth)
            rows[label].append(e["total_error"])
            cells.append(f"{e['total_error']:5.2f}/{e['type_i_error']:5.2f}/{e['type_ii_error']:5.2f} {1000 * t:5.0f}")
        print(f"  {path.name.split('-')[0]:8s} " + " ".join(f"{c:>22s}" for c in cells))
    print("  mean total error: " + ", ".join(f"{k} {np.mean(v):.2f} %" for k, v in rows.items())
          + "  (CSF paper: 4.39 %, tuned per sample)")


TILED_CHILD = r"""
import json, resource, sys, time
from pathlib import Path
from curbside.ground import AIRBORNE_PARAMS, SMRFParams
from curbside.pipeline import GroundStage, index_inputs
from curbside.pipeline.run import run_tiled
from curbside.cli.ground import _first_file_xyz, measured_once
from curbside.ground.smrf import simple_morphological_filter
import numpy as np

folder, out, which, tile, workers = sys.argv[1], Path(sys.argv[2]), sys.argv[3], float(sys.argv[4]), int(sys.argv[5])
first = index_inputs([folder]).files[0]
xyz = _first_file_xyz(first)
if which == "default":
    params, words = measured_once(AIRBORNE_PARAMS["smrf"], xyz)
else:
    params, words = SMRFParams(slope=0.1), "plain"
if len(sys.argv) > 6:  # the warm-up process: the kernels compiled into numba's cache (the filter, the engine on one file)
    simple_morphological_filter(xyz, params)
    run_tiled([first.path], GroundStage("smrf", params), out.with_name("warm_" + out.name), tile, None, 1, None)
    print(json.dumps({}))
    sys.exit(0)
report = run_tiled([folder], GroundStage("smrf", params), out, tile, None, workers, None)
own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
peaks = sorted(report.worker_peaks.values(), reverse=True)[:workers]
cpu = report.process_cpu_seconds or report.cpu_seconds
print(json.dumps({"points": report.points, "tiles": report.tiles, "buffer": report.buffer, "process_cpu_s": cpu,
                  "job_cpu_s": report.cpu_seconds, "mib": own + sum(peaks) / 2 ** 20, "failed": len(report.failed),
                  "driver_mib": own, "worker_mib": [p / 2 ** 20 for p in peaks],
                  "words": words}))
"""


def _export(rev: str, folder: Path) -> Path:
    """``rev`` of this repository's src/ exported into ``folder`` (git archive); returns its src path."""
    import subprocess

    repo = Path(__file__).resolve().parents[1]
    folder.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(["git", "-C", str(repo), "archive", rev, "src"], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, check=True)
    return folder / "src"


def _tiled_child(src: Path, folder: Path, out: Path, which: str, tile: float, workers: int, warm: bool = False) -> dict:
    """One tiled run in a fresh process importing curbside from ``src``; its JSON line as a dict (``warm``: only
    compile the kernels into numba's cache, so that the timed process and its workers load them)."""
    import json
    import shutil
    import subprocess

    shutil.rmtree(out.with_name(out.name + ".tiles"), ignore_errors=True)
    out.unlink(missing_ok=True)
    env = {**os.environ, "PYTHONPATH": str(src)}
    argv = [sys.executable, "-c", TILED_CHILD, str(folder), str(out), which, str(tile), str(workers)] + (["warm"] * warm)
    done = subprocess.run(argv,
                          env=env, check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def _classes_by_position(path: Path) -> np.ndarray:
    """The classes of a merged LAZ ordered by the points' integer coordinates (tiles may be merged in any order)."""
    import laspy

    las = laspy.read(path)
    keys = (np.asarray(las.Z), np.asarray(las.Y), np.asarray(las.X))
    if "gps_time" in las.point_format.dimension_names:  # points at one place: the pulse's time orders them
        keys = (np.asarray(las.gps_time),) + keys
    order = np.lexsort(keys)
    return np.asarray(las.classification)[order]


def tiled_default(n: int, against: str, work: Path, tile: float, workers: int, runs=("old", "new", "plain")) -> None:
    """The airborne default tiled, old (``against``) and new (this tree) in one run, with plain SMRF beside them.

    Parameters
    ----------
    n : int
        The mosaic is n x n copies of the AHN tile (43,536 points each).
    against : str
        The git revision whose code is the old default.
    work : pathlib.Path
        Scratch folder (the mosaic, the export, the outputs).
    tile : float
        Tile side, m.
    workers : int
        Local worker processes.
    runs : tuple of str
        Which of "old", "new" and "plain" to run (the comparisons need their runs).
    """
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from scale_bench import AHN_TILE, replicate

    folder = replicate(AHN_TILE, work / f"mosaic_{n}", n)[0].parent
    new_src = Path(__file__).resolve().parents[1] / "src"
    old_src = _export(against, work / f"export_{against}") if "old" in runs else None
    wanted, runs = runs, {}
    for name, src, which in (("old", old_src, "default"), ("new", new_src, "default"), ("plain", new_src, "plain")):
        if name not in wanted:
            continue
        _tiled_child(src, folder, work / f"{name}.laz", which, tile, workers, warm=True)
        runs[name] = _tiled_child(src, folder, work / f"{name}.laz", which, tile, workers)
        r = runs[name]
        print(f"  {name:5s} ({which}, {src}): {r['points']:,} points, {r['tiles']} tiles of {tile:g} m + {r['buffer']:g} m "
              f"buffer, {workers} workers: {r['process_cpu_s']:.1f} CPU s of every process = "
              f"{r['points'] / r['process_cpu_s'] / 1e6:.3f} M points per CPU-second; driver + workers peak "
              f"{r['mib']:.0f} MiB (driver {r['driver_mib']:.0f}, workers "
              f"{', '.join(f'{w:.0f}' for w in r['worker_mib'])}); failed {r['failed']}", flush=True)
    if not {"old", "new", "plain"} <= set(runs):
        return
    same = np.array_equal(_classes_by_position(work / "old.laz"), _classes_by_position(work / "new.laz"))
    print(f"  airborne default: {runs['old']['words']}")
    print(f"  new / old speed {runs['old']['process_cpu_s'] / runs['new']['process_cpu_s']:.2f} x; plain SMRF / new "
          f"{runs['new']['process_cpu_s'] / runs['plain']['process_cpu_s']:.2f} x; old and new labels "
          f"{'identical on every point' if same else 'DIFFER'} (load average {os.getloadavg()[0]:.1f})")


def main(argv=None) -> int:
    """Run the benchmark (frames, an airborne tile, with --isprs the samples).

    Parameters
    ----------
    argv : list of str, optional
        The command line (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status (0).
    """
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=20, help="timed runs of the frame (median)")
    parser.add_argument("--tile-size", type=float, default=500.0, help="side of the airborne tile, m (4 points/m^2)")
    parser.add_argument("--isprs", action="store_true", help="also score the ISPRS samples")
    parser.add_argument("--tiled", type=int, metavar="N", help="also run the airborne SMRF default tiled on N x N AHN "
                                                               "copies, this tree against --against")
    parser.add_argument("--against", default="HEAD", help="--tiled: the git revision of the old code (default HEAD)")
    parser.add_argument("--work", type=Path, default=Path("ground_bench_work"), help="--tiled: scratch folder")
    parser.add_argument("--tile", type=float, default=512.0, help="--tiled: tile side, m")
    parser.add_argument("--workers", type=int, default=2, help="--tiled: worker processes")
    parser.add_argument("--runs", default="old,new,plain", help="--tiled: which runs (old, new, plain)")
    parser.add_argument("--skip-frames", action="store_true", help="skip the CSF frame and airborne-tile comparisons")
    args = parser.parse_args(argv)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, python {platform.python_version()}")
    if args.tiled:
        tiled_default(args.tiled, args.against, args.work, args.tile, args.workers, tuple(args.runs.split(",")))
    if args.skip_frames:
        return 0
    xyz, truth, _ = synthetic_street_frame(0)
    compare("synthetic VLP-16 street canyon frame, paper defaults", xyz, truth, CSFParams(), args.repeat)
    compare("synthetic VLP-16 street canyon frame, street-frame preset", xyz, truth, STREET_FRAME_PARAMS["csf"],
            args.repeat)
    frame = simulated_frame(7)
    if frame is not None:
        cloud, sim_truth, source = frame
        compare(source + ", paper defaults", cloud.xyz, sim_truth, CSFParams(), args.repeat)
        compare(source + ", street-frame preset", cloud.xyz, sim_truth, STREET_FRAME_PARAMS["csf"], args.repeat)
    tile, tile_truth = synthetic_terrain(1, size=args.tile_size, density=4.0)
    compare("airborne tile", tile, tile_truth, CSFParams(cloth_resolution=1.0, rigidness=2), 3, peer_repeat=1)
    if args.isprs:
        isprs(CSFParams(), AIRBORNE_PARAMS["csf"], AIRBORNE_PARAMS["smrf"])
    return 0



if __name__ == "__main__":
    sys.exit(main())
