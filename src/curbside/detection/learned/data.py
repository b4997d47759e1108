"""Training frames for the learned detectors: folders as ``curbside simulate uav`` writes them.

A data set folder is a simulate output (``velodyne/*.bin`` + ``boxes/*.txt``) or any folder below
which such outputs lie (one per seed, or a ``train/`` split); every frame with a box file is used.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import InputFileError
from ..boxes import read_seed_boxes
from .config import CLASS_NAMES, LearnedConfig

logger = logging.getLogger(__name__)


@dataclass
class Frame:
    """One labelled frame: points (N, 4) float32 x y z reflectance, boxes (M, 7), labels (M,) int (CLASS_NAMES)."""

    name: str
    points: np.ndarray
    boxes: np.ndarray
    labels: np.ndarray


def frame_files(dataset_dir) -> list[tuple[Path, Path]]:
    """(velodyne .bin, boxes .txt) pairs under ``dataset_dir``, sorted by path.

    Parameters
    ----------
    dataset_dir : str or pathlib.Path
        A ``curbside simulate uav`` output or a folder of them (every ``velodyne/`` below it is read).

    Returns
    -------
    list of tuple of pathlib.Path
        (scan, boxes file) per frame with both; none is a one-line InputFileError.
    """
    root = Path(dataset_dir)
    if not root.is_dir():
        raise InputFileError(f"{root}: no such data set folder; give a folder written by 'curbside simulate uav'")
    pairs = []
    for velodyne in sorted(p for p in [root / "velodyne", *root.rglob("velodyne")] if p.is_dir()):
        for bin_path in sorted(velodyne.glob("*.bin")):
            txt = velodyne.parent / "boxes" / (bin_path.stem + ".txt")
            if txt.is_file():
                pairs.append((bin_path, txt))
    pairs = sorted(set(pairs))
    if not pairs:
        raise InputFileError(f"{root}: no velodyne/*.bin with boxes/*.txt below it; write frames with 'curbside simulate uav'")
    return pairs


def read_frame(bin_path: Path, box_path: Path, config: LearnedConfig | None = None) -> Frame:
    """Read one frame, keeping only the points inside the detection range (with a 2 m margin).

    Parameters
    ----------
    bin_path : pathlib.Path
        The KITTI ``.bin`` scan.
    box_path : pathlib.Path
        Its truth boxes (the seed paper's format).
    config : LearnedConfig, optional
        The detection range; the defaults where None.

    Returns
    -------
    Frame
        Name, points (float32), the boxes of known classes and their class indices.
    """
    cfg = config or LearnedConfig()
    raw = np.fromfile(bin_path, dtype=np.float32)
    if raw.size % 4:
        raise InputFileError(f"{bin_path}: size is not a multiple of 16 bytes; not a KITTI velodyne .bin")
    pts = raw.reshape(-1, 4)
    keep = ((pts[:, 0] > cfg.x_min - 2) & (pts[:, 0] < cfg.x_max + 2)
            & (pts[:, 1] > cfg.y_min - 2) & (pts[:, 1] < cfg.y_max + 2))
    boxes, names, _ = read_seed_boxes(box_path)
    known = np.array([n in CLASS_NAMES for n in names], dtype=bool)
    labels = np.array([CLASS_NAMES.index(n) for n, k in zip(names, known) if k], dtype=np.int64)
    name = f"{bin_path.parent.parent.name}/{bin_path.stem}"
    return Frame(name, np.ascontiguousarray(pts[keep]), boxes[known], labels)


def load_frames(dataset_dir, config: LearnedConfig | None = None, limit: int | None = None) -> list[Frame]:
    """All labelled frames under ``dataset_dir`` (a folder or a list of folders; the first ``limit`` of each
    folder when given: the frames sort by path, so a limit picks the same frames of a data set every time).

    Parameters
    ----------
    dataset_dir : str, pathlib.Path or list of them
        The folders read (:func:`frame_files`).
    config : LearnedConfig, optional
        The detection range; the defaults where None.
    limit : int, optional
        Frames read per folder.

    Returns
    -------
    list of Frame
        The frames.
    """
    dirs = [dataset_dir] if isinstance(dataset_dir, (str, Path)) else list(dataset_dir)
    pairs = [pair for d in dirs for pair in frame_files(d)[:limit]]
    frames = [read_frame(b, t, config) for b, t in pairs]
    logger.info("%d frames from %s (%d boxes)", len(frames), dataset_dir, sum(len(f.boxes) for f in frames))
    return frames


def crop_frame(points: np.ndarray, boxes: np.ndarray, labels: np.ndarray, x0: float, x1: float):
    """Points and boxes whose centres lie in ``x0 <= x < x1``: the window a training step sees.

    Parameters
    ----------
    points : numpy.ndarray
        (N, >=3) points.
    boxes : numpy.ndarray
        (M, 7) truth boxes.
    labels : numpy.ndarray
        (M,) labels of ``boxes``.
    x0, x1 : float
        The window's x range (m).

    Returns
    -------
    tuple of numpy.ndarray
        (points inside, boxes whose centres are inside, their labels).
    """
    keep_p = (points[:, 0] >= x0) & (points[:, 0] < x1)
    keep_b = (boxes[:, 0] >= x0) & (boxes[:, 0] < x1)
    return points[keep_p], boxes[keep_b], labels[keep_b]
