"""An AB3DMOT-style baseline (Weng et al. 2020, "3D Multi-Object Tracking: A Baseline and New
Evaluation Metrics"), kept as that paper's code is shaped: one Kalman filter object per track.

Its model and settings as AB3DMOT's KITTI code: a 10-D constant-velocity state
``x y z theta l w h vx vy vz`` with a time step of one frame, P0 = 10 I with 10,000 on the
velocities, Q = I with 0.01 on the velocities, R = I; the measured heading flipped by pi where it
points backwards; association by Hungarian matching on 3D IoU (threshold 0.01) or on centre
distance; every unmatched detection starts a track; a track is reported while it was updated
less than ``max_age`` frames ago and has ``min_hits`` hits (or within the first ``min_hits``
frames); it is deleted after ``max_age`` frames without a detection. This is the comparison the
issue asks for, written here (AB3DMOT itself is not on PyPI).
"""
from __future__ import annotations

import numpy as np

from .filters import wrap
from .iou import iou_3d
from .tracker import TrackRecord, assign


class _PerTrackKF:
    """filterpy's KalmanFilter equations for one track, in plain numpy (AB3DMOT's matrices)."""

    F = np.eye(10)
    F[0, 7] = F[1, 8] = F[2, 9] = 1.0
    H = np.eye(7, 10)
    Q = np.eye(10)
    Q[7:, 7:] *= 0.01
    R = np.eye(7)

    def __init__(self, z):
        self.x = np.zeros(10)
        self.x[:7] = z
        self.P = np.eye(10) * 10.0
        self.P[7:, 7:] *= 1000.0

    def predict(self):
        """One constant-velocity step: x = F x, P = F P F^T + Q."""
        self.x = self.F @ self.x
        self.P = self.F @ self.P @ self.F.T + self.Q

    def update(self, z):
        """Kalman update with the measured box ``z`` (7,); covariance in Joseph form."""
        y = z - self.H @ self.x
        S = self.H @ self.P @ self.H.T + self.R
        K = self.P @ self.H.T @ np.linalg.inv(S)
        self.x = self.x + K @ y
        A = np.eye(10) - K @ self.H
        self.P = A @ self.P @ A.T + K @ self.R @ K.T


def _filterpy_kf(z):
    from filterpy.kalman import KalmanFilter

    kf = KalmanFilter(dim_x=10, dim_z=7)
    kf.F, kf.H = _PerTrackKF.F.copy(), _PerTrackKF.H.copy()
    kf.P[7:, 7:] *= 1000.0
    kf.P *= 10.0
    kf.Q[7:, 7:] *= 0.01
    kf.x[:7] = np.asarray(z).reshape(7, 1)
    return kf


class _Track:
    def __init__(self, z, cls, score, track_id, use_filterpy):
        self.kf = _filterpy_kf(z) if use_filterpy else _PerTrackKF(z)
        self.cls, self.score, self.id = cls, score, track_id
        self.hits, self.time_since_update = 1, 0

    def state(self):
        """The track's filter state as a flat 10-vector."""
        return np.asarray(self.kf.x, float).reshape(-1)

    def predict(self):
        """Predict one frame ahead (heading wrapped) and count a frame without update."""
        self.kf.predict()
        x = self.kf.x
        x[3] = wrap(x[3])
        self.time_since_update += 1

    def update(self, z, score):
        """Update with the matched box ``z`` and its detection ``score``.

        The measured heading is flipped by pi where it points backwards (AB3DMOT's orientation
        correction) and moved by 2 pi where needed so the innovation does not cross the wrap.
        """
        z = np.array(z, float)
        x = self.kf.x
        x[3] = wrap(x[3])
        heading = float(np.ravel(x)[3])
        if abs(wrap(z[3] - heading)) > np.pi / 2:  # orientation correction, as AB3DMOT
            z[3] = wrap(z[3] + np.pi)
        if abs(heading - z[3]) > np.pi:  # keep the innovation short across the wrap
            z[3] += 2 * np.pi * np.sign(heading - z[3])
        self.kf.update(z.reshape(-1, 1) if hasattr(self.kf, "dim_z") else z)
        x = self.kf.x
        x[3] = wrap(x[3])
        self.hits += 1
        self.time_since_update = 0
        self.score = score


