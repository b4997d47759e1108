"""A white blob's candidate marking: its best-fit rectangle (:class:`Candidate`, :func:`fit_rectangle`).

Shared by the blob search (:mod:`curbside.markings.extract`) and the split of fused blobs
(:mod:`curbside.markings.fused`), which the search calls: kept apart so neither imports the other back.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Candidate:
    """A white blob's best-fit rectangle, in plan (x, y) and raster pixels."""

    centre: np.ndarray          # (2,) plan x, y
    length: float
    width: float
    heading: float              # long axis, (-pi/2, pi/2]
    area: float                 # blob area, m2
    rectangularity: float
    vertices: int               # Douglas-Peucker vertices of the blob outline
    edge_support: float
    truncated: bool             # touches unscanned pixels or the raster's edge
    pixels: np.ndarray          # (K, 2) column, row of the blob's pixels (its piece)
    piece_of_long_line: bool = False
    fused: bool = False         # split from a blob it shared with another marking (markings.fused)
    painted_corners: np.ndarray = field(default_factory=lambda: np.ones(4, dtype=bool))

    def corners_xy(self) -> np.ndarray:
        """The rectangle's four plan corners.

        Returns
        -------
        (4, 2) float64 array
            Rear right, front right, front left, rear left (``heading`` points from rear to front).
        """
        u = np.array([np.cos(self.heading), np.sin(self.heading)])
        v = np.array([-u[1], u[0]])
        hl, hw = self.length / 2, self.width / 2
        return np.array([self.centre - hl * u - hw * v, self.centre + hl * u - hw * v,
                         self.centre + hl * u + hw * v, self.centre - hl * u + hw * v])


def fit_rectangle(points: np.ndarray):
    """Best-fit rectangle of a blob's pixel centres, by moments: (centre col,row, length px, width
    px, heading, rectangularity).

    A filled L x W rectangle has variances L^2/12 and W^2/12 along its axes (each pixel adds 1/12 of
    its own extent), so the sides come out unbiased by the staircase of a slanted edge, which
    inflates a hull-based rectangle (cv2.minAreaRect) by about a pixel.  Rectangularity is the
    intersection over union of the blob and that rectangle: 1 for a clean rectangle, lower for a
    blotch, an arrow or an ellipse.

    Parameters
    ----------
    points : (K, 2) array
        Column, row of the blob's pixels.

    Returns
    -------
    centre : (2,) float64 array
        Column, row of the rectangle's centre.
    length, width : float
        Its sides, pixels.
    heading : float
        Direction of its length in pixel axes, rad in [-pi/2, pi/2).
    rectangularity : float
        Intersection over union of blob and rectangle, 0-1.
    """
    pts = points.astype(np.float64)
    centre = pts.mean(axis=0)
    d = pts - centre
    cov = d.T @ d / max(len(pts), 1) + np.eye(2) / 12.0
    evals, evecs = np.linalg.eigh(cov)
    u = evecs[:, 1]
    length, width = np.sqrt(12.0 * evals[1]), np.sqrt(12.0 * evals[0])
    theta = float(np.arctan2(u[1], u[0]))
    theta = (theta + np.pi / 2) % np.pi - np.pi / 2
    a, b = d @ u, d @ np.array([-u[1], u[0]])
    inside = np.count_nonzero((np.abs(a) <= length / 2) & (np.abs(b) <= width / 2))
    union = len(pts) + length * width - inside
    return centre, float(length), float(width), theta, float(inside / union) if union > 0 else 0.0
