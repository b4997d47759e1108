"""Upright 3D boxes: one convention, text formats, exact rotated IoU, rotated NMS.

Convention (everywhere in :mod:`curbside.detection`): an (N, 7) float64 array of
``x, y, z, length, width, height, yaw`` in the sensor (velodyne) frame: centre of the box,
length along the heading, width across it, height along +Z, yaw about +Z in radians
(0 = heading along +x), wrapped to [-pi, pi).

Text formats:

* the seed paper's ``<class> <w> <l> <h> <R> <x> <y> <z>`` (centre, sensor frame), optionally
  with a score appended (:func:`read_seed_boxes`, :func:`write_seed_boxes`);
* KITTI object ``label_2`` in the camera frame a ``calib.txt`` defines, optionally with a score
  (:func:`read_kitti_label`, :func:`write_kitti_label`), through :mod:`curbside.io.kitti`.

IoU is exact for upright boxes: the bird's-eye-view intersection of two rotated rectangles is a
convex polygon (Sutherland-Hodgman clipping of one rectangle by the other's four half-planes,
area by the shoelace formula) and the 3D intersection is that area times the overlap of the two
height intervals. KITTI's and OpenPCDet's evaluators compute the same quantity (``rotate_iou``,
``boxes_iou3d``); it is written here in numba because those live in CUDA / C++ extensions.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import DataError, FormatError, InputFileError
from . import _iou_kernels  # numba clipping kernels, module level: numba caches them on disk

#: column names of the (N, 7) box array
COLUMNS = ("x", "y", "z", "length", "width", "height", "yaw")
CLASSES = ("Car", "Pedestrian")


def as_boxes(boxes, name: str = "boxes") -> np.ndarray:
    """``boxes`` as a C-contiguous (N, 7) float64 array; a clear error for another shape, NaN or size <= 0.

    Parameters
    ----------
    boxes : array_like
        (N, 7) x y z length width height yaw, or one box (7,); empty gives (0, 7).
    name : str
        What the error message calls them.

    Returns
    -------
    numpy.ndarray
        (N, 7) float64.
    """
    arr = np.ascontiguousarray(np.asarray(boxes, dtype=np.float64))
    if arr.size == 0:
        return np.zeros((0, 7))
    if arr.ndim == 1 and arr.shape[0] == 7:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != 7:
        raise DataError(f"{name}: expected an (N, 7) array x y z length width height yaw; got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise DataError(f"{name}: NaN or infinite values in {int((~np.isfinite(arr)).any(axis=1).sum())} boxes")
    if np.any(arr[:, 3:6] <= 0):
        raise DataError(f"{name}: length, width and height must be > 0")
    return arr


def wrap_angle(angle):
    """Angles wrapped to [-pi, pi).

    Parameters
    ----------
    angle : float or array_like
        Angles, radians.

    Returns
    -------
    numpy.ndarray
        The same angles in [-pi, pi), float64.
    """
    return (np.asarray(angle, dtype=np.float64) + np.pi) % (2 * np.pi) - np.pi


def bev_corners(boxes) -> np.ndarray:
    """(N, 4, 2) bird's-eye-view corners, counter-clockwise: front-right, front-left, rear-left, rear-right.

    Parameters
    ----------
    boxes : array_like
        (N, 7) boxes.

    Returns
    -------
    numpy.ndarray
        (N, 4, 2) corner x y.
    """
    b = as_boxes(boxes)
    c, s = np.cos(b[:, 6]), np.sin(b[:, 6])
    # local corners (+l/2, -w/2), (+l/2, +w/2), (-l/2, +w/2), (-l/2, -w/2): counter-clockwise
    lx = np.array([0.5, 0.5, -0.5, -0.5])[None] * b[:, 3:4]
    ly = np.array([-0.5, 0.5, 0.5, -0.5])[None] * b[:, 4:5]
    x = b[:, 0:1] + lx * c[:, None] - ly * s[:, None]
    y = b[:, 1:2] + lx * s[:, None] + ly * c[:, None]
    return np.stack([x, y], axis=2)


def corners_3d(boxes) -> np.ndarray:
    """(N, 8, 3) corners: the four BEV corners at the bottom, then the same four at the top.

    Parameters
    ----------
    boxes : array_like
        (N, 7) boxes.

    Returns
    -------
    numpy.ndarray
        (N, 8, 3) corner x y z.
    """
    b = as_boxes(boxes)
    bev = bev_corners(b)
    bottom = np.concatenate([bev, (b[:, 2] - b[:, 5] / 2)[:, None, None].repeat(4, 1)], axis=2)
    top = np.concatenate([bev, (b[:, 2] + b[:, 5] / 2)[:, None, None].repeat(4, 1)], axis=2)
    return np.concatenate([bottom, top], axis=1)


def points_in_boxes(points, boxes, margin: float = 0.0) -> np.ndarray:
    """(N, M) boolean: point n lies inside box m (closed, grown by ``margin`` on every side).

    Parameters
    ----------
    points : array_like
        (N, >= 3) points; x y z are read.
    boxes : array_like
        (M, 7) boxes.
    margin : float
        Grows each box by this on every side, m.

    Returns
    -------
    numpy.ndarray
        (N, M) bool.
    """
    p = np.asarray(points, dtype=np.float64)[:, :3]
    b = as_boxes(boxes)
    out = np.zeros((len(p), len(b)), dtype=bool)
    for m, (cx, cy, cz, length, width, height, yaw) in enumerate(b):
        d = p - (cx, cy, cz)
        c, s = np.cos(yaw), np.sin(yaw)
        out[:, m] = ((np.abs(d[:, 0] * c + d[:, 1] * s) <= length / 2 + margin)
                     & (np.abs(-d[:, 0] * s + d[:, 1] * c) <= width / 2 + margin)
                     & (np.abs(d[:, 2]) <= height / 2 + margin))
    return out


# -- exact rotated IoU ------------------------------------------------------------------------
def _pairwise(a, b, mode: int) -> np.ndarray:
    a, b = as_boxes(a, "boxes a"), as_boxes(b, "boxes b")
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    k = _iou_kernels

    def parts(x):
        # corners, z interval, BEV area, volume, circumradius (a cheap reject), BEV centre
        z = np.column_stack([x[:, 2] - x[:, 5] / 2, x[:, 2] + x[:, 5] / 2])
        return (np.ascontiguousarray(bev_corners(x)), z, x[:, 3] * x[:, 4], x[:, 3] * x[:, 4] * x[:, 5],
                0.5 * np.hypot(x[:, 3], x[:, 4]), np.ascontiguousarray(x[:, :2]))

    ca, za, aa, va, ra, xa = parts(a)
    cb, zb, ab, vb, rb, xb = parts(b)
    return k.pairwise(ca, cb, za, zb, aa, ab, va, vb, ra, rb, xa, xb, mode)


def iou_bev(a, b) -> np.ndarray:
    """(N, M) exact bird's-eye-view IoU of rotated boxes ``a`` (N, 7) and ``b`` (M, 7).

    Parameters
    ----------
    a : array_like
        (N, 7) boxes, x y z length width height yaw (upright: yaw about z only).
    b : array_like
        (M, 7) boxes.

    Returns
    -------
    numpy.ndarray
        (N, M) float64 bird's-eye IoU in [0, 1].
    """
    return _pairwise(a, b, 0)


def iou_3d(a, b) -> np.ndarray:
    """(N, M) exact 3D IoU of upright rotated boxes: BEV intersection area x height overlap over the union.

    Parameters
    ----------
    a : array_like
        (N, 7) boxes, x y z length width height yaw (upright: yaw about z only).
    b : array_like
        (M, 7) boxes.

    Returns
    -------
    numpy.ndarray
        (N, M) float64 3D IoU in [0, 1].
    """
    return _pairwise(a, b, 1)


def intersection_bev(a, b) -> np.ndarray:
    """(N, M) area of the BEV intersection, m^2.

    Parameters
    ----------
    a : array_like
        (N, 7) boxes, x y z length width height yaw (upright: yaw about z only).
    b : array_like
        (M, 7) boxes.

    Returns
    -------
    numpy.ndarray
        (N, M) float64 intersection areas, m^2.
    """
    return _pairwise(a, b, 2)


def intersection_3d(a, b) -> np.ndarray:
    """(N, M) volume of the 3D intersection, m^3.

    Parameters
    ----------
    a : array_like
        (N, 7) boxes, x y z length width height yaw (upright: yaw about z only).
    b : array_like
        (M, 7) boxes.

    Returns
    -------
    numpy.ndarray
        (N, M) float64 intersection volumes, m^3.
    """
    return _pairwise(a, b, 3)


def nms_bev(boxes, scores, threshold: float, max_out: int | None = None) -> np.ndarray:
    """Indices kept by greedy non-maximum suppression on rotated BEV IoU, highest score first.

    Parameters
    ----------
    boxes : array_like
        (M, 7) boxes.
    scores : array_like
        (M,) scores.
    threshold : float
        A box overlapping a kept one by more than this BEV IoU is suppressed.
    max_out : int, optional
        Stop after keeping this many boxes.

    Returns
    -------
    numpy.ndarray
        int64 indices into ``boxes`` of the kept boxes, by descending score.
    """
    b = as_boxes(boxes)
    scores = np.asarray(scores, dtype=np.float64)
    if len(b) != len(scores):
        raise DataError(f"nms_bev: {len(b)} boxes but {len(scores)} scores")
    order = np.argsort(-scores, kind="stable")
    if len(order) == 0:
        return order
    iou = iou_bev(b[order], b[order])
    keep = []
    suppressed = np.zeros(len(order), dtype=bool)
    for i in range(len(order)):
        if suppressed[i]:
            continue
        keep.append(order[i])
        if max_out is not None and len(keep) >= max_out:
            break
        suppressed |= iou[i] > threshold
    return np.asarray(keep, dtype=np.int64)


# -- seed paper text: <class> <w> <l> <h> <R> <x> <y> <z> [score] ------------------------------
def format_seed_lines(boxes, labels, scores=None) -> str:
    """Text of the seed paper's format (one box per line), with the score as a ninth column when given.

    Parameters
    ----------
    boxes : array_like
        (M, 7) boxes, sensor frame.
    labels : sequence of str
        (M,) class names.
    scores : array_like, optional
        (M,) scores (a ninth column).

    Returns
    -------
    str
        ``<class> <w> <l> <h> <R> <x> <y> <z> [score]`` lines, each ending in a newline.
    """
    b = as_boxes(boxes)
    labels = list(labels)
    if len(labels) != len(b) or (scores is not None and len(scores) != len(b)):
        raise DataError(f"{len(b)} boxes but {len(labels)} labels" + ("" if scores is None else f" and {len(scores)} scores"))
    lines = []
    for k, (x, y, z, length, width, height, yaw) in enumerate(b):
        line = f"{labels[k]} {width:.3f} {length:.3f} {height:.3f} {wrap_angle(yaw):.5f} {x:.3f} {y:.3f} {z:.3f}"
        if scores is not None:
            line += f" {float(scores[k]):.4f}"
        lines.append(line)
    return "".join(line + "\n" for line in lines)


def parse_seed_lines(text: str, source: str = "boxes") -> tuple[np.ndarray, list[str], np.ndarray | None]:
    """Parse the seed paper's format: (boxes (N, 7), labels, scores or None when no line has a score).

    Parameters
    ----------
    text : str
        The file's text (blank lines skipped).
    source : str
        What the one-line FormatError calls it (a line with another column count, a non-number, scores
        on some lines only).

    Returns
    -------
    boxes : numpy.ndarray
        (N, 7) x y z length width height yaw.
    labels : list of str
        (N,) class names.
    scores : numpy.ndarray or None
        (N,) scores, or None when no line has one.
    """
    rows, labels, scores = [], [], []
    for line_no, line in enumerate(text.splitlines(), 1):
        tokens = line.split()
        if not tokens:
            continue
        if len(tokens) not in (8, 9):
            raise FormatError(f"{source}:{line_no}: {len(tokens)} values; a box line is <class> <w> <l> <h> <R> <x> <y> <z> [score]")
        try:
            v = [float(t) for t in tokens[1:]]
        except ValueError:
            raise FormatError(f"{source}:{line_no}: non-numeric value in {line.strip()!r}") from None
        w, length, h, yaw, x, y, z = v[:7]
        rows.append([x, y, z, length, w, h, yaw])
        labels.append(tokens[0])
        scores.append(v[7] if len(v) == 8 else np.nan)
    boxes = as_boxes(np.array(rows).reshape(-1, 7), source)
    s = np.array(scores)
    if s.size and np.isnan(s).any() and not np.isnan(s).all():
        raise FormatError(f"{source}: some box lines have a score and some do not")
    return boxes, labels, (None if s.size == 0 or np.isnan(s).all() else s)


def read_seed_boxes(path) -> tuple[np.ndarray, list[str], np.ndarray | None]:
    """Read a ``boxes/NNNNNN.txt`` file of the seed paper's format (see :func:`parse_seed_lines`).

    Parameters
    ----------
    path : str or pathlib.Path
        The file (a missing one is a one-line InputFileError).

    Returns
    -------
    tuple
        (boxes (N, 7), labels, scores or None), as :func:`parse_seed_lines`.
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: no such file")
    return parse_seed_lines(path.read_text(encoding="utf-8", errors="replace"), str(path))


