"""Per-frame road chain speed: ground (CSF, numba) + road split on ~29k-point VLP-16 frames.

Prints frames/s for one process and for two worker processes (the 2-core target is >= 50 frames/s),
and curbside's CSF beside the `cloth-simulation-filter` package (the paper's CSF) doing the same work:
the same frames, whole, with the same parameters (as benchmarks/ground_bench.py compares them).

    .venv/bin/python benchmarks/roads_bench.py [--frames 200] [--workers 2] [--unique 100]

It also compares ground options on the same frames (ms/frame and ground error against the
simulator's truth, 2/11/64/65/66 = ground): CSF defaults, ``curbside.ground.STREET_FRAME_PARAMS``
(cloth 2.0 m, threshold 0.3 m), and CSF on the road corridor only (|x| <= 25 m, |y| <= 20 m) with
the points outside classified by a coarse CSF pass (cloth 4 m), so every point keeps a class
(``curbside.roads.ride.corridor_ground``, the roads default).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def make_frames(n_unique: int):
    """(frames, where they come from): the simulator's VLP-16 ride, else the analytic street.

    Parameters
    ----------
    n_unique : int
        Frames to make.

    Returns
    -------
    tuple of (list of Cloud, str)
    """
    try:  # the simulator's VLP-16 ride where it exists
        from curbside.simulate.ride import simulate_ride
        from curbside.simulate.scene import generate_street

        ride = simulate_ride(generate_street(3, length=max(120.0, 0.6 * n_unique)), 3, n_frames=n_unique)
        return list(ride.frames), "curbside.simulate ride"
    except ImportError:
        from tests.roads.synthetic import vlp16_frame

        return [vlp16_frame(seed=i, left=3.0, right=4.0, n_azimuth=2900)[0] for i in range(n_unique)], "analytic street (tests/roads/synthetic.py)"


from curbside.classes import GROUND_FAMILY as TRUTH_GROUND  # noqa: E402

# The CSF parameters both implementations run with in the peer comparison (the package's defaults
# but a 0.5 m cloth, as the street frames need).
PEER_CSF = dict(cloth_resolution=0.5, rigidness=3, time_step=0.65, class_threshold=0.5, iterations=500,
                slope_smooth=True)


def ground_options():
    """name -> cloud -> ground mask."""
    from curbside.ground import STREET_FRAME_PARAMS, classify_ground
    from curbside.roads.frame_ground import corridor_ground

    street = STREET_FRAME_PARAMS["csf"]

    def csf(params):
        return lambda cloud: np.asarray(classify_ground(cloud, "csf", params, require_ground=False).mask, bool)

    return {"csf default": csf(None), "street-frame": csf(street),
            "corridor default (roads' csf)": corridor_ground(), "corridor street-frame": corridor_ground(street)}


def compare_ground(frames) -> None:
    """Print ms/frame and ground error against the simulator's truth of each ground option.

    Parameters
    ----------
    frames : list of Cloud
        The frames.
    """
    truth_ok = [c.get("classification") is not None for c in frames]
    for name, fn in ground_options().items():
        fn(frames[0])  # warm
        t0 = time.perf_counter()
        masks = [fn(c) for c in frames]
        ms = 1000 * (time.perf_counter() - t0) / len(frames)
        if all(truth_ok):
            err = np.mean(np.concatenate([m != np.isin(c["classification"], TRUTH_GROUND) for m, c in zip(masks, frames)]))
            tail = f"ground error {100 * err:.2f} % of points"
        else:
            tail = "no truth"
        print(f"  ground option {name:30s}: {ms:6.1f} ms/frame, {tail}")


def chain(cloud):
    """Ground (the roads default) and split of one frame; its status.

    Parameters
    ----------
    cloud : Cloud
        A VLP-16 frame.

    Returns
    -------
    str
        split_frame's status.
    """
    from curbside.roads.frame_ground import ground_function
    from curbside.roads.split import split_frame

    global _GROUND
    try:
        g = _GROUND
    except NameError:
        g = _GROUND = ground_function("csf")
    return split_frame(cloud, g(cloud)).status


def run_chunk(frames):
    """The chain on each frame.

    Parameters
    ----------
    frames : list of Cloud
        The frames.

    Returns
    -------
    list of str
        Each frame's status.
    """
    return [chain(c) for c in frames]


def _peer_csf(xyz: np.ndarray) -> np.ndarray:
    """The CSF package's ground mask with :data:`PEER_CSF` (the mapping of benchmarks/ground_bench.py)."""
    import os

    import CSF

    f = CSF.CSF()
    f.params.bSloopSmooth = PEER_CSF["slope_smooth"]
    f.params.cloth_resolution = PEER_CSF["cloth_resolution"]
    f.params.rigidness = PEER_CSF["rigidness"]
    f.params.time_step = PEER_CSF["time_step"]
    f.params.class_threshold = PEER_CSF["class_threshold"]
    f.params.interations = PEER_CSF["iterations"]
    sys.stdout.flush()
    saved = os.dup(1)  # the package prints progress from C++: silence file descriptor 1 meanwhile
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            f.setPointCloud(np.ascontiguousarray(xyz, np.float64))
            ground, off = CSF.VecInt(), CSF.VecInt()
            f.do_filtering(ground, off, False)
        finally:
            os.dup2(saved, 1)
            os.close(saved)
    mask = np.zeros(len(xyz), bool)
    mask[np.asarray(ground, np.int64)] = True
    return mask


