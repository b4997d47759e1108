"""``curbside evaluate objects``: the paper's experiment, segmentation quality, real-scan scores.

    curbside evaluate objects [--dataset SET.npz | --sim-scenes 20] [--kitti SCAN.bin ...] [--out DIR]

With ``--kitti`` alone only the real scans are scored, with the shipped model (or ``--model``):
nothing is simulated or trained unless ``--dataset`` or ``--sim-scenes`` asks for the paper's
experiment too.  Without ``--kitti`` the experiment runs on 60 simulated streets by default.

1. 1,000 objects in the paper's class mix (286 walls, 109 poles, 43 pedestrians, 416 trees,
   146 bushes), 800 train / 200 test: accuracy per class and overall of BPNN, DT and SVM on the
   paper's five features, and of curbside's best model on the extended features; confusion PNGs.
2. Segmentation quality (over- and under-segmented objects) on the simulated scenes' instance truth.
3. Per-class per-point recall and precision of a model (default: the shipped one) on a
   SemanticKITTI scan.
Everything goes to ``DIR/objects_evaluation.json`` and PNGs beside it; the simulated object set to
``DIR/objects_set.npz`` (``--dataset`` reruns the experiment on it).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from .args import positive, seed


def add_parser(sub) -> None:
    """Add ``curbside evaluate objects``'s parser (its options and help) to the subparsers ``sub``."""
    parser = sub.add_parser("objects", help="object classification: the paper's BPNN/DT/SVM table and more")
    parser.add_argument("--dataset", default=None, help="labelled object set (.npz/.csv) for the paper's experiment")
    parser.add_argument("--sim-scenes", type=positive, default=None,
                        help="simulated streets to draw objects from for the paper's experiment (default 60 without "
                             "--kitti, none with it; 60 give the paper's 416 trees; with --sweeps 20 do)")
    parser.add_argument("--sim-seed", type=seed, default=1000, help="seed of the first simulated street")
    parser.add_argument("--length", type=float, default=100.0, help="length of each simulated street, m")
    parser.add_argument("--sweeps", action=argparse.BooleanOptionalAction, default=False,
                        help="also take objects from single KITTI-like sweeps every 20 m of each street: sparse, "
                             "one-sided objects, the harder setting (default off)")
    parser.add_argument("--kitti", action="append", default=[], metavar="SCAN.bin",
                        help="SemanticKITTI scan (labels/ beside velodyne/) to score per point with the model; repeatable. "
                             "Alone it simulates and trains nothing")
    parser.add_argument("--model", default=None, help="model for the real-scan scores (default: the shipped model)")
    parser.add_argument("--out", default="evaluation_objects", help="output folder (default evaluation_objects)")
    parser.add_argument("--seed", type=seed, default=0, help="seed of the 800/200 draw and of training")
    parser.add_argument("--bpnn-iterations", type=positive, default=10_000, help="BPNN training iterations (paper: 10,000)")
    parser.add_argument("--repeats", type=positive, default=5,
                        help="draws of the 1,000 objects and the 800/200 split; accuracies are averaged (default 5)")
    parser.set_defaults(run=run)


def run(args) -> int:
    """Run ``curbside evaluate objects`` with the parsed ``args``; returns the exit status."""
    import json

    import numpy as np

    from ..errors import DataError
    from ..io import atomic_output

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise DataError(f"--out {out} is a file, not a folder: name a folder (it is made if missing)")
    for scan in args.kitti:
        _check_scan(scan)  # a missing scan or label file is reported before minutes of work
    report: dict = {}
    if args.dataset or args.sim_scenes is not None or not args.kitti:
        _paper_experiment(args, out, report)
    if args.kitti:
        report["real_scans"] = [_score_scan(scan, args.model) for scan in args.kitti]
    out.mkdir(parents=True, exist_ok=True)
    with atomic_output(out / "objects_evaluation.json") as tmp:
        tmp.write_text(json.dumps(report, indent=2, default=lambda o: o.item() if isinstance(o, np.generic) else str(o)))
    print(f"-> {out / 'objects_evaluation.json'}")
    return 0


def _check_scan(scan) -> None:
    from ..errors import InputFileError

    path = Path(scan)
    label = path.parent.parent / "labels" / (path.stem + ".label")
    if not path.is_file():
        raise InputFileError(f"--kitti {scan}: no such scan")
    if not label.is_file():
        raise InputFileError(f"--kitti {scan}: no label file {label} (SemanticKITTI keeps labels/ beside velodyne/)")


