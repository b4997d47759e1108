"""Iterative closest point: point-to-point (Besl and McKay 1992) and point-to-plane (Chen and
Medioni 1992), vectorised over a scipy cKDTree.

Both return a 4x4 matrix that maps ``src`` onto ``dst`` and an :class:`ICPStats`. Open3D's
``registration_icp`` does the same; it is not a dependency of curbside, so the few lines of
linear algebra live here (``benchmarks/`` times them against Open3D where it is installed).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..errors import DataError


@dataclass(frozen=True)
class ICPStats:
    """Outcome of an ICP run: iterations used, final inlier RMSE (m), fitness (share of source
    points with a correspondence within ``max_distance``), correspondences, converged flag."""

    iterations: int
    rmse: float
    fitness: float
    correspondences: int
    converged: bool

    def to_json(self) -> dict:
        """The statistics as a JSON-ready dict."""
        return asdict(self)


def rigid_fit(src: np.ndarray, dst: np.ndarray, weights=None, yaw_only: bool = False) -> np.ndarray:
    """Least-squares rigid transform (4x4) mapping ``src`` rows onto ``dst`` rows (Kabsch/Umeyama).

    ``yaw_only`` keeps Z up: a rotation about Z plus a 3D translation (gravity-aligned frames).

    Parameters
    ----------
    src, dst : (N, 3) arrays
        Paired points.
    weights : (N,) array, optional
        Weight of each pair; None: equal.
    yaw_only : bool, optional
        Rotate about Z only.

    Returns
    -------
    (4, 4) array
        Raises DataError with fewer than 3 pairs (2 with ``yaw_only``) or no positive weight.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    w = np.ones(len(src)) if weights is None else np.asarray(weights, dtype=np.float64)
    if len(src) < (2 if yaw_only else 3) or w.sum() <= 0:
        raise DataError(f"a rigid fit needs at least {2 if yaw_only else 3} point pairs; got {len(src)}")
    w = w / w.sum()
    cs, cd = w @ src, w @ dst
    a, b = src - cs, dst - cd
    if yaw_only:
        # 2D Procrustes in the plane: the angle that best turns a's xy onto b's xy
        sxx = np.sum(w * (a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
        sxy = np.sum(w * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
        th = np.arctan2(sxy, sxx)
        R = np.array([[np.cos(th), -np.sin(th), 0.0], [np.sin(th), np.cos(th), 0.0], [0.0, 0.0, 1.0]])
    else:
        H = (a * w[:, None]).T @ b
        U, _, Vt = np.linalg.svd(H)
        D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
        R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = cd - R @ cs
    return T


def apply_transform(T: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """Rows of ``xyz`` mapped by the 4x4 ``T``."""
    return np.asarray(xyz, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]


def _check(src, dst):
    src = np.asarray(src, dtype=np.float64).reshape(-1, 3)
    dst = np.asarray(dst, dtype=np.float64).reshape(-1, 3)
    if len(src) < 3 or len(dst) < 3:
        raise DataError(f"ICP needs at least 3 points on each side; got {len(src)} source and {len(dst)} target points")
    if not (np.isfinite(src).all() and np.isfinite(dst).all()):
        raise DataError("ICP input holds NaN or infinite coordinates")
    return src, dst


def icp_point_to_point(src, dst, init=None, max_distance: float = 1.0, max_iterations: int = 30,
                       tolerance: float = 1e-7, yaw_only: bool = False, tree=None):
    """Point-to-point ICP: nearest neighbours within ``max_distance``, then a Kabsch fit, repeated.

    Parameters
    ----------
    src, dst : (N, 3), (M, 3) arrays
        Source points (moved) and target points (fixed).
    init : (4, 4) array, optional
        Starting transform of ``src`` (identity by default).
    max_distance : float
        Correspondences farther apart than this are ignored, m.
    max_iterations : int
        Upper bound on iterations.
    tolerance : float
        Stop when the RMSE changes by less than this, m.
    yaw_only : bool
        Rotate about Z only (gravity-aligned frames such as a phone's).
    tree : cKDTree, optional
        A prebuilt tree of ``dst`` (saves rebuilding it across calls).

    Returns
    -------
    (T, ICPStats)
        ``T`` maps ``src`` onto ``dst``.
    """
    src, dst = _check(src, dst)

    def step(p, j):
        q = dst[j]
        fit = rigid_fit(p, q, yaw_only=yaw_only)
        return fit, float(np.sqrt(np.mean(np.sum((apply_transform(fit, p) - q) ** 2, axis=1))))

    return _iterate(src, dst, step, 2 if yaw_only else 3, init, max_distance, max_iterations, tolerance, tree)


def _iterate(src, dst, step, min_pairs: int, init, max_distance: float, max_iterations: int, tolerance: float, tree):
    """The loop both ICP variants share: match ``src`` (moved by the current transform) to its nearest
    ``dst`` points within ``max_distance``, let ``step(moved_inliers, dst_index)`` return the
    incremental transform and its RMSE, compose, and stop when the RMSE settles."""
    tree = tree if tree is not None else cKDTree(dst)
    T = np.eye(4) if init is None else np.asarray(init, dtype=np.float64).copy()
    prev, rmse, n, it, converged = np.inf, np.inf, 0, 0, False
    for it in range(1, max_iterations + 1):
        moved = apply_transform(T, src)
        dist, j = tree.query(moved, distance_upper_bound=max_distance, workers=-1)
        ok = np.isfinite(dist)
        n = int(ok.sum())
        if n < min_pairs:
            break
        increment, rmse = step(moved[ok], j[ok])
        T = increment @ T
        if abs(prev - rmse) < tolerance:
            converged = True
            break
        prev = rmse
    return T, ICPStats(it, rmse, n / len(src), n, converged)


def estimate_normals(xyz: np.ndarray, k: int = 16, tree=None) -> np.ndarray:
    """Unit normals (N,3) by PCA of each point's ``k`` nearest neighbours, oriented +Z where
    possible (the smallest-eigenvalue eigenvector of the neighbourhood covariance)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    k = int(min(k, len(xyz)))
    if k < 3:
        raise DataError(f"normals need at least 3 points; got {len(xyz)}")
    tree = tree if tree is not None else cKDTree(xyz)
    normals = np.empty_like(xyz)
    for start in range(0, len(xyz), 200_000):  # chunks keep the (n, k, 3) neighbourhoods small
        q = xyz[start:start + 200_000]
        _, idx = tree.query(q, k=k, workers=-1)
        nb = xyz[idx]
        nb = nb - nb.mean(axis=1, keepdims=True)
        cov = np.einsum("nki,nkj->nij", nb, nb)
        _, vecs = np.linalg.eigh(cov)
        normals[start:start + len(q)] = vecs[:, :, 0]
    flip = normals[:, 2] < 0
    normals[flip] *= -1
    return normals


def _small_rotation(rx: float, ry: float, rz: float) -> np.ndarray:
    """The rotation of the small-angle vector (rx, ry, rz) (Rodrigues), so the matrix stays orthonormal."""
    w = np.array([rx, ry, rz])
    th = np.linalg.norm(w)
    if th < 1e-15:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def icp_point_to_plane(src, dst, dst_normals, init=None, max_distance: float = 1.0, max_iterations: int = 30,
                       tolerance: float = 1e-7, tree=None):
    """Point-to-plane ICP: minimises sum (n_j . (T p_i - q_j))^2 over nearest neighbours, linearised
    in a small rotation per step (Low 2004), repeated.

    Parameters
    ----------
    src, dst : (N, 3), (M, 3) arrays
        Source points (moved) and target points (fixed).
    dst_normals : (M, 3) array
        Unit normals of the target points (e.g. :func:`estimate_normals`).
    init : (4, 4) array, optional
        Starting transform of ``src``.
    max_distance : float
        Correspondences farther apart than this are ignored, m.
    max_iterations, tolerance, tree :
        As in :func:`icp_point_to_point`.

    Returns
    -------
    (T, ICPStats)
        ``T`` maps ``src`` onto ``dst``; ``rmse`` is the point-to-plane RMSE of the inliers.
    """
    src, dst = _check(src, dst)
    normals = np.asarray(dst_normals, dtype=np.float64).reshape(-1, 3)
    if len(normals) != len(dst):
        raise DataError(f"{len(normals)} normals for {len(dst)} target points")
    def step(p, j):
        q, nv = dst[j], normals[j]
        c = p.mean(axis=0)  # linearise about the centroid: national coordinates (1e5 m) would swamp the rotation
        A = np.hstack([np.cross(p - c, nv), nv])
        b = np.einsum("ij,ij->i", nv, q - p)
        x, *_ = np.linalg.lstsq(A, b, rcond=None)
        R = _small_rotation(*x[:3])
        increment = np.eye(4)
        increment[:3, :3] = R
        increment[:3, 3] = c + x[3:] - R @ c
        res = np.einsum("ij,ij->i", nv, apply_transform(increment, p) - q)
        return increment, float(np.sqrt(np.mean(res ** 2)))

    return _iterate(src, dst, step, 6, init, max_distance, max_iterations, tolerance, tree)
