"""KITTI tracking labels (``label_02/SSSS.txt``) and per-frame detections, read and written.

One line per box: ``frame track_id type truncated occluded alpha x1 y1 x2 y2 h w l x y z ry [score]``,
in the rectified camera frame (x right, y down, z forward; the ground plane is x-z; location is the
box's bottom centre; ``ry`` the rotation about the camera's y axis). A ``curbside detect`` output
folder holds the same boxes per frame as KITTI object labels, ``label_2/NNNNNN.txt``
(``type truncated occluded alpha x1 y1 x2 y2 h w l x y z ry score``).

The tracker works in a z-up frame, the simulator's sensor axes (x = z_cam, y = -x_cam,
z = -y_cam), with box centres and the heading ``theta = -ry - pi/2``:
:func:`camera_to_tracker` and :func:`tracker_to_camera` convert.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import FormatError, InputFileError
from .registry import atomic_output

_NUMERIC = ("truncated", "occluded", "alpha", "x1", "y1", "x2", "y2", "h", "w", "l", "x", "y", "z", "ry")


@dataclass
class TrackingTable:
    """Boxes of a sequence, column-wise: frame, track_id, type, the KITTI fields, optional score."""

    frame: np.ndarray
    track_id: np.ndarray
    type: np.ndarray
    values: np.ndarray  # (N, 14): truncated occluded alpha x1 y1 x2 y2 h w l x y z ry
    score: np.ndarray | None = None
    source: str = ""
    n_frames: int | None = field(default=None)  # frames in the sequence, when known beyond the last box

    def __len__(self) -> int:
        return len(self.frame)

    def column(self, name: str) -> np.ndarray:
        """The numeric column ``name`` (one of the KITTI tracking fields) for every row."""
        return self.values[:, _NUMERIC.index(name)]

    def subset(self, mask) -> "TrackingTable":
        """The rows where ``mask`` is true, as a new table of the same source."""
        return TrackingTable(self.frame[mask], self.track_id[mask], self.type[mask], self.values[mask],
                             None if self.score is None else self.score[mask], self.source, self.n_frames)

    def boxes(self) -> np.ndarray:
        """(N, 7) boxes ``x y z theta l w h`` in the tracker's frame."""
        v = self.values
        return camera_to_tracker(v[:, 10:13], v[:, 7:10], v[:, 13])

    def frames(self, first: int = 0):
        """Yield (frame, boxes (m, 7), types, scores) for every frame from ``first`` to the last, empty ones included."""
        boxes = self.boxes()
        scores = self.score if self.score is not None else np.ones(len(self))
        last = max(int(self.frame.max()) + 1 if len(self) else 0, self.n_frames or 0)
        starts = np.searchsorted(self.frame, np.arange(first, last + 1))
        for k, f in enumerate(range(first, last)):
            sl = slice(starts[k], starts[k + 1])
            yield f, boxes[sl], list(self.type[sl]), scores[sl]


def camera_to_tracker(location, dimensions, rotation_y) -> np.ndarray:
    """KITTI camera boxes (bottom centre (N, 3), h w l (N, 3), ry (N,)) -> (N, 7) ``x y z theta l w h``."""
    loc = np.asarray(location, np.float64).reshape(-1, 3)
    hwl = np.asarray(dimensions, np.float64).reshape(-1, 3)
    ry = np.asarray(rotation_y, np.float64).reshape(-1)
    theta = (-ry - np.pi / 2 + np.pi) % (2 * np.pi) - np.pi
    return np.column_stack([loc[:, 2], -loc[:, 0], -loc[:, 1] + hwl[:, 0] / 2, theta, hwl[:, 2], hwl[:, 1], hwl[:, 0]])


def tracker_to_camera(boxes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`camera_to_tracker`: (location (N, 3), dimensions h w l (N, 3), rotation_y (N,))."""
    b = np.asarray(boxes, np.float64).reshape(-1, 7)
    loc = np.column_stack([-b[:, 1], -(b[:, 2] - b[:, 6] / 2), b[:, 0]])
    ry = (-b[:, 3] - np.pi / 2 + np.pi) % (2 * np.pi) - np.pi
    return loc, b[:, [6, 5, 4]], ry


def _parse_lines(lines, source: str, with_frame: bool, frame_no: int = 0):
    """Rows of (frame, track_id, type, 14 values, score or nan) from label lines; one-line errors."""
    expect = (17, 18) if with_frame else (15, 16)
    rows = []
    for line_no, line in enumerate(lines, 1):
        tokens = line.split()
        if not tokens:
            continue
        if len(tokens) not in expect:
            raise FormatError(f"{source}:{line_no}: {len(tokens)} columns; a KITTI {'tracking' if with_frame else 'object'} "
                              f"line has {expect[0]} ({expect[1]} with a score)")
        head = tokens[:2] if with_frame else [str(frame_no), "-1"]
        body = tokens[2:] if with_frame else tokens
        try:
            frame, track = int(head[0]), int(float(head[1]))
            vals = [float(t) for t in body[1:]]
        except ValueError:
            raise FormatError(f"{source}:{line_no}: non-numeric value in {line.strip()!r}") from None
        if not np.all(np.isfinite(vals)):
            raise FormatError(f"{source}:{line_no}: NaN or infinite value in {line.strip()!r}; drop or fix the box")
        if frame < 0:
            raise FormatError(f"{source}:{line_no}: negative frame number {frame}")
        rows.append((frame, track, body[0], vals[:14], vals[14] if len(vals) == 15 else np.nan, line_no))
    return rows


def _table(rows, source: str, n_frames=None) -> TrackingTable:
    frames = np.array([r[0] for r in rows], dtype=np.int64)
    scores = np.array([r[4] for r in rows], dtype=np.float64)
    has_score = len(rows) > 0 and not np.isnan(scores).any()
    if len(rows) and np.isnan(scores).any() and not np.isnan(scores).all():
        bad = rows[int(np.flatnonzero(np.isnan(scores))[0])][5]
        raise FormatError(f"{source}:{bad}: line without a score where others have one; give every line a score or none")
    return TrackingTable(frames, np.array([r[1] for r in rows], dtype=np.int64),
                         np.array([r[2] for r in rows], dtype=object),
                         np.array([r[3] for r in rows], dtype=np.float64).reshape(-1, 14),
                         scores if has_score else None, source, n_frames)


def read_tracking(path) -> TrackingTable:
    """Read a KITTI tracking text file; frames must not decrease (one-line error otherwise)."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: no such file")
    rows = _parse_lines(path.read_text(encoding="utf-8", errors="replace").splitlines(), str(path), True)
    for prev, row in zip(rows, rows[1:]):
        if row[0] < prev[0]:
            raise FormatError(f"{path}:{row[5]}: frame {row[0]} after frame {prev[0]}: lines must be sorted by frame")
    return _table(rows, str(path))