def write_seed_boxes(path, boxes, labels, scores=None) -> Path:
    """Write boxes in the seed paper's format (atomic).

    Parameters
    ----------
    path : str or pathlib.Path
        The text file to write.
    boxes : array_like
        (M, 7) boxes in the sensor frame.
    labels : sequence of str
        (M,) class names.
    scores : array_like, optional
        (M,) scores; without them the file holds truth boxes.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    from ..io.registry import atomic_output

    text = format_seed_lines(boxes, labels, scores)
    with atomic_output(path) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    return Path(path)


# -- KITTI label_2 ----------------------------------------------------------------------------
def read_kitti_label(path, calib: dict) -> tuple[np.ndarray, list[str], np.ndarray | None]:
    """KITTI ``label_2`` file -> (boxes (N, 7) in the velodyne frame, types, scores or None).

    ``DontCare`` and other types are kept (the evaluator decides); use ``calib`` from
    :func:`curbside.io.kitti.read_calib`.

    Parameters
    ----------
    path : str or pathlib.Path
        The label file.
    calib : dict
        The frame's calibration (camera to velodyne).

    Returns
    -------
    boxes : numpy.ndarray
        (N, 7) boxes in the velodyne frame, yaw wrapped.
    labels : list of str
        (N,) KITTI types.
    scores : numpy.ndarray or None
        (N,) scores when every line has one, None when none has (some only is a FormatError).
    """
    from ..io.kitti import boxes_to_velo, read_kitti_boxes

    raw = read_kitti_boxes(path)
    boxes = boxes_to_velo(raw, calib) if raw else np.zeros((0, 7))
    boxes[:, 6] = wrap_angle(boxes[:, 6])
    labels = [r["type"] for r in raw]
    has = ["score" in r for r in raw]
    if any(has) and not all(has):
        raise FormatError(f"{path}: some label lines have a score and some do not")
    scores = np.array([r["score"] for r in raw]) if raw and all(has) else None
    return boxes, labels, scores


def kitti_dicts(boxes, labels, calib: dict, scores=None) -> list[dict]:
    """Velodyne-frame boxes as KITTI label dicts in ``calib``'s rectified camera frame
    (inverse of :func:`curbside.io.kitti.boxes_to_velo`), for :func:`curbside.io.kitti.write_kitti_boxes`.

    Parameters
    ----------
    boxes : array_like
        (M, 7) boxes in the velodyne frame.
    labels : sequence of str
        (M,) class names.
    calib : dict
        The frame's KITTI calibration (:func:`curbside.io.kitti.read_calib`).
    scores : array_like, optional
        (M,) scores, written as each dict's ``score``.

    Returns
    -------
    list of dict
        One KITTI label dict per box (type, dimensions, bottom-centre location, rotation_y, ...).
    """
    from ..io.kitti import velo_to_cam, velo_to_cam_matrix

    b = as_boxes(boxes)
    labels = list(labels)
    if len(labels) != len(b):
        raise DataError(f"{len(b)} boxes but {len(labels)} labels")
    if len(b) == 0:
        return []
    rot = velo_to_cam_matrix(calib)[:3, :3]
    centre_cam = velo_to_cam(b[:, :3], calib)
    # location is the bottom centre: camera y points down
    bottom = centre_cam + np.column_stack([np.zeros(len(b)), b[:, 5] / 2, np.zeros(len(b))])
    heading = np.column_stack([np.cos(b[:, 6]), np.sin(b[:, 6]), np.zeros(len(b))]) @ rot.T
    ry = wrap_angle(np.arctan2(-heading[:, 2], heading[:, 0]))
    out = []
    for k in range(len(b)):
        d = {"type": labels[k], "truncated": 0.0, "occluded": 0, "alpha": -10.0, "bbox": [0.0, 0.0, 0.0, 0.0],
             "dimensions": [b[k, 5], b[k, 4], b[k, 3]], "location": bottom[k].tolist(), "rotation_y": float(ry[k])}
        if scores is not None:
            d["score"] = float(scores[k])
        out.append(d)
    return out


def write_kitti_label(path, boxes, labels, calib: dict, scores=None) -> Path:
    """Write velodyne-frame boxes as a KITTI ``label_2`` file in ``calib``'s camera frame (atomic).

    Parameters
    ----------
    path : str or pathlib.Path
        The label file to write.
    boxes : array_like
        (M, 7) boxes in the velodyne frame.
    labels : sequence of str
        (M,) class names.
    calib : dict
        The frame's KITTI calibration.
    scores : array_like, optional
        (M,) scores.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    from ..io.kitti import write_kitti_boxes

    return write_kitti_boxes(kitti_dicts(boxes, labels, calib, scores), path)
