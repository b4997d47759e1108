"""The detector interface the CLI and the tracker use: points in, upright boxes out.

    detector = get_detector("baseline")          # or "pvrcnn", "pointrcnn" (curbside.detection.learned)
    dets = detector.predict(points)              # points (N, 4): x y z reflectance, sensor frame
    dets.boxes, dets.scores, dets.labels         # (M, 7), (M,), (M,) 'Car' | 'Pedestrian'
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import DataError
from .boxes import CLASSES, as_boxes

MODELS = ("baseline", "pvrcnn", "pointrcnn")


@dataclass
class Detections:
    """Boxes found in one frame: ``boxes`` (M, 7) in the sensor frame, ``scores`` (M,) in [0, 1], ``labels`` (M,) str."""

    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))
    scores: np.ndarray = field(default_factory=lambda: np.zeros(0))
    labels: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U10"))

    def __post_init__(self):
        self.boxes = as_boxes(self.boxes, "detections")
        self.scores = np.asarray(self.scores, dtype=np.float64).reshape(-1)
        self.labels = np.asarray(self.labels, dtype="<U10").reshape(-1)
        if not (len(self.boxes) == len(self.scores) == len(self.labels)):
            raise DataError(f"detections: {len(self.boxes)} boxes, {len(self.scores)} scores, {len(self.labels)} labels")
        unknown = set(self.labels.tolist()) - set(CLASSES)
        if unknown:
            raise DataError(f"detections: unknown labels {sorted(unknown)}; use {', '.join(CLASSES)}")

    def __len__(self) -> int:
        return len(self.boxes)

    def subset(self, mask) -> "Detections":
        """The detections selected by ``mask`` (a boolean mask or indices), as new Detections.

        Parameters
        ----------
        mask : array_like
            (N,) bool, or indices into the detections.

        Returns
        -------
        Detections
            The selected boxes, scores and labels.
        """
        return Detections(self.boxes[mask], self.scores[mask], self.labels[mask])


class Detector:
    """Base class: ``predict(points) -> Detections``; subclasses implement :meth:`_predict`."""

    name = "detector"

    def predict(self, points) -> Detections:
        """Detect cars and pedestrians in one frame: ``points`` (N, >=3), x y z [reflectance] in the sensor frame.

        Parameters
        ----------
        points : array_like
            (N, >= 3) x y z [reflectance], sensor frame (checked by :func:`check_points`).

        Returns
        -------
        Detections
            Boxes (M, 7), scores (M,) and labels (M,) ("Car" or "Pedestrian").
        """
        return self._predict(check_points(points))

    def _predict(self, points: np.ndarray) -> Detections:  # pragma: no cover - abstract
        raise NotImplementedError


def check_points(points) -> np.ndarray:
    """(N, 4) float64 x y z reflectance; a clear error for an empty frame, a wrong shape or NaN coordinates.

    Parameters
    ----------
    points : array_like
        (N, >= 3) x y z [reflectance ...]; columns past the fourth are dropped, a missing reflectance is 0.

    Returns
    -------
    numpy.ndarray
        (N, 4) float64.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] < 3:
        raise DataError(f"points: expected an (N, 4) array x y z reflectance; got shape {p.shape}")
    if len(p) == 0:
        raise DataError("empty frame: no points to detect objects in")
    if p.shape[1] == 3:
        p = np.column_stack([p, np.zeros(len(p))])
    p = p[:, :4]
    if not np.all(np.isfinite(p[:, :3])):
        raise DataError(f"points: {int((~np.isfinite(p[:, :3])).any(axis=1).sum())} points have NaN or infinite coordinates")
    return p
