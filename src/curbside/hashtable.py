"""An open-addressing hash table of int64 codes in numba (Fibonacci hashing, linear probing): the
O(n) grouping that the COPC writer (spill cells, octree nodes) and the harmonisation (voxels) use
instead of ``np.unique``'s sort.

A table is two arrays of ``1 << bits`` slots, ``table_code`` and ``table_id`` (-1: empty), at most
half full (:func:`table_bits`); ``shift`` is ``64 - bits`` and ``mask`` is ``(1 << bits) - 1``.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def slot(code, shift):
    """The home slot of an int64 ``code`` in a table of ``1 << (64 - shift)`` slots (Fibonacci hashing)."""
    return np.int64((np.uint64(code) * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(shift))


@njit(cache=True, nogil=True)
def table_bits(n):
    """Bits of an open-addressing table at most half full with ``n`` keys (at least 16 slots)."""
    bits = 4
    while (1 << bits) < 2 * n:
        bits += 1
    return bits


@njit(cache=True, nogil=True)
def find_or_insert(table_code, table_id, code, new_id, shift, mask):
    """The id of ``code`` in the table; a code not in it yet is inserted with ``new_id`` (the caller
    sees the new id come back and counts it).

    Parameters
    ----------
    table_code, table_id : (1 << bits,) int arrays
        The table's codes and ids (-1: an empty slot).
    code : int
        The code looked up.
    new_id : int
        Its id where it is inserted.
    shift, mask : int
        ``64 - bits`` and ``(1 << bits) - 1``.

    Returns
    -------
    int
    """
    h = slot(code, shift)
    while True:
        g = table_id[h]
        if g == -1:
            table_code[h] = code
            table_id[h] = new_id
            return new_id
        if table_code[h] == code:
            return g
        h = (h + 1) & mask


@njit(cache=True, nogil=True)
def find(table_code, table_id, code, shift, mask):
    """The id of ``code`` in the table, -1 where it is not in it (:func:`find_or_insert`'s probing,
    without the insert).

    Parameters
    ----------
    table_code, table_id : (1 << bits,) int arrays
        The table's codes and ids (-1: an empty slot).
    code : int
        The code looked up.
    shift, mask : int
        ``64 - bits`` and ``(1 << bits) - 1``.

    Returns
    -------
    int
    """
    h = slot(code, shift)
    while table_id[h] != -1:
        if table_code[h] == code:
            return table_id[h]
        h = (h + 1) & mask
    return np.int64(-1)


@njit(cache=True, nogil=True)
def hash_groups(codes):
    """Group id of every int64 code (0..G-1, in first-seen order) and the code of each group."""
    n = codes.shape[0]
    bits = table_bits(n)
    mask = (1 << bits) - 1
    shift = 64 - bits
    table_code = np.empty(1 << bits, np.int64)
    table_id = np.full(1 << bits, -1, np.int64)
    group = np.empty(n, np.int64)
    uniq = np.empty(n, np.int64)
    k = 0
    for i in range(n):
        g = find_or_insert(table_code, table_id, codes[i], k, shift, mask)
        if g == k:
            uniq[k] = codes[i]
            k += 1
        group[i] = g
    return group, uniq[:k].copy()