def _score_scan(scan, model_path) -> dict:
    """Per-class per-point recall and precision of the model on one SemanticKITTI scan."""
    import logging

    from ..evaluation import objects as ev
    from ..objects import dataset as ds
    from ..objects.classify import DEFAULT_CLASSES, DEFAULT_MODEL_PATH, classify_cloud, load_model
    from ..objects.segment import SegmentParams

    xyz, semantic, _ = ds.read_semantickitti(scan)
    model = load_model(model_path)
    logging.getLogger(__name__).info("scoring %s with %s", scan, model_path or DEFAULT_MODEL_PATH)
    result = classify_cloud(xyz, model, SegmentParams())
    truth = ds.truth_to_object_class(ds.semantickitti_to_curbside(semantic, result.segmentation.height_above_ground))
    scores = ev.point_scores(truth, result.classification, DEFAULT_CLASSES[:-1])
    trunk = semantic == 71
    scores["trunk (as tree)"] = {"recall": float((result.classification[trunk] == 5).mean()) if trunk.any() else float("nan"),
                                 "truth_points": int(trunk.sum())}
    print(f"real scan {scan}: {len(xyz):,} points, {result.n_objects} objects "
          f"(model {model_path or 'shipped: ' + DEFAULT_MODEL_PATH.name})")
    for name, s in scores.items():
        prec = f"precision {s['precision']:.3f}" if "precision" in s else ""
        print(f"  {name:18s} recall {s['recall']:.3f} {prec}  ({s['truth_points']} points)")
    return {"scan": str(scan), "model": str(model_path or DEFAULT_MODEL_PATH), "points": int(len(xyz)),
            "objects": result.n_objects, "scores": scores}


def _paper_experiment(args, out: Path, report: dict) -> None:
    """The paper's BPNN / DT / SVM table on a labelled object set (given, or from simulated streets)."""
    from ..errors import DataError
    from ..evaluation import objects as ev
    from ..objects import dataset as ds

    data = ds.ObjectDataset.load(args.dataset) if args.dataset else _simulated_set(args, out, report)
    if args.dataset:
        report["source"] = str(args.dataset)
    report["object_set"] = {ds._class_name(k): v for k, v in sorted(data.class_counts().items())}
    try:
        ds.paper_mix(data, seed=args.seed)
    except DataError as exc:
        raise DataError(f"{exc} (have {report['object_set']})") from None
    seeds = range(args.seed, args.seed + max(1, args.repeats))
    exp = ev.repeated_paper_experiment(data, seeds, bpnn_iterations=args.bpnn_iterations)
    out.mkdir(parents=True, exist_ok=True)
    report["paper_experiment"] = exp
    print(f"paper experiment: {exp['n_train']} train / {exp['n_test']} test objects, mix {exp['class_mix']}, "
          f"mean of {len(seeds)} draws")
    for line in ev.format_table(exp):
        print("  " + line)
    best = [k for k in exp["results"] if k not in ev.PAPER_ACCURACY][0]
    for key in ("bpnn", best):
        r = exp["results"][key]
        ev.plot_confusion(r["confusion"], exp["classes"], out / f"objects_confusion_{key}.png",
                          title=f"{key}: {100 * r['overall']:.1f}% (mean of {len(seeds)} draws of {exp['n_test']} test objects)")


def _simulated_set(args, out: Path, report: dict):
    """Objects (and segmentation quality) from ``--sim-scenes`` simulated streets (60 by default)."""
    from ..evaluation import objects as ev
    from ..objects import dataset as ds
    from ..objects.segment import SegmentParams, segment_objects
    from ..progress import progress

    params = SegmentParams()
    n_scenes = 60 if args.sim_scenes is None else args.sim_scenes
    sets, quality = [], []
    seeds = range(args.sim_seed, args.sim_seed + n_scenes)
    for seed in progress(seeds, total=n_scenes, description="simulated scenes"):
        clouds = [(f"sim{seed}", ds.simulated_scene(seed, args.length))]
        if args.sweeps:
            clouds += [(f"sim{seed}s{k}", c) for k, c in enumerate(ds.simulated_sweeps(seed, args.length))]
        for name, cloud in clouds:
            seg = segment_objects(cloud.xyz, params)
            sets.append(ds.objects_from_cloud(cloud.xyz, cloud["classification"], params, name, segmentation=seg))
            if "instance" in cloud:
                quality.append(ev.segmentation_quality(seg.instance, cloud["instance"], params.min_points))
    data = ds.ObjectDataset.concat(sets)
    out.mkdir(parents=True, exist_ok=True)  # made once there is something to write
    data.save(out / "objects_set.npz")  # rerun the experiment on it with --dataset
    report["source"] = (f"{n_scenes} simulated streets of {args.length:g} m, seeds {seeds.start}-{seeds.stop - 1}"
                        + (", each scanned once merged and in single sweeps every 20 m" if args.sweeps else ""))
    if quality:
        total = {k: sum(q[k] for q in quality) for k in ("truth_objects", "predicted_objects", "matched",
                                                         "over_segmented", "under_segmented_predictions", "missed")}
        total["matched_rate"] = total["matched"] / max(total["truth_objects"], 1)
        total["over_rate"] = total["over_segmented"] / max(total["truth_objects"], 1)
        total["under_rate"] = total["under_segmented_predictions"] / max(total["predicted_objects"], 1)
        report["segmentation"] = total
        print(f"segmentation: {total['truth_objects']} truth objects, {100 * total['matched_rate']:.1f}% matched, "
              f"{100 * total['over_rate']:.1f}% over-segmented, {100 * total['under_rate']:.1f}% of predictions "
              f"under-segmented, {total['missed']} missed")
    return data
