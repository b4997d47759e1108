"""Per-object geometric features, computed for all objects at once (bincount and sorting, no loop).

The paper's five (Song et al., seed 001): the volume of the object's box (length x width x height
of the plan-oriented box), the density (points per occupied raster cell) and the three eigenvalues
of the covariance matrix H = X'X'^T / m. curbside adds shape descriptors that do not depend on the
sensor's range as much: linearity, planarity, sphericity, flatness, verticality, height above ground, height
percentiles, horizontal spread per height band, footprint, box proportions, point count.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DataError

PAPER_FEATURES: tuple[str, ...] = ("volume", "density", "eigenvalue_1", "eigenvalue_2", "eigenvalue_3")
EXTENDED_FEATURES: tuple[str, ...] = PAPER_FEATURES + (
    "length", "width", "height", "top_above_ground", "bottom_above_ground",
    "linearity", "planarity", "sphericity", "flatness", "principal_verticality", "normal_verticality",
    "z10", "z25", "z50", "z75", "z90",
    "spread_low", "spread_mid", "spread_high", "spread_ratio",
    "footprint_area", "footprint_fill", "elongation", "slenderness", "log_point_count",
)
FEATURE_SETS = {"paper": PAPER_FEATURES, "extended": EXTENDED_FEATURES}
_EPS = 1e-12


@dataclass
class ObjectFeatures:
    """Features of K objects: ``values`` (K, F) in the order of ``names``; ``ids`` are instance ids.

    ``centroid`` (K,3), ``box`` (K,7: cx, cy, cz, length, width, height, yaw radians) and
    ``point_count`` (K,) feed the inventory.
    """

    ids: np.ndarray
    names: tuple[str, ...]
    values: np.ndarray
    centroid: np.ndarray
    box: np.ndarray
    point_count: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)

    def matrix(self, names=EXTENDED_FEATURES) -> np.ndarray:
        """Columns ``names`` (a feature-set name or a list of feature names) as a (K, F) array."""
        if isinstance(names, str):
            names = feature_names(names)
        index = {n: i for i, n in enumerate(self.names)}
        missing = [n for n in names if n not in index]
        if missing:
            raise DataError(f"features {', '.join(missing)} not computed; have {', '.join(self.names)}")
        return self.values[:, [index[n] for n in names]]


def feature_names(feature_set: str) -> tuple[str, ...]:
    try:
        return FEATURE_SETS[feature_set]
    except KeyError:
        from ..errors import ParameterError

        raise ParameterError(f"unknown feature set {feature_set!r}; known: {', '.join(FEATURE_SETS)}") from None


def object_features(xyz, instance, n_objects: int | None = None, cell_size: float = 0.2,
                    height_above_ground=None) -> ObjectFeatures:
    """Features of every object ``1..n_objects`` of ``instance`` (0 = not an object).

    Objects without points get no row. ``height_above_ground`` (N,) makes ``top_above_ground`` and
    ``bottom_above_ground`` absolute; without it they are measured from the object's lowest point.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    instance = np.asarray(instance)
    if xyz.ndim != 2 or xyz.shape[1] != 3 or instance.shape != (len(xyz),):
        raise DataError(f"object_features needs xyz (N,3) and instance (N,); got {xyz.shape} and {instance.shape}")
    sel = instance > 0
    if n_objects is None:
        n_objects = int(instance.max()) if len(instance) else 0
    empty = ObjectFeatures(np.zeros(0, np.int32), EXTENDED_FEATURES, np.zeros((0, len(EXTENDED_FEATURES))),
                           np.zeros((0, 3)), np.zeros((0, 7)), np.zeros(0, np.int64))
    if not sel.any() or n_objects == 0:
        return empty
    p = xyz[sel]
    if not np.isfinite(p).all():
        raise DataError("object points have NaN or infinite coordinates; remove them before computing features")
    origin = p.min(axis=0)
    p = p - origin  # keeps sums precise with projected coordinates (1e5-1e6 m)
    raw = instance[sel].astype(np.int64) - 1
    counts_all = np.bincount(raw, minlength=n_objects)
    present = np.flatnonzero(counts_all > 0)
    remap = np.full(n_objects, -1, dtype=np.int64)
    remap[present] = np.arange(len(present))
    ids = remap[raw]
    K = len(present)
    count = counts_all[present].astype(np.float64)

    def per_object_sum(w):
        return np.bincount(ids, weights=w, minlength=K)

    mean = np.column_stack([per_object_sum(p[:, k]) for k in range(3)]) / count[:, None]
    d = p - mean[ids]
    cov = np.empty((K, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            cov[:, a, b] = cov[:, b, a] = per_object_sum(d[:, a] * d[:, b]) / count
    vals, vecs = np.linalg.eigh(cov)  # ascending
    vals = np.clip(vals[:, ::-1], 0.0, None)
    vecs = vecs[:, :, ::-1]
    e1, e2, e3 = vals[:, 0], vals[:, 1], vals[:, 2]

    # Plan-oriented box: long axis from the 2-D covariance of x, y.
    theta = 0.5 * np.arctan2(2 * cov[:, 0, 1], cov[:, 0, 0] - cov[:, 1, 1])
    c, s = np.cos(theta)[ids], np.sin(theta)[ids]
    u = d[:, 0] * c + d[:, 1] * s
    v = -d[:, 0] * s + d[:, 1] * c
    umin, umax = _group_min(u, ids, K), _group_max(u, ids, K)
    vmin, vmax = _group_min(v, ids, K), _group_max(v, ids, K)
    zmin, zmax = _group_min(p[:, 2], ids, K), _group_max(p[:, 2], ids, K)
    length, width, height = umax - umin, vmax - vmin, zmax - zmin
    volume = length * width * height

    # Density: points per occupied plan cell.
    cij = np.floor(p[:, :2] / cell_size).astype(np.int64)
    ncy = int(cij[:, 1].max()) + 1
    ncx = int(cij[:, 0].max()) + 1
    key = (ids * ncx + cij[:, 0]) * ncy + cij[:, 1]
    cell_keys = np.unique(key)
    cells = np.bincount(cell_keys // (ncx * ncy), minlength=K).astype(np.float64)
    density = count / cells

    if height_above_ground is not None:
        hag = np.asarray(height_above_ground, dtype=np.float64)[sel]
        top = _group_max(hag, ids, K)
        bottom = _group_min(hag, ids, K)
    else:
        top, bottom = height, np.zeros(K)

    # Height percentiles, relative to the object's bottom and its height.
    order = np.lexsort((p[:, 2], ids))
    zs = p[order, 2]
    first = np.r_[0, np.cumsum(count.astype(np.int64))[:-1]]
    pct = []
    for q in (0.10, 0.25, 0.50, 0.75, 0.90):
        at = first + np.round(q * (count - 1)).astype(np.int64)
        pct.append((zs[at] - zmin) / np.maximum(height, _EPS))

    # Horizontal spread (rms distance to the plan centroid) in the low, middle and high third.
    band = np.minimum((3 * (p[:, 2] - zmin[ids]) / np.maximum(height[ids], _EPS)).astype(np.int64), 2)
    r2 = d[:, 0] ** 2 + d[:, 1] ** 2
    bk = ids * 3 + band
    band_n = np.bincount(bk, minlength=3 * K).reshape(K, 3)
    band_r2 = np.bincount(bk, weights=r2, minlength=3 * K).reshape(K, 3)
    spread = np.sqrt(band_r2 / np.maximum(band_n, 1))
    spread_ratio = spread[:, 2] / (spread[:, 0] + 0.05)

    safe_e1 = np.maximum(e1, _EPS)
    linearity = np.where(e1 > _EPS, (e1 - e2) / safe_e1, 0.0)
    planarity = np.where(e1 > _EPS, (e2 - e3) / safe_e1, 0.0)
    sphericity = np.where(e1 > _EPS, e3 / safe_e1, 0.0)
    # Scale-free in the second direction: a long wall is flat though (e2 - e3) / e1 is small.
    flatness = np.where(e2 > _EPS, 1.0 - e3 / np.maximum(e2, _EPS), 0.0)
    principal_vert = np.abs(vecs[:, 2, 0])
    normal_vert = 1.0 - np.abs(vecs[:, 2, 2])
    footprint = cells * cell_size**2
    fill = footprint / np.maximum((length + cell_size) * (width + cell_size), _EPS)
    elongation = width / np.maximum(length, cell_size)
    slenderness = height / np.maximum(length, cell_size)

    values = np.column_stack([
        volume, density, e1, e2, e3,
        length, width, height, top, bottom,
        linearity, planarity, sphericity, flatness, principal_vert, normal_vert,
        *pct,
        spread[:, 0], spread[:, 1], spread[:, 2], spread_ratio,
        footprint, fill, elongation, slenderness, np.log10(count),
    ])
    yaw = theta
    box_c_uv = np.column_stack([(umin + umax) / 2, (vmin + vmax) / 2])
    cx = mean[:, 0] + box_c_uv[:, 0] * np.cos(yaw) - box_c_uv[:, 1] * np.sin(yaw)
    cy = mean[:, 1] + box_c_uv[:, 0] * np.sin(yaw) + box_c_uv[:, 1] * np.cos(yaw)
    box = np.column_stack([cx + origin[0], cy + origin[1], (zmin + zmax) / 2 + origin[2], length, width, height, yaw])
    return ObjectFeatures(
        ids=(present + 1).astype(np.int32), names=EXTENDED_FEATURES, values=values,
        centroid=mean + origin, box=box, point_count=count.astype(np.int64),
    )


def _group_min(x, ids, K):
    out = np.full(K, np.inf)
    np.minimum.at(out, ids, x)
    return out


def _group_max(x, ids, K):
    out = np.full(K, -np.inf)
    np.maximum.at(out, ids, x)
    return out
