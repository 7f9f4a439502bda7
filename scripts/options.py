"""Argument types shared by the command-line scripts (argparse ``type=`` callables).

Each turns bad text into an ``argparse.ArgumentTypeError``, so argparse prints
``error: argument --x: ...`` and exits with status 2 instead of a traceback.
Counts are at most :data:`~shieldgame.arenas.base.MAX_COUNT` (the compiled loops count in 64-bit
integers, and no run of 2**31 episodes, steps or backups per decision ends);
counts that size arrays are also checked against the memory budget
(:mod:`shieldgame.arenas.budget`) by :func:`check_budgets` after parsing,
since ``--memory-budget`` may come later on the command line.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from shieldgame.arenas.base import MAX_COUNT, MAX_HORIZON  # the caps of the command line and the configs

__all__ = [
    "MAX_COUNT",
    "MAX_HORIZON",
    "positive_int",
    "non_negative_int",
    "horizon",
    "seed",
    "probability",
    "positive_float",
    "non_negative_float",
    "memory_size",
    "add_memory_budget",
    "check_budgets",
    "output_path",
    "comma_list",
    "planning_pairs",
]

T = TypeVar("T")


def _int(text: str, what: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None


def _bounded(value: int, what: str) -> int:
    if value > MAX_COUNT:
        raise argparse.ArgumentTypeError(f"expected {what} of at most {MAX_COUNT:,}, got {value:,}")
    return value


def positive_int(text: str) -> int:
    """An integer in 1..MAX_COUNT."""
    value = _int(text, "a positive integer")
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return _bounded(value, "a positive integer")


def non_negative_int(text: str) -> int:
    """An integer in 0..MAX_COUNT."""
    value = _int(text, "a non-negative integer")
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {value}")
    return _bounded(value, "a non-negative integer")


def horizon(text: str) -> int:
    """A look-ahead N of the predictive shield: an integer in 0..MAX_HORIZON (the configs' bound)."""
    value = _int(text, "a non-negative integer horizon")
    if not 0 <= value <= MAX_HORIZON:
        raise argparse.ArgumentTypeError(f"expected a horizon N in 0..{MAX_HORIZON:,}, got {value:,}")
    return value


def seed(text: str) -> int:
    """A seed: an integer >= 0 (what numpy's SeedSequence accepts)."""
    value = _int(text, "a non-negative integer seed")
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer seed, got {value}")
    return value


def _float(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return value


def probability(text: str) -> float:
    """A real number in [0, 1] (an exploration rate, ε)."""
    value = _float(text, "a number in [0, 1]")
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {value}")
    return value


def positive_float(text: str) -> float:
    """A finite real number > 0."""
    value = _float(text, "a positive number")
    if value <= 0.0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {value}")
    return value


def non_negative_float(text: str) -> float:
    """A finite real number >= 0 (a delay in seconds)."""
    value = _float(text, "a finite non-negative number")
    if value < 0.0:
        raise argparse.ArgumentTypeError(f"expected a finite non-negative number, got {value}")
    return value


def output_path(text: str) -> Path:
    """An output file or folder: a non-empty path without NUL bytes (``''`` is not the current folder).

    What is at the path is checked by the result set before any work
    (:func:`shieldgame.scripts.resultset.check_target`).
    """
    if not text or not text.strip():
        raise argparse.ArgumentTypeError(f"expected an output path, got {text!r}")
    if "\0" in text:
        raise argparse.ArgumentTypeError(f"expected an output path without NUL bytes, got {text!r}")
    return Path(text)


def comma_list(item: Callable[[str], T], what: str) -> Callable[[str], tuple[T, ...]]:
    """A ``type=`` for ``A,B,C``: each part through ``item``; an empty list or an empty part is refused."""

    def parse(text: str) -> tuple[T, ...]:
        parts = [p.strip() for p in text.split(",")]
        if not text.strip() or any(not p for p in parts):
            raise argparse.ArgumentTypeError(
                f"expected a comma-separated list of {what} (no empty entries), got {text!r}"
            )
        return tuple(item(p) for p in parts)

    return parse


def memory_size(text: str) -> int:
    """A size in bytes: ``8GiB``, ``512MiB``, ``16G`` or a plain number of bytes."""
    from shieldgame.arenas.budget import parse_size

    try:
        return parse_size(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def add_memory_budget(parser: argparse.ArgumentParser) -> None:
    """The ``--memory-budget`` option (see :func:`check_budgets`)."""
    from shieldgame.arenas.budget import BUDGET_ENV

    parser.add_argument(
        "--memory-budget",
        type=memory_size,
        default=None,
        metavar="SIZE",
        help=f"the most memory the run's tables may take (e.g. 8GiB; default ${BUDGET_ENV} or 4GiB); "
        "bigger inputs are refused up front",
    )


def planning_pairs(k: int | None) -> tuple[int | None, int, str]:
    """The ``check_budgets`` entry of a predictive shield's K: its sampled pairs, one int64 array per decision."""
    return k, 8, "the sampled pairs of one planning decision"


def check_budgets(
    parser: argparse.ArgumentParser, args: argparse.Namespace, sized: dict[str, tuple[int | None, int, str]]
) -> None:
    """Apply ``--memory-budget`` and refuse counts whose arrays exceed the budget (argparse error, exit 2).

    ``sized`` maps an option to ``(value, bytes per unit, what the array holds)``.
    """
    import os

    from shieldgame.arenas.budget import BUDGET_ENV, MemoryBudgetError, check_fits

    budget = getattr(args, "memory_budget", None)
    if budget is not None:
        os.environ[BUDGET_ENV] = str(budget)  # read by every table check of this run and its worker processes
    for option, (value, each, what) in sized.items():
        if value is None:
            continue
        try:
            check_fits(f"{option} {value:,} ({what})", value * each)
        except (MemoryBudgetError, ValueError) as err:
            parser.error(str(err))
