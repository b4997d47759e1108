"""``curbside evaluate tracking ...``: tracking scores (CLEAR MOT: MOTA, MOTP, ID switches; IDF1 by
motmetrics; HOTA by TrackEval), bird's-eye centre distance, matched within 2 m, per class.

    curbside evaluate tracking PRED TRUTH             score a `curbside track` output against KITTI tracking labels
    curbside evaluate tracking --kitti LABEL_DIR      the real-motion protocol: noisy detections from the labels,
                                                      tracker tuned leave-one-sequence-out and on all, vs AB3DMOT
    curbside evaluate tracking --scenarios            the seed paper's two scenarios: position RMSE of UKF, EKF, KF
    curbside evaluate tracking --uav DIR [DIR ...]    simulated UAV truth -> noisy detections -> tracker (UKF, EKF, KF)
        [--truth visible|filled]                      which boxes must be reported: the seen ones, the rest of each
                                                      track don't care (default: what the paper labels, a cuboid per
                                                      scan around each object the scan holds), or the seen ones and
                                                      every blink of up to --fill-gaps frames

Writes PREFIX.json (``--out``, default ``tracking_eval``) and prints the table.
"""
from __future__ import annotations

from .args import emit_summary

# The seed paper labels each scan by hand (labelCloud: a cuboid around every object in the point
# cloud, section III-a), i.e. only where the scan shows the object, as the simulator's own label_2
# does: ``visible`` is the paper's truth and the default; ``filled`` (interpolated boxes in blinks
# of up to DEFAULT_FILL_GAPS frames, most of them without a single point) stays for comparison.
DEFAULT_TRUTH = "visible"
DEFAULT_FILL_GAPS = 10  # --truth filled: the blinks of a UAV flight's truth filled, frames
DEFAULT_MIN_POINTS = 1  # --truth visible: points a box needs to be required


