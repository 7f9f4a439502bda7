"""What a compiled (numba) loop may be handed: arrays checked just before the call.

The compiled loops index their arrays without bounds checks. Numba trusts
the shape and data pointer of each array it receives, so an array of the
wrong shape, dtype or memory layout is read or written out of bounds (a
segfault, or silent heap corruption) instead of raising. The arrays come
from places a caller does not control: a learner's Q-table and sample model
can be replaced, resized or retyped by the learner itself (a subclass's
``q_values``, a training callback, user code between two calls).

So the rule for every compiled call:

1. make every call into untrusted code first (``q_values``, callbacks,
   property reads of a learner's attributes);
2. then fetch each array once into a local, check it with
   :func:`kernel_array` (or :func:`model_arrays` for a sample model), and hand
   exactly those locals to the loop, with no Python call in between that
   could run the learner's code;
3. index *values* read from those arrays (a model's successor states, a
   planning list's pair codes) are range-checked inside the loop where they
   are used: the checks cost what the loop's own work costs, never a scan of
   the whole array.

The checks here are O(1): shape, dtype, contiguity and writability, never
the contents.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

__all__ = ["kernel_array", "ModelArrays", "model_arrays"]


def kernel_array(value: Any, name: str, shape: tuple[int, ...], dtype: Any, *, writable: bool = False) -> np.ndarray:
    """``value`` itself if it is an ndarray a compiled loop can index as ``shape`` and ``dtype``.

    Args:
        value: the candidate array (never converted or copied: the loop must
            see exactly the object that was checked, and a conversion of a
            world-sized array would cost what the world costs).
        name: how the error names it (``"DynaQ.q"``).
        shape: the exact shape expected.
        dtype: the exact dtype expected (``np.int64``, ``np.float64``, ``np.bool_``).
        writable: the loop writes into it.

    Raises:
        ValueError: ``value`` is not a numpy array, or its shape, dtype,
            layout (C-contiguous, aligned) or writability is not what the
            loop needs; the message names ``name``, what it is and what was
            expected. (One exception type for all of them: to the caller it
            is one mistake, an array the loop cannot take.)
    """
    if _fits(value, shape, dtype, writable):  # the message is built only on failure
        return value
    expected = f"a {'writable ' if writable else ''}C-contiguous {np.dtype(dtype)} array of shape {shape}"
    if not isinstance(value, np.ndarray):
        raise ValueError(f"{name} must be {expected}, got {type(value).__name__}")
    flags = value.flags
    layout = "C-contiguous" if flags.c_contiguous else "not C-contiguous"
    if not flags.aligned:
        layout += ", unaligned"
    if writable and not flags.writeable:
        layout += ", read-only"
    raise ValueError(f"{name} must be {expected}, got {value.dtype} {value.shape} ({layout})")


class ModelArrays(NamedTuple):
    """A sample model's three arrays, as the compiled loops read them.

    ``next_state``: int64 (S, A), -1 for a pair never observed;
    ``reward``: float64 (S, A); ``terminal``: bool (S, A).
    """

    next_state: np.ndarray
    reward: np.ndarray
    terminal: np.ndarray


def model_arrays(
    model: Any, n_states: int, n_actions: int, *, owner: str = "the learner's sample model", writable: bool = False
) -> ModelArrays:
    """The checked arrays of ``model`` (a SampleModel-like object, or a :class:`ModelArrays` to check again).

    Each attribute is read once; the returned tuple holds exactly the
    objects that were checked, so a loop given them reads what was checked
    even if the model's attributes are replaced afterwards.

    Raises ValueError naming ``owner``'s array, what it is and the expected
    ``(n_states, n_actions)`` layout (int64 successors, float64 rewards, bool
    terminal flags, C-contiguous, writable when ``writable``).
    """
    shape = (int(n_states), int(n_actions))
    if isinstance(model, ModelArrays):
        values = tuple(model)
    else:
        values = (getattr(model, "next_state", None), getattr(model, "reward", None), getattr(model, "terminal", None))
    # unrolled: this runs at every planning decision
    if (
        _fits(values[0], shape, _INT64, writable)
        and _fits(values[1], shape, _FLOAT64, writable)
        and _fits(values[2], shape, _BOOL, writable)
    ):
        return ModelArrays(*values)
    for value, name, dtype in zip(values, _FIELDS, _DTYPES):  # the first problem, by name
        if not isinstance(value, np.ndarray) or value.shape != shape:
            got = f"shape {np.shape(value)}" if isinstance(value, np.ndarray) else repr(type(value).__name__)
            raise ValueError(f"{owner} must cover {shape} (states, actions) like the controller: model.{name} is {got}")
        if value.dtype != dtype:
            what = {"next_state": "state indices", "reward": "rewards", "terminal": "terminal flags"}[name]
            raise ValueError(f"{owner}'s model.{name} must hold {what} as {dtype}, got {value.dtype}")
        kernel_array(value, f"{owner}'s model.{name}", shape, dtype, writable=writable)
    raise AssertionError("unreachable: some array did not fit")


_FIELDS = ModelArrays._fields
_INT64, _FLOAT64, _BOOL = np.dtype(np.int64), np.dtype(np.float64), np.dtype(np.bool_)
_DTYPES = (_INT64, _FLOAT64, _BOOL)


def _fits(value: Any, shape: tuple[int, ...], dtype: np.dtype, writable: bool) -> bool:
    if not (isinstance(value, np.ndarray) and value.shape == shape and value.dtype == dtype):
        return False
    flags = value.flags
    return flags.c_contiguous and flags.aligned and (flags.writeable or not writable)