def read_detection_folder(folder) -> TrackingTable:
    """Read a ``curbside detect`` output folder (``label_2/NNNNNN.txt`` per frame, score last) as one table."""
    folder = Path(folder)
    label_dir = folder / "label_2" if (folder / "label_2").is_dir() else folder
    files = sorted(label_dir.glob("*.txt"))
    if not files:
        raise InputFileError(f"{folder}: no label_2/NNNNNN.txt detection files; give a `curbside detect` output folder "
                             "or a KITTI tracking text file")
    rows = []
    for f in files:
        if not f.stem.isdigit():
            raise FormatError(f"{f}: detection files are named by frame number (NNNNNN.txt)")
        rows += _parse_lines(f.read_text(encoding="utf-8", errors="replace").splitlines(), str(f), False, int(f.stem))
    return _table(rows, str(folder), n_frames=int(files[-1].stem) + 1)


def read_detections(path) -> TrackingTable:
    """A KITTI tracking file or a ``curbside detect`` output folder."""
    path = Path(path)
    if path.is_dir():
        return read_detection_folder(path)
    return read_tracking(path)


def format_line(frame, track_id, type_, values, score=None) -> str:
    """One KITTI tracking line (score appended when given).

    Parameters
    ----------
    frame, track_id : int
        Frame index and track id.
    type_ : str
        The object type ("Car", "Pedestrian", ...).
    values : sequence of 14 float
        truncated occluded alpha x1 y1 x2 y2 h w l x y z ry, as in :attr:`TrackingTable.values`.
    score : float, optional
        Detection or track score.

    Returns
    -------
    str
        The line, without a newline.
    """
    v = values
    text = (f"{int(frame)} {int(track_id)} {type_} {v[0]:.2f} {int(v[1])} {v[2]:.6f} {v[3]:.2f} {v[4]:.2f} {v[5]:.2f} {v[6]:.2f} "
            + " ".join(f"{x:.6f}" for x in v[7:14]))
    return text + (f" {float(score):.4f}" if score is not None else "")


def write_tracking(table: TrackingTable, path) -> Path:
    """Write a table as a KITTI tracking file (atomic), sorted by frame then track id."""
    order = np.lexsort((table.track_id, table.frame))
    lines = [format_line(table.frame[k], table.track_id[k], table.type[k], table.values[k],
                         None if table.score is None else table.score[k]) for k in order]
    with atomic_output(path) as tmp:
        Path(tmp).write_text("\n".join(lines) + ("\n" if lines else ""), encoding="utf-8")
    return Path(path)


def table_from_boxes(frame, track_id, types, boxes, score=None, source: str = "") -> TrackingTable:
    """A table from tracker-frame boxes (N, 7); 2D boxes and alpha unknown (0 and -10 as KITTI writes them).

    Parameters
    ----------
    frame, track_id : array of int (N,)
        Frame index and track id per box.
    types : array of str (N,)
        Object type per box.
    boxes : array (N, 7)
        ``x y z theta l w h`` in the tracker frame (:func:`camera_to_tracker`).
    score : array (N,), optional
        Scores per box.
    source : str
        Where the boxes came from (kept on the table).

    Returns
    -------
    TrackingTable
        Truncation and occlusion 0, alpha -10, 2D boxes 0.
    """
    loc, hwl, ry = tracker_to_camera(boxes)
    n = len(loc)
    values = np.column_stack([np.zeros(n), np.zeros(n), np.full(n, -10.0), np.zeros((n, 4)), hwl, loc, ry])
    return TrackingTable(np.asarray(frame, np.int64).reshape(-1), np.asarray(track_id, np.int64).reshape(-1),
                         np.asarray(types, dtype=object).reshape(-1), values,
                         None if score is None else np.asarray(score, np.float64).reshape(-1), source)
