"""The seed paper's data augmentation (Sec. IV-a), applied to points and boxes together.

1. random global scaling: every point (and every box centre and size) times s ~ U[0.97, 1.3];
2. global translation: an offset per axis drawn from N(0, sigma^2), sigma drawn from
   {0.2, 0.3, 0.4, 0.5} (one sigma per frame, the paper's "different variance values");
3. global rotation about Z: P' = R_z(beta) P with beta ~ U[-pi/4, pi/4]; box yaw += beta.

Scaling and rotation are about the sensor origin, so boxes stay upright and exact. Each call takes
a ``numpy.random.Generator``: the same seed gives the same augmented frame.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import params as _params
from ..errors import DataError, ParameterError
from .boxes import as_boxes, wrap_angle


@dataclass(frozen=True)
class AugmentParams:
    """Global augmentation (seed paper 003, Sec. IV-a: scaling, translation, rotation about Z)."""

    scale_min: float = field(default=0.97, metadata={"help": "smallest global scale factor", "range": (0.1, 10.0)})
    scale_max: float = field(default=1.3, metadata={"help": "largest global scale factor", "range": (0.1, 10.0)})
    translation_sigmas: tuple = field(default=(0.2, 0.3, 0.4, 0.5),
                                      metadata={"help": "standard deviations (m) a frame's translation sigma is drawn from"})
    rotation_max: float = field(default=float(np.pi / 4), metadata={"help": "largest rotation about Z either way, rad",
                                                                    "range": (0.0, float(np.pi)), "strict_lower": False})

    def __post_init__(self):
        _params.validate(self)
        if self.scale_min > self.scale_max:
            raise ParameterError(f"AugmentParams.scale_min = {self.scale_min} is above scale_max = {self.scale_max}")
        sig = np.asarray(self.translation_sigmas, dtype=np.float64)
        if sig.ndim != 1 or sig.size == 0 or np.any(sig < 0) or not np.all(np.isfinite(sig)):
            raise ParameterError(f"AugmentParams.translation_sigmas = {self.translation_sigmas!r}: give one or more sigmas >= 0")


@dataclass(frozen=True)
class Transform:
    """One draw of the augmentation: p' = R_z(rotation) (scale p + translation)."""

    scale: float
    translation: np.ndarray
    rotation: float

    def apply_points(self, points: np.ndarray) -> np.ndarray:
        """A copy of ``points`` (N, >=3) with x, y, z transformed; the other columns are kept.

        Parameters
        ----------
        points : numpy.ndarray
            (N, >= 3) points.

        Returns
        -------
        numpy.ndarray
            (N, >= 3) float64 copy, x y z scaled, translated, then turned about z.
        """
        out = np.array(points, dtype=np.float64, copy=True)
        c, s = np.cos(self.rotation), np.sin(self.rotation)
        xyz = out[:, :3] * self.scale + self.translation
        out[:, 0] = c * xyz[:, 0] - s * xyz[:, 1]
        out[:, 1] = s * xyz[:, 0] + c * xyz[:, 1]
        out[:, 2] = xyz[:, 2]
        return out

    def apply_boxes(self, boxes) -> np.ndarray:
        """A copy of ``boxes`` (M, 7) transformed: centres moved, sizes scaled, headings turned by ``rotation``.

        Parameters
        ----------
        boxes : array_like
            (M, 7) boxes.

        Returns
        -------
        numpy.ndarray
            (M, 7) the transformed boxes, yaw wrapped.
        """
        b = as_boxes(boxes).copy()
        if len(b) == 0:
            return b
        b[:, :3] = self.apply_points(b[:, :3])
        b[:, 3:6] *= self.scale
        b[:, 6] = wrap_angle(b[:, 6] + self.rotation)
        return b


def draw_transform(rng: np.random.Generator, params: AugmentParams | None = None) -> Transform:
    """Draw one scale, translation and rotation (in the paper's order).

    Parameters
    ----------
    rng : numpy.random.Generator
        Draws the transform.
    params : AugmentParams, optional
        The ranges; the paper's where None.

    Returns
    -------
    Transform
        Scale in [scale_min, scale_max], translation N(0, sigma) per axis with sigma drawn from
        ``translation_sigmas``, rotation about z in [-rotation_max, rotation_max].
    """
    p = params or AugmentParams()
    scale = float(rng.uniform(p.scale_min, p.scale_max))
    sigma = float(rng.choice(np.asarray(p.translation_sigmas, dtype=np.float64)))
    translation = rng.normal(0.0, sigma, 3)
    rotation = float(rng.uniform(-p.rotation_max, p.rotation_max))
    return Transform(scale, translation, rotation)


def augment_frame(points, boxes, rng: np.random.Generator, params: AugmentParams | None = None):
    """Augment one frame with one transform drawn from ``rng``.

    Parameters
    ----------
    points : numpy.ndarray
        (N, >=3) points; columns past x, y, z are kept as they are.
    boxes : array_like
        (M, 7) truth boxes (cx, cy, cz, length, width, height, yaw).
    rng : numpy.random.Generator
        Draws the transform (a seeded generator makes it repeatable).
    params : AugmentParams, optional
        Ranges of the scale, translation and rotation; the defaults where None.

    Returns
    -------
    tuple
        (points (N, >=3), boxes (M, 7), the Transform drawn).
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise DataError(f"points: expected (N, >=3); got shape {pts.shape}")
    if not isinstance(rng, np.random.Generator):
        raise ParameterError("augment_frame needs a numpy.random.Generator (np.random.default_rng(seed))")
    t = draw_transform(rng, params)
    return t.apply_points(pts), t.apply_boxes(boxes), t
