"""3D detection of cars and pedestrians in UAV LiDAR frames (seed paper 003).

    from curbside.detection import get_detector, iou_3d
    dets = get_detector("baseline").predict(points)   # points (N, 4) x y z reflectance, sensor frame
    iou_3d(dets.boxes, truth_boxes)                   # exact rotated 3D IoU

Boxes are (N, 7) float64 ``x y z length width height yaw`` in the sensor frame (:mod:`boxes`).
Modules: :mod:`boxes` (convention, text formats, exact IoU, NMS), :mod:`augment` (the paper's
scaling / translation / rotation), :mod:`base` (the detector interface), :mod:`baseline`
(training-free), :mod:`frames` (frames folders in, label_2 / paper boxes out), :mod:`dataset`
(the simulated UAV data set), :mod:`learned` (PV-RCNN- and PointRCNN-style PyTorch detectors). Names are imported lazily (no numba / torch on import).
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "as_boxes": "boxes", "iou_bev": "boxes", "iou_3d": "boxes", "nms_bev": "boxes", "bev_corners": "boxes",
    "corners_3d": "boxes", "points_in_boxes": "boxes", "read_seed_boxes": "boxes", "write_seed_boxes": "boxes",
    "read_kitti_label": "boxes", "write_kitti_label": "boxes", "wrap_angle": "boxes", "CLASSES": "boxes",
    "AugmentParams": "augment", "augment_frame": "augment",
    "Detections": "base", "Detector": "base", "get_detector": "registry", "check_points": "base", "MODELS": "base",
    "BaselineDetector": "baseline", "BaselineParams": "baseline",
    "find_frames": "frames", "read_points": "frames", "detect_frames": "frames", "write_frame": "frames",
    "load_index": "dataset", "load_frame": "dataset", "build_dataset": "dataset", "DatasetParams": "dataset",
}
__all__ = list(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
