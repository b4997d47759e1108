"""``curbside evaluate detection DATASET [--detector SPEC ...]``: the seed paper's Table I.

DATASET is a data set folder with ``index.csv`` (``python -m curbside.detection.dataset``; its
``--split``, default ``test``, is scored) or one ``curbside simulate uav`` output (velodyne/ +
boxes/). Each ``--detector`` is ``baseline``, ``pvrcnn`` or ``pointrcnn`` (packaged weights), or
``LABEL=MODEL:WEIGHTS.pt`` (e.g. ``"PV-RCNN w/o DA=pvrcnn:pvrcnn_noaug.pt"``), with pointrcnn's inference
options after commas (``"PointRCNN 1 view=pointrcnn,views=1"``: 4 test-time views by default). Per detector: AP
car at 3D IoU 0.7, pedestrian at 0.55 and 0.5, mAP, over 11 recall points and R40, and frames/s;
``--augmented-test`` adds the same scores on the paper's augmentation of the test frames;
``--also-min-points K`` scores the same detections once more with truth boxes of fewer than K
points as DontCare (e.g. 6, Waymo's LEVEL_1), beside the main ``--min-points`` figure.
Writes PREFIX.json and PREFIX.png (precision-recall curves).
"""
from __future__ import annotations

import argparse

from .args import positive, emit_summary


