"""The Dyna-Q planning list kept in step with the sample model: the observed pairs in first-seen order.

Planning draws an index into this list (O(1) a sample). The learner's kernels
extend it as they record pairs; code that updates the model behind the
learner's back is caught up by :func:`append_missing_pairs`, and :class:`Same`
lets the learner remember which objects the list last agreed with.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def append_missing_pairs(model_next_state: np.ndarray, pairs: np.ndarray, n_pairs: np.ndarray, owner: str) -> None:
    """Append to the planning list (``pairs[:n_pairs[0]]``) the model's observed pairs it lacks, keeping its order.

    Pairs the model no longer has (it was replaced) are dropped; ``owner``
    names the learner in errors about a corrupt list.
    """
    known = model_next_state >= 0
    n_known = int(np.count_nonzero(known))
    n_listed = int(n_pairs[0])
    if n_known == n_listed:
        return
    if not 0 <= n_listed <= len(pairs):
        raise ValueError(f"{owner}._n_pairs is {n_listed}, outside 0..{len(pairs)}")
    listed_codes = pairs[:n_listed]
    if n_listed and (listed_codes.min() < 0 or listed_codes.max() >= len(pairs)):
        raise ValueError(f"{owner}._pairs holds codes outside 0..{len(pairs) - 1}")
    listed = np.zeros(len(pairs), dtype=bool)
    listed[listed_codes] = True
    listed &= known.ravel()  # a pair can only disappear if the model was replaced
    kept = [code for code in listed_codes if listed[code]]
    missing = np.flatnonzero(known.ravel() & ~listed)
    codes = np.concatenate([np.asarray(kept, dtype=np.int64), missing.astype(np.int64)])
    pairs[:] = 0
    pairs[: len(codes)] = codes
    n_pairs[0] = len(codes)


class Same:
    """An object compared by identity (a numpy array's ``==`` compares elements)."""

    __slots__ = ("value",)

    def __init__(self, value: Any) -> None:
        self.value = value

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Same) and other.value is self.value

    __hash__ = None  # type: ignore[assignment]
