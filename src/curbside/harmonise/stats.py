"""Table 3 of seed paper 002: points, mean 2-D density and average point spacing per source.

The paper's density is "determined per 2D grid": points per m2 over the occupied cells of a plan
grid (so a wall or a tree, many points over one cell, raises it), and its spacing is
``1 / sqrt(density)`` (S1: 11916.4 points/m2 -> 0.009 m; AHN4: 92.1 -> 0.104 m). Cells are
counted streaming: memory grows with the area covered, not with the points.
"""
from __future__ import annotations

import numpy as np


_KERNEL_MIN = 100_000  # points from which the numba kernel pays for loading numba
_KERNEL = []


def _run_start_keys():
    """The numba kernel behind :meth:`DensityStats.add` (compiled at first use, so importing this
    module does not import numba): :meth:`DensityStats.cell_keys` of the points that start a run
    of equal keys, the same floor and the same packing."""
    if not _KERNEL:
        from numba import njit

        @njit(cache=True, nogil=True)
        def run_start_keys(xyz, cell):  # pragma: no cover - compiled by numba
            out = np.empty(xyz.shape[0], np.int64)
            m = 0
            last = np.int64(0)
            for i in range(xyz.shape[0]):
                ix = np.int64(np.floor(xyz[i, 0] / cell))
                iy = np.int64(np.floor(xyz[i, 1] / cell))
                key = (ix << 32) ^ (iy & 0xFFFFFFFF)
                if i == 0 or key != last:
                    out[m] = key
                    m += 1
                    last = key
            return out[:m]

        _KERNEL.append(run_start_keys)
    return _KERNEL[0]


class DensityStats:
    """Points and occupied plan cells of a cloud seen chunk by chunk."""

    def __init__(self, cell: float = 1.0):
        self.cell = float(cell)
        self.points = 0
        self.cells = np.zeros(0, np.int64)

    def cell_keys(self, xy: np.ndarray) -> np.ndarray:
        """One int64 key per point of ``xy``: its plan cell's column and row packed together."""
        ij = np.floor(np.asarray(xy)[:, :2] / self.cell).astype(np.int64)
        return (ij[:, 0] << 32) ^ (ij[:, 1] & 0xFFFFFFFF)

    def add(self, xyz: np.ndarray) -> None:
        """Count a chunk's points ``xyz`` and add its occupied plan cells."""
        if len(xyz) == 0:
            return
        self.points += len(xyz)
        # neighbours in a scan mostly share a cell: repeats are dropped first (in the kernel that
        # computes the keys, one pass), so the unique sorts few keys
        xyz = np.asarray(xyz)
        if len(xyz) >= _KERNEL_MIN and xyz.dtype == np.float64 and xyz.ndim == 2:
            starts = _run_start_keys()(xyz, self.cell)
        else:
            keys = self.cell_keys(xyz)
            run_start = np.empty(len(keys), bool)
            run_start[0] = True
            np.not_equal(keys[1:], keys[:-1], out=run_start[1:])
            starts = keys[run_start]
        self.cells = np.union1d(self.cells, np.unique(starts))

    @property
    def area(self) -> float:
        """Occupied plan area, m2."""
        return float(len(self.cells)) * self.cell * self.cell

    @property
    def density(self) -> float:
        """Mean points per m2 over the occupied cells (NaN when empty)."""
        return self.points / self.area if self.area else float("nan")

    @property
    def spacing(self) -> float:
        """Average point spacing, m: 1 / sqrt(density) (inf when empty)."""
        d = self.density
        return float(1.0 / np.sqrt(d)) if d and np.isfinite(d) and d > 0 else float("inf")

    def inside(self, xyz: np.ndarray) -> np.ndarray:
        """Mask of the points that fall in cells this cloud occupies (its footprint)."""
        keys = self.cell_keys(xyz)
        pos = np.minimum(np.searchsorted(self.cells, keys), max(len(self.cells) - 1, 0))
        return (self.cells[pos] == keys) if len(self.cells) else np.zeros(len(keys), bool)

    def row(self, name: str) -> dict:
        """One row of Table 3."""
        return {"source": name, "points": int(self.points), "area_m2": self.area,
                "mean_2d_density": self.density, "average_spacing": self.spacing}


def table3(clouds: dict, cell: float = 1.0, footprint: DensityStats | None = None) -> list[dict]:
    """Table 3 rows for named (N, 3) arrays; with ``footprint``, points outside it are left out
    (the national tile clipped to the scan's area, as the paper compares them)."""
    rows = []
    for name, xyz in clouds.items():
        xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        if footprint is not None:
            xyz = xyz[footprint.inside(xyz)]
        stats = DensityStats(cell)
        stats.add(xyz)
        rows.append(stats.row(name))
    return rows
