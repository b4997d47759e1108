"""The k nearest points in plan, on a grid of cells (SMRF's plane refinement asks it for every ground point).

The points are counted into square cells (about CELL_POINTS a cell over their bounding box) and sorted by
cell; a query scans the rings of cells around its own, nearest first, and stops once no point of the next
ring can come nearer than its k-th.  The answer is exact (the k nearest, nearest first); points at one
distance come in the order of their numbers.  scipy's cKDTree answered the same queries at about 2 us each
on a 512 m AHN tile (a third of the airborne default's time); this grid answers them several times faster.
cKDTree orders points at one distance by its own traversal, so where such a tie falls on the k-th place the
two can pick a different point (quantised coordinates make ties common: 47 of 38,010 ISPRS samp11 points);
the labels SMRF gives are compared on the ISPRS samples and the AHN tile in tests/ground/test_neighbours.py.
"""
from __future__ import annotations

import numba
import numpy as np

#: points per cell, on average over the points' bounding box: the 3 x 3 cells around a query then hold
#: about 3 x 12 points, about what the 13 nearest of a ground point need
CELL_POINTS = 4.0


@numba.njit(cache=True)
def _count_sort(cells, n_cells):
    """(start, order): order lists the points by cell (by number within a cell), cell c's points are
    order[start[c]:start[c + 1]]."""
    start = np.zeros(n_cells + 1, dtype=np.int64)
    for c in cells:
        start[c + 1] += 1
    for c in range(n_cells):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(len(cells), dtype=np.int64)
    for i in range(len(cells)):
        c = cells[i]
        order[fill[c]] = i
        fill[c] += 1
    return start, order


@numba.njit(cache=True)
def _insert(best_d, best_i, count, k, d2, m):
    """Put (d2, m) into the sorted best lists (distance, then number); returns the new count."""
    if count == k and (d2 > best_d[k - 1] or (d2 == best_d[k - 1] and m > best_i[k - 1])):
        return count
    pos = count if count < k else k - 1
    while pos > 0 and (best_d[pos - 1] > d2 or (best_d[pos - 1] == d2 and best_i[pos - 1] > m)):
        best_d[pos] = best_d[pos - 1]
        best_i[pos] = best_i[pos - 1]
        pos -= 1
    best_d[pos] = d2
    best_i[pos] = m
    return count + 1 if count < k else k


@numba.njit(cache=True)
def _scan_cell(sx, sy, start, order, c, qx, qy, best_d, best_i, count, k):
    # sx, sy: the points' coordinates sorted by cell (read in a row), order: their numbers
    for t in range(start[c], start[c + 1]):
        dx = sx[t] - qx
        dy = sy[t] - qy
        count = _insert(best_d, best_i, count, k, dx * dx + dy * dy, order[t])
    return count


@numba.njit(cache=True)
def _knn(x, y, start, order, x0, y0, cell, nx, ny, qx, qy, k, out):
    """out[j] = the k nearest points to (qx[j], qy[j]), nearest first (ties by number); each query lies
    inside the grid's bounds."""
    best_d = np.empty(k)
    best_i = np.empty(k, dtype=np.int64)
    for j in range(len(qx)):
        px, py = qx[j], qy[j]
        cx = min(max(int(np.floor((px - x0) / cell)), 0), nx - 1)
        cy = min(max(int(np.floor((py - y0) / cell)), 0), ny - 1)
        fx, fy = px - (x0 + cx * cell), py - (y0 + cy * cell)
        gap = max(min(min(fx, cell - fx), min(fy, cell - fy)), 0.0)
        count = _scan_cell(x, y, start, order, cy * nx + cx, px, py, best_d, best_i, 0, k)
        r = 0
        while True:
            # no point of ring r + 1 lies nearer than r cells + the gap to the query's own cell border
            bound = (r * cell + gap) * (1.0 - 1e-9)
            if count == k and best_d[k - 1] < bound * bound:
                break
            if r >= nx and r >= ny:
                break
            r += 1
            lo_x, hi_x, lo_y, hi_y = cx - r, cx + r, cy - r, cy + r
            for iy in (lo_y, hi_y):  # the ring's bottom and top rows, whole
                if 0 <= iy < ny:
                    for ix in range(max(lo_x, 0), min(hi_x, nx - 1) + 1):
                        count = _scan_cell(x, y, start, order, iy * nx + ix, px, py, best_d, best_i, count, k)
            for ix in (lo_x, hi_x):  # its left and right columns, between them
                if 0 <= ix < nx:
                    for iy in range(max(lo_y + 1, 0), min(hi_y - 1, ny - 1) + 1):
                        count = _scan_cell(x, y, start, order, iy * nx + ix, px, py, best_d, best_i, count, k)
        for t in range(k):
            out[j, t] = best_i[t]


