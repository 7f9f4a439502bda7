"""The reference: Algorithm 1's planning phase (lines 7-13) by the book, as the shield game over the model.

* :func:`window_by_masks`: Reach-bar(s_t, N+1) and Reach-bar(s_t, N) from the
  safety model's world-sized ``reach_bar`` masks, the pairs from
  ``model.observed_pairs`` over the mask, each pair's corrected successor
  through ``controller.a_safe``;
* :func:`plan_by_game`: each of the K backups one cycle of the shield game
  over a :class:`~shieldgame.model_arena.ModelArena` (through ``raw_env``)
  whose frozen time is the decision's t, with a tabular shield player
  (a_safe) as the opponent;
* :func:`sweep_by_game`: the converged planner the same way, one full-step
  backup per pair and sweep.

Its cost grows with the world; fed the same sample indices it produces
bit-identical Q_W to the compiled planners (:mod:`shieldgame.planners`), and
the tests use it as their oracle.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldgame.kernel_args import model_arrays
from shieldgame.planners import Convergence
from shieldgame.protocol import LEARNER, SHIELD, Agent
from shieldgame.window import Window, WindowParts, _window_horizon

__all__ = ["window_by_masks", "pairs_by_mask", "plan_by_game", "sweep_by_game"]


def window_by_masks(controller: Any, model: Any, state: int, t: int, horizon: int) -> WindowParts:
    """The same :class:`~shieldgame.window.WindowParts` as :func:`~shieldgame.window.window_parts`, by the book.

    The reference implementation's window, from world-sized masks and
    ``a_safe`` calls: Reach-bar from the safety model's ``reach_bar`` masks,
    the pairs from ``model.observed_pairs`` over the mask, each pair's
    corrected successor through ``controller.a_safe``. Its cost grows with
    the world; the tests compare it with :func:`shieldgame.window.window_parts`.
    """
    state, t, horizon = int(state), int(t), _window_horizon(horizon)
    arrays = model_arrays(model, controller.n_states, controller.n_actions)
    sigma = controller.model
    reach_n_mask = sigma.reach_bar(state, horizon)
    reach_n = np.flatnonzero(reach_n_mask)
    reach_n1 = np.flatnonzero(sigma.reach_bar(state, horizon + 1))
    pair_states, pair_actions = pairs_by_mask(model, reach_n_mask)
    nexts = set()
    for s, a in zip(pair_states.tolist(), pair_actions.tolist()):
        if controller.in_domain(s, t):
            s2 = int(arrays.next_state[s, controller.a_safe(s, a, t)])
            if s2 >= 0:
                nexts.add(s2)
    extra = np.array(sorted(nexts - set(reach_n1.tolist())), dtype=np.int64)
    if len(extra) and int(extra[-1]) >= controller.n_states:  # corrupt input, named rather than read out of bounds
        raise ValueError(
            f"the learner's sample model claims successor state {int(extra[-1])}, outside 0..{controller.n_states - 1}"
        )
    local = np.union1d(reach_n1, extra).astype(np.int64)
    win = Window(state, t, horizon, reach_n, reach_n1, local, pair_states, pair_actions)
    return WindowParts(win, extra, np.searchsorted(local, reach_n1), np.searchsorted(local, extra))


def pairs_by_mask(model: Any, reach_n_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The reference's pair list: ``model.observed_pairs`` over a Reach-bar mask (state, then action order)."""
    return model.observed_pairs(reach_n_mask)


def plan_by_game(
    game: Any,
    opponent: Agent,
    q_w: dict[int, np.ndarray],
    pair_states: np.ndarray,
    pair_actions: np.ndarray,
    draws: np.ndarray,
    alpha: float | None,
    gamma: float,
) -> int:
    """The K backups, each one cycle of the shield game over the model arena.

    Args:
        game: a :class:`shieldgame.game.raw_env` over a ModelArena whose frozen
            time is the decision's t, with the shield's controller.
        opponent: the tabular shield player (a_safe); it answers the proposal.
        q_w: Q_W as {state: row}; it must hold every model next-state reached.
        pair_states, pair_actions, draws: the sampled pairs, as in :func:`shieldgame.planners.plan_compiled`.
        alpha: the step size; ``None`` is the full step Q_W(s', a') <- target
            (the converged planner's backup).

    Returns the number of backups made (samples outside dom(C_t) and those
    whose corrected pair M does not know are skipped, as in the compiled loop).
    """
    controller = game.controller
    t = game.arena.t
    updates = 0
    for p in draws:
        s, a = int(pair_states[p]), int(pair_actions[p])
        if not controller.in_domain(s, t):
            continue  # a_safe is undefined outside dom(C_t); the game would refuse this start
        game.reset(options={"start": s})
        game.step(a)  # the learner's move: the sampled proposal a'
        applied = opponent.act(game.observe(SHIELD))  # a_safe(s', a')
        game.step(applied)
        step = game.last_step
        if not step["modelled"]:
            continue  # M(s', a_safe(s', a')) is empty
        reward = game.rewards[LEARNER]
        s2 = step["next_state"]
        target = reward
        if not game.terminations[LEARNER]:
            row = q_w[s2]
            best = row[0]
            for c in range(1, len(row)):
                if row[c] > best:
                    best = row[c]
            target += gamma * best
        row = q_w[s]
        if alpha is None:
            row[a] = target
        else:
            row[a] += alpha * (target - row[a])
        updates += 1
    return updates


def sweep_by_game(
    game: Any,
    opponent: Agent,
    q_w: dict[int, np.ndarray],
    pair_states: np.ndarray,
    pair_actions: np.ndarray,
    gamma: float,
    tolerance: float,
    max_sweeps: int,
) -> Convergence:
    """The converged planner as the game: one full-step backup per pair and sweep, as the compiled sweeps.

    Sweeps until the largest change of a sweep is below ``tolerance`` or
    ``max_sweeps`` were made; ``game``, ``opponent`` and ``q_w`` as in :func:`plan_by_game`.
    """
    every_pair = np.arange(len(pair_states), dtype=np.int64)
    sweeps = backups = 0
    change = float("inf")
    while len(pair_states) and sweeps < max_sweeps:
        before = np.array([q_w[int(s)][int(a)] for s, a in zip(pair_states, pair_actions)])
        backups += plan_by_game(game, opponent, q_w, pair_states, pair_actions, every_pair, None, gamma)
        after = np.array([q_w[int(s)][int(a)] for s, a in zip(pair_states, pair_actions)])
        change = float(np.max(np.abs(after - before)))  # each pair is backed up once a sweep; NaN propagates
        sweeps += 1
        if change < tolerance:
            break
    if not len(pair_states):
        change = 0.0
    converged = change < tolerance
    bound = gamma * change / (1.0 - gamma)
    return Convergence(sweeps, backups, change, converged, bound)
