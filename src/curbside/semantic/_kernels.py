"""Numba kernels of the learned classifier: the eigenvalue features (covariance of each point's
neighbours and its closed-form eigen decomposition), the context's window means and the random
forests' class probabilities, and the label smoothing's mean-field iterations.

Eigenvalue features: hand-written rather than ``numpy.linalg.eigh`` on an (m, 3, 3) stack because the stack (gathered
neighbours, covariances, LAPACK per matrix) took about 0.6 s of a 0.5 s budget on a 42 k voxel
HDL-64 scan; the closed form (Smith 1961) in one pass over the neighbour indices takes a few ms.

Forest: hand-written rather than scikit-learn's ``predict_proba`` because that one runs each tree as a
joblib task (a (n, classes) array per tree, summed under a lock, threads that sleep-wait on a busy
machine) over 64-byte nodes, about 0.12 s of CPU a stage for 40 trees on 32 k voxels; one compiled
pass over compact nodes, the rows against one tree at a time (the tree stays in cache), does the
same sums. It gives scikit-learn's numbers exactly: the same comparisons (float32 feature against a
float64 threshold; ``x <= t`` equals ``x <= t32`` for the largest float32 ``t32 <= t``), the same
leaf fractions, summed tree by tree in the forest's order and divided by the number of trees.
"""
from __future__ import annotations

import math
import os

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


@numba.njit(cache=True, nogil=True)
def _features(points, idx, out, lo, hi):
    k = idx.shape[1]
    for i in range(lo, hi):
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


#: fewest points a thread of the eigen kernel takes (about 1.5 ms of work: more than the hand-over)
PARALLEL_MIN_POINTS = 10000
_POOL: list = []


