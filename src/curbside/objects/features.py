"""Per-object geometric features, computed for all objects at once (bincount and sorting, no loop).

The paper's five (Song et al., seed 001): the volume of the object's box (length x width x height
of the plan-oriented box), the density (points per occupied raster cell) and the three eigenvalues
of the covariance matrix H = X'X'^T / m. curbside adds shape descriptors that do not depend on the
sensor's range as much: linearity, planarity, sphericity, flatness, verticality, height above ground, height
percentiles, horizontal spread per height band, footprint, box proportions, point count, and the
thin vertical core (share of points within 0.25 m in plan of the most populated cell, and the height
that core spans, over the object's height, and its plan RMS radius): a pole carrying a sign or lamp
head keeps a tall thin core, a tree crown or bush does not, a trunk's core is thicker.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..errors import DataError

PAPER_FEATURES: tuple[str, ...] = ("volume", "density", "eigenvalue_1", "eigenvalue_2", "eigenvalue_3")
EXTENDED_FEATURES: tuple[str, ...] = PAPER_FEATURES + (
    "length", "width", "height", "top_above_ground", "bottom_above_ground",
    "linearity", "planarity", "sphericity", "flatness", "principal_verticality", "normal_verticality",
    "z10", "z25", "z50", "z75", "z90",
    "spread_low", "spread_mid", "spread_high", "spread_ratio",
    "footprint_area", "footprint_fill", "elongation", "slenderness", "log_point_count",
    "core_share", "core_height", "core_width",
)
# A thin vertical core: points within this plan radius of the object's most populated cell.
CORE_RADIUS = 0.25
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
        return feature_columns(self.values, self.names, names,
                               lambda missing: f"features {', '.join(missing)} not computed; have {', '.join(self.names)}")


def feature_columns(values: np.ndarray, have, names, missing_message) -> np.ndarray:
    """Columns ``names`` of ``values``, whose columns are the features ``have``.

    Parameters
    ----------
    values : array (K, len(have))
        One row per object.
    have : sequence of str
        The names of ``values``' columns.
    names : str or sequence of str
        A feature set's name (:func:`feature_names`) or feature names, in the order wanted.
    missing_message : callable
        Given the names ``have`` lacks, the message of the :class:`~curbside.errors.DataError` raised.

    Returns
    -------
    array (K, len(names))
    """
    if isinstance(names, str):
        names = feature_names(names)
    index = {n: i for i, n in enumerate(have)}
    missing = [n for n in names if n not in index]
    if missing:
        raise DataError(missing_message(missing))
    return values[:, [index[n] for n in names]]


def feature_names(feature_set: str) -> tuple[str, ...]:
    """The feature names of a set of :data:`FEATURE_SETS` ("paper", "extended", ...); ParameterError if unknown."""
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

    Parameters
    ----------
    xyz : array (N, 3)
        The points.
    instance : array of int (N,)
        Object id per point, 0 for none.
    n_objects : int, optional
        Highest object id (default ``instance.max()``).
    cell_size : float
        Plan cell size of the cell-count features, m.
    height_above_ground : array (N,), optional
        Each point's height above the ground.

    Returns
    -------
    ObjectFeatures
        One row per object with points: ids, the extended feature values, centroid, oriented box
        and point count.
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
    present, count, starts, p, origin, hag = _grouped_points(xyz, instance, sel, n_objects, height_above_ground)
    raw_out = np.empty((len(present), _N_RAW))
    _object_kernel(p, hag, starts, float(cell_size), raw_out)
    values, mean, box = _feature_table(raw_out, count, cell_size, height_above_ground is not None)
    box[:, :3] += origin
    return ObjectFeatures(
        ids=(present + 1).astype(np.int32), names=EXTENDED_FEATURES, values=values,
        centroid=mean + origin, box=box, point_count=count.astype(np.int64),
    )


def _grouped_points(xyz, instance, sel, n_objects: int, height_above_ground):
    """The object points grouped object by object, shifted to their lowest corner.

    Parameters
    ----------
    xyz, instance : (N, 3), (N,)
        All points and their object ids (0 = none).
    sel : (N,) bool
        ``instance > 0``.
    n_objects : int
        Number of object ids ``1..n_objects``.
    height_above_ground : (N,) array or None
        Height of each point above the ground; zeros where None.

    Returns
    -------
    present : (K,) int64
        Zero-based ids of the objects with points.
    count : (K,) float64
        Their point counts.
    starts : (K + 1,) int64
        Where each object's points begin in ``p``.
    p : (M, 3) float64
        The grouped points minus ``origin``.
    origin : (3,) float64
        Per-column minimum of the object points.
    hag : (M,) float64
        Height above ground of the grouped points.
    """
    idx = np.flatnonzero(sel)
    raw = instance[idx].astype(np.int64) - 1
    if raw.max() >= n_objects:
        raise DataError(f"instance ids go up to {int(raw.max()) + 1} but n_objects is {n_objects}")
    counts_all = np.bincount(raw, minlength=n_objects)
    present = np.flatnonzero(counts_all > 0)
    remap = np.full(n_objects, -1, dtype=np.int64)
    remap[present] = np.arange(len(present))
    ids = remap[raw]
    count = counts_all[present].astype(np.float64)

    # One pass per object over its points, grouped by a counting sort (numba): a single gather.
    starts = np.r_[0, np.cumsum(counts_all[present])].astype(np.int64)
    take = idx[_group_order(ids, starts)]
    p = np.take(xyz, take, axis=0)
    origin = _column_min(p)  # NaN when any coordinate is not finite
    if not np.isfinite(origin).all():
        raise DataError("object points have NaN or infinite coordinates; remove them before computing features")
    p -= origin  # keeps sums precise with projected coordinates (1e5-1e6 m)
    hag = (np.asarray(height_above_ground, dtype=np.float64)[take] if height_above_ground is not None
           else np.zeros(len(p)))
    return present, count, starts, p, origin, hag


def _feature_table(raw_out, count, cell_size: float, absolute_height: bool):
    """The feature rows, centroids and boxes (relative to the points' origin) from the kernel's output.

    Parameters
    ----------
    raw_out : (K, _N_RAW) array
        What :func:`_object_kernel` wrote, one row per object.
    count : (K,) float64
        Point count of each object.
    cell_size : float
        Footprint grid cell, m.
    absolute_height : bool
        Whether the kernel had the height above ground (top and bottom are then absolute).

    Returns
    -------
    values : (K, len(EXTENDED_FEATURES)) array
    mean : (K, 3) array
        Centroids, relative to the origin.
    box : (K, 7) array
        ``cx, cy, cz, length, width, height, yaw``, centre relative to the origin.
    """
    K = len(raw_out)
    (mx, my, mz, e1, e2, e3, v1z, v3z, theta, umin, umax, vmin, vmax, zmin, zmax, hmin, hmax, cells,
     q10, q25, q50, q75, q90, s_low, s_mid, s_high, core_n, core_z, core_w) = raw_out.T
    mean = np.column_stack([mx, my, mz])
    length, width, height = umax - umin, vmax - vmin, zmax - zmin
    volume = length * width * height
    density = count / np.maximum(cells, 1)
    if absolute_height:
        top, bottom = hmax, hmin
    else:
        top, bottom = height, np.zeros(K)
    pct = [q10, q25, q50, q75, q90]
    spread = np.column_stack([s_low, s_mid, s_high])
    spread_ratio = spread[:, 2] / (spread[:, 0] + 0.05)
    vecs_z = (v1z, v3z)

    safe_e1 = np.maximum(e1, _EPS)
    linearity = np.where(e1 > _EPS, (e1 - e2) / safe_e1, 0.0)
    planarity = np.where(e1 > _EPS, (e2 - e3) / safe_e1, 0.0)
    sphericity = np.where(e1 > _EPS, e3 / safe_e1, 0.0)
    # Scale-free in the second direction: a long wall is flat though (e2 - e3) / e1 is small.
    flatness = np.where(e2 > _EPS, 1.0 - e3 / np.maximum(e2, _EPS), 0.0)
    principal_vert = np.abs(vecs_z[0])
    normal_vert = 1.0 - np.abs(vecs_z[1])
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
        core_n / count, np.where(height > _EPS, core_z / np.maximum(height, _EPS), 0.0), core_w,
    ])
    yaw = theta
    box_c_uv = np.column_stack([(umin + umax) / 2, (vmin + vmax) / 2])
    cx = mean[:, 0] + box_c_uv[:, 0] * np.cos(yaw) - box_c_uv[:, 1] * np.sin(yaw)
    cy = mean[:, 1] + box_c_uv[:, 0] * np.sin(yaw) + box_c_uv[:, 1] * np.cos(yaw)
    box = np.column_stack([cx, cy, (zmin + zmax) / 2, length, width, height, yaw])
    return values, mean, box


_N_RAW = 29


@njit(cache=True)
def _column_min(p):
    """Per-column minimum of an (N,3) array in one pass; NaN if any value is NaN or infinite."""
    out = np.full(3, np.inf)
    for i in range(len(p)):
        for c in range(3):
            v = p[i, c]
            if not np.isfinite(v):
                out[:] = np.nan
                return out
            if v < out[c]:
                out[c] = v
    return out


@njit(cache=True)
def _group_order(ids, starts):
    """Counting sort: point indices grouped by object (stable), objects in id order."""
    fill = starts[:-1].copy()
    order = np.empty(len(ids), dtype=np.int64)
    for i in range(len(ids)):
        k = ids[i]
        order[fill[k]] = i
        fill[k] += 1
    return order


@njit(cache=True)
def _object_kernel(p, hag, starts, cell, out):
    """Raw per-object statistics; ``p`` and ``hag`` grouped by object, object k at starts[k]:starts[k+1].

    One thread: a prange over objects cost 50 % more CPU and lost wall time on a busy 2-core machine."""
    K = len(starts) - 1
    for k in range(K):
        a = starts[k]
        b = starts[k + 1]
        n = b - a
        mx = 0.0
        my = 0.0
        mz = 0.0
        for i in range(a, b):
            mx += p[i, 0]
            my += p[i, 1]
            mz += p[i, 2]
        mx /= n
        my /= n
        mz /= n
        cov = np.zeros((3, 3))
        zmin = np.inf
        zmax = -np.inf
        hmin = np.inf
        hmax = -np.inf
        for i in range(a, b):
            dx = p[i, 0] - mx
            dy = p[i, 1] - my
            dz = p[i, 2] - mz
            cov[0, 0] += dx * dx
            cov[0, 1] += dx * dy
            cov[0, 2] += dx * dz
            cov[1, 1] += dy * dy
            cov[1, 2] += dy * dz
            cov[2, 2] += dz * dz
            zmin = min(zmin, p[i, 2])
            zmax = max(zmax, p[i, 2])
            hmin = min(hmin, hag[i])
            hmax = max(hmax, hag[i])
        for r in range(3):
            for c in range(r, 3):
                cov[r, c] /= n
                cov[c, r] = cov[r, c]
        vals, vecs = np.linalg.eigh(cov)  # ascending
        theta = 0.5 * np.arctan2(2.0 * cov[0, 1], cov[0, 0] - cov[1, 1])
        ct = np.cos(theta)
        st = np.sin(theta)
        umin = np.inf
        umax = -np.inf
        vmin = np.inf
        vmax = -np.inf
        height = zmax - zmin
        hb = 3.0 / height if height > 1e-12 else 0.0
        bn = np.zeros(3)
        br = np.zeros(3)
        keys = np.empty(n, dtype=np.int64)
        xmin = np.inf
        ymin = np.inf
        for i in range(a, b):
            xmin = min(xmin, p[i, 0])
            ymin = min(ymin, p[i, 1])
        zs = np.empty(n)
        for i in range(a, b):
            dx = p[i, 0] - mx
            dy = p[i, 1] - my
            u = dx * ct + dy * st
            v = -dx * st + dy * ct
            umin = min(umin, u)
            umax = max(umax, u)
            vmin = min(vmin, v)
            vmax = max(vmax, v)
            band = min(int((p[i, 2] - zmin) * hb), 2)
            bn[band] += 1.0
            br[band] += dx * dx + dy * dy
            keys[i - a] = int((p[i, 0] - xmin) / cell) * 1_000_003 + int((p[i, 1] - ymin) / cell)
            zs[i - a] = p[i, 2]
        keys.sort()
        cells = 1
        run = 1
        best_run = 1
        best_key = keys[0]
        for i in range(1, n):
            if keys[i] != keys[i - 1]:
                cells += 1
                run = 1
            else:
                run += 1
            if run > best_run:
                best_run = run
                best_key = keys[i]
        # The most populated cell's centre; a pole's shaft (with or without a sign or lamp head) is there.
        px = xmin + (best_key // 1_000_003 + 0.5) * cell
        py = ymin + (best_key % 1_000_003 + 0.5) * cell
        r2 = CORE_RADIUS * CORE_RADIUS
        core_n = 0
        csx = 0.0
        csy = 0.0
        css = 0.0
        core_lo = np.inf
        core_hi = -np.inf
        for i in range(a, b):
            ddx = p[i, 0] - px
            ddy = p[i, 1] - py
            if ddx * ddx + ddy * ddy <= r2:
                core_n += 1
                csx += ddx
                csy += ddy
                css += ddx * ddx + ddy * ddy
                core_lo = min(core_lo, p[i, 2])
                core_hi = max(core_hi, p[i, 2])
        zs.sort()
        o = out[k]
        o[0] = mx
        o[1] = my
        o[2] = mz
        o[3] = max(vals[2], 0.0)
        o[4] = max(vals[1], 0.0)
        o[5] = max(vals[0], 0.0)
        o[6] = vecs[2, 2]
        o[7] = vecs[2, 0]
        o[8] = theta
        o[9] = umin
        o[10] = umax
        o[11] = vmin
        o[12] = vmax
        o[13] = zmin
        o[14] = zmax
        o[15] = hmin
        o[16] = hmax
        o[17] = cells
        qs = (0.10, 0.25, 0.50, 0.75, 0.90)
        for j in range(5):
            at = int(qs[j] * (n - 1) + 0.5)
            o[18 + j] = (zs[at] - zmin) / height if height > 1e-12 else 0.0
        for j in range(3):
            o[23 + j] = np.sqrt(br[j] / bn[j]) if bn[j] > 0 else 0.0
        o[26] = core_n
        o[27] = core_hi - core_lo if core_n > 0 else 0.0
        # Plan RMS radius of the core about its own centre: a pole's shaft is thinner than a trunk.
        o[28] = np.sqrt(max(css / core_n - (csx / core_n) ** 2 - (csy / core_n) ** 2, 0.0)) if core_n > 0 else 0.0
