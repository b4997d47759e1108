"""``curbside evaluate harmonise RUN_DIR... [--truth DIR ...] [--dtm-holdout CLOUD [--crs EPSG:7415]] [--out PREFIX]``.

Seed paper 002's Table 3 (points, mean 2-D density, average spacing per source) and Table 4
(relative altimetric accuracy against a plane through the marking corners, marking-to-GNSS
residual, ICP cloud-to-cloud mean) for `curbside harmonise` output folders made from simulated
phone scans (`curbside simulate phone`): the truth (transform.json with the IMU drift) is read
beside the run's scan, or from --truth (one per run). Every registered point is also compared
with its true position (RMSE 3D). --dtm-holdout CLOUD holds CLOUD's ground points out
of a DTM, fold by fold (10 folds: every ground point once), and reports the DTM's RMSE at them (and a TIN's). Writes PREFIX.json and PREFIX.png.
"""
from __future__ import annotations

from .args import emit_summary


def add_parser(sub) -> None:
    """Add ``curbside evaluate harmonise``'s parser (its options and help) to the subparsers ``sub``."""
    parser = sub.add_parser("harmonise", help="Tables 3 and 4 of the smartphone paper for harmonise runs; DTM hold-out RMSE",
                            description=__doc__.split("\n\n", 1)[1])
    parser.add_argument("runs", metavar="RUN_DIR", nargs="*", help="folders written by curbside harmonise")
    parser.add_argument("--truth", action="append", default=[], metavar="DIR",
                        help="simulator folder (transform.json) of a run's scan, once per run (default: the scan's folder)")
    parser.add_argument("--dtm-holdout", metavar="CLOUD", help="classified cloud: DTM RMSE at held-out ground points")
    parser.add_argument("--folds", type=int, default=10, help="hold-out folds of the DTM check (default 10: each ground "
                        "point held out once)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the hold-out draw (default 0)")
    parser.add_argument("--crs", help="CRS of --dtm-holdout's cloud where its file names none")
    parser.add_argument("--truth-c2c", nargs=2, action="append", default=[], metavar=("PHONE_DIR", "ALS"),
                        help="C2C (before/after ICP) of a simulated phone scan at its true position against the ALS "
                             "ground: the floor a perfect registration reaches (repeatable)")
    parser.add_argument("--out", metavar="PREFIX", help="report prefix (default: harmonise_eval in the first run's folder)")
    parser.set_defaults(run=run)


def run(args) -> int:
    """Run ``curbside evaluate harmonise`` with the parsed ``args``; returns the exit status."""
    from pathlib import Path

    import curbside
    from ..errors import ParameterError
    from ..evaluation.harmonise import dtm_holdout, evaluate_run, plot_table4, table4_line
    from ..harmonise.pipeline import write_report

    if not args.runs and not args.dtm_holdout and not args.truth_c2c:
        raise ParameterError("give harmonise RUN_DIR folders, --truth-c2c PHONE_DIR ALS and/or --dtm-holdout CLOUD")
    if args.truth and len(args.truth) != len(args.runs):
        raise ParameterError(f"--truth given {len(args.truth)} times for {len(args.runs)} runs: give it once per run")
    if not 2 <= args.folds <= 1000:
        raise ParameterError(f"--folds {args.folds}: must be 2 to 1000")
    rows = [evaluate_run(r, args.truth[k] if args.truth else None) for k, r in enumerate(args.runs)]
    result = {"table4": rows}
    for row in rows:
        for t3 in row["table3"]:
            print(f"  Table 3 {Path(row['run']).name}: {Path(t3['source']).name}: {t3['points']:,} points, "
                  f"{t3['mean_2d_density']:.1f} points/m2, spacing {t3['average_spacing']:.3f} m")
        print("  Table 4 " + table4_line(row))
    if args.truth_c2c:
        from ..evaluation.harmonise import truth_c2c

        result["truth_c2c"] = [truth_c2c(phone, als, seed=args.seed) for phone, als in args.truth_c2c]
        for r in result["truth_c2c"]:
            print(f"  C2C at the true position {Path(r['phone']).name}: {r['after_icp']['mean']:.3f} m after ICP "
                  f"({r['before_icp']['mean']:.3f} m before, signed {r['before_icp']['signed_mean']:+.3f} m)")
    if args.dtm_holdout:
        cloud = curbside.read(args.dtm_holdout)
        if cloud.crs is None and args.crs:
            cloud.crs = curbside.cloud._as_crs(args.crs)
        result["dtm_holdout"] = {"cloud": args.dtm_holdout, **dtm_holdout(cloud, folds=args.folds, seed=args.seed)}
        d = result["dtm_holdout"]
        print(f"  DTM {d['resolution']:g} m, {d['folds']}-fold hold-out over {d['ground_points']:,} ground points: RMSE "
              f"{d['rmse']:.3f} m ({d['covered']:.1%} covered); TIN of the same points {d['tin_rmse']:.3f} m")
    first = Path(args.runs[0]) if args.runs else Path((args.dtm_holdout or args.truth_c2c[0][0]))
    first = first if first.is_dir() else first.parent
    prefix = Path(args.out) if args.out else first / "harmonise_eval"
    json_path = write_report(result, prefix.with_name(prefix.name + ".json"))
    outputs = [str(json_path)]
    if rows:
        outputs.append(str(plot_table4(rows, prefix.with_name(prefix.name + ".png"))))
    emit_summary(args, {"report": outputs[0], "files": outputs, "results": result}, "report: " + ", ".join(outputs))
    return 0
