"""The compiled kernels of tabular Dyna-Q: the one implementation of the algorithm.

:class:`~shieldgame.agents.dyna_q.DynaQ` calls them from both of its paths
(the compiled training loop :func:`_train_episodes` and the step-by-step
protocol), with the same PRNG state, so an identical sequence of transitions
gives an identical Q-table bit for bit. Private to the learner: nothing here
checks its arrays' shapes (the learner does, before every call).
"""

from __future__ import annotations

import numba
import numpy as np

from shieldgame.arenas.dynamics import tabular_step

# splitmix64 (Steele, Lea & Flood 2014): a tiny PRNG whose whole state is one
# uint64, so it can live in a length-1 array owned by the learner and be shared
# by the compiled training loop and the step-by-step protocol path. Constants
# are typed uint64 explicitly: numba would otherwise mix int64 and uint64 into
# float64.
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_INV_2_53 = 1.0 / 9007199254740992.0


@numba.njit(cache=True, inline="always")
def _next_u64(rng: np.ndarray) -> np.uint64:
    rng[0] += _GOLDEN
    z = rng[0]
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return z ^ (z >> _S31)


@numba.njit(cache=True, inline="always")
def _uniform(rng: np.ndarray) -> float:
    """A float in [0, 1) with 53 random bits."""
    return float(_next_u64(rng) >> _S11) * _INV_2_53


@numba.njit(cache=True, inline="always")
def _rand_below(rng: np.ndarray, n: int) -> int:
    """An integer in [0, n) (n >= 1); the bias of the float method is < 2**-40 here."""
    i = int(_uniform(rng) * n)
    return i if i < n else n - 1


@numba.njit(cache=True)
def _greedy(q_row: np.ndarray, mask: np.ndarray) -> int:
    """argmax over the allowed actions, first maximum wins (up, down, left, right, stop)."""
    best = -1
    best_value = -np.inf
    for a in range(q_row.shape[0]):
        if mask[a] and (best < 0 or q_row[a] > best_value):
            best = a
            best_value = q_row[a]
    return best


@numba.njit(cache=True)
def _epsilon_greedy(q_row: np.ndarray, mask: np.ndarray, epsilon: float, rng: np.ndarray) -> int:
    """With probability epsilon a uniformly random allowed action, else the greedy one.

    Exactly one uniform draw decides explore/exploit, and exploring draws one
    more: the protocol path and the compiled loop therefore consume the PRNG
    identically.
    """
    if _uniform(rng) < epsilon:
        n_allowed = 0
        for a in range(mask.shape[0]):
            if mask[a]:
                n_allowed += 1
        k = _rand_below(rng, n_allowed)
        for a in range(mask.shape[0]):
            if mask[a]:
                if k == 0:
                    return a
                k -= 1
    return _greedy(q_row, mask)


@numba.njit(cache=True, inline="always")
def _q_update(q: np.ndarray, s: int, a: int, r: float, s2: int, terminal: bool, alpha: float, gamma: float) -> None:
    """Q(s,a) += alpha * (target - Q(s,a)); target = r (+ gamma max Q(s') unless terminal)."""
    target = r
    if not terminal:
        best = q[s2, 0]
        for b in range(1, q.shape[1]):
            if q[s2, b] > best:
                best = q[s2, b]
        target += gamma * best
    q[s, a] += alpha * (target - q[s, a])


@numba.njit(cache=True)
def _model_record(
    model_next: np.ndarray,
    model_reward: np.ndarray,
    model_terminal: np.ndarray,
    pairs: np.ndarray,
    n_pairs: np.ndarray,
    s: int,
    a: int,
    r: float,
    s2: int,
    terminal: bool,
) -> None:
    """M(s, a) <- (r, s'); a first-seen pair joins the list planning samples from."""
    if model_next[s, a] < 0:
        n = n_pairs[0]
        if n < 0 or n >= pairs.shape[0]:
            raise ValueError(
                "the planning list's length "
                + str(n)
                + " is outside 0.."
                + str(pairs.shape[0] - 1)
                + " with a new pair to add"
            )
        pairs[n] = s * model_next.shape[1] + a
        n_pairs[0] = n + 1
    model_next[s, a] = s2
    model_reward[s, a] = r
    model_terminal[s, a] = terminal


@numba.njit(cache=True)
def _plan(
    q: np.ndarray,
    model_next: np.ndarray,
    model_reward: np.ndarray,
    model_terminal: np.ndarray,
    pairs: np.ndarray,
    n_pairs: int,
    planning_steps: int,
    alpha: float,
    gamma: float,
    rng: np.ndarray,
) -> int:
    """``planning_steps`` backups on uniformly sampled observed pairs; returns the count done.

    The pair codes and the model's successors are range-checked where they
    are read (a corrupt planning list or model raises, never indexes out of
    bounds); the caller checks the arrays' shapes.
    """
    if n_pairs == 0:
        return 0
    if n_pairs < 0 or n_pairs > pairs.shape[0]:
        raise ValueError("the planning list's length " + str(n_pairs) + " is outside 0.." + str(pairs.shape[0]))
    n_states, n_actions = model_next.shape
    for _ in range(planning_steps):
        code = pairs[_rand_below(rng, n_pairs)]
        if code < 0 or code >= n_states * n_actions:
            raise ValueError("planning pair code " + str(code) + " is outside 0.." + str(n_states * n_actions - 1))
        s = code // n_actions
        a = code - s * n_actions
        s2 = model_next[s, a]
        if s2 < 0 or s2 >= n_states:
            raise ValueError(
                "the sample model's successor of the planning pair ("
                + str(s)
                + ", "
                + str(a)
                + ") is "
                + str(s2)
                + ", not a state in 0.."
                + str(n_states - 1)
            )
        _q_update(q, s, a, model_reward[s, a], s2, model_terminal[s, a], alpha, gamma)
    return planning_steps


