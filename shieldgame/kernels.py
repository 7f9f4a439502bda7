"""Compiled helpers shared by the controller's verified-safe check and the planning loops."""

from __future__ import annotations

import numba
import numpy as np

__all__: list[str] = []  # internal: imported by name from shieldgame.verified_safe and the planning modules


@numba.njit(cache=True)
def first_argmax(values: np.ndarray, row: int) -> int:
    """``np.argmax(values[row])``: the first maximum (ties: up, down, left, right, stop), a NaN counting as the largest."""
    best = values[row, 0]
    if np.isnan(best):
        return 0
    arg = 0
    for c in range(1, values.shape[1]):
        v = values[row, c]
        if np.isnan(v):
            return c
        if v > best:
            best = v
            arg = c
    return arg


@numba.njit(cache=True)
def hash_slot(keys: np.ndarray, key: int) -> int:
    """The slot of ``key`` in the open-addressing set ``keys`` (-1 marks a free slot): where it is or would go."""
    mask = keys.shape[0] - 1
    i = key & mask
    while keys[i] != -1 and keys[i] != key:
        i = (i + 1) & mask
    return i


@numba.njit(cache=True, inline="always")
def doubled(values: np.ndarray, count: int) -> np.ndarray:
    """A buffer twice ``count`` long holding the first ``count`` of ``values``."""
    grown = np.empty(2 * count, dtype=np.int64)
    grown[:count] = values[:count]
    return grown


@numba.njit(cache=True, inline="always")
def rehashed(order: np.ndarray, count: int, size: int) -> np.ndarray:
    """The hash set of the first ``count`` states of ``order`` in ``size`` slots (a power of two)."""
    keys = np.full(size, -1, dtype=np.int64)
    for r in range(count):
        keys[hash_slot(keys, order[r])] = order[r]
    return keys
