"""``curbside detect``: 3D boxes of cars and pedestrians in UAV (or KITTI) LiDAR frames.

    curbside detect FRAMES OUT [--model baseline|pvrcnn|pointrcnn] [--weights W.pt]
    curbside detect train DATASET [DATASET ...] OUT.pt [--model pvrcnn|pointrcnn] [--no-augment]

FRAMES holds ``velodyne/*.bin`` and ``calib.txt`` (as ``curbside simulate uav`` writes it) or is a
KITTI object folder (``velodyne/`` + ``calib/``). Per frame, OUT gets ``label_2/NNNNNN.txt`` (KITTI
object format with the score last, camera frame of the calibration) and ``boxes/NNNNNN.txt`` (the
seed paper's ``<class> <w> <l> <h> <R> <x> <y> <z>`` plus the score, sensor frame).

``detect train`` reads every labelled frame below each DATASET folder (``curbside simulate uav``
outputs, or a data set's ``train/``; e.g. ``/work/data/uav/train/seed_*[234789]`` picks the seeds
with seed % 5 in {2, 3, 4}) and writes the weights to OUT.pt. ``pointrcnn`` (cluster proposals +
learned canonical refinement) trains for ``--epochs`` over precomputed crops; ``pvrcnn`` for
``--steps`` windows.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from .args import positive, seed, emit_summary

USAGE = """curbside detect FRAMES OUT [--model baseline|pvrcnn|pointrcnn] [--weights W.pt] [--views 1|2|4] [--threads N]
       curbside detect train DATASET [DATASET ...] OUT.pt [--model pvrcnn|pointrcnn] [--epochs N | --steps N]
                             [--init W.pt] [--lr LR] [--no-augment] [--seed S]"""


def add_parser(sub) -> None:
    """Add ``curbside detect``'s parser (its options and help) to the subparsers ``sub``.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The subparsers of ``curbside`` (or of ``curbside evaluate``) the parser is added to.
    """
    parser = sub.add_parser(
        "detect", usage=USAGE, help="3D boxes of cars and pedestrians in LiDAR frames (baseline, PV-RCNN, PointRCNN)",
        description=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("target", metavar="FRAMES|train", help="a folder of frames, or the word train")
    parser.add_argument("paths", nargs="*", metavar="PATH", help="OUT; or DATASET [DATASET ...] OUT.pt")
    parser.add_argument("--model", default=None,
                        help="baseline (training-free, default for detection), pvrcnn or pointrcnn (default for train: pointrcnn)")
    parser.add_argument("--weights", default=None, help="weights file of a learned model (default: the packaged ones)")
    from .. import params
    from ..detection.refine_params import RefineInferenceParams

    params.add_arguments(parser, RefineInferenceParams, only_given=True)
    # 1: on the 2-core machine one torch thread was faster than two for pointrcnn (session 18, 20 test frames at
    # load 12: 82 CPU-ms / 343 ms wall a frame against 243 / 981; detection.learned.INFERENCE_THREADS)
    parser.add_argument("--threads", type=positive, default=1,
                        help="torch threads of a learned model, detecting or training (default 1: faster than 2 here)")
    t = parser.add_argument_group("train")
    t.add_argument("--steps", type=positive, default=6000, help="pvrcnn: training steps (default 6000)")
    t.add_argument("--epochs", type=positive, default=None, help="pointrcnn: passes over the training crops (default 16)")
    t.add_argument("--init", default=None, metavar="W.pt",
                   help="pointrcnn: go on training these weights (a new learning-rate cycle) instead of starting afresh")
    t.add_argument("--lr", type=float, default=None, help="pointrcnn: peak learning rate (default 0.002)")
    t.add_argument("--no-augment", dest="augment", action="store_false",
                   help="train without the paper's augmentation (scaling, translation, rotation)")
    t.add_argument("--seed", type=seed, default=0, help="training seed (default 0)")
    t.add_argument("--limit", type=positive, default=None, help="use only the first N frames of each folder (quick runs)")
    parser.set_defaults(run=run)


def run(args) -> int:
    """Run ``curbside detect`` with the parsed ``args``; returns the exit status.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        0; bad input raises a one-line :class:`~curbside.errors.CurbsideError` that the entry point prints.
    """
    from ..errors import ParameterError

    if args.target == "train":
        if len(args.paths) < 2:
            raise ParameterError("usage: curbside detect train DATASET [DATASET ...] OUT.pt [--model pvrcnn|pointrcnn]")
        return _train(args, [Path(p) for p in args.paths[:-1]], Path(args.paths[-1]))
    if len(args.paths) != 1:
        raise ParameterError("usage: curbside detect FRAMES OUT [--model baseline|pvrcnn|pointrcnn]")
    return _detect(args, Path(args.target), Path(args.paths[0]))


def _detect(args, frames: Path, out: Path) -> int:
    from ..detection.registry import get_detector
    from ..detection.frames import detect_frames, find_frames
    from ..errors import ParameterError
    from ..io.registry import check_folder_writable, folder_lock, output_transaction

    model = args.model or "baseline"
    find_frames(frames)  # a folder without scans or calibration is refused before a model is loaded
    threads = {} if model == "baseline" else {"threads": args.threads}
    detector = get_detector(model, args.weights, **threads, **_inference_options(args, model))
    if out.exists() and not out.is_dir():
        raise ParameterError(f"{out}: exists and is not a folder; OUT is the folder for label_2/ and boxes/")
    check_folder_writable(out)
    with output_transaction(folders=[out]):
        out.mkdir(parents=True, exist_ok=True)
        with folder_lock(out):
            summary = detect_frames(frames, out, detector, progress=True)
    n, s = summary["frames"], summary["detector_seconds"]
    boxes = summary["boxes"]
    emit_summary(args, {"model": model, "frames": n, "boxes": boxes, "detector_seconds": s, "output": str(out)},
                 f"curbside detect ({model}): {n} frames, {boxes['Car']} Car and {boxes['Pedestrian']} Pedestrian boxes, "
                 f"{n / s if s > 0 else float('inf'):.1f} frames/s -> {out}/label_2, {out}/boxes")
    return 0


def _inference_options(args, model: str) -> dict:
    """The pointrcnn inference options given on the command line (refused with another model)."""
    import dataclasses

    from .. import params
    from ..detection.refine_params import RefineInferenceParams
    from ..errors import ParameterError

    given = [f.name for f in dataclasses.fields(RefineInferenceParams) if hasattr(args, f.name)]
    if given and model != "pointrcnn":
        raise ParameterError(f"--{given[0].replace('_', '-')} is an option of --model pointrcnn, not {model}")
    return dataclasses.asdict(params.from_args(RefineInferenceParams, args)) if given else {}


def _train(args, datasets: list[Path], out_pt: Path) -> int:
    import time

    from ..errors import ParameterError
    from ..io.registry import check_writable, output_transaction

    model = args.model or "pointrcnn"
    if model not in ("pvrcnn", "pointrcnn"):
        if model == "baseline":
            raise ParameterError("the baseline detector is training-free; train --model pvrcnn or pointrcnn")
        raise ParameterError(f"unknown model name {model!r}; choose baseline, pvrcnn or pointrcnn")
    for dataset in datasets:
        if not dataset.is_dir():
            raise ParameterError(f"{dataset}: no such folder; DATASET is a folder of 'curbside simulate uav' outputs "
                                 "(e.g. /work/data/uav/train)")
    if out_pt.suffix != ".pt":
        raise ParameterError(f"{out_pt}: the weights file ends in .pt (the last PATH is OUT.pt, the others DATASET folders)")
    check_writable(out_pt)
    from ..detection import learned

    t0 = time.perf_counter()
    with output_transaction(files=[out_pt]):
        path = learned.train_detector(datasets, out_pt, model=model, steps=args.steps, augment=args.augment, seed=args.seed,
                                      threads=args.threads, limit=args.limit, epochs=args.epochs, progress=True,
                                      init=args.init, lr=args.lr)
    seconds = time.perf_counter() - t0
    emit_summary(args, {"model": model, "datasets": [str(d) for d in datasets], "augment": args.augment,
                        "seconds": round(seconds, 1), "output": str(path)},
                 f"curbside detect train ({model}, {'with' if args.augment else 'without'} augmentation, "
                 f"{len(datasets)} folder{'s' if len(datasets) > 1 else ''}): {seconds:.0f} s -> {path}")
    return 0
