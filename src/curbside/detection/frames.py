"""Folders of frames in, per-frame detection files out (what ``curbside detect`` and ``monitor`` run).

A frames folder is either ``curbside simulate uav``'s layout (``velodyne/NNNNNN.bin`` and one
``calib.txt``) or KITTI's object layout (``velodyne/NNNNNN.bin`` and ``calib/NNNNNN.txt``, also
below a ``training/`` or ``testing/`` folder). Each frame's detections are written twice:

* ``label_2/NNNNNN.txt``: KITTI object format with the score last
  (``type truncated occluded alpha x1 y1 x2 y2 h w l x y z ry score``), in the camera frame its
  calibration defines (the image box is not computed: ``0 0 0 0``; alpha -10 as KITTI's unknown);
* ``boxes/NNNNNN.txt``: the seed paper's ``<class> <w> <l> <h> <R> <x> <y> <z> score``, sensor frame.
"""
from __future__ import annotations

import logging
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError, InputFileError
from ..io.registry import atomic_output
from .base import Detections, Detector
from .boxes import write_kitti_label, write_seed_boxes

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class FrameSource:
    """One frame: its scan and the calibration file that defines its camera frame."""

    stem: str
    velodyne: Path
    calib: Path


def _velodyne_dir(folder: Path) -> Path:
    for cand in (folder / "velodyne", folder / "training" / "velodyne", folder / "testing" / "velodyne"):
        if cand.is_dir():
            return cand
    raise InputFileError(f"{folder}: no velodyne/ folder of .bin scans; FRAMES is a folder as 'curbside simulate uav' "
                         "writes it (velodyne/*.bin + calib.txt) or a KITTI object folder (velodyne/ + calib/)")


def find_frames(folder) -> list[FrameSource]:
    """The frames of a folder, sorted by name, each with its calibration; clear errors when either is missing.

    Parameters
    ----------
    folder : str or pathlib.Path
        A folder with ``velodyne/*.bin`` and ``calib.txt`` (or ``calib/NNNNNN.txt``), or a KITTI object
        folder (``training/`` or ``testing/`` below it is looked in too).

    Returns
    -------
    list of FrameSource
        (stem, scan path, calibration path) per frame.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputFileError(f"{folder}: no such folder")
    velodyne = _velodyne_dir(folder)
    scans = sorted(velodyne.glob("*.bin"))
    if not scans:
        raise InputFileError(f"{velodyne}: no .bin scans")
    root = velodyne.parent
    shared = root / "calib.txt"
    per_frame = root / "calib"
    out = []
    for scan in scans:
        own = per_frame / f"{scan.stem}.txt"
        calib = own if own.is_file() else shared if shared.is_file() else None
        if calib is None:
            raise InputFileError(f"{scan}: frame without calibration: no {shared} and no {own}; the camera frame of "
                                 "label_2 needs Tr_velo_to_cam (copy the calib.txt 'curbside simulate uav' wrote)")
        out.append(FrameSource(scan.stem, scan, calib))
    return out


def read_points(path) -> np.ndarray:
    """(N, 4) float64 x y z reflectance of a KITTI ``.bin``; an empty or NaN frame is a clear error.

    Parameters
    ----------
    path : str or pathlib.Path
        The scan.

    Returns
    -------
    numpy.ndarray
        (N, 4) float64.
    """
    from ..io.kitti import read_bin

    cloud = read_bin(path, labels=False)
    if len(cloud) == 0:
        raise DataError(f"{path}: empty frame (0 points); remove it or re-export the scan")
    if not np.all(np.isfinite(cloud.xyz)):
        raise DataError(f"{path}: {int((~np.isfinite(cloud.xyz)).any(axis=1).sum())} points with NaN coordinates")
    return np.column_stack([cloud.xyz, cloud["reflectance"].astype(np.float64)])


def write_frame(out: Path, stem: str, dets: Detections, calib: dict) -> list[Path]:
    """``out/label_2/STEM.txt`` and ``out/boxes/STEM.txt`` of one frame's detections.

    Parameters
    ----------
    out : pathlib.Path
        The output folder; label_2/ and boxes/ are made in it.
    stem : str
        The frame's name (e.g. "000042").
    dets : Detections
        The frame's detections.
    calib : dict
        The frame's KITTI calibration, for the camera-frame labels.

    Returns
    -------
    list of pathlib.Path
        The two files written.
    """
    (out / "label_2").mkdir(parents=True, exist_ok=True)
    (out / "boxes").mkdir(parents=True, exist_ok=True)
    return [write_kitti_label(out / "label_2" / f"{stem}.txt", dets.boxes, dets.labels, calib, dets.scores),
            write_seed_boxes(out / "boxes" / f"{stem}.txt", dets.boxes, dets.labels, dets.scores)]


def detect_frames(folder, out, detector: Detector, progress: bool = False) -> dict:
    """Detect in every frame of ``folder`` and write the per-frame files into ``out``.

    Parameters
    ----------
    folder : str or pathlib.Path
        A folder of frames (velodyne/*.bin scans, each with its KITTI calibration).
    out : str or pathlib.Path
        Output folder (label_2/ and boxes/ per frame).
    detector : Detector
        Predicts each frame's boxes.
    progress : bool
        Show a progress bar.

    Returns
    -------
    dict
        A summary: frames, boxes per class, seconds spent in the detector.
    """
    from ..io.kitti import read_calib
    from ..progress import progress as bar

    frames = find_frames(folder)
    calibs = {}
    for f in frames:  # read every calibration first: a broken one stops the run before any output
        if f.calib not in calibs:
            calibs[f.calib] = read_calib(f.calib)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    counts = {"Car": 0, "Pedestrian": 0}
    seconds = 0.0
    for f in (bar(frames, description="detect") if progress else frames):
        points = read_points(f.velodyne)
        t0 = time.perf_counter()
        dets = detector.predict(points)
        seconds += time.perf_counter() - t0
        write_frame(out, f.stem, dets, calibs[f.calib])
        for label in dets.labels:
            counts[str(label)] += 1
    shared = frames[0].velodyne.parent.parent / "calib.txt"
    if shared.is_file():
        # the camera frame of label_2 travels with the detections (the tracker and monitor read it)
        with atomic_output(out / "calib.txt") as tmp:
            shutil.copyfile(shared, tmp)
    return {"frames": len(frames), "boxes": counts, "detector_seconds": seconds}