def compare_peer_csf(frames) -> None:
    """Print curbside's CSF and the package's on the same whole frames with the same parameters.

    Parameters
    ----------
    frames : list of Cloud
        The frames.
    """
    try:
        import CSF  # noqa: F401  (the cloth-simulation-filter package)
    except ImportError:
        print("  cloth-simulation-filter not installed: no peer timing")
        return
    from curbside.ground import CSFParams, classify_ground

    p = CSFParams(**PEER_CSF)
    classify_ground(frames[0], "csf", p, require_ground=False)  # compiled before timing
    t0 = time.perf_counter()
    ours = [classify_ground(c, "csf", p, require_ground=False).mask for c in frames]
    to = (time.perf_counter() - t0) / len(frames)
    t0 = time.perf_counter()
    theirs = [_peer_csf(c.xyz) for c in frames]
    tp = (time.perf_counter() - t0) / len(frames)
    agree = np.mean(np.concatenate([a == b for a, b in zip(ours, theirs)]))
    print(f"  CSF, same frames and parameters: curbside {1000 * to:.1f} ms/frame, cloth-simulation-filter "
          f"{1000 * tp:.1f} ms/frame (ratio peer/curbside {tp / to:.2f}x), labels agree on {100 * agree:.1f} % of points")


def main() -> int:
    """Time the chain (1 and N processes), the ground options, the stages apart and the peer CSF."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--unique", type=int, default=100,
                    help="distinct frames (consecutive, from the ride's start): 100 is 40 m of street with its "
                         "junction; 8 is the junction alone, the side-road search's worst case")
    args = ap.parse_args()
    unique, source = make_frames(args.unique)
    frames = [unique[i % len(unique)] for i in range(args.frames)]
    print(f"frames: {args.frames} ({len(unique)} distinct) from {source}, {np.mean([len(c) for c in unique]):.0f} points each")
    run_chunk(unique[:2])  # compile / load the numba cache
    t0 = time.perf_counter()
    run_chunk(frames)
    t1 = time.perf_counter() - t0
    print(f"curbside ground+split, 1 process: {args.frames / t1:.1f} frames/s")
    if args.workers > 1:
        from curbside.roads.params import RoadParams
        from curbside.roads.pool import process_pool
        from curbside.roads.ride import _split_input, _split_job

        # The pool and the job a ride uses (curbside.roads.ride.process_frames): one frame a job, so
        # a worker takes the next frame when it is done (a fixed share of the frames each left one
        # worker idle while the other split the costly junction frames), the result pickled back.
        def jobs(clouds):
            return [(_split_input(c), "csf", RoadParams(), None) for c in clouds]

        with process_pool(args.workers) as pool:
            list(pool.map(_split_job, jobs(unique[:1] * 2 * args.workers)))  # start and warm the workers
            t0 = time.perf_counter()
            list(pool.map(_split_job, jobs(frames)))
            tw = time.perf_counter() - t0
        print(f"curbside ground+split, {args.workers} processes: {args.frames / tw:.1f} frames/s")
    compare_ground(frames[: min(len(frames), 40)])
    # Stages apart, and the peer CSF.
    from curbside.roads.frame_ground import ground_function
    from curbside.roads.split import split_frame

    g = ground_function("csf")
    masks = [g(c) for c in unique]
    t0 = time.perf_counter()
    for i in range(args.frames):
        g(frames[i])
    tg = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(args.frames):
        split_frame(frames[i], masks[i % len(unique)])
    ts, cs = time.perf_counter() - t0, time.process_time() - c0
    # CPU time drifts less than wall time on a shared host: compare code versions on it.
    print(f"  ground (curbside roads csf: corridor): {1000 * tg / args.frames:.1f} ms/frame; split: {1000 * ts / args.frames:.1f} "
          f"ms/frame ({1000 * cs / args.frames:.1f} ms CPU)")
    compare_peer_csf(frames[: min(args.frames, 3)])  # seconds per frame: a few are enough
    return 0


if __name__ == "__main__":
    sys.exit(main())