class AB3DMOT:
    """The baseline tracker; :meth:`step` per frame, :attr:`records` holds what it reported."""

    def __init__(self, cost: str = "iou", min_iou: float = 0.01, max_distance: float = 2.0, max_age: int = 2,
                 min_hits: int = 3, use_filterpy: bool = False):
        self.cost, self.min_iou, self.max_distance = cost, min_iou, max_distance
        self.max_age, self.min_hits, self.use_filterpy = max_age, min_hits, use_filterpy
        self.tracks: list[_Track] = []
        self.frame_count = 0
        self.next_id = 1
        self.records: list[TrackRecord] = []

    def step(self, frame: int, boxes, classes, scores=None) -> None:
        """Advance one frame with its detections (boxes (m, 7) in the tracker's frame).

        Predicts every track, matches the detections to them, updates the matched tracks, starts a track
        on every unmatched detection, appends the reported tracks' states to ``records`` and drops the
        tracks not updated for ``max_age`` frames.

        Parameters
        ----------
        frame : int
            The frame's number, stored in the records.
        boxes : array_like
            (m, 7) detected boxes ``x y z theta l w h``.
        classes : sequence
            The class of each box; a box matches only tracks of its class.
        scores : array_like, optional
            Detection score of each box; None: 1 for all.

        Returns
        -------
        None
            The frame's reported tracks are appended to ``self.records``.
        """
        boxes = np.asarray(boxes, float).reshape(-1, 7)
        scores = np.ones(len(boxes)) if scores is None else np.asarray(scores, float)
        self.frame_count += 1
        for t in self.tracks:
            t.predict()
        rows, cols = self._associate(boxes, classes)
        for r, c in zip(rows, cols):
            self.tracks[r].update(boxes[c], float(scores[c]))
        for c in np.setdiff1d(np.arange(len(boxes)), cols):
            self.tracks.append(_Track(boxes[c], classes[c], float(scores[c]), self.next_id, self.use_filterpy))
            self.next_id += 1
        alive = []
        for t in self.tracks:
            if t.time_since_update < self.max_age and (t.hits >= self.min_hits or self.frame_count <= self.min_hits):
                x = t.state()
                self.records.append(TrackRecord(frame, t.id, t.cls, x[:7].copy(), x[7:10].copy(), t.score,
                                                t.time_since_update == 0))
            if t.time_since_update < self.max_age:
                alive.append(t)
        self.tracks = alive

    def _associate(self, boxes, classes):
        if not self.tracks or not len(boxes):
            return np.empty(0, int), np.empty(0, int)
        pred = np.array([t.state()[:7] for t in self.tracks])
        if self.cost == "iou":
            cost, gate = 1.0 - iou_3d(pred, boxes), 1.0 - self.min_iou
        else:
            cost = np.hypot(pred[:, None, 0] - boxes[None, :, 0], pred[:, None, 1] - boxes[None, :, 1])
            gate = self.max_distance
        same = np.array([t.cls for t in self.tracks], dtype=object)[:, None] == np.asarray(classes, dtype=object)[None, :]
        cost = np.where(same, cost, np.inf)
        return assign(cost, gate)


def run_ab3dmot(frames, **kwargs) -> list[TrackRecord]:
    """Run the baseline over (frame, boxes, classes, scores); records sorted by frame and id."""
    tracker = AB3DMOT(**kwargs)
    for frame, boxes, classes, scores in frames:
        tracker.step(int(frame), boxes, classes, scores)
    return sorted(tracker.records, key=lambda r: (r.frame, r.track_id))
