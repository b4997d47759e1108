"""``curbside track DETS OUT [--filter ukf|ekf|kf]``: multi-object tracking of 3D boxes.

DETS is a KITTI tracking text file (``frame track_id type truncated occluded alpha x1 y1 x2 y2 h w
l x y z ry [score]``, camera frame, ground plane x-z; the input track ids are ignored) or a
``curbside detect`` output folder (``label_2/NNNNNN.txt`` per frame, score last). OUT is the same
KITTI tracking format with the tracker's ids. Beside OUT go ``tracks.csv`` (one row per track:
frames, speeds, path length) and, where a ``poses.csv`` places the frames in the world (the UAV
simulator's, found beside DETS or one folder up, or given with ``--poses``), the tracking runs in
the world frame and ``trajectories.gpkg`` (``--vector-format geojson``: RFC 7946 GeoJSON) and
``trajectories.png`` are written too.
"""
from __future__ import annotations

from .args import emit_summary


def add_parser(sub) -> None:
    """Add ``curbside track``'s parser (its options and help) to the subparsers ``sub``."""
    parser = sub.add_parser("track", help="track 3D boxes over frames (UKF / EKF / KF + Hungarian matching)",
                            description=__doc__.split("\n\n", 1)[1])
    parser.add_argument("dets", metavar="DETS", help="KITTI tracking text file or `curbside detect` output folder")
    parser.add_argument("output", metavar="OUT", help="output KITTI tracking text file")
    parser.add_argument("--poses", metavar="POSES", help="poses.csv placing the frames in the world (default: found beside DETS)")
    parser.add_argument("--no-poses", action="store_true", help="ignore any poses.csv: track in the sensor frame")
    add_tracking_options(parser)
    parser.set_defaults(run=run)


def add_tracking_options(parser) -> None:
    """The tracker's and the filter's declared parameters and the vector format (``track`` and ``monitor``)."""
    from .. import params
    from ..io.vector import add_vector_options
    from ..tracking.filters import FilterParams
    from ..tracking.tracker import TrackerParams

    from ..tracking.tracker import PRESETS

    add_vector_options(parser)
    parser.add_argument("--preset", choices=sorted(PRESETS), help="tuned settings: kitti (the declared defaults, tuned on "
                        "KITTI tracking), uav (tuned on simulated UAV flights' noisy truth boxes) or uav-pointrcnn (on the "
                        "same flights' pointrcnn boxes); options given on top win")
    params.add_arguments(parser, TrackerParams, only_given=True)  # a preset yields to what is given
    params.add_arguments(parser, FilterParams, prefix="f_", only_given=True)
    for action in parser._actions:  # the declaration's free-text options get their choices here
        if action.dest == "filter":
            action.choices = ["ukf", "ekf", "kf"]
        elif action.dest == "cost":
            action.choices = ["distance", "iou"]


def tracking_params(args) -> tuple:
    """(TrackerParams, FilterParams) of ``--preset`` with the options given on top (``track`` and ``monitor``).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (an option given is an attribute; tracker options by field name,
        filter options as ``f_FIELD``).

    Returns
    -------
    tuple of (TrackerParams, FilterParams)
        The tracker's and the filter's parameters; ParameterError where a CTRA option would change nothing.
    """
    from ..tracking.filters import FilterParams
    from ..tracking.tracker import TrackerParams, preset_params

    tracker = {f: getattr(args, f) for f in TrackerParams.__dataclass_fields__ if hasattr(args, f)}
    filt = {f: getattr(args, "f_" + f) for f in FilterParams.__dataclass_fields__ if hasattr(args, "f_" + f)}
    tracker_params, filter_params = preset_params(getattr(args, "preset", None), tracker, filt)
    _refuse_unused_motion_options(tracker_params, filter_params, filt)
    return tracker_params, filter_params


def _refuse_unused_motion_options(tracker_params, filter_params, given: dict) -> None:
    """The CTRA model and its noises act only in the UKF and EKF with ``--f-motion ctra``: given
    anywhere else they would change nothing, so they are refused rather than ignored."""
    from ..errors import ParameterError

    if filter_params.motion == "ctra" and tracker_params.filter == "kf":
        raise ParameterError("--f-motion ctra is a UKF/EKF model; the kf keeps its linear constant-velocity model: "
                             "use --filter ukf or ekf, or leave --f-motion out")
    for name in ("yaw_accel", "init_turn_rate"):
        if name in given and (filter_params.motion != "ctra" or tracker_params.filter == "kf"):
            option = "--f-" + name.replace("_", "-")
            raise ParameterError(f"{option} is a noise of the UKF/EKF's ctra model, which this run ({tracker_params.filter}, "
                                 f"motion {filter_params.motion}) does not use: add --f-motion ctra with --filter ukf or "
                                 f"ekf, or leave {option} out")


def run(args) -> int:
    """Run ``curbside track`` with the parsed ``args``; returns the exit status."""
    from pathlib import Path

    import numpy as np

    from ..errors import FormatError
    from ..evaluation.tracking import records_table
    from ..io.kitti_tracking import read_detections, write_tracking
    from ..io.registry import check_writable
    from ..io.vector import vector_path
    from ..tracking import products

    tracker_params, filter_params = tracking_params(args)
    dets_path, out = Path(args.dets), Path(args.output)
    check_writable(out, inputs=[dets_path] if dets_path.is_file() else [])
    table = read_detections(dets_path)
    table = table.subset(table.type.astype(str) != "DontCare")
    bad = np.flatnonzero(np.any(table.values[:, 7:10] <= 0, axis=1))
    if len(bad):
        raise FormatError(f"{dets_path}: box of frame {int(table.frame[bad[0]])} has a size <= 0 (h w l = "
                          f"{' '.join(f'{v:g}' for v in table.values[bad[0], 7:10])}); drop it or fix it")
    pose_path = None if args.no_poses else (Path(args.poses) if args.poses else products.find_poses(dets_path))
    poses = products.read_poses(pose_path) if pose_path else None
    records, world_xy = products.track_table(table, tracker_params, filter_params, poses)
    write_tracking(records_table(records, str(out)), out)
    summaries = products.track_summaries(records, tracker_params.frame_period,
                                         None if world_xy is None else list(world_xy))
    written = [out, products.write_csv(summaries, out.with_name("tracks.csv"))]
    if world_xy is not None:
        vectors = vector_path(out.parent, "trajectories", args.vector_format)
        written.append(products.write_trajectories(records, world_xy, summaries, vectors, poses.crs))
        written.append(products.plot_trajectories(records, world_xy, out.with_name("trajectories.png"),
                                                  f"{len(summaries)} tracks ({tracker_params.filter.upper()})", crs=poses.crs))
    n_frames = max(int(table.frame.max()) + 1 if len(table) else 0, table.n_frames or 0)
    classes = {}
    for row in summaries:
        classes[row["class"]] = classes.get(row["class"], 0) + 1
    emit_summary(args, {"detections": len(table), "frames": n_frames, "tracks": len(summaries), "tracks_by_class": classes,
                        "boxes": len(records), "poses": str(pose_path) if poses else None,
                        "files": [str(p) for p in written]},
                 f"{len(table)} detections in {n_frames} frames -> {len(summaries)} tracks "
                 f"({', '.join(f'{v} {k}' for k, v in sorted(classes.items())) or 'none'}), {len(records)} boxes"
                 f"{'; world frame from ' + str(pose_path) if poses else ''}\n"
                 "wrote " + ", ".join(str(p) for p in written))
    return 0
