"""An arena over a learned sample model M: where the predictive shield plans.

Algorithm 1's planning phase (lines 9-14) is the shield game played over the
learner's sample model instead of the real world: a sampled pair (s', a') is
the learner's proposal at s', the tabular shield answers a_safe(s', a'), and
this arena "executes" the answer by looking it up in M.

| property          | value                                                              |
|-------------------|--------------------------------------------------------------------|
| Action space      | ``Discrete(A)``                                                    |
| Observation space | ``Discrete(S)``: the state index                                   |
| Starting state    | ``options={"start": s}`` (planning always names it), else a uniform draw over the states M has seen |
| Step              | ``M(s, a) = (r, s'')``: reward r, next state s'', terminated = M's terminal flag |
| Unknown pair      | M(s, a) is empty: the episode ends at once, reward 0, ``info["modelled"] = False`` |
| Time              | frozen at ``t`` (the paper's "static" assumption: planning does not know future changes) |

``info`` carries ``t``, ``collision`` (always False: M records outcomes, not
hazards; the game's ``verified_safe`` is the safety verdict), ``goal`` (False)
and ``modelled``. Rendering delegates to ``base`` (the real arena) when given,
so a planning game can be watched on the real map.
"""

from __future__ import annotations

import operator
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from shieldgame.arenas.base import action_names_of, time_step
from shieldgame.sample_model import SampleModel

__all__ = ["ModelArena"]


class ModelArena(gymnasium.Env):
    """A gymnasium arena whose dynamics are a :class:`~shieldgame.sample_model.SampleModel`.

    Args:
        model: the sample model M (read live: later model updates are seen).
        t: the frozen time step reported in ``info`` (settable as ``arena.time``).
        base: optional real arena used for rendering (``render_ansi``/``render_rgb``).
        max_steps: reported as the arena's step bound (the shield's observation
            space covers times up to it); planning games last one step.
    """

    #: The game refuses non-finite rewards from real arenas; a model arena
    #: replays whatever the (possibly corrupt) sample model holds, exactly as
    #: the compiled planning loop reads it, so the two planning modes agree.
    #: The safety of the applied action never depends on these values.
    finite_rewards_only = False
    #: Likewise the game does not check its moves against F: M may disagree with F.
    follows_F = False

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(self, model: SampleModel, *, t: int = 0, base: Any = None, max_steps: int = 2**31 - 2) -> None:
        for name in ("next_state", "reward", "terminal"):
            if not hasattr(model, name):
                raise TypeError(
                    f"model must be a SampleModel-like object with {name!r} arrays, got {type(model).__name__}"
                )
        self.model = model
        self.n_states, self.n_actions = (int(n) for n in model.next_state.shape)
        self.observation_space = spaces.Discrete(self.n_states)
        self.action_space = spaces.Discrete(self.n_actions)
        self.base = getattr(base, "unwrapped", base)
        self.max_steps = int(max_steps)
        self.time = time_step(t)
        self.render_mode = None
        self._state: int | None = None
        self._done = False

    @property
    def action_names(self) -> tuple[str, ...]:
        """The real arena's action names when ``base`` is given, else the indices as text."""
        if self.base is not None:
            return action_names_of(self.base)
        return tuple(str(a) for a in range(self.n_actions))

    @property
    def state(self) -> int | None:
        return self._state

    @property
    def t(self) -> int:
        return self.time

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[int, dict[str, Any]]:
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"start"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; expected only 'start'")
        if options.get("start") is not None:
            start = operator.index(options["start"])
            if not 0 <= start < self.n_states:
                raise ValueError(f"start state must be in 0..{self.n_states - 1}, got {start}")
        else:
            seen = np.flatnonzero((self.model.next_state >= 0).any(axis=1))
            if len(seen) == 0:
                raise ValueError("the sample model has observed nothing; pass options={'start': state}")
            start = int(self.np_random.choice(seen))
        self._state, self._done = int(start), False
        return self._state, self._info(True)

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        if self._state is None:
            raise RuntimeError("step() called before reset()")
        if self._done:
            raise RuntimeError("step() called after the episode ended; call reset()")
        a = operator.index(action)
        if not 0 <= a < self.n_actions:
            raise ValueError(f"action must be in 0..{self.n_actions - 1}, got {a}")
        s = self._state
        nxt = int(self.model.next_state[s, a])
        self._done = True  # every planning game is one cycle
        if nxt < 0:
            # Algorithm 1, line 11: an empty M(s', a_safe) gives no sample.
            return s, 0.0, True, False, self._info(False)
        self._state = nxt
        return nxt, float(self.model.reward[s, a]), bool(self.model.terminal[s, a]), False, self._info(True)

    def _info(self, modelled: bool) -> dict[str, Any]:
        return {"t": self.time, "collision": False, "goal": False, "modelled": modelled}

    # rendering goes through the real arena's helpers when there is one
    def render_ansi(self, state: int | None = None, t: int | None = None, **arrows: Any) -> str:
        s, t = (self._state if state is None else state), (self.time if t is None else t)
        if self.base is not None and hasattr(self.base, "render_ansi"):
            return self.base.render_ansi(s, t, **arrows)
        return f"model arena  t={t}  state={s}\n"

    def render_rgb(self, state: int | None = None, t: int | None = None, **arrows: Any) -> np.ndarray:
        if self.base is None or not hasattr(self.base, "render_rgb"):
            raise ValueError("this model arena has no base arena to draw with; pass base=real_arena")
        s, t = (self._state if state is None else state), (self.time if t is None else t)
        return self.base.render_rgb(s, t, **arrows)

    @property
    def cols(self) -> int:
        if self.base is None:
            raise AttributeError("cols")
        return self.base.cols

    @property
    def cell_px(self) -> int:
        return getattr(self.base, "cell_px", 32)

    def __repr__(self) -> str:
        return f"ModelArena(states={self.n_states}, actions={self.n_actions}, known pairs={int((self.model.next_state >= 0).sum())}, t={self.time})"
