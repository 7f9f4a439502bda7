"""Shield Gymnasium's toy_text worlds through their own transition tables.

Gymnasium's toy_text environments (``CliffWalking-v1``, ``FrozenLake-v1``,
...) publish their dynamics as a table ``P[s][a] = [(prob, next, reward,
terminated), ...]``. :class:`ToyTextArena` reads that table once and turns it
into the :class:`~shieldgame.arenas.SafetyRelevant` description the safety core
needs, while every applied action still goes to the real gymnasium env, so
its own sampler decides what happens:

* ``successors()``: F(s, a) is the set of next states with nonzero
  probability. Slippery worlds therefore give a set-valued F (branching 3),
  and the exact controller must keep *every* possible successor safe.
* ``transition_probabilities()``: the same successor table and, aligned with
  it, the probability of each successor (outcomes of ``P`` that share a next
  state are added up), for the probabilistic controller
  (:class:`shieldgame.ProbabilisticController`).
* A hazard is either a **state** (FrozenLake's holes: being there is the
  accident, ``hazards(t)``) or a **transition** (CliffWalking's fall: the
  outcome has reward -100 and teleports to the start, a perfectly safe state,
  so only the action can be unsafe: ``hazard_transitions()``). A pair (s, a)
  is a hazard transition when *any* of its nonzero-probability outcomes is a
  hazard outcome. The adapter knows both built-in conventions and takes the
  rule as an argument for other worlds.

| property          | value                                                        |
|-------------------|--------------------------------------------------------------|
| Action space      | the env's own ``Discrete(nA)`` with the env's own indices    |
|                   | (CliffWalking 0 up, 1 right, 2 down, 3 left; FrozenLake      |
|                   | 0 left, 1 down, 2 right, 3 up); there is no stop action      |
| Observation space | the env's own ``Discrete(nS)`` state index                   |
| Reward, end       | the env's own (plus truncation after ``max_steps``, if given)|
| ``info``          | ``t``, ``collision`` (this step was a hazard outcome or      |
|                   | entered a hazard state), ``hazards``, ``goal``, ``prob``     |

Actions keep the env's indices on purpose: an agent written for the
gymnasium env works unchanged, and ties in a learner's argmax break in the
env's index order. These worlds have no "stop", so the paper's default
fallback (stop, action 4) does not exist here: the arena names its own
``fallback_action`` (0), which ``SafetyController.for_arena(arena)`` uses
where it is safe, otherwise the first safe action in index order.

Where no strategy keeps every successor safe from the start,
``SafetyController.check_start`` raises :class:`shieldgame.PreconditionError`
for the start state: the shield refuses instead of promising what it cannot.
(The stock slippery FrozenLake maps are *not* such worlds: pushing into the
left wall never slips into a hole, so a safe, if goal-less, strategy exists;
a start with a hole on every side, ``desc=["HHH", "HSH", "HGH"]``, is one.)

Example::

    arena = ToyTextArena("CliffWalking-v1")
    controller = SafetyController.for_arena(arena)   # fallback: arena.fallback_action
"""

from __future__ import annotations

import operator
from typing import Any, Callable

import gymnasium
import numpy as np
from gymnasium import spaces

from shieldgame.arenas.base import MAX_COUNT, integer, time_step

__all__ = ["ToyTextArena", "HazardOutcome", "KNOWN_WORLDS", "make", "CLIFF_REWARD"]

#: CliffWalking's reward for a fall (the env's own constant, not exported by gymnasium).
CLIFF_REWARD = -100

#: ``rule(state, action, prob, next_state, reward, terminated) -> bool``: is this outcome a hazard?
HazardOutcome = Callable[[int, int, float, int, float, bool], bool]

# How far the probabilities of one P[s][a] may add up away from 1 (float rounding of p = 1/3 and the like).
_SUM_TOLERANCE = 1e-9

#: The gymnasium ids this adapter has conventions for (and is tested on).
KNOWN_WORLDS: tuple[str, ...] = ("CliffWalking-v1", "FrozenLake-v1", "FrozenLake8x8-v1")

