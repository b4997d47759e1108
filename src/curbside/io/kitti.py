"""KITTI: velodyne ``.bin`` scans, SemanticKITTI ``.label`` files, object ``label_2`` boxes, calibration.

Velodyne scans are float32 rows ``x y z reflectance`` (x forward, y left, z up). Reflectance is a
0..1 float; it becomes the standard uint16 ``intensity`` column (scaled by 65535) and is kept
verbatim as a float32 ``reflectance`` column, which the writer uses first, so ``.bin -> Cloud ->
.bin`` gives the same bytes back. Scans whose reflectance runs past 1 (some converters store 0..255)
keep their values unscaled in ``intensity``.

A scan read from ``.../velodyne/NNNNNN.bin`` gets ``semantic_label`` (uint16) and ``instance``
columns when ``.../labels/NNNNNN.label`` (SemanticKITTI layout) or a same-stem ``.label`` beside it
exists.

Object labels (``label_2/NNNNNN.txt``) are in the rectified camera frame (x right, y down, z forward;
``location`` is the bottom centre of the box, ``dimensions`` are h w l). :func:`boxes_to_velo`
turns them into curbside's box convention in the velodyne frame: centre x y z, length, width,
height, yaw about +Z.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..cloud import Cloud
from ..errors import DataError, FormatError, InputFileError
from .registry import Format, atomic_output, check_readable

_ROW = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("reflectance", "<f4")])


# -- velodyne scans ---------------------------------------------------------------------------
def find_label_file(bin_path) -> Path | None:
    """The SemanticKITTI label file of a scan, or None: ``labels/NNNNNN.label`` beside ``velodyne/``, or same stem."""
    bin_path = Path(bin_path)
    same_stem = bin_path.with_suffix(".label")
    if same_stem.is_file():
        return same_stem
    if bin_path.parent.name == "velodyne":
        sibling = bin_path.parent.parent / "labels" / f"{bin_path.stem}.label"
        if sibling.is_file():
            return sibling
    return None


def read_bin(path, labels: bool | str | Path = True) -> Cloud:
    """Read a KITTI velodyne scan; ``labels`` True looks for a SemanticKITTI label file, a path names one."""
    path = Path(path)
    check_readable(path)
    size = path.stat().st_size
    if size % _ROW.itemsize:
        raise FormatError(
            f"{path}: size {size} bytes is not a multiple of 16 (float32 x y z reflectance per point); "
            "the file is truncated or not a KITTI velodyne scan"
        )
    rows = np.fromfile(path, dtype=_ROW)
    xyz = np.column_stack([rows["x"], rows["y"], rows["z"]]).astype(np.float64)
    reflectance = rows["reflectance"].copy()
    finite = np.nan_to_num(reflectance, nan=0.0, posinf=0.0, neginf=0.0)
    unit = finite.size == 0 or finite.max() <= 1.0
    scale = 65535.0 if unit else 1.0
    intensity = np.round(np.clip(finite.astype(np.float64) * scale, 0, 65535)).astype(np.uint16)
    cloud = Cloud(
        xyz, {"intensity": intensity, "reflectance": reflectance},
        meta={"source": str(path), "sensor": "velodyne", "kitti_reflectance_scale": scale},
    )
    label_path = None
    if isinstance(labels, (str, Path)):
        label_path = Path(labels)
    elif labels:
        label_path = find_label_file(path)
    if label_path is not None:
        semantic, instance = read_label(label_path)
        if len(semantic) != len(cloud):
            raise FormatError(f"{label_path}: {len(semantic)} labels for {len(cloud)} points in {path}; the files do not belong together")
        cloud["semantic_label"] = semantic
        cloud["instance"] = instance
        cloud.meta["label_source"] = str(label_path)
    return cloud


# float32 spacing reaches 2 mm (1 mm rounding) at 2**14 m
_FLOAT32_MM_LIMIT = 2.0**14


def write_bin(cloud: Cloud, path, **_ignored) -> None:
    """Write float32 x y z reflectance; reflectance from the ``reflectance`` column, else intensity / 65535."""
    cloud.check_finite(f"{path} (KITTI .bin cannot hold NaN coordinates)")
    reach = float(np.abs(cloud.xyz).max()) if len(cloud) else 0.0
    if reach > _FLOAT32_MM_LIMIT:
        raise DataError(
            f"{path}: coordinates reach {reach:.0f} m; float32 would lose more than 1 mm. KITTI scans are in the "
            "sensor frame: subtract an origin first (cloud.transformed(translation=-origin))"
        )
    rows = np.empty(len(cloud), dtype=_ROW)
    rows["x"], rows["y"], rows["z"] = cloud.xyz[:, 0], cloud.xyz[:, 1], cloud.xyz[:, 2]
    if "reflectance" in cloud:
        rows["reflectance"] = cloud["reflectance"]
    elif "intensity" in cloud:
        scale = cloud.meta.get("kitti_reflectance_scale", 65535.0)
        rows["reflectance"] = cloud["intensity"].astype(np.float64) / scale
    else:
        rows["reflectance"] = 0.0
    rows.tofile(path)


# -- SemanticKITTI labels ---------------------------------------------------------------------
def read_label(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a SemanticKITTI ``.label``: uint32 per point, low 16 bits class, high 16 bits instance."""
    path = Path(path)
    check_readable(path)
    size = path.stat().st_size
    if size % 4:
        raise FormatError(f"{path}: size {size} bytes is not a multiple of 4 (one uint32 per point); the label file is truncated")
    raw = np.fromfile(path, dtype="<u4")
    return (raw & 0xFFFF).astype(np.uint16), (raw >> 16).astype(np.uint16)


