"""Dyna-Q's two training loops (:meth:`shieldgame.agents.dyna_q.DynaQ.train` runs them chunk by chunk).

* :func:`compiled_episodes`: whole episodes inside one numba function
  (``_dyna_q_kernels._train_episodes``) over an arena's tabular dynamics;
* :func:`stepped_episodes`: episodes in the arena itself, its own ``reset``
  and ``step``, through the same kernels and the same PRNG.

Both read the learner's arrays through its checked accessors right before
each compiled call, after the last call into code the learner does not control.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from shieldgame.agents._dyna_q_kernels import _draw_seed, _dyna_observe, _epsilon_greedy, _train_episodes

__all__ = ["compiled_episodes", "stepped_episodes", "report_chunk"]


def compiled_episodes(learner: Any, dyn: Any, max_steps: int) -> Callable[[np.ndarray, np.ndarray, np.ndarray], None]:
    """``learner``'s compiled loop over tabular dynamics, as ``run(returns, steps, counts)``."""
    arrays = (
        np.ascontiguousarray(dyn.next_state, dtype=np.int64),
        np.ascontiguousarray(dyn.hazard_schedule, dtype=np.bool_),
        np.ascontiguousarray(dyn.goal, dtype=np.bool_),
        np.ascontiguousarray(dyn.start_cells, dtype=np.int64),
    )
    if len(arrays[3]) == 0:
        raise ValueError("the arena has no start cells to train from")
    rewards = (float(dyn.step_reward), float(dyn.goal_reward), float(dyn.collision_reward))
    if not np.isfinite(rewards).all():
        raise ValueError(f"the arena's rewards (step, goal, collision) must be finite, got {rewards}")

    alpha, gamma, epsilon = float(learner.config.alpha), float(learner.config.gamma), float(learner.config.epsilon)
    planning_steps = int(learner.config.planning_steps)

    def run(returns: np.ndarray, steps: np.ndarray, counts: np.ndarray) -> None:
        # Fetched and checked for every chunk: the callback (or the bar)
        # runs between chunks and may have replaced them.
        q, model, pairs, n_pairs, rng = learner._sync_pairs()
        _train_episodes(
            q,
            model.next_state,
            model.reward,
            model.terminal,
            pairs,
            n_pairs,
            *arrays,
            *rewards,
            alpha,
            gamma,
            epsilon,
            planning_steps,
            max_steps,
            returns,
            steps,
            counts,
            rng,
        )
        learner._note_pairs_agree(model, pairs, n_pairs)

    return run


def stepped_episodes(
    learner: Any, arena: Any, max_steps: int, returns: np.ndarray, steps: np.ndarray, counts: np.ndarray
) -> None:
    """``learner``'s episodes in the arena itself: its reset and step, the same kernels and PRNG as the compiled loop."""
    c = learner.config
    alpha, gamma, epsilon, planning_steps = float(c.alpha), float(c.gamma), float(c.epsilon), int(c.planning_steps)
    enabled = _enabled_rows(arena, learner.n_states, learner.n_actions)
    learner._sync_pairs()
    for episode in range(returns.shape[0]):
        _, _, _, _, rng = learner._kernel_arrays()
        s = learner._arena_state(arena.reset(seed=int(_draw_seed(rng)))[0])
        total, t = 0.0, 0
        while t < max_steps:
            q, _, _, _, rng = learner._kernel_arrays()  # after the arena's code, right before the kernel
            a = int(_epsilon_greedy(q[s], enabled[s], epsilon, rng))
            obs, reward, terminated, truncated, _ = arena.step(a)
            s2, r = learner._arena_state(obs), float(reward)
            if not np.isfinite(r):
                raise ValueError(f"the arena returned a non-finite reward {reward!r} for ({s}, {a}) -> {s2}")
            terminated = bool(terminated)
            q, model, pairs, n_pairs, rng = learner._kernel_arrays()
            counts[1] += _dyna_observe(
                q,
                model.next_state,
                model.reward,
                model.terminal,
                pairs,
                n_pairs,
                s,
                a,
                r,
                s2,
                terminated,
                alpha,
                gamma,
                planning_steps,
                True,
                rng,
            )
            total += r
            t += 1
            s = s2
            if terminated or truncated:
                break
        counts[0] += t
        returns[episode] = total
        steps[episode] = t


def _enabled_rows(arena: Any, n_states: int, n_actions: int) -> np.ndarray:
    """bool (S, A): the actions an arena offers in each state (its F's enabled pairs), every action where it has no F.

    A state that offers none keeps every action (the arena's step decides what they do there).
    """
    base = getattr(arena, "unwrapped", arena)
    succ = np.asarray(base.successors()) if callable(getattr(base, "successors", None)) else None
    if succ is None or succ.ndim != 3 or succ.shape[:2] != (n_states, n_actions):
        return np.ones((n_states, n_actions), dtype=np.bool_)
    enabled = (succ >= 0).any(axis=2)
    enabled[~enabled.any(axis=1)] = True
    return np.ascontiguousarray(enabled)


def report_chunk(
    bar: Any,
    callback: Callable[[int, np.ndarray, np.ndarray], None] | None,
    returns: np.ndarray,
    steps: np.ndarray,
    done_now: int,
    done: int,
) -> None:
    """After a chunk of training: advance the bar by ``done_now`` episodes and call the callback with the curves so far."""
    if bar is not None:
        bar.update(done_now)
        bar.set_postfix(episode=done, ret=f"{returns[done - 1]:.0f}", steps=int(steps[done - 1]))
    if callback is not None:
        callback(done, returns[:done], steps[:done])
