"""Per-voxel voting between sources (seed paper 002, section 3.6, equation 1).

For every voxel that two or more sources populate, each criterion gives each source a binary
score ``s_c`` (1: it wins that criterion in this voxel; a tie gives every tied source 1):

* ``recency``: the most recent acquisition time among the voxel's points (per point where the
  file gives absolute GPS time, else the dataset's date);
* ``rgb``: the source has colour on its points in this voxel;
* ``resolution``: the finer dataset point spacing (Table 3's average spacing);
* ``metadata``: the most informative attributes (classification, intensity, returns, ...).

``S = sum_c w_c s_c`` with user weights summing to 1 (paper default: recency twice each of the
others); the source with the highest ``S`` keeps its points in the voxel, the others lose theirs.
A tie in ``S`` goes to the recency winner, then to the lower source id (the scan is 0).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .. import params as _params
from ..errors import ParameterError

CRITERIA = ("recency", "rgb", "resolution", "metadata")


@dataclass(frozen=True)
class Weights:
    """Criterion weights of the voxel vote (seed paper 002: recency twice each of the others)."""

    recency: float = field(default=0.4, metadata={"help": "weight of the more recent acquisition", "range": (0.0, 1.0),
                                                  "strict_lower": False})
    rgb: float = field(default=0.2, metadata={"help": "weight of having colour", "range": (0.0, 1.0), "strict_lower": False})
    resolution: float = field(default=0.2, metadata={"help": "weight of the finer point spacing", "range": (0.0, 1.0),
                                                     "strict_lower": False})
    metadata: float = field(default=0.2, metadata={"help": "weight of the richer attributes", "range": (0.0, 1.0),
                                                   "strict_lower": False})

    def __post_init__(self):
        _params.validate(self)
        total = sum(getattr(self, c) for c in CRITERIA)
        if not math.isclose(total, 1.0, abs_tol=1e-6):
            given = ",".join(f"{c}={getattr(self, c):g}" for c in CRITERIA)
            raise ParameterError(f"weights {given} sum to {total:g}; they must sum to 1")

    def as_array(self) -> np.ndarray:
        """The weights as a float array in ``CRITERIA`` order."""
        return np.array([getattr(self, c) for c in CRITERIA], dtype=np.float64)

    def to_text(self) -> str:
        """The weights as ``recency=..,rgb=..,...`` text (what ``--weights`` takes)."""
        return ",".join(f"{c}={getattr(self, c):g}" for c in CRITERIA)


def parse_weights(text: str) -> Weights:
    """``"recency=0.4,rgb=0.2,resolution=0.2,metadata=0.2"`` -> :class:`Weights`.

    Criteria left out weigh 0; an unknown criterion, a repeated one, a value that is not a number
    or weights that do not sum to 1 raise ParameterError.
    """
    values: dict[str, float] = {}
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        name, sep, value = part.partition("=")
        name = name.strip().lower()
        if not sep:
            raise ParameterError(f"--weights: {part!r} is not NAME=VALUE (e.g. recency=0.4,rgb=0.2,resolution=0.2,metadata=0.2)")
        if name not in CRITERIA:
            raise ParameterError(f"--weights: unknown criterion {name!r}; the criteria are {', '.join(CRITERIA)}")
        if name in values:
            raise ParameterError(f"--weights: criterion {name!r} is given twice")
        try:
            values[name] = float(value)
        except ValueError:
            raise ParameterError(f"--weights: {name}={value!r} is not a number") from None
    if not values:
        raise ParameterError("--weights is empty; give e.g. recency=0.4,rgb=0.2,resolution=0.2,metadata=0.2")
    try:
        return Weights(**{c: values.get(c, 0.0) for c in CRITERIA})
    except ParameterError as exc:
        raise ParameterError(f"--weights: {str(exc).replace('Weights.', '')}") from None


@dataclass(frozen=True)
class VoxelEvidence:
    """What each source brings to each contested voxel: arrays of shape (sources, voxels)."""

    count: np.ndarray        # points of the source in the voxel
    has_rgb: np.ndarray      # any of them coloured
    latest: np.ndarray       # most recent acquisition time, POSIX seconds (-inf where absent)
    spacing: np.ndarray      # (sources,) dataset average point spacing, m
    metadata: np.ndarray     # (sources,) number of informative attributes


def criterion_scores(ev: VoxelEvidence) -> np.ndarray:
    """Binary scores (criteria, sources, voxels); absent sources score 0 everywhere."""
    present = ev.count > 0
    n_src, n_vox = present.shape

    def best(values: np.ndarray, higher: bool) -> np.ndarray:
        v = np.where(present, values, -np.inf if higher else np.inf)
        top = v.max(axis=0) if higher else v.min(axis=0)
        return present & np.isclose(v, top[None, :], rtol=0.0, atol=1e-9)

    latest = ev.latest
    recency = present & (latest >= np.where(present, latest, -np.inf).max(axis=0)[None, :] - 1.0)  # 1 s tolerance
    rgb = present & ev.has_rgb
    spacing = best(np.broadcast_to(ev.spacing[:, None], (n_src, n_vox)), higher=False)
    metadata = best(np.broadcast_to(ev.metadata[:, None].astype(np.float64), (n_src, n_vox)), higher=True)
    return np.stack([recency, rgb, spacing, metadata]).astype(np.float64)


def vote(ev: VoxelEvidence, weights: Weights) -> tuple[np.ndarray, np.ndarray]:
    """(winning source per voxel, combined score S of every source (sources, voxels))."""
    s = criterion_scores(ev)
    total = np.tensordot(weights.as_array(), s, axes=1)  # (sources, voxels)
    present = ev.count > 0
    # ties in S: the recency winner first, then the lower source id
    n_src = present.shape[0]
    key = total + 1e-6 * s[0] - 1e-9 * np.arange(n_src)[:, None]
    key = np.where(present, key, -np.inf)
    return key.argmax(axis=0), np.where(present, total, np.nan)