def write_label(path, semantic, instance=None) -> Path:
    """Write a SemanticKITTI ``.label`` (atomic). Values must fit 16 bits."""
    semantic = np.asarray(semantic)
    instance = np.zeros_like(semantic) if instance is None else np.asarray(instance)
    if semantic.shape != instance.shape or semantic.ndim != 1:
        raise DataError(f"semantic and instance must be equal-length 1-D arrays; got {semantic.shape} and {instance.shape}")
    for name, values in (("semantic", semantic), ("instance", instance)):
        if values.size and (values.min() < 0 or values.max() > 0xFFFF):
            raise DataError(f"{name} labels must fit 0..65535 for a .label file; got {values.min()}..{values.max()}")
    raw = (instance.astype(np.uint32) << 16) | semantic.astype(np.uint32)
    with atomic_output(path) as tmp:
        raw.astype("<u4").tofile(tmp)
    return Path(path)


# -- object boxes (label_2) -------------------------------------------------------------------
def label_rows(lines, source, counts, layout: str):
    """Yield (line number, name, values) for each non-blank line of a label file whose lines hold a
    name and then numbers (KITTI label_2, the seed paper's boxes).

    Parameters
    ----------
    lines : iterable of str
        The file's lines.
    source : str or Path
        What the errors name (the file).
    counts : tuple of int
        The token counts a line may have (the name included).
    layout : str
        Appended to "N values" in the error for a line of another count: what a line holds.

    Returns
    -------
    iterator of (int, str, list of float)
        A line with a count not in ``counts`` or a value that is no number raises a one-line FormatError.
    """
    for line_no, line in enumerate(lines, 1):
        tokens = line.split()
        if not tokens:
            continue
        if len(tokens) not in counts:
            raise FormatError(f"{source}:{line_no}: {len(tokens)} values{layout}")
        try:
            values = [float(t) for t in tokens[1:]]
        except ValueError:
            raise FormatError(f"{source}:{line_no}: non-numeric value in {line.strip()!r}") from None
        yield line_no, tokens[0], values


def read_kitti_boxes(path) -> list[dict]:
    """Read a KITTI object label file: one dict per line (type, truncated, occluded, alpha, bbox,
    dimensions (h, w, l), location (x, y, z, camera frame), rotation_y, and score when present)."""
    path = Path(path)
    if not path.exists():
        raise InputFileError(f"{path}: no such file")
    boxes = []
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    for _, name, v in label_rows(lines, path, (15, 16), ", a KITTI label line has 15 (or 16 with score)"):
        box = {
            "type": name,
            "truncated": v[0],
            "occluded": int(v[1]),
            "alpha": v[2],
            "bbox": np.array(v[3:7]),
            "dimensions": np.array(v[7:10]),
            "location": np.array(v[10:13]),
            "rotation_y": v[13],
        }
        if len(v) == 15:
            box["score"] = v[14]
        boxes.append(box)
    return boxes


def write_kitti_boxes(boxes, path) -> Path:
    """Write boxes (dicts as :func:`read_kitti_boxes` returns) as a KITTI label file (atomic)."""
    lines = []
    for k, box in enumerate(boxes):
        try:
            vals = [float(box.get("truncated", 0.0)), int(box.get("occluded", 0)), float(box.get("alpha", -10.0)),
                    *np.asarray(box.get("bbox", [0, 0, 0, 0]), float), *np.asarray(box["dimensions"], float),
                    *np.asarray(box["location"], float), float(box["rotation_y"])]
        except KeyError as exc:
            raise DataError(f"box {k} has no {exc.args[0]!r}; a KITTI box needs dimensions, location, rotation_y") from None
        if len(vals) != 14:
            raise DataError(f"box {k}: bbox needs 4 values, dimensions and location 3 each")
        text = f"{box.get('type', 'Car')} {vals[0]:.2f} {vals[1]:d} {vals[2]:.2f} " + " ".join(f"{x:.2f}" for x in vals[3:])
        if box.get("score") is not None:
            text += f" {float(box['score']):.4f}"
        lines.append(text)
    with atomic_output(path) as tmp:
        Path(tmp).write_text("\n".join(lines) + ("\n" if lines else ""), encoding="utf-8")
    return Path(path)


