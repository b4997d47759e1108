"""Pooled road-split figures over several simulated rides (hard cases included: ramps, junctions,
verges, cones, pedestrians, curves): simulate, run ``curbside roads``, pool with ``evaluate roads --pair``.

    .venv/bin/python benchmarks/roads_eval_rides.py [--seeds 3 5 7 11 13] [--frames 200] [--work /tmp/roads_rides]
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

CURBSIDE = [sys.executable, "-m", "curbside.cli.main"]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[3, 5, 7, 11, 13])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--work", default="/tmp/roads_rides")
    args = ap.parse_args()
    work = Path(args.work)
    pairs = []
    for seed in args.seeds:
        ride, out = work / f"ride{seed}", work / f"roads{seed}"
        if not (ride / "frame_truth.csv").is_file():
            subprocess.run(CURBSIDE + ["simulate", "ride", "--seed", str(seed), "--out", str(ride), "--frames", str(args.frames)],
                           check=True, stdout=subprocess.DEVNULL)
        subprocess.run(CURBSIDE + ["roads", str(ride), str(out), "--poses", str(ride / "poses.csv")], check=True,
                       stdout=subprocess.DEVNULL)
        pairs += ["--pair", str(out), str(ride)]
    return subprocess.run(CURBSIDE + ["evaluate", "roads", *pairs, "--out", str(work / "pooled")]).returncode


if __name__ == "__main__":
    sys.exit(main())
