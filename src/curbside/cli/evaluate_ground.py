"""``curbside evaluate ground PRED [TRUTH]``: type I, type II and total error (ISPRS convention).

PRED is a classified cloud (class 2 = ground).  TRUTH is a second cloud of the same points in
the same order whose classification is the truth (class 2 = ground, anything else object), a
SemanticKITTI ``.label`` file (ground: road 40, parking 44, sidewalk 48, other-ground 49, lane
marking 60, terrain 72), or, with ``--truth-column NAME``, a column of PRED itself.  Writes
PREFIX.json and PREFIX.png.
"""
from __future__ import annotations


def add_parser(sub) -> None:
    """Add ``curbside evaluate ground``'s parser (its options and help) to the subparsers ``sub``."""
    parser = sub.add_parser("ground", help="score a ground classification: type I, type II, total error (ISPRS)",
                            description=__doc__.split("\n\n", 1)[1])
    parser.add_argument("pred", metavar="PRED", help="classified cloud (class 2 = ground)")
    parser.add_argument("truth", metavar="TRUTH", nargs="?", help="truth cloud, same points in the same order")
    parser.add_argument("--truth-column", metavar="NAME",
                        help="read the truth from this column of PRED (or of TRUTH) instead of its classification")
    parser.add_argument("--out", metavar="PREFIX", help="report prefix (default: PRED's name + _ground_eval)")
    parser.set_defaults(run=run)


def run(args) -> int:
    """Run ``curbside evaluate ground`` with the parsed ``args``; returns the exit status."""
    from pathlib import Path

    import curbside
    from ..errors import DataError, ParameterError
    from ..evaluation.ground import ground_errors, plot_errors, write_json

    pred_path = Path(args.pred)
    pred = curbside.read(pred_path)
    if args.truth is None and args.truth_column is None:
        raise ParameterError("give a TRUTH cloud or --truth-column NAME (a truth column of PRED)")
    kitti = args.truth is not None and Path(args.truth).suffix.lower() == ".label"
    if kitti:
        import numpy as np

        from .. import classes
        from ..evaluation.roads import read_truth_labels
        from ..objects.dataset import SEMANTICKITTI_MAP

        # The SemanticKITTI codes curbside reads as ground (road, parking, sidewalk, other-ground,
        # lane marking, terrain): one translation of its labels, the object sets' own.
        ground_family = (classes.GROUND, classes.ROAD, classes.SIDEWALK, classes.CURB, classes.ROAD_MARKING)
        kitti_ground = tuple(k for k, v in SEMANTICKITTI_MAP.items() if v in ground_family)

        if args.truth_column:
            raise ParameterError("--truth-column reads a column of a cloud; a .label file is its own truth")
        codes, _ = read_truth_labels(args.truth, len(pred))
        truth_cloud = curbside.Cloud(pred.xyz, classification=np.where(np.isin(codes, kitti_ground), 2, 1).astype(np.uint8))
    else:
        truth_cloud = curbside.read(args.truth) if args.truth else pred
    truth_name = "classification" if kitti else (args.truth_column or "classification")
    if truth_name not in truth_cloud:
        raise DataError(f"{args.truth or args.pred} has no {truth_name!r} column; got {', '.join(truth_cloud.column_names)}")
    if "classification" not in pred:
        raise DataError(f"{pred_path} has no classification column: run `curbside ground` on it first")
    if len(truth_cloud) != len(pred):
        raise DataError(f"PRED has {len(pred)} points and TRUTH {len(truth_cloud)}: they must be the same points, "
                        "in the same order")
    errors = ground_errors(pred["classification"], truth_cloud[truth_name])
    errors["pred"] = str(pred_path)
    errors["truth"] = str(args.truth or f"{pred_path}:{truth_name}")
    if kitti:
        errors["truth_ground_codes"] = list(kitti_ground)
    prefix = Path(args.out) if args.out else pred_path.with_name(pred_path.name.split(".")[0] + "_ground_eval")
    json_path = write_json(errors, prefix.with_name(prefix.name + ".json"))
    png_path = plot_errors({pred_path.name.split(".")[0]: errors}, prefix.with_name(prefix.name + ".png"))
    print(f"total error {errors['total_error']:.2f} %, type I {errors['type_i_error']:.2f} %, "
          f"type II {errors['type_ii_error']:.2f} %, kappa {errors['kappa']:.1f} % "
          f"({errors['points']} points, {errors['ground_points']} ground)")
    print(f"report: {json_path}, {png_path}")
    return 0