@numba.njit(cache=True)
def _bounds(xyz, rows):
    x0 = x1 = xyz[rows[0], 0]
    y0 = y1 = xyz[rows[0], 1]
    for r in rows:
        x, y = xyz[r, 0], xyz[r, 1]
        x0, x1, y0, y1 = min(x0, x), max(x1, x), min(y0, y), max(y1, y)
    return x0, y0, x1, y1


@numba.njit(cache=True)
def _cells(xyz, rows, x0, y0, cell, nx, ny):
    """Each point's cell (row * nx + column, int32), as :func:`_knn` finds a query's."""
    out = np.empty(len(rows), dtype=np.int32)
    for t in range(len(rows)):
        cx = min(max(int(np.floor((xyz[rows[t], 0] - x0) / cell)), 0), nx - 1)
        cy = min(max(int(np.floor((xyz[rows[t], 1] - y0) / cell)), 0), ny - 1)
        out[t] = cy * nx + cx
    return out


@numba.njit(cache=True)
def _gather(xyz, rows, order, column):
    out = np.empty(len(order))
    for t in range(len(order)):
        out[t] = xyz[rows[order[t]], column]
    return out


class PlanNeighbours:
    """The points ``xyz[rows]`` on a grid, to ask for the k nearest in plan of any point.

    Parameters
    ----------
    xyz : (N, 2) or (N, 3) array
        Coordinates, m (only x and y are used).
    rows : (M,) int array, optional
        The points taken (default all); the answers number them 0 .. M - 1.  No copy of their coordinates is
        made but the grid's own (16 bytes a point, plus 8 for their order: a 512 m AHN tile's 4 M ground
        points).
    """

    def __init__(self, xyz: np.ndarray, rows: np.ndarray | None = None):
        xyz = np.ascontiguousarray(xyz, dtype=np.float64)
        rows = np.arange(len(xyz)) if rows is None else np.ascontiguousarray(rows, dtype=np.int64)
        x0, y0, x1, y1 = _bounds(xyz, rows) if len(rows) else (0.0, 0.0, 0.0, 0.0)
        self.x0, self.y0 = float(x0), float(y0)
        width, height = float(x1) - self.x0, float(y1) - self.y0
        cell = float(np.sqrt(max(width * height, 1e-12) * CELL_POINTS / max(len(rows), 1)))
        cell = max(cell, (max(width, height) + 1e-9) / 4096.0, 1e-6)  # at most 4096 cells a side
        self.cell = cell
        self.nx, self.ny = int(width / cell) + 1, int(height / cell) + 1
        cells = _cells(xyz, rows, self.x0, self.y0, cell, self.nx, self.ny)
        self.start, self.order = _count_sort(cells, self.nx * self.ny)
        del cells
        # the coordinates by cell: a cell's points are read in a row
        self.x, self.y = _gather(xyz, rows, self.order, 0), _gather(xyz, rows, self.order, 1)

    def query(self, qxy: np.ndarray, k: int) -> np.ndarray:
        """The ``k`` nearest points to each query, nearest first (at one distance, by number).

        Parameters
        ----------
        qxy : (Q, 2) array
            Query points, m.  One outside the points' bounds (the segment test's candidates may lie beyond
            the ground's) is searched from the nearest border cell; the rings' bound still holds there, since
            every cell of ring r + 1 lies at least r cells beyond that border cell.
        k : int
            Neighbours asked for (at most the number of points).

        Returns
        -------
        (Q, k) int64 array
            Indices into ``xy``.
        """
        qxy = np.asarray(qxy, dtype=np.float64)
        out = np.empty((len(qxy), k), dtype=np.int64)
        _knn(self.x, self.y, self.start, self.order, self.x0, self.y0, self.cell, self.nx, self.ny,
             np.ascontiguousarray(qxy[:, 0]), np.ascontiguousarray(qxy[:, 1]), int(k), out)
        return out
