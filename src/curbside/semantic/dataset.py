"""Labelled scans for the learned classifier: reading, per-voxel truth, a cache, training samples.

A training scan is a KITTI velodyne ``.bin`` with its ``.label`` (SemanticKITTI ids, or curbside
codes as the simulator writes them), a folder of those (``velodyne/`` + ``labels/``), or a LAS/LAZ
file whose classification holds curbside/ASPRS codes. All must be in a sensor frame (sensor at
the origin).
"""
from __future__ import annotations

import dataclasses
import hashlib
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import classes as C
from ..errors import DataError, InputFileError
from ..io.registry import visible_files
from .features import FEATURE_SET_VERSION, FeatureParams, compute_features
from .labels import IGNORE, N_CLASSES, from_curbside_codes, from_semantickitti

log = logging.getLogger(__name__)

LABEL_SETS = ("auto", "semantickitti", "curbside")
SCAN_SUFFIXES = (".bin", ".las", ".laz", ".ply", ".pcd")


@dataclass
class LabelledScan:
    """Per voxel: features ``X``, majority class ``y`` and centroid; per point: voxel index and
    class; ``group``: the scan's sequence (its folder), which out-of-fold training keeps together."""

    name: str
    X: np.ndarray
    y: np.ndarray
    point_voxel: np.ndarray
    point_labels: np.ndarray
    centroids: np.ndarray
    group: str = ""


def expand_scans(paths) -> list[Path]:
    """Scan files of ``paths``: files as given, folders (or their ``velodyne/``) by name.

    Parameters
    ----------
    paths : iterable of path-like
        Scan files, or folders of them.

    Returns
    -------
    list of Path
        InputFileError where a path does not exist or a folder holds no scans.
    """
    out = []
    for p in map(Path, paths):
        if p.is_dir():
            folder = p / "velodyne" if (p / "velodyne").is_dir() else p
            found = visible_files(folder, SCAN_SUFFIXES)
            if not found:
                raise InputFileError(f"{p}: no scans ({', '.join(SCAN_SUFFIXES)}) in this folder")
            out += found
        elif p.is_file():
            out.append(p)
        else:
            raise InputFileError(f"{p}: no such file or folder")
    return out


def read_labelled(path, label_set: str = "auto"):
    """(xyz, intensity or None, raw labels, label set) of one labelled scan.

    Parameters
    ----------
    path : path-like
        A KITTI ``.bin`` with its ``labels/*.label``, or a LAS/LAZ/PLY file with classes.
    label_set : str, optional
        ``"auto"``, or the label set to read the labels as.

    Returns
    -------
    tuple
        (xyz (n, 3), intensity (n,) or None, raw labels (n,), label set name).
    """
    from .. import read
    from ..io.kitti import read_bin

    path = Path(path)
    if path.suffix.lower() == ".bin":
        cloud = read_bin(path, labels=True)
        if "semantic_label" not in cloud:
            raise InputFileError(f"{path}: no .label file beside the scan (labels/{path.stem}.label); "
                                 "a training scan needs its labels")
        raw = np.asarray(cloud["semantic_label"], dtype=np.int64)
        intensity = cloud["reflectance"] if "reflectance" in cloud else cloud.get("intensity")
    else:
        cloud = read(path)
        if "classification" not in cloud:
            raise InputFileError(f"{path}: no classification column; a training scan needs per-point classes")
        raw = np.asarray(cloud["classification"], dtype=np.int64)
        intensity = cloud.get("intensity")
    if label_set == "auto":
        kitti = np.isin(raw, (40, 48)).any() and not np.isin(raw, (C.ROAD, C.SIDEWALK)).any()
        label_set = "semantickitti" if kitti else "curbside"
    return cloud.xyz, intensity, raw, label_set


def _voxel_majority(point_voxel: np.ndarray, labels: np.ndarray, n_voxels: int) -> np.ndarray:
    """Most frequent non-ignored class of each voxel (IGNORE where all its points are ignored)."""
    keep = labels != IGNORE
    counts = np.bincount(point_voxel[keep] * N_CLASSES + labels[keep].astype(np.int64),
                         minlength=n_voxels * N_CLASSES).reshape(n_voxels, N_CLASSES)
    y = np.argmax(counts, axis=1).astype(np.uint8)
    y[counts.sum(axis=1) == 0] = IGNORE
    return y


