"""curbside's Cloth Simulation Filter against the ``CSF`` package (cloth-simulation-filter, C++
with OpenMP) on the same inputs, in one run:

* a VLP-16-like street frame (16 rings x 1800 azimuths, about 28k points, exact truth);
* an airborne tile of about 1 M points (synthetic terrain, buildings, trees; exact truth);
* with ``--isprs``: the five ISPRS reference samples in ../shared/data/isprs with one
  parameter set for all (curbside CSF, the CSF package, curbside SMRF).

Prints both times, the ratio, the label agreement and the ISPRS errors (type I, II, total).
numba kernels are compiled (and warmed) before timing.  Run:

    python benchmarks/ground_bench.py [--isprs] [--tile-size 500] [--repeat 20]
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
    args = parser.parse_args(argv)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, python {platform.python_version()}")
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
