"""How much the SemanticKITTI road / sidewalk IoU depends on chance: the same scan split again after
removing a few random ground points (0.4 % of ~70k by default) from the CSF ground mask.

    .venv/bin/python benchmarks/roads_kitti_thinning.py [--seeds 8] [--drop 250] [--data ../shared/data]

Seed 0 is the unthinned scan (the figure `curbside evaluate roads` gives); the mean and the minimum
over the seeds say how robust that figure is. Needs ../shared/data/semantickitti (sequence 00 frame 0).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--drop", type=int, default=250, help="ground points removed per seed")
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    args = ap.parse_args()
    import curbside
    from curbside.roads.ride import ground_function
    from curbside.roads.split import RoadParams, split_frame

    seq = Path(args.data) / "semantickitti" / "sequences" / "00"
    scan, label = seq / "velodyne" / "000000.bin", seq / "labels" / "000000.label"
    if not scan.is_file() or not label.is_file():
        print(f"no SemanticKITTI scan under {seq}: pass --data with the folder that holds semantickitti/", file=sys.stderr)
        return 2
    cloud = curbside.read(scan, labels=False)
    truth = np.fromfile(label, np.uint32) & 0xFFFF
    ground = ground_function("csf")(cloud)

    def iou(pred, t, p):
        a, b = np.isin(truth, t), np.isin(pred, p)
        return (a & b).sum() / (a | b).sum()

    rows = []
    for seed in range(args.seeds):
        g = ground.copy()
        if seed:
            rng = np.random.default_rng(seed)
            g[rng.choice(np.flatnonzero(g), args.drop, replace=False)] = False
        pred = split_frame(cloud, g, RoadParams()).classification
        rows.append((iou(pred, (40, 60), (11,)), iou(pred, (48,), (64,))))
        print(f"seed {seed}: road IoU {rows[-1][0]:.3f}  sidewalk IoU {rows[-1][1]:.3f}", flush=True)
    r = np.array(rows)
    print(f"mean road {r[:, 0].mean():.3f} sidewalk {r[:, 1].mean():.3f}; min road {r[:, 0].min():.3f} sidewalk {r[:, 1].min():.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