#: The action names of the known toy_text envs, in their own index order (by the env's class).
_ACTION_NAMES: dict[str, tuple[str, ...]] = {
    "CliffWalkingEnv": ("up", "right", "down", "left"),
    "FrozenLakeEnv": ("left", "down", "right", "up"),
}


def _cliff_fall(state: int, action: int, prob: float, next_state: int, reward: float, terminated: bool) -> bool:
    """CliffWalking's fall: the only outcome with reward -100 (it resets to the start, unterminated)."""
    return reward == CLIFF_REWARD


class ToyTextArena(gymnasium.Env):
    """A toy_text environment as a shieldable arena (see the module docstring).

    Args:
        env: a gymnasium id (made with ``gymnasium.make(env, **make_kwargs)``)
            or an env instance whose ``unwrapped`` has ``P``, ``observation_space``
            and ``action_space`` of type ``Discrete``.
        hazard_states: bool (nS,) mask of the states that are accidents to be
            in. Default: FrozenLake's holes (``H`` in ``desc``), else none.
        hazard_outcome: a :data:`HazardOutcome` rule marking outcomes of
            ``P`` that are accidents in themselves. Default: CliffWalking's
            fall (reward -100), else none.
        max_steps: optional truncation limit on top of the env's own.
        render_mode: passed to ``gymnasium.make`` when ``env`` is an id.
        **make_kwargs: passed to ``gymnasium.make`` (``is_slippery``, ``map_name``, ...).

    :attr:`action_names` name the env's actions; :attr:`fallback_action` (0)
    is the controller's default fallback, because these worlds have no stop action.
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(
        self,
        env: str | gymnasium.Env,
        *,
        hazard_states: np.ndarray | None = None,
        hazard_outcome: HazardOutcome | None = None,
        max_steps: int | None = None,
        render_mode: str | None = None,
        **make_kwargs: Any,
    ) -> None:
        env = _toy_text_env(env, render_mode, make_kwargs)
        base = env.unwrapped
        table = base.P
        if max_steps is not None:
            max_steps = integer(max_steps, "max_steps", minimum=1, maximum=MAX_COUNT)
        self.env = env
        self.name = env.spec.id if env.spec is not None else type(base).__name__
        self.render_mode = env.render_mode
        self.max_steps = max_steps
        self.n_states = int(base.observation_space.n)
        self.n_actions = int(base.action_space.n)
        self.observation_space = spaces.Discrete(self.n_states)
        self.action_space = spaces.Discrete(self.n_actions)
        self.hazards_constant_from = 0  # toy_text worlds are static
        #: What each action index means (the env's own order; indices as text for other envs).
        self.action_names: tuple[str, ...] = _ACTION_NAMES.get(
            type(base).__name__, tuple(str(a) for a in range(self.n_actions))
        )
        #: The controller's default fallback: these worlds have no stop, so action 0 where it is safe.
        self.fallback_action = 0
        # ``rows`` and ``cols`` exist only where the env is a grid in row-major order (FrozenLake's
        # ``desc``, CliffWalking's ``shape``): frames draw arrows per cell, encoders use (row, col).
        rows, cols = self._grid_shape(base)
        if rows is not None:
            self.rows, self.cols = rows, cols
        self._renderers: dict[str, Any] = {}

        self._hazard_states = self._default_hazard_states(base) if hazard_states is None else self._mask(hazard_states)
        rule = hazard_outcome if hazard_outcome is not None else self._default_hazard_outcome(base)
        self.hazard_rule = rule
        self._read_table(table, rule)
        self._t = 0
        self._state: int | None = None
        self._done = False

    # -- reading P ----------------------------------------------------------
    @staticmethod
    def _default_hazard_states(base: Any) -> np.ndarray:
        desc = getattr(base, "desc", None)
        if type(base).__name__ == "FrozenLakeEnv" and desc is not None:
            # Holes end the episode with reward 0; falling in is the accident.
            return np.asarray(desc).ravel() == b"H"
        return np.zeros(int(base.observation_space.n), dtype=bool)

    @staticmethod
    def _default_hazard_outcome(base: Any) -> HazardOutcome | None:
        return _cliff_fall if type(base).__name__ == "CliffWalkingEnv" else None

    def _mask(self, mask: Any) -> np.ndarray:
        mask = np.asarray(mask)
        if mask.shape != (self.n_states,) or mask.dtype != bool:
            raise ValueError(
                f"hazard_states must be a bool mask of shape ({self.n_states},), got {mask.dtype} {mask.shape}"
            )
        return mask.copy()

    def _read_table(self, table: dict, rule: HazardOutcome | None) -> None:
        """Build F, the hazard transitions, the goal mask and the outcome index from P."""
        S, A = self.n_states, self.n_actions
        succ_sets: list[list[dict[int, float]]] = []
        bad = np.zeros((S, A), dtype=bool)
        goal = np.zeros(S, dtype=bool)
        # (s, a) -> list of (next, reward, terminated, is_hazard): how step() tells a fall from a plain move.
        self._outcomes: dict[tuple[int, int], list[tuple[int, float, bool, bool]]] = {}
        for s in range(S):
            row = table.get(s)
            if row is None or len(row) != A:
                raise ValueError(f"P[{s}] must have an entry for each of the {A} actions, got {row!r:.80}")
            succ_sets.append([])
            for a in range(A):
                nexts, outs = self._read_pair(s, a, row[a], rule)
                for nxt, _, terminated, hazard in outs:
                    bad[s, a] |= hazard and not self._hazard_states[nxt]  # a state hazard is already in S_t
                    if terminated and not hazard:
                        goal[nxt] = True
                succ_sets[s].append(nexts)
                self._outcomes[(s, a)] = outs
        self._succ, self._probs = _padded(succ_sets)
        self._bad = bad if bad.any() else None
        self.goal_mask = goal & ~self._hazard_states
        self.goal_mask.setflags(write=False)

    def _read_pair(
        self, s: int, a: int, entries: Any, rule: HazardOutcome | None
    ) -> tuple[dict[int, float], list[tuple[int, float, bool, bool]]]:
        """P[s][a]'s support (next state -> its total probability, sorted) and its outcomes, checked."""
        nexts: dict[int, float] = {}
        outs = []
        for prob, nxt, reward, terminated in entries:
            if prob <= 0:  # F is the support of the distribution
                continue
            nxt = int(nxt)
            if not 0 <= nxt < self.n_states:
                raise ValueError(f"P[{s}][{a}] leads to {nxt}, outside the states 0..{self.n_states - 1}")
            hazard = bool(rule(s, a, float(prob), nxt, float(reward), bool(terminated))) if rule else False
            hazard |= bool(self._hazard_states[nxt])
            nexts[nxt] = nexts.get(nxt, 0.0) + float(prob)
            outs.append((nxt, float(reward), bool(terminated), hazard))
        if not nexts:
            raise ValueError(f"P[{s}][{a}] has no outcome with nonzero probability")
        total = sum(nexts.values())
        if abs(total - 1.0) > _SUM_TOLERANCE:
            raise ValueError(f"the probabilities of P[{s}][{a}] add up to {total!r}, expected 1")
        return dict(sorted(nexts.items())), outs

    # -- SafetyRelevant -----------------------------------------------------
    def successors(self) -> np.ndarray:
        """int64 (S, A, B): the nonzero-probability successors of P, padded with -1."""
        return self._succ.copy()

    def transition_probabilities(self) -> tuple[np.ndarray, np.ndarray]:
        """``(successors, probabilities)``: :meth:`successors` and float64 (S, A, B) P(s' | s, a) beside it.

        Entry ``[s, a, k]`` of the second array is the probability of the
        successor ``successors[s, a, k]`` (0 in the -1 padding); each row adds
        up to 1 (checked when ``P`` is read, to within 1e-9).
        """
        return self._succ.copy(), self._probs.copy()

    def hazards(self, t: int) -> np.ndarray:
        """bool (S,): the hazard states (the same at every t)."""
        time_step(t)
        return self._hazard_states.copy()

    def state_labels(self, t: int = 0) -> dict[str, np.ndarray]:
        """{label: bool (S,)}: ``goal`` (the goal outcomes' states) and, in FrozenLake, ``hole`` and ``start``."""
        out = {"goal": self.goal_mask.copy()}
        desc = getattr(self.env.unwrapped, "desc", None)
        if type(self.env.unwrapped).__name__ == "FrozenLakeEnv" and desc is not None:
            flat = np.asarray(desc).ravel()
            out["hole"], out["start"] = flat == b"H", flat == b"S"
        return out

    def hazard_transitions(self) -> np.ndarray | None:
        """bool (S, A): pairs with a hazard outcome that lands outside the hazard states (the cliff fall)."""
        return None if self._bad is None else self._bad.copy()

    @property
    def start_cells(self) -> np.ndarray | None:
        """int64: the states ``reset`` may draw (the env's ``initial_state_distrib`` support), or None if it has none."""
        distribution = getattr(self.env.unwrapped, "initial_state_distrib", None)
        if distribution is None:
            return None
        cells = np.flatnonzero(np.asarray(distribution) > 0).astype(np.int64)
        return cells if len(cells) else None

    # -- gymnasium API ------------------------------------------------------
    @property
    def state(self) -> int | None:
        return self._state

    @property
    def t(self) -> int:
        return self._t

    def _info(self, collision: bool, goal: bool, prob: float = 1.0) -> dict[str, Any]:
        return {"t": self._t, "collision": collision, "hazards": self._hazard_states.copy(), "goal": goal, "prob": prob}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[int, dict[str, Any]]:
        """Reset the real env; ``options={"start": s}`` then puts it in state ``s``.

        Setting ``unwrapped.s`` is how toy_text envs are placed: their step
        reads only ``self.s``, so the real dynamics continue from there.
        """
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"start"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; expected only 'start'")
        obs, info = self.env.reset(seed=seed)
        state = int(obs)
        if options.get("start") is not None:
            start = operator.index(options["start"])
            if not 0 <= start < self.n_states:
                raise ValueError(f"start state must be in 0..{self.n_states - 1}, got {start}")
            self.env.unwrapped.s = start
            state = start
        self._state, self._t, self._done = state, 0, False
        return state, self._info(False, False, float(info.get("prob", 1.0)))

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        """Send ``action`` to the real env and report whether its outcome was a hazard."""
        if self._state is None:
            raise RuntimeError("step() called before reset()")
        if self._done:
            raise RuntimeError("step() called after the episode ended; call reset()")
        if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
            raise ValueError(f"action must be an integer in 0..{self.n_actions - 1}, got {action!r}")
        if not 0 <= action < self.n_actions:
            raise ValueError(f"action must be an integer in 0..{self.n_actions - 1}, got {action!r}")
        s = self._state
        obs, reward, terminated, truncated, info = self.env.step(int(action))
        nxt = int(obs)
        collision = self._fell(s, int(action), nxt, float(reward), bool(terminated))
        self._state, self._t = nxt, self._t + 1
        if self.max_steps is not None and self._t >= self.max_steps and not terminated:
            truncated = True
        self._done = bool(terminated or truncated)
        goal = bool(terminated) and bool(self.goal_mask[nxt]) and not collision
        return (
            nxt,
            float(reward),
            bool(terminated),
            bool(truncated),
            self._info(collision, goal, float(info.get("prob", 1.0))),
        )

    def _fell(self, s: int, a: int, nxt: int, reward: float, terminated: bool) -> bool:
        """Whether the step (s, a) -> ``nxt`` was a hazard outcome of P, or landed in a hazard state."""
        # Which published outcome happened? A fall and a plain move may share the next
        # state (CliffWalking's start), so the reward and the end flag disambiguate.
        matches = [o for o in self._outcomes[(s, a)] if o[0] == nxt and o[1] == reward and o[2] == terminated]
        return any(o[3] for o in matches) or bool(self._hazard_states[nxt])

    def render(self) -> Any:
        """The real env's own frame (``ansi`` text or an ``rgb_array``)."""
        return self.env.render()

    @staticmethod
    def _grid_shape(base: Any) -> tuple[int | None, int | None]:
        n = int(base.observation_space.n)
        desc = getattr(base, "desc", None)
        shape = np.asarray(desc).shape if desc is not None else getattr(base, "shape", None)
        if shape is not None and len(shape) == 2 and int(shape[0]) * int(shape[1]) == n:
            return int(shape[0]), int(shape[1])
        return None, None

    def _frame(self, mode: str, state: int | None) -> Any:
        """The env's own renderer in ``mode``, drawing ``state`` (default: where the agent is).

        A toy_text env draws its agent from ``s`` (and ``lastaction``), whatever
        render mode it was made with; a shallow copy of it with the mode and
        the position set draws the frame, so the real env is never touched.
        """
        import copy

        live = self.env.unwrapped
        twin = self._renderers.get(mode)
        if twin is None:
            twin = copy.copy(live)
            twin.render_mode = mode
            for attr in ("window_surface", "clock"):  # its own pygame surface, not the real env's window
                if hasattr(twin, attr):
                    setattr(twin, attr, None)
            self._renderers[mode] = twin
        here = self._state if state is None else int(state)
        if here is None:
            raise RuntimeError("render before reset(): the agent is nowhere yet")
        twin.s = here
        twin.lastaction = getattr(live, "lastaction", None) if here == self._state else None
        return twin.render()

    def render_ansi(self, state: int | None = None, t: int | None = None, **_: Any) -> str:
        """The env's own text frame of ``state`` (FrozenLake's map with the agent highlighted, CliffWalking's ``x``)."""
        text = self._frame("ansi", state)
        return text if text.endswith("\n") else text + "\n"

    def render_rgb(self, state: int | None = None, t: int | None = None, **_: Any) -> np.ndarray:
        """The env's own picture of ``state`` (pygame, as ``render_mode="rgb_array"`` draws it), uint8 (H, W, 3)."""
        return np.ascontiguousarray(self._frame("rgb_array", state), dtype=np.uint8)

    def close(self) -> None:
        self.env.close()

    def __repr__(self) -> str:
        branching = self._succ.shape[2]
        return f"ToyTextArena({self.name!r}, states={self.n_states}, actions={self.n_actions}, branching={branching})"