def in_row_chunks(kernel, n: int, threads: int, *args, min_rows: int = PARALLEL_MIN_POINTS) -> None:
    """Run ``kernel(*args, lo, hi)`` over rows 0..n in up to ``threads`` contiguous chunks at once,
    each of ``min_rows`` rows at least.

    The kernels are serial and release the GIL, on a small thread pool, rather than numba's
    ``parallel=True``: its OpenMP threads spin-wait after every parallel region (GNU libgomp's
    default policy), measured at about 7 ms of the other core's CPU per region, which on a shared
    machine is taken from other work; a pool's idle threads sleep.

    Parameters
    ----------
    kernel : numba function
        Serial, GIL-releasing kernel called as ``kernel(*args, lo, hi)`` on rows ``lo:hi``.
    n : int
        Rows in all.
    threads : int
        Chunks run at once (at most the cores, and ``n // min_rows``).
    *args
        The kernel's leading arguments.
    min_rows : int, optional
        Fewest rows a chunk gets (below that one thread does all).
    """
    threads = max(1, min(int(threads), os.cpu_count() or 1, n // max(1, int(min_rows))))
    if threads == 1:
        kernel(*args, 0, n)
        return
    if not _POOL or _POOL[0][0] != os.getpid():  # a forked child inherits the pool but not its threads
        from concurrent.futures import ThreadPoolExecutor

        _POOL[:] = [(os.getpid(), ThreadPoolExecutor(max_workers=os.cpu_count() or 2, thread_name_prefix="curbside-semantic"))]
    step = (n + threads - 1) // threads
    jobs = [_POOL[0][1].submit(kernel, *args, lo, min(n, lo + step)) for lo in range(0, n, step)]
    for job in jobs:
        job.result()


def neighbourhood_features(points: np.ndarray, idx: np.ndarray, workers: int = 2) -> np.ndarray:
    """(m, 8) features of each point's neighbours ``idx`` (m, k): linearity, planarity, scattering,
    verticality, |principal z|, log eigenvalue sum, height above and below the neighbours; on
    ``workers`` threads (see :func:`in_row_chunks`).

    Parameters
    ----------
    points : (m, 3) array
        The points (voxel centroids).
    idx : (m, k) int array
        Each point's neighbours, itself included.
    workers : int, optional
        Threads.

    Returns
    -------
    (m, 8) float64 array
    """
    out = np.empty((len(points), 8), dtype=np.float64)
    in_row_chunks(_features, len(points), workers, np.ascontiguousarray(points, dtype=np.float64),
                  np.ascontiguousarray(idx, dtype=np.int64), out)
    return out


@numba.njit(cache=True)
def window_range(grid, flat, size):
    """Per cell ``flat`` of a 2-D ``grid`` of lowest heights (inf where empty): the highest minus the
    lowest non-empty cell of the ``size`` x ``size`` window around it, edges repeated (as
    ``scipy.ndimage`` maximum_filter - minimum_filter with mode "nearest", read at those cells only:
    the grid-wide filters took 8 ms on a 0.25 m grid of an HDL-64 scan).

    Parameters
    ----------
    grid : (rows, cols) float array
        Lowest height per cell, inf where empty.
    flat : (N,) int array
        The cells read (flat indices).
    size : int
        Window side, cells.

    Returns
    -------
    (N,) float64 array
        inf where the window is all empty.
    """
    rows, cols = grid.shape
    half = size // 2
    out = np.empty(flat.shape[0])
    for i in range(flat.shape[0]):
        r0 = flat[i] // cols
        c0 = flat[i] % cols
        hi = -np.inf
        lo = np.inf
        for dr in range(-half, size - half):
            r = min(max(r0 + dr, 0), rows - 1)
            for dc in range(-half, size - half):
                v = grid[r, min(max(c0 + dc, 0), cols - 1)]
                lo = min(lo, v)
                if v < np.inf:
                    hi = max(hi, v)
        out[i] = hi - lo
    return out



@numba.njit(cache=True, nogil=True)
def forest_proba_rows(X, roots, nodes, thresholds, leaf_values, out, lo, hi):
    """``out[lo:hi]`` (rows, classes): the mean over the trees of the leaf fractions of rows ``lo:hi``
    of ``X``, summed tree by tree in order (one tree at a time over the rows, so the tree stays in
    cache: short runs of rows that met every tree in turn were measured slower).

    ``nodes`` (m, 4) int32 per split: feature, left, right, NaN goes left; a child (or a root) below
    0 is the leaf ``-child - 1`` of ``leaf_values``. The walk branches (the NaN test keeps the
    compiler from turning it into a select): neighbouring voxels mostly take the same path, and a
    predicted branch lets the CPU load the next node ahead. Measured against branch-free selects and
    two or four rows walked in lockstep, it was as fast on the first stage and twice as fast on the second.

    Parameters
    ----------
    X : (N, F) float32 array
        The feature rows.
    roots : (T,) int32 array
        Each tree's root (a split index, or below 0 a leaf).
    nodes : (m, 4) int32 array
        Per split: feature, left child, right child, whether NaN goes left.
    thresholds : (m,) float32 array
        Split thresholds (rounded down to float32, so ``x <= t`` is scikit-learn's test).
    leaf_values : (L, classes) float64 array
        Class fractions of each leaf.
    out : (N, classes) float64 array
        Filled at rows ``lo:hi``.
    lo, hi : int
        The rows this call evaluates.
    """
    n_classes = out.shape[1]
    out[lo:hi] = 0.0
    for t in range(roots.shape[0]):
        for i in range(lo, hi):
            a = roots[t]
            while a >= 0:
                x = X[i, nodes[a, 0]]
                if x <= thresholds[a] or (x != x and nodes[a, 3] == 1):  # NaN: the side its split learnt
                    a = nodes[a, 1]
                else:
                    a = nodes[a, 2]
            for c in range(n_classes):
                out[i, c] += leaf_values[-a - 1, c]
    out[lo:hi] /= roots.shape[0]


@numba.njit(cache=True)
def window_means(cum, lo, hi, out, col):
    """``out[i, col + c] = (cum[hi[i], 1 + c] - cum[lo[i], 1 + c]) / max(cum[hi[i], 0] - cum[lo[i], 0], 1e-9)``:
    mean of each class over a window from cumulative sums ``cum`` (cells, 1 + classes; count first).

    One pass, a row of ``cum`` read once per voxel: the numpy form (gather, subtract, divide, transpose
    into ``out``) made a temporary per step and took about 2 ms a window on 32 k voxels.

    Parameters
    ----------
    cum : (cells + 1, 1 + classes) array
        Cumulative sums along the ray or row: count first, then each class's probability.
    lo, hi : (N,) int arrays
        Each voxel's window, as rows of ``cum``.
    out : (N, columns) float32 array
        Written at columns ``col:col + classes``.
    col : int
        First column written.
    """
    n_classes = cum.shape[1] - 1
    for i in range(lo.shape[0]):
        a = hi[i]
        b = lo[i]
        count = max(cum[a, 0] - cum[b, 0], 1e-9)
        for c in range(n_classes):
            out[i, col + c] = (cum[a, 1 + c] - cum[b, 1 + c]) / count


@numba.njit(cache=True)
def cell_means(grids, flat, out, col):
    """``out[i, col + c] = grids[1 + c, flat[i]] / max(grids[0, flat[i]], 1e-9)``: mean of each class
    over a voxel's window from window sums ``grids`` (1 + classes, cells; count first), read at the
    voxel's cell only (numpy divided the whole grid, then gathered and transposed).

    Parameters
    ----------
    grids : (1 + classes, cells) array
        Window sums per cell: count first, then each class's probability.
    flat : (N,) int array
        Each voxel's cell (flat index).
    out, col
        As in :func:`window_means`.
    """
    n_classes = grids.shape[0] - 1
    for i in range(flat.shape[0]):
        f = flat[i]
        count = max(grids[0, f], 1e-9)
        for c in range(n_classes):
            out[i, col + c] = grids[1 + c, f] / count


@numba.njit(cache=True)
def mean_field(idx, w, unary, proba, weight, iterations):
    """Mean-field iterations q <- softmax(unary + weight * sum_j w_ij q_j), from q = proba; one pass
    over voxel, neighbour and class in a loop (numba), as the numpy gather of every voxel's
    neighbours' rows (m x k x C) each iteration cost more than the classifier's second stage.

    Parameters
    ----------
    idx, w : (m, k) int and float arrays
        Each voxel's neighbours and their normalised weights.
    unary : (m, C) array
        Log of the classifier's probabilities.
    proba : (m, C) array
        The classifier's probabilities, the first ``q``.
    weight : float
        Weight of the neighbours' message against the unary term.
    iterations : int
        Mean-field iterations.

    Returns
    -------
    (m, C) array
    """
    m = idx.shape[0]
    q = proba.copy()
    new = np.empty_like(q)
    for _ in range(iterations):
        mean_field_rows(idx, w, unary, q, weight, new, 0, m)  # one copy of the update, all rows
        q, new = new, q
    return q


@numba.njit(cache=True, nogil=True)
def mean_field_rows(idx, w, unary, q, weight, new, lo, hi):
    """One mean-field iteration of :func:`mean_field` for rows ``lo:hi``: ``new[i]`` from ``q``
    (serial, GIL released: :func:`in_row_chunks` runs row chunks on threads; every row's sums run
    in :func:`mean_field`'s order, so the result is the same bit for bit).

    Parameters
    ----------
    idx, w, unary, weight
        As in :func:`mean_field`.
    q : (m, C) array
        The current probabilities.
    new : (m, C) array
        Written at rows ``lo:hi``.
    lo, hi : int
        The rows.
    """
    k = idx.shape[1]
    n_classes = unary.shape[1]
    logits = np.empty(n_classes)
    for i in range(lo, hi):
        for c in range(n_classes):
            logits[c] = 0.0
        for j in range(k):  # neighbour-major: each neighbour's row read once, contiguous
            wij = w[i, j]
            if wij == 0.0:
                continue
            row = idx[i, j]
            for c in range(n_classes):
                logits[c] += wij * q[row, c]
        top = -np.inf
        for c in range(n_classes):
            logits[c] = unary[i, c] + weight * logits[c]
            top = max(top, logits[c])
        total = 0.0
        for c in range(n_classes):
            logits[c] = np.exp(logits[c] - top)
            total += logits[c]
        for c in range(n_classes):
            new[i, c] = logits[c] / total


def mean_field_threads(idx, w, unary, proba, weight: float, iterations: int, threads: int = 1) -> np.ndarray:
    """:func:`mean_field` with each iteration's rows split over ``threads`` threads
    (:func:`in_row_chunks`); the same result bit for bit.

    Parameters
    ----------
    idx, w, unary, proba, weight, iterations
        As in :func:`mean_field`.
    threads : int, optional
        Threads.

    Returns
    -------
    (m, C) array
    """
    q = np.array(proba, dtype=np.float64)
    new = np.empty_like(q)
    for _ in range(int(iterations)):
        in_row_chunks(mean_field_rows, len(q), threads, idx, w, unary, q, float(weight), new)
        q, new = new, q
    return q


@numba.njit(cache=True, inline="always")
def _heap_push(keys, nodes, size, key, node):
    i = size
    keys[i] = key
    nodes[i] = node
    while i > 0:
        parent = (i - 1) >> 1
        if keys[parent] <= keys[i]:
            break
        keys[parent], keys[i] = keys[i], keys[parent]
        nodes[parent], nodes[i] = nodes[i], nodes[parent]
        i = parent
    return size + 1


@numba.njit(cache=True, inline="always")
def _heap_pop(keys, nodes, size):
    """Remove the smallest entry (returned as key, node); the new size is ``size - 1``."""
    key, node = keys[0], nodes[0]
    size -= 1
    keys[0], nodes[0] = keys[size], nodes[size]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        child = left
        if left + 1 < size and keys[left + 1] < keys[left]:
            child = left + 1
        if keys[i] <= keys[child]:
            break
        keys[child], keys[i] = keys[i], keys[child]
        nodes[child], nodes[i] = nodes[i], nodes[child]
        i = child
    return key, node


@numba.njit(cache=True)
def grid_reach(z, width, start, cell, tolerance, step, length_cost):
    """Dijkstra from the cells ``start`` over the 8-neighbour grid of heights ``z`` (flat, row
    length ``width``, NaN cells are not crossed). An edge costs max(0, |dz| - tolerance) +
    length_cost x its length in m (the tolerance is per edge: a diagonal's too, so a kerb crossed
    slantwise costs as much as one crossed square on).

    Parameters
    ----------
    z : (h * w,) float64 array
        Height per cell, row by row; NaN where the cell is not crossed.
    width : int
        Row length ``w``.
    start : (s,) int array
        Flat indices of the cells the paths start from (cost 0).
    cell : float
        Cell side, m.
    tolerance : float
        Height change per edge that costs nothing, m.
    step : float
        A change higher than this counts as a step crossed, m.
    length_cost : float
        Tie-break cost per metre of path.

    Returns
    -------
    climb, steps, length, rise : (h * w,) float64 arrays
        Per cell, along its cheapest path: the step cost (the tie-break left out; inf where
        unreached), the steps higher than ``step`` crossed, the length in m, the sum of |dz|.
    origin : (h * w,) int64 array
        The path's starting cell (-1: unreached).
    """
    n = len(z)
    cost = np.full(n, np.inf)
    climb = np.zeros(n)
    steps = np.zeros(n)
    length = np.zeros(n)
    rise = np.zeros(n)
    origin = np.full(n, -1, dtype=np.int64)
    done = np.zeros(n, dtype=np.bool_)
    keys = np.empty(8 * n + len(start) + 1)
    nodes = np.empty(8 * n + len(start) + 1, dtype=np.int64)
    size = 0
    for s in start:
        if not np.isnan(z[s]) and cost[s] > 0.0:
            cost[s] = 0.0
            origin[s] = s
            size = _heap_push(keys, nodes, size, 0.0, s)
    height = n // width
    di = (-1, -1, -1, 0, 0, 1, 1, 1)
    dj = (-1, 0, 1, -1, 1, -1, 0, 1)
    while size > 0:
        key, u = _heap_pop(keys, nodes, size)
        size -= 1
        if done[u]:
            continue
        done[u] = True
        ui, uj = u // width, u % width
        for k in range(8):
            vi, vj = ui + di[k], uj + dj[k]
            if vi < 0 or vj < 0 or vi >= height or vj >= width:
                continue
            v = vi * width + vj
            if done[v] or np.isnan(z[v]):
                continue
            cells = 1.4142135623730951 if (di[k] != 0 and dj[k] != 0) else 1.0
            dz = abs(z[v] - z[u])
            excess = max(0.0, dz - tolerance)
            c = key + excess + length_cost * cells * cell
            if c < cost[v]:
                cost[v] = c
                climb[v] = climb[u] + excess
                steps[v] = steps[u] + (1.0 if dz > step else 0.0)
                length[v] = length[u] + cells * cell
                rise[v] = rise[u] + dz
                origin[v] = origin[u]
                size = _heap_push(keys, nodes, size, c, v)
    climb[origin < 0] = np.inf
    return climb, steps, length, rise, origin
