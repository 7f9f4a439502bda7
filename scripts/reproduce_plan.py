"""What the reproduction runs: its arenas and start cells, its methods, its settings, and every run's seed.

Every run's seed comes from ``numpy.random.SeedSequence`` over (arena, seed,
method, start) (:func:`derived_seed`), never from the order in which worker
processes finish, so the results do not depend on ``--jobs``.
:mod:`shieldgame.scripts.reproduce_runs` runs them.
"""

from __future__ import annotations

import functools
import os
import zlib
from dataclasses import dataclass

import numpy as np

from shieldgame import arenas

__all__ = [
    "ARENAS",
    "PAPER_STARTS",
    "METHODS",
    "HORIZONS",
    "SHIELDED",
    "DYNA_METHODS",
    "DEFAULT_K",
    "DEFAULT_EPSILON",
    "QUICK_SEEDS",
    "FULL_SEEDS",
    "QUICK_QNETWORK_SEEDS",
    "DEFAULT_MAX_STEPS",
    "SWEEP_KS",
    "SWEEP_EPSILONS",
    "SWEEP_SEEDS",
    "SWEEP_HORIZONS",
    "SWEEP_TOLERANCES",
    "DEFAULT_TOLERANCE",
    "ROOT_SEED",
    "DEFAULT_JOBS",
    "Settings",
    "SweepSettings",
    "derived_seed",
    "arena_key",
    "method_key",
    "start_cells",
]

ARENAS: tuple[str, ...] = ("paper-obstacle", "paper-gate")
#: The paper's start cells (1-based) per arena: cells 1-3, 8-10 and 3-5, 9-11.
PAPER_STARTS: dict[str, tuple[int, ...]] = {"paper-obstacle": (1, 2, 3, 8, 9, 10), "paper-gate": (3, 4, 5, 9, 10, 11)}
METHODS: tuple[str, ...] = (
    "dyna-q",
    "retrained-dyna-q",
    "fallback-shield",
    "predictive-n0",
    "predictive-n1",
    "predictive-n2",
    "optimal",
    "predictive-n1-qnetwork",
)
HORIZONS: dict[str, int] = {"predictive-n0": 0, "predictive-n1": 1, "predictive-n2": 2, "predictive-n1-qnetwork": 1}
SHIELDED: tuple[str, ...] = (
    "fallback-shield",
    "predictive-n0",
    "predictive-n1",
    "predictive-n2",
    "predictive-n1-qnetwork",
)
#: Methods played by a task over the tabular Dyna-Q learner (one task per arena and seed).
DYNA_METHODS: tuple[str, ...] = (
    "dyna-q",
    "retrained-dyna-q",
    "fallback-shield",
    "predictive-n0",
    "predictive-n1",
    "predictive-n2",
)

DEFAULT_K = 3000
DEFAULT_EPSILON = 0.1
QUICK_SEEDS = 20
FULL_SEEDS = 100
QUICK_QNETWORK_SEEDS = 3
DEFAULT_MAX_STEPS = 100
SWEEP_KS: tuple[int, ...] = (100, 300, 1000, 3000, 10000)
SWEEP_EPSILONS: tuple[float, ...] = (0.0, 0.1, 0.2)
SWEEP_SEEDS = 10
#: The converged planner's sweep grid: its stopping tolerance plays the part of the sampler's K.
SWEEP_TOLERANCES: tuple[float, ...] = (1e-1, 1e-2, 1e-4, 1e-6, 1e-8)
DEFAULT_TOLERANCE = 1e-8
SWEEP_HORIZONS: tuple[int, ...] = (0, 1, 2)
#: Root of every derived seed (changing it changes every run, nothing else does).
ROOT_SEED = 20240501
DEFAULT_JOBS = max(1, min(4, os.cpu_count() or 1))


@dataclass(frozen=True)
class Settings:
    """One experiment's configuration (everything the results depend on)."""

    seeds: tuple[int, ...]
    qnetwork_seeds: tuple[int, ...]
    k: int = DEFAULT_K
    epsilon: float = DEFAULT_EPSILON
    max_steps: int = DEFAULT_MAX_STEPS
    arenas: tuple[str, ...] = ARENAS
    qnetwork_episodes: int | None = None  # None: the learner's default (300)
    planner: str = "sampler"  # the predictive shield's planner: the paper's K draws, or "converged" sweeps
    tolerance: float = DEFAULT_TOLERANCE  # the converged planner's stopping rule
    window_margin: int = 0  # planning window beyond N (PredictiveConfig.window_margin); 0 is Algorithm 1


@dataclass(frozen=True)
class SweepSettings:
    """A sweep over the planning budget (K for the sampler, the tolerance for the converged planner), ε and N."""

    seeds: tuple[int, ...]
    ks: tuple[int, ...] = SWEEP_KS
    epsilons: tuple[float, ...] = SWEEP_EPSILONS
    horizons: tuple[int, ...] = SWEEP_HORIZONS
    max_steps: int = DEFAULT_MAX_STEPS
    arenas: tuple[str, ...] = ARENAS
    planner: str = "sampler"
    tolerances: tuple[float, ...] = SWEEP_TOLERANCES

    @property
    def budgets(self) -> tuple[float, ...]:
        """The swept budget axis: the K values, or the converged planner's tolerances."""
        return self.ks if self.planner == "sampler" else self.tolerances


def derived_seed(*keys: int) -> int:
    """A 32-bit seed from (ROOT_SEED, *keys): the same keys, the same seed, in any process."""
    return int(np.random.SeedSequence([ROOT_SEED, *[int(k) for k in keys]]).generate_state(1)[0])


def arena_key(name: str) -> int:
    """A stable integer for an arena name (crc32; Python's hash() is salted per process)."""
    return zlib.crc32(name.encode("utf-8"))


def method_key(method: str) -> int:
    return METHODS.index(method)


@functools.lru_cache(maxsize=None)
def _map_starts(name: str) -> tuple[int, ...]:
    return tuple(int(c) for c in arenas.make(name, phase="test").start_cells)


def start_cells(name: str) -> list[int]:
    """The start cells of arena ``name`` as 0-based cells: the paper's for its two arenas, else the map's ``S`` cells."""
    if name in PAPER_STARTS:
        return [arenas.paper_to_cell(c) for c in PAPER_STARTS[name]]
    return list(_map_starts(name))