def _padded(succ_sets: list[list[dict[int, float]]]) -> tuple[np.ndarray, np.ndarray]:
    """The supports as read-only (S, A, B) successors (padded with -1) and probabilities (padded with 0)."""
    S, A = len(succ_sets), len(succ_sets[0])
    width = max(len(n) for row in succ_sets for n in row)
    succ = np.full((S, A, width), -1, dtype=np.int64)
    probs = np.zeros((S, A, width), dtype=np.float64)
    for s in range(S):
        for a in range(A):
            row = succ_sets[s][a]
            succ[s, a, : len(row)] = list(row)
            probs[s, a, : len(row)] = list(row.values())
    succ.setflags(write=False)
    probs.setflags(write=False)
    return succ, probs


def _toy_text_env(env: str | gymnasium.Env, render_mode: str | None, make_kwargs: dict[str, Any]) -> gymnasium.Env:
    """The env ``ToyTextArena`` wraps (made from an id), refused unless it publishes ``P`` over Discrete spaces."""
    if isinstance(env, str):
        env = gymnasium.make(env, render_mode=render_mode, **make_kwargs)
    elif make_kwargs or render_mode is not None:
        raise ValueError(
            f"make arguments {sorted(make_kwargs) + (['render_mode'] if render_mode else [])} only apply "
            "when env is a gymnasium id; got an env instance"
        )
    if not isinstance(env, gymnasium.Env):
        raise TypeError(f"env must be a gymnasium id or a gymnasium.Env, got {type(env).__name__}")
    base = env.unwrapped
    table = getattr(base, "P", None)
    if not isinstance(table, dict) or not table:
        raise ValueError(
            f"{type(base).__name__} publishes no transition table P[s][a] = [(prob, next, reward, terminated)]; "
            "expected a gymnasium toy_text env such as CliffWalking-v1 or FrozenLake-v1"
        )
    if not isinstance(base.observation_space, spaces.Discrete) or not isinstance(base.action_space, spaces.Discrete):
        raise ValueError(
            f"{type(base).__name__} needs Discrete observation and action spaces, got "
            f"{base.observation_space} and {base.action_space}"
        )
    return env


def make(env_id: str, **kwargs: Any) -> ToyTextArena:
    """``ToyTextArena(env_id, **kwargs)``: e.g. ``make("FrozenLake-v1", is_slippery=False)``."""
    return ToyTextArena(env_id, **kwargs)
