"""Compiled helpers shared by the controller's verified-safe check and the planning loops."""

from __future__ import annotations

import numba
import numpy as np

__all__: list[str] = []  # internal: imported by name from shieldgame.controller and the planning modules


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