def add_parser(sub) -> None:
    """Add ``curbside evaluate tracking``'s parser (its options and help) to the subparsers ``sub``.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The ``curbside evaluate`` subparsers.
    """
    parser = sub.add_parser("tracking", help="score tracking: MOTA, MOTP, ID switches, IDF1, HOTA; the paper's scenarios",
                            description=__doc__.split("\n\n", 1)[1], formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    parser.add_argument("pred", metavar="PRED", nargs="?", help="tracker output, KITTI tracking text file")
    parser.add_argument("truth", metavar="TRUTH", nargs="?", help="truth, KITTI tracking label file (or a simulate uav folder)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--kitti", metavar="LABEL_DIR", help="KITTI tracking label_02 folder: run the real-motion protocol")
    mode.add_argument("--scenarios", action="store_true", help="the seed paper's pedestrian-turn and car-speed scenarios")
    mode.add_argument("--uav", metavar="DIR", nargs="+", help="`curbside simulate uav` folders: simulated tracking")
    parser.add_argument("--seeds", type=int, nargs="+", help="noise seeds the figures are measured on "
                        "(default: 10 11 12 for --kitti, 0-19 for --scenarios, 0 1 2 for --uav)")
    parser.add_argument("--tune-seeds", type=int, nargs="+", default=None, help="--kitti, --uav --tune-on, --scenarios --scenario-tuning: "
                        "noise seeds the tuning uses (default 0; 100 for --scenarios, whose figures are measured on 0-19)")
    parser.add_argument("--scenario-tuning", action="store_true", help="--scenarios: tune each filter's process noise "
                        "per scenario on --tune-seeds (one grid for all) before measuring on --seeds")
    parser.add_argument("--motion", choices=("ca", "ctra"), default="ca", help="--scenarios: the UKF's and EKF's motion model: ca "
                        "(the paper's constant acceleration, default) or ctra (constant turn rate and acceleration, the heading "
                        "drives the velocity; both filters tune its two noises on one grid)")
    parser.add_argument("--passes", type=int, default=2, help="--kitti: coordinate-descent passes of the tuning (default 2)")
    parser.add_argument("--config", metavar="JSON", help="--uav: tracker parameters as a JSON object or file, or a preset name "
                        "(kitti, uav; default: the declared, KITTI-tuned ones)")
    parser.add_argument("--tune-on", metavar="DIR", nargs="+", help="--uav: also tune on these flights (other seeds) and score with that")
    parser.add_argument("--tune-from", metavar="NAME", help="--uav --tune-on: start the tuning from this preset's recorded start "
                        "and search its grid (uav, uav-pointrcnn: evaluation.tracking.UAV_TUNINGS; reproduces the preset; uav-s20: session 20's retune, not shipped); "
                        "default: from --config over the whole UAV grid")
    parser.add_argument("--truth", dest="truth_kind", choices=("visible", "filled"), default=None,
                        help="--uav (or a UAV folder as TRUTH): visible = the boxes seen by at least --min-points points must be "
                        "reported, the frames between a track's first and last sighting are don't care (KITTI devkit style; "
                        "the default: the seed paper labels a cuboid around each object in each scan); filled = every box "
                        "seen by a point and the track's blinks of up to --fill-gaps frames must be reported")
    # None: not given (a KITTI label file as TRUTH refuses them given); resolved by _truth_options
    parser.add_argument("--fill-gaps", type=int, default=None,
                        help=f"--truth filled: truth blinks of up to this many frames are filled (default {DEFAULT_FILL_GAPS})")
    parser.add_argument("--min-points", type=int, default=None,
                        help=f"--truth visible: fewest points in a box that must be reported (default {DEFAULT_MIN_POINTS})")
    parser.add_argument("--detector", choices=("baseline", "pvrcnn", "pointrcnn"),
                        help="--uav: track this detector's boxes on the flights instead of noisy truth boxes")
    parser.add_argument("--detections", metavar="DIR", help="--uav: track the boxes a detector wrote to DIR/<flight name> "
                        "(`curbside detect FLIGHT DIR/<flight name>`) for each --uav and --tune-on flight, instead of noisy truth")
    parser.add_argument("--work", metavar="DIR", help="--uav --detector: folder for the detector's per-frame files "
                        "(default: a temporary folder)")
    parser.add_argument("--radius", type=float, help="--uav: score only boxes within this ground distance of the sensor, m")
    parser.add_argument("--max-distance", type=float, default=2.0, help="largest centre distance of a match, m (default 2)")
    parser.add_argument("--out", metavar="PREFIX", default="tracking_eval", help="report prefix (default tracking_eval)")
    parser.set_defaults(run=run)


def _row(name, s) -> str:
    if not s.get("sequences"):
        return f"  {name:34s} (no truth of this class)"
    return (f"  {name:34s} MOTA {s['MOTA']:.3f}  MOTP {s['MOTP_m']:.3f} m  IDSW {s['IDSW']:4d}  IDF1 {s['IDF1']:.3f}  "
            f"HOTA {s['HOTA'] if s['HOTA'] is None else format(s['HOTA'], '.3f')}  FP {s['FP']:5d}  FN {s['FN']:5d}  GT {s['GT']}")


def _print_kitti(res) -> None:
    from ..evaluation.tracking import EVAL_CLASSES

    print(f"KITTI tracking {', '.join(res['sequences'])}: figures on noise seeds {res['eval_seeds']}, "
          f"tuning on seeds {res['tune_seeds']}")
    for c in EVAL_CLASSES:
        print(f"{c}:")
        for held in res["sequences"]:
            print(_row(f"UKF tracker, held-out {held}", res["loso"][held][c]))
        print(_row("UKF tracker, leave-one-out overall", res["loso"]["overall"][c]))
        print(_row("UKF tracker, tuned on all", res["tuned_on_all"][c]))
        print(_row("AB3DMOT-style (3D IoU)", res["ab3dmot"][c]))
        print(_row("AB3DMOT-style (centre distance)", res["ab3dmot_distance"][c]))
    print(f"frames/s: tracker {res['tuned_on_all']['frames_per_s']:.0f}, AB3DMOT-style {res['ab3dmot']['frames_per_s']:.0f}")


def _uav(args, config, ev, log) -> dict:
    """``--uav``: noisy truth boxes or, with ``--detector``, the detector's boxes, tracked and scored."""
    import tempfile
    from pathlib import Path

    from ..errors import ParameterError

    shared = sorted({str(Path(f).resolve()) for f in args.uav} & {str(Path(f).resolve()) for f in args.tune_on or ()})
    if shared:  # tuning on a scored flight makes its figure in-sample
        raise ParameterError(f"--tune-on {shared[0]} is also scored (--uav){f' (and {len(shared) - 1} more)' if len(shared) > 1 else ''}: "
                             "tune on other flights")

    grid = None
    if args.tune_from:
        if not args.tune_on or args.config:
            raise ParameterError("--tune-from needs --tune-on and sets the start itself: leave --config out")
        config, grid = ev.uav_tuning(args.tune_from)
    if args.detections and args.detector:
        raise ParameterError("--detections gives the boxes --detector would make: give one of them")

    def protocol(work):
        dets = tune = None
        if work is not None:  # the detector on the measured flights and on those tuned on
            dets = ev.detector_detections(args.uav, args.detector, work)
            tune = ev.detector_detections(args.tune_on, args.detector, work) if args.tune_on else None
        elif args.detections:
            dets, tune = saved_detections(args.uav, args.detections), saved_detections(args.tune_on or (), args.detections) or None
        return ev.uav_protocol(args.uav, config, tuple(args.seeds or (0, 1, 2)), fill_gaps=args.fill_gaps, radius=args.radius,
                               tune_folders=args.tune_on or (), tune_seeds=tuple(args.tune_seeds or (0,)), log=log.info, detections=dets,
                               tune_detections=tune, truth=args.truth_kind, min_points=args.min_points, tune_grid=grid)

    if not args.detector:
        return protocol(None)
    if args.work:
        return protocol(args.work)
    with tempfile.TemporaryDirectory(prefix="curbside_uav_dets_") as tmp:
        return protocol(tmp)


def saved_detections(folders, root) -> dict:
    """{flight: TrackingTable} of the boxes `curbside detect` wrote for each flight to ``root``/<flight name>.

    Parameters
    ----------
    folders : sequence of paths
        The flights.
    root : path
        The folder holding one `curbside detect` output per flight, named as the flight.

    Returns
    -------
    dict
    """
    from pathlib import Path

    from ..errors import InputFileError
    from ..io.kitti_tracking import read_detection_folder

    missing = [f for f in folders if not (Path(root) / Path(f).name).is_dir()]
    if missing:
        raise InputFileError(f"--detections: no `curbside detect` output {Path(root) / Path(missing[0]).name}; run curbside detect "
                             f"{missing[0]} {Path(root) / Path(missing[0]).name} (one folder per flight, named as the flight)")
    return {str(f): read_detection_folder(Path(root) / Path(f).name) for f in folders}


def _pred_and_truth(args, ev):
    """(pred, truth, report head) of ``evaluate tracking PRED TRUTH``: a UAV flight folder as TRUTH gives
    its seen boxes (the default --truth visible; read by the caller, with its don't-care boxes) or, with
    --truth filled, its filled truth (blinks of up to --fill-gaps frames filled); a KITTI label file's boxes are scored as they are, so the options that choose a
    flight's truth are refused with it rather than ignored."""
    from pathlib import Path

    from ..errors import ParameterError
    from ..io.kitti_tracking import read_tracking

    folder = Path(args.truth).is_dir()
    if not folder:
        given = ([f"--truth {args.truth_kind}"] if args.truth_kind == "visible" else []) + \
                (["--min-points"] if args.min_points is not None else []) + (["--fill-gaps"] if args.fill_gaps is not None else [])
        if given:
            raise ParameterError(f"{' and '.join(given)} {'needs' if len(given) == 1 else 'need'} a UAV folder as TRUTH "
                                 f"(`curbside simulate uav` output); {args.truth} is a KITTI label file, whose boxes are "
                                 f"scored as they are: leave {'it' if len(given) == 1 else 'them'} out")
    _truth_options(args)
    pred = read_tracking(args.pred)
    res = {"pred": args.pred, "truth": args.truth}
    if not folder:
        return pred, read_tracking(args.truth), res
    res.update(truth_kind=args.truth_kind, fill_gaps=args.fill_gaps if args.truth_kind == "filled" else None,
               min_points=args.min_points if args.truth_kind == "visible" else None)
    # the filled truth is read here; the visible one (required and don't-care boxes) by the caller
    return pred, ev.read_uav_truth(args.truth, args.fill_gaps if args.truth_kind == "filled" else 0), res


def _truth_options(args) -> None:
    """--truth, --fill-gaps and --min-points not given take their defaults; an option of the other
    truth is refused rather than ignored (--fill-gaps meant the filled truth when it was the default)."""
    from ..errors import ParameterError

    args.truth_kind = DEFAULT_TRUTH if args.truth_kind is None else args.truth_kind
    for option, value, truth in (("--fill-gaps", args.fill_gaps, "filled"), ("--min-points", args.min_points, "visible")):
        if value is not None and args.truth_kind != truth:
            raise ParameterError(f"{option} applies to the {truth} truth, but this scores the {args.truth_kind} one: "
                                 f"add --truth {truth}, or leave {option} out")
    args.fill_gaps = DEFAULT_FILL_GAPS if args.fill_gaps is None else args.fill_gaps
    args.min_points = DEFAULT_MIN_POINTS if args.min_points is None else args.min_points


def run(args) -> int:
    """Run ``curbside evaluate tracking`` with the parsed ``args``.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit status (0; bad options raise ParameterError, which the CLI turns into exit 2).
    """
    import json
    import logging
    from pathlib import Path

    from ..errors import ParameterError
    from ..evaluation import tracking as ev

    log = logging.getLogger("curbside.evaluate.tracking")
    if args.kitti:
        res = ev.kitti_protocol(args.kitti, tuple(args.tune_seeds or (0,)), tuple(args.seeds or (10, 11, 12)), args.passes, log=log.info)
        _print_kitti(res)
    elif args.scenarios:
        from ..tracking.scenarios import scenario_table

        seeds = args.seeds or list(range(20))
        tune_seeds = (args.tune_seeds or [100]) if args.scenario_tuning else None
        if tune_seeds and set(tune_seeds) & set(seeds):
            # a noise seed both tuned and measured on makes the table an in-sample figure
            raise ParameterError(f"--tune-seeds {' '.join(map(str, sorted(set(tune_seeds) & set(seeds))))} are also measured "
                                 "(--seeds): tune on other seeds (default 100)")
        res = {"seeds": seeds, "tune_seeds": tune_seeds, "motion": args.motion,
               "position_rmse_m": scenario_table(seeds, tune_seeds=tune_seeds, motion=args.motion)}
        for name, row in res["position_rmse_m"].items():
            print(f"{name}: position RMSE " + ", ".join(f"{k} {row[k]:.4f} m" for k in ("ukf", "ekf", "kf", "detections"))
                  + f"; UKF - EKF {1e3 * row['ukf_minus_ekf']:+.3f} +- {1e3 * row['ukf_minus_ekf_se']:.3f} mm (paired, 1 s.e.)"
                  + (f"; process noise {row['process_noise']}" if "process_noise" in row else ""))
    elif args.uav:
        from ..tracking.tracker import PRESETS

        config = None
        if args.config in PRESETS:  # a preset's settings as the flat config
            config = {**ev.default_config(), **PRESETS[args.config][0], **{"f_" + k: v for k, v in PRESETS[args.config][1].items()}}
        elif args.config:
            try:
                config = json.loads(Path(args.config).read_text()) if Path(args.config).is_file() else json.loads(args.config)
            except ValueError as exc:
                raise ParameterError(f"--config {args.config}: not a JSON object ({exc})") from None
        _truth_options(args)
        res = _uav(args, config, ev, log)
        for name in ("ukf", "ekf", "kf"):
            for c in ev.EVAL_CLASSES:
                print(_row(f"{name.upper()} {c}", res[name][c]))
        if "tuned_on_uav" in res:
            for c in ev.EVAL_CLASSES:
                print(_row(f"UKF tuned on {len(res['tuned_on_uav']['folders'])} other flights, {c}", res["tuned_on_uav"]["ukf"][c]))
    else:
        if not (args.pred and args.truth):
            raise ParameterError("give PRED and TRUTH, or one of --kitti, --scenarios, --uav")
        pred, truth, res = _pred_and_truth(args, ev)
        n = int(max(truth.frame.max() if len(truth) else -1, pred.frame.max() if len(pred) else -1)) + 1
        if res.get("truth_kind") == "visible":  # the reports on don't-care boxes left out
            from ..tracking.products import find_poses, read_poses

            found = find_poses(Path(args.truth) / "label_2")
            truth, dont_care = ev.read_uav_visible_truth(args.truth, args.min_points, read_poses(found) if found else None)
            pred = ev.drop_dont_care(truth, dont_care, pred, args.max_distance, n)
        for c in ev.EVAL_CLASSES:
            res[c] = ev.score_sequences([(truth, pred, n)], c, args.max_distance)
            print(_row(c, res[c]))
    out = Path(args.out).with_suffix(".json") if not str(args.out).endswith(".json") else Path(args.out)
    ev.write_results(res, out)  # provenance stamped in
    emit_summary(args, {"report": str(out), "results": res}, f"report: {out}")
    return 0
