"""``curbside evaluate roads PRED TRUTH``: the bicycle paper's Tables 1-2 per side, point IoU, curb offset error."""
from __future__ import annotations

from pathlib import Path

from .args import positive


def add_parser(sub) -> None:
    """Register ``curbside evaluate roads``."""
    parser = sub.add_parser("roads", help="score a road split: frame confusion per side, point IoU, curb offset",
                            description="PRED = OUT folder of `curbside roads` and TRUTH = simulator ride folder "
                                        "(labels/, frame_truth.csv); or PRED = one classified cloud and TRUTH = a "
                                        "truth cloud or .label file.")
    parser.add_argument("pred", metavar="PRED", nargs="?")
    parser.add_argument("truth", metavar="TRUTH", nargs="?")
    parser.add_argument("--pair", nargs=2, action="append", metavar=("PRED", "TRUTH"), default=[],
                        help="a ride pair (PRED folder, TRUTH simulator folder); repeat it to pool several rides into "
                             "one table (with --out)")
    parser.add_argument("--out", help="report prefix (writes PREFIX.json, and PREFIX.png of the frame tables where "
                                      "frames are scored); default PRED/roads_eval for folders, PRED's name + _eval for a cloud")
    parser.add_argument("--labels", default="auto", choices=["auto", "curbside", "semantickitti"],
                        help="truth label set of a single cloud")
    parser.add_argument("--max-frames", type=positive, default=None, help="score the points of at most this many frames")
    parser.set_defaults(run=run)


def run(args) -> int:
    """Score PRED against TRUTH (or each ``--pair``) and write the report (exit code 0)."""
    from ..io.registry import output_transaction

    prefix = _report_prefix(args)
    # the JSON and the PNG appear together or not at all (a full disk while the PNG is drawn)
    with output_transaction(files=[prefix.with_suffix(".json")] if prefix is not None else []):
        return _evaluate(args)


def _report_prefix(args) -> Path | None:
    """Where the report goes, as :func:`_evaluate` decides it (None where it cannot tell yet)."""
    if args.out:
        return Path(args.out)
    if args.pred is None:
        return None
    pred = Path(args.pred)
    return pred / "roads_eval" if pred.is_dir() else pred.with_name(pred.name.split(".")[0] + "_eval")


def check_truth_covers(pred: Path, truth: Path, max_frames: int | None = None) -> None:
    """Refuse a truth ride that lacks the label of a predicted frame: scoring the others without a
    word would report a figure over fewer frames than the user asked for."""
    from ..errors import DataError

    ride_products = {"ride"}
    frames = sorted(p.name[:-4] for p in pred.glob("*.laz") if p.name[:-4] not in ride_products)
    if max_frames:
        frames = frames[:max_frames]
    labels = truth / "labels"
    if not labels.is_dir():
        return  # evaluate_ride names the missing folder
    missing = [f for f in frames if not (labels / f"{f}.label").is_file()]
    if missing:
        raise DataError(f"{labels}: no truth label for {len(missing)} of {len(frames)} predicted frames "
                        f"({', '.join(missing[:3])}{' ...' if len(missing) > 3 else ''}); give the truth ride these "
                        "frames came from, or score fewer with --max-frames")


def _evaluate(args) -> int:
    """Scores of one prediction against its truth (a ride folder or one cloud)."""
    from ..errors import InputFileError
    from ..evaluation import roads as ev

    if args.pair or (args.pred is None) != (args.truth is None):
        if args.pred is not None or args.truth is not None:
            if args.pred is None or args.truth is None:
                raise InputFileError("give PRED and TRUTH together, or ride pairs with --pair PRED TRUTH")
            args.pair.insert(0, [args.pred, args.truth])
        if not args.out:
            raise InputFileError("pooling rides (--pair) needs --out PREFIX for the report")
        for pred, truth in args.pair:
            for p in (Path(pred), Path(truth)):
                if not p.is_dir():
                    raise InputFileError(f"{p}: not a folder; --pair takes a `curbside roads` output folder and a simulator ride folder")
            check_truth_covers(Path(pred), Path(truth))
        report = ev.evaluate_rides([(Path(a), Path(b)) for a, b in args.pair])
        paths = ev.write_report(report, Path(args.out))
        for line in ev.summary_lines(report):
            print(line)
        print("report: " + ", ".join(str(p) for p in paths))
        return 0
    if args.pred is None:
        raise InputFileError("nothing to score: give PRED TRUTH, or --pair PRED TRUTH (repeatable)")
    pred, truth = Path(args.pred), Path(args.truth)
    for p in (pred, truth):
        if not p.exists():
            raise InputFileError(f"{p}: no such file or folder")
    if pred.is_dir():
        check_truth_covers(pred, truth, args.max_frames)
        report = ev.evaluate_ride(pred, truth, args.max_frames)
        prefix = Path(args.out) if args.out else pred / "roads_eval"
    else:
        report = ev.evaluate_cloud(pred, truth, args.labels)
        prefix = Path(args.out) if args.out else pred.with_name(pred.name.split(".")[0] + "_eval")
    paths = ev.write_report(report, prefix)
    for line in ev.summary_lines(report):
        print(line)
    print("report: " + ", ".join(str(p) for p in paths))
    return 0
