"""Synthetic UAV frames with known boxes: a flat ground 50 m below the sensor, a car, a pedestrian."""
from __future__ import annotations

import numpy as np

CAR = np.array([6.0, -3.0, -50.0 + 0.75, 4.4, 1.8, 1.5, 0.4])
PED = np.array([-4.0, 5.0, -50.0 + 0.875, 0.45, 0.45, 1.75, 0.0])


def surface_points(box, rng, density=40.0, sides=True):
    """Points on the top (and sides) of an upright box, as a LiDAR from above sees it."""
    x, y, z, length, width, height, yaw = box
    n_top = int(density * length * width)
    u = rng.uniform(-0.5, 0.5, (n_top, 2)) * (length, width)
    local = [np.column_stack([u, np.full(n_top, height / 2)])]
    if sides:
        n_side = int(density * length * height / 2)
        v = rng.uniform(-0.5, 0.5, (n_side, 2)) * (length, height)
        local.append(np.column_stack([v[:, 0], np.full(n_side, -width / 2), v[:, 1]]))
    p = np.vstack(local)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.column_stack([x + c * p[:, 0] - s * p[:, 1], y + s * p[:, 0] + c * p[:, 1], z + p[:, 2]])


def frame(seed=0, ground_half=30.0, ground_density=6.0):
    """(points (N, 4), truth boxes (2, 7), labels): ground, the car, the pedestrian (a head and shoulders)."""
    rng = np.random.default_rng(seed)
    n_ground = int(ground_density * (2 * ground_half) ** 2)
    ground = np.column_stack([rng.uniform(-ground_half, ground_half, (n_ground, 2)), rng.normal(-50.0, 0.02, n_ground)])
    car = surface_points(CAR, rng)
    head = PED[:3] + [0.0, 0.0, PED[5] / 2 - 0.02]
    ped = head + rng.normal(0, 0.03, (4, 3)) * [1, 1, 0.3]
    xyz = np.vstack([ground, car, ped])
    return np.column_stack([xyz, rng.uniform(0, 1, len(xyz))]), np.vstack([CAR, PED]), ["Car", "Pedestrian"]


def write_frames(folder, n=2, calib=True):
    """A frames folder as ``curbside simulate uav`` writes it (velodyne/*.bin, boxes/*.txt, calib.txt)."""
    from pathlib import Path

    from curbside.detection.boxes import write_seed_boxes
    from curbside.simulate.platforms_common import kitti_calib_text

    folder = Path(folder)
    (folder / "velodyne").mkdir(parents=True, exist_ok=True)
    for k in range(n):
        pts, boxes, labels = frame(k)
        pts.astype(np.float32).tofile(folder / "velodyne" / f"{k:06d}.bin")
        write_seed_boxes(folder / "boxes" / f"{k:06d}.txt", boxes, labels)
    if calib:
        (folder / "calib.txt").write_text(kitti_calib_text())
    return folder