#: credit rules as the kernels read them (the order of shieldgame.credit.CREDITS)
CREDIT_APPLIED, CREDIT_PROPOSED, CREDIT_BOTH = 0, 1, 2


@numba.njit(cache=True)
def _dyna_observe(
    q: np.ndarray,
    model_next: np.ndarray,
    model_reward: np.ndarray,
    model_terminal: np.ndarray,
    pairs: np.ndarray,
    n_pairs: np.ndarray,
    s: int,
    a: int,
    r: float,
    s2: int,
    terminated: bool,
    alpha: float,
    gamma: float,
    planning_steps: int,
    learn_q: bool,
    rng: np.ndarray,
) -> int:
    """Dyna-Q steps (d)-(f) for one real transition of action ``a``; returns the number of Q backups.

    ``learn_q = False`` is deployment (Algorithm 1, line 16): only the model learns.
    """
    return _credited_observe(
        q,
        model_next,
        model_reward,
        model_terminal,
        pairs,
        n_pairs,
        s,
        a,
        a,
        r,
        s2,
        terminated,
        CREDIT_APPLIED,
        0.0,
        alpha,
        gamma,
        planning_steps,
        learn_q,
        rng,
    )


@numba.njit(cache=True)
def _credited_observe(
    q: np.ndarray,
    model_next: np.ndarray,
    model_reward: np.ndarray,
    model_terminal: np.ndarray,
    pairs: np.ndarray,
    n_pairs: np.ndarray,
    s: int,
    applied: int,
    proposed: int,
    r: float,
    s2: int,
    terminated: bool,
    credit: int,
    penalty: float,
    alpha: float,
    gamma: float,
    planning_steps: int,
    learn_q: bool,
    rng: np.ndarray,
) -> int:
    """One real step under a credit rule (shieldgame.credit); returns the number of Q backups.

    The model records the applied transition whatever the rule (it is what
    happened, and what the predictive shield plans with), so planning
    replays applied transitions only. The real step's backups are the
    rule's: the applied pair (CREDIT_APPLIED), the proposed pair with the
    applied step's reward and successor (CREDIT_PROPOSED), or the applied
    pair and then, when they differ, the proposed pair with ``r - penalty``
    (CREDIT_BOTH). CREDIT_APPLIED makes exactly the backups of plain Dyna-Q.
    """
    _model_record(model_next, model_reward, model_terminal, pairs, n_pairs, s, applied, r, s2, terminated)
    if not learn_q:
        return 0
    done = 0
    if credit != CREDIT_PROPOSED or proposed == applied:
        _q_update(q, s, applied, r, s2, terminated, alpha, gamma)
        done += 1
    if proposed != applied and credit != CREDIT_APPLIED:
        reward = r - penalty if credit == CREDIT_BOTH else r
        _q_update(q, s, proposed, reward, s2, terminated, alpha, gamma)
        done += 1
    return done + _plan(
        q, model_next, model_reward, model_terminal, pairs, n_pairs[0], planning_steps, alpha, gamma, rng
    )


@numba.njit(cache=True)
def _train_episodes(
    q: np.ndarray,
    model_next: np.ndarray,
    model_reward: np.ndarray,
    model_terminal: np.ndarray,
    pairs: np.ndarray,
    n_pairs: np.ndarray,
    dyn_next: np.ndarray,
    hazard_schedule: np.ndarray,
    goal: np.ndarray,
    start_cells: np.ndarray,
    step_reward: float,
    goal_reward: float,
    collision_reward: float,
    alpha: float,
    gamma: float,
    epsilon: float,
    planning_steps: int,
    max_steps: int,
    returns: np.ndarray,
    steps: np.ndarray,
    counts: np.ndarray,
    rng: np.ndarray,
) -> None:
    """Train for ``len(returns)`` episodes; fills ``returns``/``steps``, adds to counts = [env steps, updates]."""
    all_enabled = np.ones(q.shape[1], dtype=np.bool_)
    for episode in range(returns.shape[0]):
        s = start_cells[_rand_below(rng, start_cells.shape[0])]
        total, t = 0.0, 0
        while t < max_steps:
            a = _epsilon_greedy(q[s], all_enabled, epsilon, rng)
            s2, r, collision, reached = tabular_step(
                dyn_next, hazard_schedule, goal, step_reward, goal_reward, collision_reward, s, a, t
            )
            terminated = collision or reached
            # The model's arrays one by one: handed on as one tuple, they cost the loop 5-15 %.
            counts[1] += _dyna_observe(
                q,
                model_next,
                model_reward,
                model_terminal,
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
            s, t = s2, t + 1
            if terminated:
                break
        counts[0] += t
        returns[episode], steps[episode] = total, t


@numba.njit(cache=True)
def _draw_seed(rng: np.ndarray) -> int:
    """A seed in [0, 2**31) from the learner's stream (for an arena's reset)."""
    return int(_next_u64(rng) >> np.uint64(33))
