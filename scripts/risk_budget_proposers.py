"""The proposers of ``shieldgame risk-budget``: who picks the action the shield then checks.

* ``random``: uniform over every action;
* ``adversarial``: the allowed action of least value (the riskiest the shield lets through);
* ``q-learning`` and ``dyna-q``: :class:`~shieldgame.agents.dyna_q.QLearning` and
  :class:`~shieldgame.agents.DynaQ` (10 planning steps), ε = 0.1, learning from every real step
  while they propose: one learner lives through all the episodes of a setting, so the later
  episodes are played by a trained learner;
* ``dqn``: Stable-Baselines3's DQN trained through the shielded view itself
  (``model.learn`` on the :class:`~shieldgame.ShieldedEnv`), the episodes counted as it learns.

The learners propose over every action (no mask), so the shield is what keeps them in bounds.
An episode counts as a hazard when any of its steps enters one (``info["collision"]``); it ends
there, as the budget's promise is about the first entry.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

PROPOSERS = ("random", "adversarial", "q-learning", "dyna-q", "dqn")
#: exploration rate of the tabular learners (the paper's 0.5 explores too much to learn in a few hundred episodes)
EPSILON = 0.1

Values = Callable[[Any], tuple[np.ndarray, np.ndarray]]


class Tally:
    """Per-setting counts: hazards, goals, steps and every episode's return."""

    def __init__(self) -> None:
        self.hazards = self.goals = self.steps = 0
        self.returns: list[float] = []

    def episode(self, hazard: bool, goal: bool, total: float) -> None:
        """Record one finished episode."""
        self.hazards += bool(hazard)
        self.goals += bool(goal)
        self.returns.append(float(total))

    def counts(self) -> dict[str, Any]:
        """The counts as the row's fields."""
        return {
            "episodes": len(self.returns),
            "hazards": self.hazards,
            "goals": self.goals,
            "steps": self.steps,
            "mean_return": float(np.mean(self.returns)) if self.returns else 0.0,
        }


def learner(kind: str, arena: Any, seed: int) -> Any:
    """A fresh tabular learner of ``kind`` for ``arena``."""
    from shieldgame.agents import DynaQ, DynaQConfig
    from shieldgame.agents.dyna_q import QLearning

    if kind == "q-learning":
        return QLearning.for_arena(arena, DynaQConfig(epsilon=EPSILON, planning_steps=0), seed=seed)
    return DynaQ.for_arena(arena, DynaQConfig(epsilon=EPSILON, planning_steps=10), seed=seed)


def play_stepped(env: Any, arena: Any, values: Values, proposer: str, episodes: int, seed: int) -> dict[str, Any]:
    """``episodes`` episodes of a random, adversarial or tabular proposer through ``env``."""
    rng = np.random.default_rng(seed)
    agent = learner(proposer, arena, seed) if proposer in ("q-learning", "dyna-q") else None
    tally = Tally()
    for episode in range(episodes):
        state, _ = env.reset(seed=seed * 1_000_003 + episode)
        total, hazard, goal = 0.0, False, False
        while True:
            if proposer == "adversarial":
                allowed, vals = values(env)
                choice = np.flatnonzero(allowed)
                action = int(choice[np.argmin(vals[choice])])
            elif agent is not None:
                action = agent.act(int(state))
            else:
                action = int(rng.integers(env.action_space.n))
            state, reward, terminated, truncated, info = env.step(action)
            if agent is not None:
                agent.observe(env.game.last_outcome)
            total += reward
            tally.steps += 1
            hazard, goal = bool(info["collision"]), goal or bool(info["goal"])
            if terminated or truncated or hazard:
                break
        tally.episode(hazard, goal, total)
    return tally.counts()


def play_dqn(env: Any, episodes: int, seed: int) -> dict[str, Any]:
    """``episodes`` episodes of SB3's DQN learning through the shielded ``env`` (the ``sb3`` extra)."""
    try:
        import gymnasium
        from stable_baselines3 import DQN
        from stable_baselines3.common.callbacks import BaseCallback
    except ImportError:
        raise SystemExit("the dqn proposer needs Stable-Baselines3: pip install 'shieldgame[sb3]'") from None

    import torch

    torch.set_num_threads(1)  # a few small matrices a step: more threads only contend on a shared machine
    tally = Tally()

    class Counted(gymnasium.Wrapper):
        """Ends an episode at its first hazard and tallies it."""

        def reset(self, **kwargs: Any) -> Any:
            self.total, self.goal = 0.0, False
            return self.env.reset(**kwargs)

        def step(self, action: Any) -> Any:
            obs, reward, terminated, truncated, info = self.env.step(int(action))
            self.total += reward
            tally.steps += 1
            hazard, self.goal = bool(info["collision"]), self.goal or bool(info["goal"])
            if terminated or truncated or hazard:
                tally.episode(hazard, self.goal, self.total)
                terminated = terminated or hazard
            return obs, reward, terminated, truncated, info

    class Enough(BaseCallback):
        def _on_step(self) -> bool:
            return len(tally.returns) < episodes

    wrapped = Counted(env)
    wrapped.reset(seed=seed)
    model = DQN(
        "MlpPolicy",
        wrapped,
        learning_starts=500,
        exploration_fraction=0.3,
        target_update_interval=500,
        policy_kwargs={"net_arch": [64, 64]},
        seed=seed,
        device="cpu",
    )
    model.learn(total_timesteps=episodes * 1_000, callback=Enough())
    return tally.counts()