def scan_group(path) -> str:
    """The sequence a scan belongs to: the folder above ``velodyne/`` (KITTI layout), else its folder.

    Parameters
    ----------
    path : path-like
        A scan file.

    Returns
    -------
    str
    """
    folder = Path(path).resolve().parent
    return str(folder.parent if folder.name == "velodyne" else folder)


def _cache_path(cache_dir: Path, path: Path, label_set: str, params: FeatureParams) -> Path:
    stat = path.stat()
    key = f"{path.resolve()}|{stat.st_size}|{stat.st_mtime_ns}|{label_set}|{FEATURE_SET_VERSION}|{dataclasses.astuple(params)}"
    return cache_dir / f"{path.stem}_{hashlib.sha1(key.encode()).hexdigest()[:16]}.npz"


def labelled_scan(path, params: FeatureParams = FeatureParams(), label_set: str = "auto",
                  cache_dir=None) -> LabelledScan:
    """Features and truth of one scan; with ``cache_dir``, read from / written to an ``.npz`` cache.

    Parameters
    ----------
    path : path-like
        Labelled scan (SemanticKITTI or curbside classification codes).
    params : FeatureParams
        Voxel feature parameters (part of the cache key).
    label_set : str
        Which labels to read: ``"auto"``, or the label set to force.
    cache_dir : path-like, optional
        Folder for the feature cache; None computes without caching.

    Returns
    -------
    LabelledScan
        Voxel features ``X``, voxel majority labels ``y``, each point's voxel and label, and voxel centroids.
    """
    path = Path(path)
    cached = _cache_path(Path(cache_dir), path, label_set, params) if cache_dir else None
    group = scan_group(path)
    if cached is not None and cached.is_file():
        z = np.load(cached)
        if "centroids" in z.files:  # caches written before the second stage lack them: recomputed
            return LabelledScan(path.stem, z["X"], z["y"], z["point_voxel"], z["point_labels"], z["centroids"], group)
    xyz, intensity, raw, used = read_labelled(path, label_set)
    feats = compute_features(xyz, intensity, params)
    if used == "semantickitti":
        labels = from_semantickitti(raw)
    else:
        labels = from_curbside_codes(raw, feats.height_above_ground[feats.point_voxel])
    y = _voxel_majority(feats.point_voxel, labels, len(feats.X))
    scan = LabelledScan(path.stem, feats.X, y, feats.point_voxel.astype(np.int32), labels,
                        feats.centroids.astype(np.float32), group)
    if cached is not None:
        cached.parent.mkdir(parents=True, exist_ok=True)
        tmp = cached.with_name(f".{cached.stem}.tmp.npz")
        np.savez(tmp, X=scan.X, y=scan.y, point_voxel=scan.point_voxel, point_labels=scan.point_labels,
                 centroids=scan.centroids)
        tmp.replace(cached)
    return scan


def training_sample(scans, samples_per_class: int, seed: int = 0,
                    prior_power: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X, y, weight) drawn from ``scans``: per scan and class at most ``samples_per_class`` voxels.

    The cap evens the classes out, which buys recall of poles and trunks with precision (a model
    trained on even classes calls vehicle where a vehicle is rare). ``weight`` gives each sample
    (class voxels / drawn voxels) ** ``prior_power`` (normalised to mean 1): 0 keeps the even
    classes, 1 restores the scans' class frequencies.

    Parameters
    ----------
    scans : iterable of LabelledScan
        Scans to draw from.
    samples_per_class : int
        Most voxels drawn per scan and class.
    seed : int
        Seed of the random draw.
    prior_power : float
        Exponent of the class-frequency weight (0 = even classes, 1 = the scans' frequencies).

    Returns
    -------
    X : (n, F) array
    y : (n,) int array
    weight : (n,) float array, mean 1

    Raises
    ------
    DataError
        When no scan holds a labelled voxel.
    """
    rng = np.random.default_rng(seed)
    xs, ys, ws = [], [], []
    for scan in scans:
        for c in range(N_CLASSES):
            rows = np.flatnonzero(scan.y == c)
            if not len(rows):
                continue
            weight = 1.0
            if len(rows) > samples_per_class:
                weight = len(rows) / samples_per_class
                rows = rng.choice(rows, samples_per_class, replace=False)
            xs.append(scan.X[rows])
            ys.append(scan.y[rows])
            ws.append(np.full(len(rows), weight ** prior_power))
    if not xs:
        raise DataError("no training scans given, or none with a labelled voxel")
    w = np.concatenate(ws)
    return np.concatenate(xs), np.concatenate(ys), w / w.mean()
