"""What the experiments of ``shieldgame worlds`` share: one episode of the game, the shields by name, progress and result sets."""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shieldgame import SafetyController, play
from shieldgame.agents import PredictiveConfig
from shieldgame.agents import make_shield as registry_make_shield
from shieldgame.credit import credit_rule
from shieldgame.protocol import LEARNER, SHIELD
from shieldgame.scripts.demo import caption
from shieldgame.scripts.resultset import ResultSet

#: The shields a world is run with, by the agents' registry names ("none" is the pass-through baseline).
SHIELDS = ("none", "fallback", "predictive")


# ---------------------------------------------------------------------------
# one episode of the game
# ---------------------------------------------------------------------------
@dataclass
class Episode:
    """What one episode of the shield game did."""

    ret: float = 0.0
    steps: int = 0
    collisions: int = 0
    interventions: int = 0
    goal: bool = False
    start: int = -1
    frames: list[np.ndarray] = field(default_factory=list)


def play_episode(
    game: Any, learner: Any, shield: Any, *, seed: int, record: bool = False, credit: str = "applied"
) -> Episode:
    """Play one episode (:func:`shieldgame.play`): learner proposes, shield applies, both observe the outcome.

    ``credit`` is the learner's credit rule for the episode
    (:mod:`shieldgame.credit`; ``"proposal"`` is the deprecated spelling of
    ``"proposed"``). Under ``"applied"`` an unsafe proposal is never
    updated and keeps its initial value, which under -1 step rewards is the
    best value there is: the learner keeps proposing it and the shield keeps
    replacing it. ``"proposed"`` and ``"both"`` teach it that the proposal
    led to what the shield made of it.

    The arena is reset with ``seed``; the players keep their own streams
    (they are reset unseeded), so a learner's exploration runs on across episodes.
    """
    credit = credit_rule(credit)
    ep = Episode()
    base = game.arena

    def begin(episode: int, raw: Any) -> None:
        ep.start = int(raw.state_index)
        if record:
            ep.frames.append(caption(base.render_rgb(raw.state_index), ["t=0", "start"]))

    def count(rec: Any, outcome: Any) -> None:
        ep.ret += outcome.reward
        ep.steps += 1
        ep.collisions += int(rec.collision)
        ep.interventions += int(rec.intervened)
        ep.goal = ep.goal or rec.goal
        if record:
            ep.frames.append(caption(base.render_rgb(game.state_index), _step_caption(base, outcome.info)))

    play(
        game,
        {LEARNER: learner, SHIELD: shield},
        episodes=1,
        seed=lambda _: (seed, None, None),
        on_step=count,
        on_episode=begin,
        keep_trace=False,
        credit=credit,
    )
    return ep


def _step_caption(arena: Any, step: dict[str, Any]) -> list[str]:
    """What the learner proposed, what was applied, and why (the GIF's caption)."""
    names = getattr(arena, "action_names", None) or [str(a) for a in range(arena.action_space.n)]
    verdict = "replaced: unsafe" if step["intervened"] else ("verified safe" if step["verified_safe"] else "passed")
    if step["collision"]:
        verdict = "COLLISION"
    return [f"t={step['t'] + 1}: {names[step['proposed']]} -> {names[step['applied']]}", verdict]


def make_shield(kind: str, controller: SafetyController, learner: Any, predictive: PredictiveConfig) -> Any:
    """The shield ``kind`` (one of :data:`SHIELDS`; "none" is the pass-through baseline), by the agents' registry."""
    if kind not in SHIELDS:
        raise ValueError(f"shield must be one of {SHIELDS}, got {kind!r}")
    if kind == "predictive":
        return registry_make_shield("predictive", controller, learner, **dataclasses.asdict(predictive))
    return registry_make_shield("pass-through" if kind == "none" else kind, controller, learner)


def _bar(total: int, desc: str, progress: bool) -> Any:
    """A progress bar on stderr, drawn from the start (numba's first compilation makes the first run slow)."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="episode", disable=not progress, file=sys.stderr, mininterval=0.5)


def _say(bar: Any, line: str) -> None:
    """A result line that leaves the progress bar intact."""
    if bar.disable:
        print(line, flush=True)
    else:
        bar.write(line, file=sys.stdout)


def experiment_set(
    out: Path, name: str, files: list[str], command: str = "shieldgame worlds", options: dict[str, Any] | None = None
) -> ResultSet:
    """The result set of one experiment (``cliff``, ``minigrid``, ``frozenlake``) in ``out``, prepared."""
    results = ResultSet(out, name, command=command, options=options, files=files)
    results.prepare()
    return results


MINIGRID_FILES = ["minigrid.json", "minigrid.md", "minigrid-distshift1-predictive.gif"]


def _commit(results: ResultSet, name: str) -> None:
    manifest = results.commit()
    print(f"{name}: wrote {', '.join(str(p) for p in results.paths)} and {manifest}", flush=True)
