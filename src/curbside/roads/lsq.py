"""Least squares of a few columns over many rows, in one compiled pass.

The road-surface fit (:func:`curbside.roads.split.fit_road_surface`) solves z = A coef for four
columns up to seven times per split, on up to ~10k rows, and a junction frame makes up to nine
splits. ``np.linalg.lstsq`` (LAPACK ``gelsd`` on the whole N x 4 matrix) and ``np.compress`` of the
kept rows took a quarter of a junction frame's split; here the 4 x 4 normal equations of the kept
rows are summed in one pass and solved. That is exact enough for these columns: each column is
scaled to unit norm first, so the Gram matrix's condition is the square of a well-scaled design's
(``benchmarks/roads_lsq_bench.py`` compares both on the fit's own data, coefficients and speed).
The solution is the pseudo-inverse one, as ``lstsq`` gives: an all-zero column (the grade-change
term of a fit seen on one side only) gets a zero coefficient.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _solve_normal(G, b):
    """The minimum-norm solution of G x = b for a Gram matrix G, with its columns scaled to unit norm."""
    m = G.shape[0]
    scale = np.zeros(m)
    for j in range(m):
        if G[j, j] > 0.0:
            scale[j] = 1.0 / np.sqrt(G[j, j])
    Gs = np.empty((m, m))
    bs = np.empty(m)
    for i in range(m):
        bs[i] = b[i] * scale[i]
        for j in range(m):
            Gs[i, j] = G[i, j] * scale[i] * scale[j]
    # pinv: a column that is all zero (scale 0) or a multiple of another gives the minimum-norm answer.
    return (np.linalg.pinv(Gs) @ bs) * scale


@njit(cache=True)
def fit_rows(A, z, rows):
    """Least-squares coefficients of ``z[rows] ~ A[rows]``.

    Parameters
    ----------
    A : (n, m) array
        Design matrix.
    z : (n,) array
        Observations.
    rows : array of int
        The rows fitted.

    Returns
    -------
    (m,) array
    """
    m = A.shape[1]
    G = np.zeros((m, m))
    b = np.zeros(m)
    for r in rows:
        for i in range(m):
            ai = A[r, i]
            b[i] += ai * z[r]
            for j in range(i, m):
                G[i, j] += ai * A[r, j]
    for i in range(m):
        for j in range(i):
            G[i, j] = G[j, i]
    return _solve_normal(G, b)


@njit(cache=True)
def fit_band(A, z, coef, lo, hi):
    """Refit on the rows whose residual ``z - A @ coef`` lies strictly between ``lo`` and ``hi``; ``A``
    has four columns (the road surface's), summed as scalars: 2.3x the speed of a loop over columns.

    Returns (coefficients, rows kept); with fewer than four rows kept the coefficients are ``coef``.

    Parameters
    ----------
    A : array (N, 4)
        The design (the road surface's columns).
    z : array (N,)
        Heights.
    coef : array (4,)
        The current coefficients.
    lo, hi : float
        The residual band kept, m.

    Returns
    -------
    (array (4,), int)
    """
    if A.shape[1] != 4:
        raise ValueError("fit_band takes a design of four columns")
    c0, c1, c2, c3 = coef[0], coef[1], coef[2], coef[3]
    g00 = g01 = g02 = g03 = g11 = g12 = g13 = g22 = g23 = g33 = 0.0
    b0 = b1 = b2 = b3 = 0.0
    kept = 0
    for r in range(A.shape[0]):
        a0, a1, a2, a3 = A[r, 0], A[r, 1], A[r, 2], A[r, 3]
        zr = z[r]
        res = zr - (a0 * c0 + a1 * c1 + a2 * c2 + a3 * c3)
        if not (res > lo and res < hi):
            continue
        kept += 1
        g00 += a0 * a0
        g01 += a0 * a1
        g02 += a0 * a2
        g03 += a0 * a3
        g11 += a1 * a1
        g12 += a1 * a2
        g13 += a1 * a3
        g22 += a2 * a2
        g23 += a2 * a3
        g33 += a3 * a3
        b0 += a0 * zr
        b1 += a1 * zr
        b2 += a2 * zr
        b3 += a3 * zr
    if kept < 4:
        return coef.copy(), kept
    G = np.array([[g00, g01, g02, g03], [g01, g11, g12, g13], [g02, g12, g22, g23], [g03, g13, g23, g33]])
    return _solve_normal(G, np.array([b0, b1, b2, b3])), kept


@njit(cache=True)
def best_hinge(x, y, knots):
    """The hinge ``y = slope * max(x - knot, 0)`` of least squared error over the candidate ``knots``:
    (index of the knot, slope, squared error). Each knot's slope has a closed form; one pass per knot,
    where a numpy expression per knot cost more in calls than in arithmetic. Every knot must leave
    some ``x`` beyond it.

    Parameters
    ----------
    x, y : (n,) arrays
        The samples.
    knots : (k,) array
        Candidate knots.

    Returns
    -------
    index : int
    slope : float
    error : float
    """
    best, best_k, best_slope = np.inf, -1, np.nan
    for k in range(knots.shape[0]):
        xy = 0.0
        xx = 0.0
        for i in range(x.shape[0]):
            t = max(x[i] - knots[k], 0.0)
            xy += t * y[i]
            xx += t * t
        slope = xy / xx
        sse = 0.0
        for i in range(x.shape[0]):
            e = y[i] - slope * max(x[i] - knots[k], 0.0)
            sse += e * e
        if sse < best:
            best, best_k, best_slope = sse, k, slope
    return best_k, best_slope, best
