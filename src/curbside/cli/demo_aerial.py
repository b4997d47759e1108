"""Demo step ``aerial``: a short simulated UAV flight, detected (the packaged pointrcnn), tracked and scored
against its truth.

The flight (``curbside simulate uav``), the detections and tracks (what ``curbside monitor`` writes)
and the scores (``curbside evaluate detection`` / ``evaluate tracking``) are all computed here, on
the simulator's own truth boxes and tracks.
"""
from __future__ import annotations

from pathlib import Path

FRAMES = 25  # 2.5 s at 10 Hz: enough for tracks to form, a few seconds of detection
#: the packaged learned detector (cluster proposals + learned refinement; its test AP in README.md)
DETECTOR = "pointrcnn"
TRACKING_PRESET = "uav-pointrcnn"  # the tracker settings tuned on the packaged pointrcnn's boxes of simulated flights


def _detection_scores(flight: Path, detections: Path) -> dict:
    """Table I row (AP car @0.7, pedestrian @0.55) of the written detections against the truth boxes."""
    import numpy as np

    from ..detection.boxes import read_seed_boxes
    from ..detection.frames import find_frames, read_points
    from ..evaluation.detection import FrameResult, count_points, detection_table

    results = []
    for f in find_frames(flight):
        gt_boxes, gt_labels, _ = read_seed_boxes(flight / "boxes" / f"{f.stem}.txt")
        boxes, labels, scores = read_seed_boxes(detections / "boxes" / f"{f.stem}.txt")
        scores = np.ones(len(boxes)) if scores is None else scores
        results.append(FrameResult(gt_boxes, gt_labels, boxes, labels, scores,
                                   count_points(read_points(f.velodyne), gt_boxes)))
    return detection_table(results)


def _track(flight: Path, out: Path, info: dict) -> tuple[list, list[Path], object]:
    """Track the detections in the world frame of the flight's poses, with the settings tuned on the
    packaged pointrcnn's boxes of simulated flights (``--preset uav-pointrcnn``); write tracks.txt, the
    trajectories (GeoPackage in the poses' CRS) and their PNG (map furniture with that CRS). Returns
    the records, the files written and the poses."""
    from ..evaluation.tracking import records_table
    from ..io.kitti_tracking import read_detection_folder, write_tracking
    from ..tracking import products
    from ..tracking.tracker import preset_params

    params, filter_params = preset_params(TRACKING_PRESET)
    table = read_detection_folder(out / "detections")
    pose_path = products.find_poses(flight / "velodyne")
    poses = products.read_poses(pose_path) if pose_path else None
    records, world_xy = products.track_table(table, params, filter_params, poses)
    write_tracking(records_table(records, str(out / "tracks.txt")), out / "tracks.txt")
    written = []
    if world_xy is not None:
        title = (f"{len({r.track_id for r in records})} tracks, {info['frames']} frames "
                 f"({DETECTOR} + {params.filter.upper()})")
        summaries = products.track_summaries(records, params.frame_period, list(world_xy))
        written.append(products.write_trajectories(records, world_xy, summaries, out / "trajectories.gpkg", poses.crs))
        written.append(products.plot_trajectories(records, world_xy, out / "trajectories.png", title, crs=poses.crs))
    return records, written, poses


def run_demo(out_dir: Path, seed: int) -> list[str]:
    """The demo's aerial traffic monitoring (paper 003) step, from ``seed``: writes its products under
    ``out_dir``; returns the lines it reports."""
    import time

    from ..detection.registry import get_detector
    from ..detection.frames import detect_frames
    from ..evaluation.tracking import EVAL_CLASSES, drop_dont_care, read_uav_visible_truth, score_sequences
    from ..io.kitti_tracking import read_tracking
    from ..simulate.scene import generate_street
    from ..simulate.uav import simulate_uav

    out = Path(out_dir) / "aerial"
    flight_dir, monitor_dir = out / "flight", out / "monitor"
    t0 = time.perf_counter()
    flight = simulate_uav(generate_street(seed, 200.0), seed, frames=FRAMES)
    flight.write(flight_dir)
    t_sim = time.perf_counter() - t0
    info = detect_frames(flight_dir, monitor_dir / "detections", get_detector(DETECTOR, None))
    records, trajectories, poses = _track(flight_dir, monitor_dir, info)
    det = _detection_scores(flight_dir, monitor_dir / "detections")
    # scored as the paper labels: the boxes each scan shows; the unseen stretches of a track don't care
    truth, dont_care = read_uav_visible_truth(flight_dir, 1, poses)
    n = info["frames"]
    pred = drop_dont_care(truth, dont_care, read_tracking(monitor_dir / "tracks.txt"), 2.0, n)
    fps = info["frames"] / info["detector_seconds"] if info["detector_seconds"] > 0 else float("inf")
    car, ped = det["rows"][0], det["rows"][1]
    lines = [f"UAV flight, seed {seed}: {info['frames']} frames simulated in {t_sim:.1f} s -> {flight_dir}",
             f"{DETECTOR} detector: {info['boxes'].get('Car', 0)} Car, {info['boxes'].get('Pedestrian', 0)} Pedestrian "
             f"boxes, {fps:.1f} frames/s",
             f"detection vs simulator truth (11-point AP, %): car @0.7 {car['ap11']:.2f}, pedestrian @0.55 "
             f"{ped['ap11']:.2f}, mAP {det['map_ap11']:.2f} (R40 mAP {det['map_ap40']:.2f})"]
    for cls in EVAL_CLASSES:
        s = score_sequences([(truth, pred, n)], cls)
        if s.get("sequences"):
            lines.append(f"tracking {cls} vs simulator truth (boxes seen): MOTA {s['MOTA']:.2f}, IDF1 {s['IDF1']:.2f}, "
                         f"IDSW {s['IDSW']}, FP {s['FP']}, FN {s['FN']} of {s['GT']} truth boxes")
        else:
            lines.append(f"tracking {cls}: no {cls} in the truth of this flight")
    lines.append(f"tracks: {monitor_dir / 'tracks.txt'}"
                 + (f", trajectories: {', '.join(str(p) for p in trajectories)}" if trajectories else ""))
    return lines
