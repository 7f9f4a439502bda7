"""A numpy ``Generator``'s draws made from inside a compiled loop: the very numbers numpy gives.

The predictive shield draws its planning samples and its ε-greedy choice
from its own ``numpy.random.Generator``. Drawing them in Python between two
compiled calls costs more than the backups they feed (``integers(n,
size=3000)`` alone is about as long as 3,000 compiled backups), and handing
the Generator object itself to numba costs several microseconds per call.
So a planning decision hands its compiled loop the bit generator's C entry
points instead (:func:`generator_handle`: the state's address and the
addresses of ``next_uint32`` and ``next_double`` that numpy's own methods
call), and the loop calls them directly:

* :func:`uniform` is ``Generator.random()``: one ``next_double``;
* :func:`bounded` is ``Generator.integers(n)`` (and each element of
  ``integers(n, size=k)``) for 1 <= n <= 2**32: numpy's Lemire rejection on
  ``next_uint32``, no draw at all when n == 1.

Both consume the generator's stream exactly as numpy does, so the
generator's state afterwards is the same too; ``tests/test_bitgen.py`` checks
both against numpy on many seeds and bounds. The caller keeps the Generator
alive (the addresses point into it) and holds its lock around the loop.
"""

from __future__ import annotations

import ctypes
from typing import Any, NamedTuple

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core.extending import intrinsic

__all__ = ["GeneratorHandle", "generator_handle", "uniform", "bounded", "MAX_BOUND"]

#: The largest n for which :func:`bounded` gives numpy's ``integers(n)`` (numpy's 32-bit path).
MAX_BOUND = 2**32

_MASK32 = np.uint64(0xFFFFFFFF)
_SHIFT32 = np.uint64(32)


class GeneratorHandle(NamedTuple):
    """Where a compiled loop finds a Generator's bit generator: its state and two of its C functions."""

    state: int
    next_uint32: int
    next_double: int


def generator_handle(rng: Any) -> GeneratorHandle | None:
    """The C entry points of ``rng``'s bit generator, or None when ``rng`` is not a numpy ``Generator``."""
    if type(rng) is not np.random.Generator:
        return None
    entry = rng.bit_generator.ctypes
    return GeneratorHandle(
        int(entry.state_address),
        int(ctypes.cast(entry.next_uint32, ctypes.c_void_p).value),
        int(ctypes.cast(entry.next_double, ctypes.c_void_p).value),
    )


@intrinsic
def _call_next_uint32(typingctx, function, state):
    """``function(state)`` for a ``uint32_t (*)(void *)`` given as an integer address."""
    if not (isinstance(function, types.Integer) and isinstance(state, types.Integer)):
        return None

    def codegen(context, builder, signature, args):
        void_p = ir.IntType(8).as_pointer()
        target = builder.inttoptr(args[0], ir.FunctionType(ir.IntType(32), [void_p]).as_pointer())
        return builder.call(target, [builder.inttoptr(args[1], void_p)])

    return types.uint32(function, state), codegen


@intrinsic
def _call_next_double(typingctx, function, state):
    """``function(state)`` for a ``double (*)(void *)`` given as an integer address."""
    if not (isinstance(function, types.Integer) and isinstance(state, types.Integer)):
        return None

    def codegen(context, builder, signature, args):
        void_p = ir.IntType(8).as_pointer()
        target = builder.inttoptr(args[0], ir.FunctionType(ir.DoubleType(), [void_p]).as_pointer())
        return builder.call(target, [builder.inttoptr(args[1], void_p)])

    return types.float64(function, state), codegen


@numba.njit(cache=True)
def uniform(state: int, next_double: int) -> float:
    """``Generator.random()``: a double in [0, 1)."""
    return _call_next_double(next_double, state)


@numba.njit(cache=True)
def bounded(state: int, next_uint32: int, n: int) -> int:
    """``Generator.integers(n)`` for 1 <= n <= 2**32 (ValueError otherwise): numpy's Lemire rejection."""
    if n < 1 or n > MAX_BOUND:
        raise ValueError("bounded draws need 1 <= n <= 2**32")
    if n == 1:  # numpy draws nothing for a range of one value
        return 0
    if n == MAX_BOUND:
        return np.int64(_call_next_uint32(next_uint32, state))
    n_u = np.uint64(n)
    m = np.uint64(_call_next_uint32(next_uint32, state)) * n_u
    leftover = m & _MASK32
    if leftover < n_u:
        threshold = (_MASK32 - (n_u - np.uint64(1))) % n_u
        while leftover < threshold:
            m = np.uint64(_call_next_uint32(next_uint32, state)) * n_u
            leftover = m & _MASK32
    return np.int64(m >> _SHIFT32)
