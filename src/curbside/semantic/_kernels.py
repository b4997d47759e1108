"""Numba kernel of the eigenvalue features: covariance of each point's neighbours and its closed-form
eigen decomposition.

Hand-written rather than ``numpy.linalg.eigh`` on an (m, 3, 3) stack because the stack (gathered
neighbours, covariances, LAPACK per matrix) took about 0.6 s of a 0.5 s budget on a 42 k voxel
HDL-64 scan; the closed form (Smith 1961) in one pass over the neighbour indices takes a few ms.
"""
from __future__ import annotations

import math

import numba
import numpy as np

@numba.njit(cache=True, inline="always")
def _eigvec(a00, a01, a02, a11, a12, a22, lam):
    """Unit eigenvector of the symmetric matrix for eigenvalue ``lam`` (largest cross product of
    two rows of A - lam I); (0, 0, 1) where the eigenvalue is not simple."""
    r0 = (a00 - lam, a01, a02)
    r1 = (a01, a11 - lam, a12)
    r2 = (a02, a12, a22 - lam)
    best = (0.0, 0.0, 1.0)
    best_n = 0.0
    for u, v in ((r0, r1), (r0, r2), (r1, r2)):
        c0 = u[1] * v[2] - u[2] * v[1]
        c1 = u[2] * v[0] - u[0] * v[2]
        c2 = u[0] * v[1] - u[1] * v[0]
        n = c0 * c0 + c1 * c1 + c2 * c2
        if n > best_n:
            best_n = n
            best = (c0, c1, c2)
    if best_n <= 1e-30:
        return 0.0, 0.0, 1.0
    s = 1.0 / math.sqrt(best_n)
    return best[0] * s, best[1] * s, best[2] * s


@numba.njit(cache=True, parallel=True)
def _features(points, idx, out):
    m, k = idx.shape
    for i in numba.prange(m):
        mx = 0.0
        my = 0.0
        mz = 0.0
        zmin = np.inf
        zmax = -np.inf
        for j in range(k):
            p = idx[i, j]
            mx += points[p, 0]
            my += points[p, 1]
            mz += points[p, 2]
            zmin = min(zmin, points[p, 2])
            zmax = max(zmax, points[p, 2])
        mx /= k
        my /= k
        mz /= k
        a00 = a01 = a02 = a11 = a12 = a22 = 0.0
        for j in range(k):
            p = idx[i, j]
            dx = points[p, 0] - mx
            dy = points[p, 1] - my
            dz = points[p, 2] - mz
            a00 += dx * dx
            a01 += dx * dy
            a02 += dx * dz
            a11 += dy * dy
            a12 += dy * dz
            a22 += dz * dz
        a00 /= k
        a01 /= k
        a02 /= k
        a11 /= k
        a12 /= k
        a22 /= k
        p1 = a01 * a01 + a02 * a02 + a12 * a12
        q = (a00 + a11 + a22) / 3.0
        p2 = (a00 - q) ** 2 + (a11 - q) ** 2 + (a22 - q) ** 2 + 2.0 * p1
        if p2 <= 1e-30:
            l1 = l2 = l3 = q
        else:
            pp = math.sqrt(p2 / 6.0)
            b00 = (a00 - q) / pp
            b11 = (a11 - q) / pp
            b22 = (a22 - q) / pp
            b01 = a01 / pp
            b02 = a02 / pp
            b12 = a12 / pp
            r = 0.5 * (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02))
            r = min(1.0, max(-1.0, r))
            phi = math.acos(r) / 3.0
            l1 = q + 2.0 * pp * math.cos(phi)
            l3 = q + 2.0 * pp * math.cos(phi + 2.0 * math.pi / 3.0)
            l2 = 3.0 * q - l1 - l3
        l1 = max(l1, 0.0)
        l2 = max(l2, 0.0)
        l3 = max(l3, 0.0)
        _, _, nz = _eigvec(a00, a01, a02, a11, a12, a22, l3)
        _, _, ez = _eigvec(a00, a01, a02, a11, a12, a22, l1)
        d = l1 + 1e-12
        z = points[i, 2]
        out[i, 0] = (l1 - l2) / d
        out[i, 1] = (l2 - l3) / d
        out[i, 2] = l3 / d
        out[i, 3] = 1.0 - abs(nz)
        out[i, 4] = abs(ez)
        out[i, 5] = math.log(l1 + l2 + l3 + 1e-9)
        out[i, 6] = z - zmin
        out[i, 7] = zmax - z


def neighbourhood_features(points: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """(m, 8) features of each point's neighbours ``idx`` (m, k): linearity, planarity, scattering,
    verticality, |principal z|, log eigenvalue sum, height above and below the neighbours."""
    out = np.empty((len(points), 8), dtype=np.float64)
    _features(np.ascontiguousarray(points, dtype=np.float64), np.ascontiguousarray(idx, dtype=np.int64), out)
    return out
