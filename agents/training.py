"""What the learners' ``train`` methods share: the result, the arena and episode checks, the progress bar."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Any, Iterator

import numpy as np

from shieldgame.arenas.base import MAX_COUNT, arena_name_of, integer, sizes_of
from shieldgame.arenas.dynamics import tabular_dynamics_of

__all__ = ["TrainingResult", "fit_arena", "episode_count", "step_limit", "progress_bar"]


@dataclass(frozen=True)
class TrainingResult:
    """What a training run did: the learning curve and the work counts.

    ``returns[i]`` and ``steps[i]`` are episode i's undiscounted return and
    length; ``updates`` counts Q backups (real plus planning).
    """

    returns: np.ndarray
    steps: np.ndarray
    env_steps: int
    updates: int
    seconds: float

    @property
    def episodes(self) -> int:
        return int(len(self.returns))


def fit_arena(learner: Any, arena: Any) -> Any:
    """The arena's tabular dynamics (None without), after checking its sizes fit ``learner``.

    A learner without an ``arena_name`` is named after the arena (for its checkpoints).
    """
    dyn = tabular_dynamics_of(arena)
    sizes = (dyn.n_states, dyn.n_actions) if dyn is not None else sizes_of(arena)
    if sizes != (learner.n_states, learner.n_actions):
        raise ValueError(f"arena has {sizes} (states, actions), this learner {(learner.n_states, learner.n_actions)}")
    if learner.arena_name is None:
        learner.arena_name = arena_name_of(arena)
    return dyn


def episode_count(configured: int, episodes: int | None) -> int:
    """``episodes``, or the config's count when None, checked as 0..MAX_COUNT."""
    return integer(configured if episodes is None else episodes, "episodes", minimum=0, maximum=MAX_COUNT)


def step_limit(configured: int, dyn: Any, arena: Any) -> int:
    """Steps per episode: the config's limit, or the arena's ``max_steps`` where it has a smaller one."""
    arena_limit = dyn.max_steps if dyn is not None else getattr(getattr(arena, "unwrapped", arena), "max_steps", None)
    return min(configured, int(arena_limit)) if arena_limit else configured


@contextlib.contextmanager
def progress_bar(enabled: bool, total: int, desc: str) -> Iterator[Any]:
    """A tqdm bar of ``total`` episodes when ``enabled`` (else None), closed however the block ends."""
    if not enabled:
        yield None
        return
    from tqdm.auto import tqdm

    bar = tqdm(total=total, desc=desc, unit="ep")
    try:
        yield bar
    finally:
        bar.close()
