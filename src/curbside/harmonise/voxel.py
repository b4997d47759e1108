"""The common voxel grid both sources are cut into (seed paper 002, section 3.6: 0.025 m).

A voxel is named by one int64 key packing its three integer indices (21 bits each, offset so
that negative indices pack too), counted from an anchor that is a multiple of the voxel size: two
clouds voxelised with the same :class:`VoxelGrid` share keys exactly where they share voxels,
whatever order or chunks their points arrive in. 21 bits per axis span 52 km at 0.025 m.

Grouping points by key is a numba hash table (O(n), first-seen order) instead of ``np.unique``
(a sort, O(n log n)): it is the inner step of the voxel down-sampling timed against Open3D in
``benchmarks/harmonise_bench.py``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from ..errors import DataError, ParameterError
from ..hashtable import find, find_or_insert, hash_groups, table_bits

_BITS = 21
_HALF = 1 << (_BITS - 1)
_MASK = (1 << _BITS) - 1


@dataclass(frozen=True)
class VoxelGrid:
    """A cubic voxel grid of side ``size`` (m) anchored at ``anchor`` (a multiple of ``size``)."""

    size: float
    anchor: tuple[float, float, float]

    def __post_init__(self):
        if not (np.isfinite(self.size) and self.size > 0):
            raise ParameterError(f"voxel size must be a positive number of metres; got {self.size!r}")

    @staticmethod
    def around(xyz: np.ndarray, size: float) -> "VoxelGrid":
        """The grid of side ``size`` anchored at the multiple of ``size`` nearest the points' centre."""
        xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        if len(xyz) == 0:
            raise DataError("cannot anchor a voxel grid on an empty cloud")
        # column by column: numpy's axis-0 min/max of an (n, 3) array took half of voxel_downsample's
        # time on 1 M points (52 of 105 ms), 16x the per-column reductions, which give the same values
        lo = np.array([xyz[:, a].min() for a in range(3)])
        hi = np.array([xyz[:, a].max() for a in range(3)])
        centre = 0.5 * (lo + hi)
        return VoxelGrid(float(size), tuple(float(v) for v in np.round(centre / size) * size))

    def indices(self, xyz: np.ndarray) -> np.ndarray:
        """(N, 3) int64 voxel indices relative to the anchor."""
        xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        return np.floor((xyz - np.asarray(self.anchor)) / self.size).astype(np.int64)

    def keys(self, xyz: np.ndarray) -> np.ndarray:
        """One int64 key per point; DataError when a point lies beyond the grid's 2^21-voxel span."""
        xyz = np.ascontiguousarray(np.asarray(xyz, dtype=np.float64).reshape(-1, 3))
        out = np.empty(len(xyz), dtype=np.int64)
        bad = _pack_keys(xyz, np.asarray(self.anchor, dtype=np.float64), float(self.size), out)
        if bad:
            span = self.size * _HALF
            raise DataError(f"{bad} points lie more than {span:,.0f} m from the voxel grid's anchor {self.anchor}; "
                            "the clouds are not in one projected CRS, or use a larger voxel size")
        return out

    def centres(self, keys: np.ndarray) -> np.ndarray:
        """(K, 3) centres of the voxels named by ``keys``."""
        k = np.asarray(keys, dtype=np.int64)
        idx = np.column_stack([((k >> (2 * _BITS)) & _MASK), ((k >> _BITS) & _MASK), (k & _MASK)]) - _HALF
        return np.asarray(self.anchor) + (idx + 0.5) * self.size


@numba.njit(cache=True, nogil=True)
def _pack_keys(xyz, anchor, size, out):
    bad = 0
    for i in range(xyz.shape[0]):
        code = np.int64(0)
        for a in range(3):
            v = np.int64(np.floor((xyz[i, a] - anchor[a]) / size)) + _HALF
            if v < 0 or v > _MASK:
                bad += 1
                v = 0
            code = (code << _BITS) | v
        out[i] = code
    return bad


def group_by_voxel(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(group id per point, key per group) with groups in first-seen order."""
    keys = np.ascontiguousarray(np.asarray(keys, dtype=np.int64))
    if keys.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return hash_groups(keys)


def voxel_downsample(xyz: np.ndarray, size: float, grid: VoxelGrid | None = None) -> np.ndarray:
    """The centroid of the points in each occupied voxel (what Open3D's ``voxel_down_sample`` returns).

    Parameters
    ----------
    xyz : (N, 3) float array
    size : voxel side, m
    grid : the grid to use (default: anchored near the points' centre)

    Returns
    -------
    (G, 3) float64 centroids, one per occupied voxel, in first-seen order.
    """
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    if len(xyz) == 0:
        return np.zeros((0, 3))
    grid = grid or VoxelGrid.around(xyz, size)
    group, uniq = group_by_voxel(grid.keys(xyz))
    counts = np.bincount(group, minlength=len(uniq)).astype(np.float64)
    out = np.empty((len(uniq), 3))
    for a in range(3):
        out[:, a] = np.bincount(group, weights=xyz[:, a], minlength=len(uniq)) / counts
    return out


def first_per_voxel(keys: np.ndarray) -> np.ndarray:
    """Boolean mask of the first point (in input order) of every voxel."""
    group, uniq = group_by_voxel(keys)
    first = np.zeros(len(keys), dtype=bool)
    seen = np.full(len(uniq), -1, dtype=np.int64)
    # the first index of each group: reversed assignment leaves the smallest index in place
    seen[group[::-1]] = np.arange(len(keys))[::-1]
    first[seen] = True
    return first


class KeyIndex:
    """Position of voxel keys in a fixed sorted key array, by a hash table (numba) instead of a binary
    search: the scan's every point is looked up among the national voxels, and a search costs
    log2(voxels) cache misses a point where the table costs about one."""

    def __init__(self, sorted_keys: np.ndarray):
        self.keys = np.ascontiguousarray(sorted_keys, dtype=np.int64)
        self._table = _key_table(self.keys)

    def lookup(self, keys: np.ndarray) -> np.ndarray:
        """(n,) int64: each key's index in the sorted keys, -1 where it is not among them."""
        return _find_keys(*self._table, np.ascontiguousarray(keys, dtype=np.int64))


@numba.njit(cache=True)
def _key_table(keys):
    bits = table_bits(keys.shape[0])
    table_code = np.empty(1 << bits, np.int64)
    table_id = np.full(1 << bits, -1, np.int64)
    for pos in range(keys.shape[0]):
        find_or_insert(table_code, table_id, keys[pos], pos, 64 - bits, (1 << bits) - 1)
    return table_code, table_id, bits


@numba.njit(cache=True, nogil=True)
def _find_keys(table_code, table_id, bits, query):
    shift, mask = 64 - bits, (1 << bits) - 1
    out = np.empty(query.shape[0], np.int64)
    last_key = np.int64(0)
    last_pos = np.int64(-2)  # no previous query yet
    for i in range(query.shape[0]):
        k = query[i]
        if last_pos != -2 and k == last_key:  # neighbouring points mostly share a voxel
            out[i] = last_pos
            continue
        pos = find(table_code, table_id, k, shift, mask)
        out[i] = pos
        last_key, last_pos = k, pos
    return out