def add_parser(sub) -> None:
    """Add ``curbside evaluate detection``'s parser (its options and help) to the subparsers ``sub``.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The subparsers of ``curbside`` (or of ``curbside evaluate``) the parser is added to.
    """
    from .. import params
    from ..evaluation.detection_params import DetectionEvalParams

    parser = sub.add_parser("detection", help="AP of 3D detectors on simulated UAV frames (paper Table I)",
                            description=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dataset", metavar="DATASET", help="data set folder (index.csv) or one simulated flight")
    parser.add_argument("--split", default="test", choices=["test", "train"], help="split to score (default test)")
    parser.add_argument("--detector", action="append", default=None, metavar="SPEC",
                        help="baseline | pvrcnn | pointrcnn | LABEL=MODEL[:WEIGHTS.pt][,views=N]; repeatable (default: baseline)")
    parser.add_argument("--limit", type=positive, default=None, help="score only the first N frames")
    parser.add_argument("--seeds", default=None, metavar="MOD:REM",
                        help="score only the seeds with seed %% MOD in REM (e.g. --split train --seeds 5:1, a validation split)")
    parser.add_argument("--augmented-test", action="store_true",
                        help="also score on the paper's augmentation of each test frame (seeded)")
    parser.add_argument("--also-min-points", type=int, action="append", default=[], metavar="K",
                        help="also score the same detections with truth of fewer than K points as DontCare; repeatable")
    parser.add_argument("--out", metavar="PREFIX", default=None, help="report prefix (default: detection_eval)")
    # 1: on the 2-core machine one torch thread was faster than two for pointrcnn (session 18, 20 test frames at
    # load 12: 82 CPU-ms / 343 ms wall a frame against 243 / 981; detection.learned.INFERENCE_THREADS)
    parser.add_argument("--threads", type=positive, default=1,
                        help="torch threads of the learned detectors (default 1: faster than 2 here)")
    params.add_arguments(parser, DetectionEvalParams)
    parser.set_defaults(run=run)


MODELS = ("baseline", "pvrcnn", "pointrcnn")


def parse_spec(spec: str) -> tuple[str, str, str | None, dict]:
    """(label, model, weights or None, options) of a ``--detector`` value
    ``[LABEL=]MODEL[:WEIGHTS][,OPTION=VALUE ...]``; the options are pointrcnn's inference fields
    (:class:`~curbside.detection.refine_params.RefineInferenceParams`), typed by their declaration.

    Parameters
    ----------
    spec : str
        One ``--detector`` value, e.g. ``"PointRCNN 1 view=pointrcnn,views=1"``.

    Returns
    -------
    tuple
        (label, model name, weights path or None, {option: typed value}); an unknown model or option, a
        non-numeric option value or options given to another model than pointrcnn is a one-line ParameterError.
    """
    import dataclasses

    from ..detection.refine_params import RefineInferenceParams
    from ..errors import ParameterError

    fields = {f.name: f for f in dataclasses.fields(RefineInferenceParams)}
    options = {}
    while "," in spec:
        head, _, tail = spec.rpartition(",")
        key, eq, value = tail.partition("=")
        if eq and key.strip().isidentifier() and key.strip() not in fields and value.partition(":")[0].strip() not in MODELS:
            # an option name, not a label ("LABEL, more=pointrcnn" names a model after its "=")
            raise ParameterError(f"--detector {spec!r}: unknown option {key.strip()}; pointrcnn takes {', '.join(fields)}")
        if not eq or key.strip() not in fields:
            break
        kind = {"int": int, "float": float, "str": str}.get(str(fields[key.strip()].type), str)
        try:
            options[key.strip()] = kind(value.strip())
        except ValueError:
            raise ParameterError(f"--detector {spec!r}: {key.strip()} takes a number, not {value.strip()!r}") from None
        spec = head
    label, _, rest = spec.rpartition("=") if "=" in spec else (spec, "", spec)
    model, _, weights = rest.partition(":")
    model = model.strip()
    if model not in MODELS:
        raise ParameterError(f"--detector {spec!r}: unknown model name {model!r}; choose baseline, pvrcnn or pointrcnn")
    if options and model != "pointrcnn":
        raise ParameterError(f"--detector {spec!r}: {sorted(options)} are options of pointrcnn, not {model}")
    return (label or model), model, (weights or None), options


def run(args) -> int:
    """Run ``curbside evaluate detection`` with the parsed ``args``; returns the exit status.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        0; bad input raises a one-line :class:`~curbside.errors.CurbsideError` that the entry point prints.
    """
    import dataclasses
    import json
    from pathlib import Path

    from .. import params
    from ..detection.registry import get_detector
    from ..evaluation.detection import (DetectionEvalParams, detection_table, labelled_frames, plot_pr_curves,
                                        run_detector)
    from ..io.registry import atomic_output, check_writable

    eval_params = params.from_args(DetectionEvalParams, args)
    for k in args.also_min_points:
        dataclasses.replace(eval_params, min_points=k)  # validated as --min-points is
    specs = [parse_spec(s) for s in (args.detector or ["baseline"])]
    out = Path(args.out or "detection_eval").with_suffix(".json")
    check_writable(out)
    frames = list(labelled_frames(args.dataset, args.split, args.limit, args.seeds))
    report = {"dataset": str(args.dataset), "split": args.split, "seeds": args.seeds, "params": dataclasses.asdict(eval_params),
              "frames_scored": [name for name, *_ in frames], "detectors": []}
    print(f"{len(frames)} {args.split} frames of {args.dataset}{f' (seeds {args.seeds})' if args.seeds else ''}; boxes within {eval_params.max_range:g} m, "
          f"truth with >= {eval_params.min_points} points")
    print(f"{'detector':28s} {'test':10s} {'AP car':>7s} {'AP ped':>7s} {'mAP':>7s} | {'R40 car':>7s} {'ped':>6s} {'mAP':>6s} | "
          f"{'ped@0.5':>7s} | {'frames/s':>8s}")
    for label, model, weights, options in specs:
        detector = get_detector(model, weights, **options, **({} if model == "baseline" else {"threads": args.threads}))
        for augmented in ([False, True] if args.augmented_test else [False]):
            results, timing = run_detector(detector, frames, augment_seed=2024 if augmented else None)
            table = detection_table(results, eval_params)
            entry = {"label": label, "model": model, "weights": weights, "options": options, "augmented_test": augmented,
                     **timing, **table}
            report["detectors"].append(entry)
            _print_row(label, augmented, entry)
            entry["also_min_points"] = {}
            for k in args.also_min_points:
                extra = detection_table(results, dataclasses.replace(eval_params, min_points=k))
                entry["also_min_points"][str(k)] = extra
                _print_row(f"  truth >= {k} points", augmented, {**entry, **extra})
    with atomic_output(out) as tmp:
        Path(tmp).write_text(json.dumps(report, indent=2), encoding="utf-8")
    png = plot_pr_curves(report["detectors"], out.with_suffix(".png"))
    emit_summary(args, {"report": str(out), "plot": str(png), "results": report}, f"-> {out}, {png}")
    return 0


def _print_row(label: str, augmented: bool, entry: dict) -> None:
    car, ped, ped50 = entry["rows"]
    fps = 1000.0 / entry["cpu_ms_per_frame"] if entry["cpu_ms_per_frame"] > 0 else float("inf")
    print(f"{label[:28]:28s} {'augmented' if augmented else 'as is':10s} {car['ap11']:7.2f} {ped['ap11']:7.2f} "
          f"{entry['map_ap11']:7.2f} | {car['ap40']:7.2f} {ped['ap40']:6.2f} {entry['map_ap40']:6.2f} | "
          f"{ped50['ap11']:7.2f} | {fps:8.1f}")
