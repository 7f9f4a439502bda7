"""The grid of ``shieldgame learn``: its learners, shields, budgets and runs (which cells can run, and with which credit)."""

from __future__ import annotations

from dataclasses import dataclass

LEARNERS = ("dyna-q", "q-learning", "qnetwork", "sb3-dqn", "sb3-ppo", "sb3-maskppo")
SHIELDS = ("none", "fallback", "predictive")


@dataclass(frozen=True)
class Budget:
    """How long each kind of learner learns: episodes for the play() learners, steps for SB3."""

    episodes: int = 200
    qnetwork_episodes: int = 200
    #: the stochastic lake's sparse reward needs more episodes
    lake_episodes: int = 1000
    sb3_steps: int = 20_000
    #: greedy deployments along the way (the learning curve's points)
    checkpoints: int = 5
    #: overrides of the play() learners' configs (``DynaQConfig`` / ``QNetworkConfig`` fields), as (name, value) pairs
    learner_options: tuple[tuple[str, float], ...] = ()

    def episodes_of(self, run: "Run") -> int:
        """The training episodes of a play() learner's run."""
        if run.learner == "qnetwork":
            return self.qnetwork_episodes
        return self.lake_episodes if run.world == "lake" else self.episodes


SMOKE = Budget(episodes=30, qnetwork_episodes=10, lake_episodes=30, sb3_steps=1_000, checkpoints=1)


@dataclass(frozen=True)
class Run:
    """One cell of the grid, one seed."""

    world: str
    learner: str
    shield: str
    credit: str  # "-" without a shield, "mask" for the masked PPO
    seed: int


def _rules(learner: str, shield: str, credits: tuple[str, ...]) -> tuple[str, ...]:
    """The credit rules a (learner, shield) cell runs with; none where it cannot run."""
    if shield == "none":
        return ("-",)
    if not credits:
        return ()
    if learner in ("sb3-ppo", "sb3-maskppo") and shield == "predictive":
        return ()  # no Q-values to plan with
    if learner == "sb3-maskppo":
        return ("mask",)  # the shield is its action mask: it never proposes outside C_t(s)
    if learner == "sb3-ppo":
        return tuple(c for c in credits if c != "applied")  # on-policy: it stores its own proposal
    return credits


def grid(
    worlds: tuple[str, ...],
    learners: tuple[str, ...],
    shields: tuple[str, ...],
    credits: tuple[str, ...],
    seeds: int,
    predictive_credits: tuple[str, ...] | None = None,
) -> list[Run]:
    """Every run of the grid; the unshielded runs once per learner, the impossible cells left out.

    ``predictive_credits``: the predictive shield's credit rules, where they differ from ``credits``.
    """
    by_shield = {"predictive": credits if predictive_credits is None else predictive_credits}
    return [
        Run(world, learner, shield, credit, seed)
        for world in worlds
        for learner in learners
        for shield in shields
        for credit in _rules(learner, shield, by_shield.get(shield, credits))
        for seed in range(seeds)
    ]
