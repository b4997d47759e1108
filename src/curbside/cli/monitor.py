"""``curbside monitor FRAMES OUT [--model baseline|pvrcnn|pointrcnn]``: traffic monitoring end to end.

Detects cars and pedestrians in every frame of FRAMES (a ``curbside simulate uav`` folder:
``velodyne/*.bin`` + ``calib.txt``, or the KITTI object layout), tracks them, and writes into OUT:

- ``detections/label_2/NNNNNN.txt`` (and ``boxes/``): what ``curbside detect`` writes;
- ``tracks.txt``: the tracked boxes, KITTI tracking format with the tracker's ids;
- ``tracks.csv``: one row per track: class, frames, speeds (mean, max), path length, start, end;
- ``summary.json``: tracks counted per class, their speeds, frames, detector and tracker time;
- where ``poses.csv`` places the frames (the simulator's): ``trajectories.gpkg`` (``--vector-format
  geojson``: RFC 7946 GeoJSON) and ``trajectories.png``.

The tracker runs with its declared (KITTI-tuned) settings; ``--preset uav`` takes those tuned on
simulated UAV flights (truth boxes with the issue's noise), ``--preset uav-pointrcnn`` those tuned on
the same flights' ``--model pointrcnn`` boxes, and any option given wins over both.
"""
from __future__ import annotations

from .args import emit_summary


def add_parser(sub) -> None:
    """Add ``curbside monitor``'s parser (its options and help) to the subparsers ``sub``."""
    from .track import add_tracking_options

    parser = sub.add_parser("monitor", help="detect and track road users: per-class counts, speeds, trajectories",
                            description=__doc__.split("\n\n", 1)[1])
    parser.add_argument("frames", metavar="FRAMES", help="frames folder (velodyne/*.bin + calib.txt)")
    parser.add_argument("output", metavar="OUT", help="output folder")
    parser.add_argument("--model", default="baseline", help="detector: baseline (default), pvrcnn or pointrcnn")
    parser.add_argument("--weights", metavar="FILE", help="weights of a learned detector (default: the packaged ones)")
    add_tracking_options(parser)
    parser.set_defaults(run=run)


def _summary(summaries, n_frames, detect_info, track_seconds, pose_path) -> dict:
    import numpy as np

    per_class = {}
    for row in summaries:
        per_class.setdefault(row["class"], []).append(row)
    classes = {}
    for name, rows in sorted(per_class.items()):
        speeds = np.array([r["mean_speed_mps"] for r in rows])
        classes[name] = {"tracks": len(rows), "moving_tracks": int(np.sum(speeds > 0.5)),
                         "mean_speed_mps": round(float(speeds.mean()), 3),
                         "max_speed_mps": round(float(max(r["max_speed_mps"] for r in rows)), 3)}
    return {"frames": n_frames, "classes": classes, "detections": detect_info["boxes"],
            "detector_seconds": round(detect_info["detector_seconds"], 3), "tracker_seconds": round(track_seconds, 3),
            "world_frame": str(pose_path) if pose_path else None}


def run(args) -> int:
    """Run ``curbside monitor`` with the parsed ``args``; returns the exit status."""
    import time
    from pathlib import Path

    from ..detection.registry import get_detector
    from ..detection.frames import detect_frames, find_frames
    from ..evaluation.tracking import records_table
    from ..io.kitti_tracking import read_detection_folder, write_tracking
    from ..io.registry import check_writable
    from ..io.vector import vector_path
    from ..tracking import products
    from .track import tracking_params

    tracker_params, filter_params = tracking_params(args)
    frames_dir, out = Path(args.frames), Path(args.output)
    find_frames(frames_dir)  # missing scans or calibration: a clear error before any work
    check_writable(out / "tracks.txt")
    detector = get_detector(args.model, args.weights)
    info = detect_frames(frames_dir, out / "detections", detector, progress=True)
    table = read_detection_folder(out / "detections")
    pose_path = products.find_poses(frames_dir / "velodyne")
    poses = products.read_poses(pose_path) if pose_path else None
    t0 = time.perf_counter()
    records, world_xy = products.track_table(table, tracker_params, filter_params, poses)
    track_seconds = time.perf_counter() - t0
    written = [write_tracking(records_table(records, str(out / "tracks.txt")), out / "tracks.txt")]
    summaries = products.track_summaries(records, tracker_params.frame_period, None if world_xy is None else list(world_xy))
    written.append(products.write_csv(summaries, out / "tracks.csv"))
    if world_xy is not None:
        vectors = vector_path(out, "trajectories", args.vector_format)
        written.append(products.write_trajectories(records, world_xy, summaries, vectors, poses.crs))
        written.append(products.plot_trajectories(records, world_xy, out / "trajectories.png",
                                                  f"{len(summaries)} tracks, {info['frames']} frames ({args.model} + "
                                                  f"{tracker_params.filter.upper()})", crs=poses.crs))
    summary = _summary(summaries, info["frames"], info, track_seconds, pose_path)
    written.append(products.write_summary(summary, out / "summary.json"))  # provenance stamped in
    counts = ", ".join(f"{v['tracks']} {k} ({v['moving_tracks']} moving, mean {v['mean_speed_mps']:.1f} m/s)"
                       for k, v in summary["classes"].items()) or "no tracks"
    emit_summary(args, {"frames": info["frames"], "detections": sum(info["boxes"].values()), "model": args.model,
                        "classes": summary["classes"], "files": [str(p) for p in written]},
                 f"{info['frames']} frames, {sum(info['boxes'].values())} detections ({args.model}) -> {counts}\n"
                 "wrote " + ", ".join(str(p) for p in written))
    return 0