# -- calibration ------------------------------------------------------------------------------
_CALIB_SHAPES = {"R0_rect": (3, 3), "R_rect": (3, 3), "R0": (3, 3)}
_CALIB_ALIASES = {"Tr_velo_cam": "Tr_velo_to_cam", "Tr_imu_velo": "Tr_imu_to_velo", "R_rect": "R0_rect"}


def read_calib(path) -> dict[str, np.ndarray]:
    """Read a KITTI calibration file: P0..P3 (3x4), R0_rect (3x3), Tr_velo_to_cam and Tr_imu_to_velo (3x4).

    Other ``key: numbers`` lines are kept as flat arrays (12 values become 3x4, 9 become 3x3).
    """
    path = Path(path)
    if not path.exists():
        raise InputFileError(f"{path}: no such file")
    calib: dict[str, np.ndarray] = {}
    for line_no, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        if ":" not in line:
            if line.strip():
                raise FormatError(f"{path}:{line_no}: expected 'key: numbers', got {line.strip()[:40]!r}")
            continue
        key, _, rest = line.partition(":")
        key = _CALIB_ALIASES.get(key.strip(), key.strip())
        try:
            values = np.array([float(t) for t in rest.split()])
        except ValueError:
            if key in ("calib_time",):
                continue
            raise FormatError(f"{path}:{line_no}: non-numeric value for {key}") from None
        shape = _CALIB_SHAPES.get(key)
        if shape is None:
            shape = {12: (3, 4), 9: (3, 3)}.get(values.size, (values.size,))
        if values.size != int(np.prod(shape)):
            raise FormatError(f"{path}:{line_no}: {key} has {values.size} values, expected {int(np.prod(shape))}")
        calib[key] = values.reshape(shape)
    if "Tr_velo_to_cam" not in calib:
        raise FormatError(f"{path}: no Tr_velo_to_cam line; got {', '.join(calib) or 'nothing'}")
    return calib


def _homogeneous(matrix: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[: matrix.shape[0], : matrix.shape[1]] = matrix
    return out


def velo_to_cam_matrix(calib: dict, rectified: bool = True) -> np.ndarray:
    """4x4 transform from velodyne to the (rectified) camera-0 frame."""
    m = _homogeneous(calib["Tr_velo_to_cam"])
    if rectified and "R0_rect" in calib:
        m = _homogeneous(calib["R0_rect"]) @ m
    return m


def velo_to_cam(points, calib: dict, rectified: bool = True) -> np.ndarray:
    """Velodyne-frame points (N,3) to the rectified camera frame (the frame of label_2 boxes)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    m = velo_to_cam_matrix(calib, rectified)
    return p @ m[:3, :3].T + m[:3, 3]


def cam_to_velo(points, calib: dict, rectified: bool = True) -> np.ndarray:
    """Rectified camera-frame points (N,3) to the velodyne frame (inverse of :func:`velo_to_cam`)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    m = np.linalg.inv(velo_to_cam_matrix(calib, rectified))
    return p @ m[:3, :3].T + m[:3, 3]


def boxes_to_velo(boxes, calib: dict) -> np.ndarray:
    """KITTI camera-frame boxes to (M,7) velodyne-frame boxes: centre x y z, length, width, height, yaw.

    The camera y axis points down and ``location`` is the bottom centre, so the centre is lifted by
    h/2; yaw about velodyne +Z is ``-rotation_y - pi/2`` (camera yaw is about +y, from the x axis).
    """
    out = np.zeros((len(boxes), 7))
    for k, box in enumerate(boxes):
        h, w, length = np.asarray(box["dimensions"], dtype=np.float64)
        centre_cam = np.asarray(box["location"], dtype=np.float64) - [0.0, h / 2.0, 0.0]
        centre = cam_to_velo(centre_cam, calib)[0]
        # the rotation between the frames is not exactly axis-aligned: take the yaw of the box's
        # heading vector mapped into the velodyne frame rather than a fixed offset
        ry = float(box["rotation_y"])
        heading_cam = np.array([np.cos(ry), 0.0, -np.sin(ry)])
        m = np.linalg.inv(velo_to_cam_matrix(calib))[:3, :3]
        heading = m @ heading_cam
        out[k] = [*centre, length, w, h, np.arctan2(heading[1], heading[0])]
    return out


FORMAT = Format(name="kitti", read=read_bin, write=write_bin)
