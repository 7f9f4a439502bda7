"""The memory budget: inputs whose tables would not fit are refused up front, by name.

A world's size decides the size of the tables built for it (the hazard
schedule, the safe sets S_t, the controller's dom(C_t) and C_t for every time
step up to the time T from which the world stops changing), and a checkpoint's
metadata declares the sizes of its arrays. Where such a table is sized, the
caller asks :func:`check_fits` first, so an input like ``@gate_open: 10000000``
is refused in a moment instead of filling memory for minutes.

The budget defaults to 4 GiB. The environment variable
``SHIELDGAME_MEMORY_BUDGET`` raises (or lowers) it: a number of bytes, or a
number with a unit (``8GiB``, ``512MiB``, ``16G``; K/M/G/T count powers of
1024). The command-line scripts take ``--memory-budget`` with the same syntax,
which sets the variable for the run (and its worker processes).
"""

from __future__ import annotations

import math
import os
import re

__all__ = [
    "DEFAULT_BUDGET",
    "BUDGET_ENV",
    "MemoryBudgetError",
    "parse_size",
    "format_size",
    "memory_budget",
    "check_fits",
    "time_table_bytes",
    "check_time_tables",
]

DEFAULT_BUDGET = 4 * 2**30
BUDGET_ENV = "SHIELDGAME_MEMORY_BUDGET"
#: bytes per time layer besides the data: the Python objects that hold one layer
LAYER_OVERHEAD = 256
_SIZE = re.compile(r"^\s*([0-9]+(?:\.[0-9]*)?)\s*([KMGT]?)(i?B?)?\s*$", re.IGNORECASE)
_UNITS = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}


class MemoryBudgetError(ValueError):
    """An input whose tables would exceed the memory budget (see :func:`memory_budget`)."""


def parse_size(text: str) -> int:
    """``"8GiB"``, ``"512M"``, ``"1000000"`` as a number of bytes (> 0); ValueError naming the text otherwise."""
    match = _SIZE.match(str(text))
    if match is None or (match[3] and match[3].lower() == "i"):
        raise ValueError(f"expected a size such as 4GiB, 512MiB or a number of bytes, got {text!r}")
    value = float(match[1]) * _UNITS[match[2].upper()]
    if not math.isfinite(value) or value < 1:
        raise ValueError(f"expected a positive size, got {text!r}")
    return int(value)


def format_size(n_bytes: float) -> str:
    """A byte count for people: ``4.0 GiB``, ``7.3 TiB``."""
    value = float(n_bytes)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(value) < 1024 or unit == "PiB":
            return f"{value:.0f} {unit}" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1024
    raise AssertionError("unreachable")


def memory_budget() -> int:
    """The budget in bytes: ``SHIELDGAME_MEMORY_BUDGET`` if set, else 4 GiB."""
    text = os.environ.get(BUDGET_ENV, "").strip()
    if not text:
        return DEFAULT_BUDGET
    try:
        return parse_size(text)
    except ValueError as err:
        raise ValueError(f"{BUDGET_ENV}={text!r}: {err}") from None


def check_fits(what: str, n_bytes: float) -> None:
    """Raise :class:`MemoryBudgetError` naming ``what`` if ``n_bytes`` exceeds the budget."""
    budget = memory_budget()
    if n_bytes > budget:
        raise MemoryBudgetError(
            f"{what} would need about {format_size(n_bytes)}, over the memory budget of {format_size(budget)}; "
            f"set {BUDGET_ENV} (e.g. {BUDGET_ENV}=16GiB) or --memory-budget to raise it"
        )


def time_table_bytes(horizon: int, n_states: int, n_actions: int) -> int:
    """Bytes of the per-time tables of a world that stops changing at ``horizon`` (T).

    For each of the T + 1 time layers: the hazard schedule, S_t and dom(C_t)
    (one byte per state each), C_t (one byte per state and action), and the
    objects holding the layer.
    """
    return (int(horizon) + 1) * (int(n_states) * (int(n_actions) + 3) + LAYER_OVERHEAD)


def check_time_tables(what: str, horizon: int, n_states: int, n_actions: int) -> None:
    """:func:`check_fits` for the per-time tables of :func:`time_table_bytes`, naming ``what`` (the input)."""
    check_fits(
        f"{what} (T = {int(horizon):,} time steps x {int(n_states):,} states)",
        time_table_bytes(horizon, n_states, n_actions),
    )
