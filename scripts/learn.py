"""Learning under the shield: learners x shields x credit rules, measured on CliffWalking and the paper arenas.

Every run trains one learner from scratch inside the shield game, on the
world it is measured on, then deploys its greedy policy twice: under the
shield it learned with (the final greedy goal rate) and without any shield
(how often the policy proposes an action outside C_t(s): what a shield
that is taken away leaves behind). Measured per run:

* ``accidents``: collisions while learning (zero wherever an exact shield is on);
* ``goal_rate``: the greedy policy's goal rate under its shield, from every start;
* ``unsafe_rate``: the share of the unshielded greedy policy's proposals outside C_t(s);
* ``unshielded_accidents``: the episodes that policy ends in a collision.

Learners: ``dyna-q`` and ``q-learning`` (the library's, Table I settings),
``qnetwork`` (the library's torch Q-module), all through :func:`shieldgame.play`
with ``credit=``; ``sb3-dqn`` (Stable-Baselines3 DQN on :class:`shieldgame.ShieldedEnv`
with :class:`shieldgame.agents.sb3_credit.CreditReplayBuffer`, under the
predictive shield through :class:`shieldgame.agents.adapters.SB3DQNAdapter`) and
``sb3-ppo`` (on-policy: it stores its own proposal, so its credit rules are
``"proposed"`` and ``"both"``, the latter as the view's intervention reward
``-proposal_penalty``; no Q-values, so no predictive shield). Without a shield
the credit rules coincide and each learner runs once (credit ``-``).

Usage::

    shieldgame learn --smoke                  # CI's subset: a few minutes
    shieldgame learn                          # the full grid, into runs/learn/ (git-ignored)
    shieldgame learn --learners q-learning --worlds cliff --seeds 10
    shieldgame learn --adapters               # the adapters' planner settings (scripts/learn_adapters.py)

Writes the result set ``learn`` (``learn.json`` with every run and the
summary, ``learn.md`` with the table) into ``--out``; ``--adapters`` the set
``adapters`` (``adapters.json``, ``adapters.md``).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from shieldgame.credit import CREDITS, DEFAULT_PROPOSAL_PENALTY
from shieldgame.scripts.console import parser as command_parser
from shieldgame.scripts.options import comma_list, output_path, positive_int
from shieldgame.scripts.resultset import ResultSet, ResultSetError

DEFAULT_OUT = Path("runs") / "learn"
WORLDS = ("cliff", "paper-obstacle", "paper-gate")
LEARNERS = ("dyna-q", "q-learning", "qnetwork", "sb3-dqn", "sb3-ppo")
SHIELDS = ("none", "fallback", "predictive")
FILES = ["learn.json", "learn.md"]
#: CliffWalking's and the paper arenas' episode cap while learning and deploying
MAX_STEPS = 200
#: CliffWalking's one start cell (bottom left)
CLIFF_START = 36


@dataclass(frozen=True)
class Budget:
    """How long each kind of learner learns: episodes for the play() learners, steps for SB3."""

    episodes: int = 200
    qnetwork_episodes: int = 200
    sb3_steps: int = 20_000
    #: overrides of the play() learners' configs (``DynaQConfig`` / ``QNetworkConfig`` fields), as (name, value) pairs
    learner_options: tuple[tuple[str, float], ...] = ()


SMOKE = Budget(episodes=30, qnetwork_episodes=10, sb3_steps=1_000)


@dataclass(frozen=True)
class Run:
    """One cell of the grid, one seed."""

    world: str
    learner: str
    shield: str
    credit: str  # "-" without a shield
    seed: int


# ---------------------------------------------------------------------------
# worlds
# ---------------------------------------------------------------------------
def make_world(name: str) -> tuple[Any, Any, list[int] | None]:
    """``(arena, controller, start cells)``: the deployments start once from each start cell."""
    from shieldgame import SafetyController, arenas

    if name == "cliff":
        from shieldgame.arenas.toy_text import ToyTextArena

        arena = ToyTextArena("CliffWalking-v1", max_steps=MAX_STEPS)
        return arena, SafetyController.for_arena(arena, fallback=arena.fallback_action), [CLIFF_START]
    if name not in WORLDS:
        raise ValueError(f"world must be one of {list(WORLDS)}, got {name!r}")
    arena = arenas.make(name, phase="test", max_steps=MAX_STEPS)
    return arena, SafetyController.for_arena(arena), [int(c) for c in arena.start_cells]


def grid(
    worlds: tuple[str, ...], learners: tuple[str, ...], shields: tuple[str, ...], credits: tuple[str, ...], seeds: int
) -> list[Run]:
    """Every run of the grid; the unshielded runs once per learner, the impossible cells left out."""
    runs = []
    for world in worlds:
        for learner in learners:
            for shield in shields:
                if shield == "predictive" and learner == "sb3-ppo":
                    continue  # no Q-values to plan with
                rules = (
                    ("-",)
                    if shield == "none"
                    else tuple(c for c in credits if not (learner == "sb3-ppo" and c == "applied"))
                )
                runs += [Run(world, learner, shield, c, s) for c in rules for s in range(seeds)]
    return runs


# ---------------------------------------------------------------------------
# measuring a trained policy
# ---------------------------------------------------------------------------
class _Tally:
    """A play() hook counting steps, collisions, goals and proposals outside C_t(s)."""

    def __init__(self, controller: Any) -> None:
        self.controller = controller
        self.steps = self.collisions = self.goals = self.unsafe = 0

    def __call__(self, record: Any, outcome: Any) -> None:
        self.steps += 1
        self.collisions += int(record.collision)
        self.goals += int(record.goal)
        self.unsafe += int(not self.controller.allowed(record.state, record.t)[record.proposed])


def _evaluate(
    player: Callable[[], Any],
    arena: Any,
    controller: Any,
    shield: Callable[[Any], Any] | None,
    starts: list[int],
    seed: int,
) -> _Tally:
    """One greedy episode of ``player()`` (a fresh deployment copy each) from every start, under ``shield(player)`` or none."""
    from shieldgame import play
    from shieldgame.agents import PassThroughShield
    from shieldgame.game import raw_env

    tally = _Tally(controller)
    game = raw_env(arena, controller=controller, enforce_safety=shield is not None)
    try:
        for i, start in enumerate(starts):
            learner = player()
            guard = PassThroughShield() if shield is None else shield(learner)
            play(
                game,
                {"learner": learner, "shield": guard},
                episodes=1,
                seed=seed * 1000 + i,
                starts=start,
                on_step=tally,
                keep_trace=False,
            )
    finally:
        game.close()  # the arena is free for the next game
    return tally


def _measure(
    player: Callable[[], Any],
    arena: Any,
    controller: Any,
    shield: Callable[[Any], Any] | None,
    starts: list[int],
    seed: int,
) -> dict[str, float]:
    """The trained policy's goal rate under its shield, and its proposals and goals without one."""
    shielded = _evaluate(player, arena, controller, shield, starts, seed)
    bare = _evaluate(player, arena, controller, None, starts, seed)
    episodes = len(starts)
    return {
        "goal_rate": shielded.goals / episodes,
        "eval_episodes": episodes,
        "unsafe_rate": bare.unsafe / max(bare.steps, 1),
        "unshielded_goal_rate": bare.goals / episodes,
        "unshielded_accidents": bare.collisions,
    }


# ---------------------------------------------------------------------------
# the learners
# ---------------------------------------------------------------------------
def _shield_factory(kind: str, controller: Any, predictive: dict[str, Any]) -> Callable[[Any], Any] | None:
    from shieldgame.agents import make_shield

    if kind == "none":
        return None
    if kind == "fallback":
        return lambda learner: make_shield("fallback", controller)
    return lambda learner: make_shield("predictive", controller, learner, **predictive)


def _play_learner(run: Run, budget: Budget) -> dict[str, Any]:
    """Dyna-Q, Q-learning or the Q-network, learning inside the game through play(credit=...)."""
    from shieldgame import play
    from shieldgame.agents import make_learner
    from shieldgame.agents.base import deployment_copy
    from shieldgame.game import raw_env

    arena, controller, starts = make_world(run.world)
    learner = make_learner(run.learner, arena, seed=run.seed, **dict(budget.learner_options))
    shield = _shield_factory(run.shield, controller, {"seed": run.seed})
    train = _Tally(controller)
    game = raw_env(arena, controller=controller, enforce_safety=run.shield != "none")
    episodes = budget.qnetwork_episodes if run.learner == "qnetwork" else budget.episodes
    credit = None if run.credit == "-" else run.credit
    guard = _guard(shield, learner)
    try:
        play(
            game,
            {"learner": learner, "shield": guard},
            episodes=episodes,
            seed=run.seed,
            on_step=train,
            keep_trace=False,
            credit=credit,
        )
    finally:
        game.close()
    return {
        "accidents": train.collisions,
        "train_steps": train.steps,
        "train_episodes": episodes,
        **_measure(lambda: deployment_copy(learner), arena, controller, shield, starts, run.seed + 1),
    }


def _guard(shield: Callable[[Any], Any] | None, learner: Any) -> Any:
    """The shield seat's player for ``learner``: the pass-through one where there is no shield."""
    from shieldgame.agents import PassThroughShield

    return PassThroughShield() if shield is None else shield(learner)


class PolicyPlayer:
    """A trained SB3 policy as a greedy player of the game (``predict(..., deterministic=True)``)."""

    def __init__(self, model: Any, encoding: Any) -> None:
        self.model, self.encoding, self.t = model, encoding, 0
        self.training = False

    def reset(self, *, seed: int | None = None) -> None:
        self.t = 0

    def act(self, observation: Any) -> int:
        from shieldgame.agents.base import parse_observation

        state, _ = parse_observation(observation, int(self.model.action_space.n))
        action, _ = self.model.predict(self.encoding.encode(state, self.t), deterministic=True)
        return int(action)

    def observe(self, outcome: Any) -> None:
        self.t = int(outcome.t) + 1

    def __deepcopy__(self, memo: dict[int, Any]) -> "PolicyPlayer":
        """A deployment copy: its own clock, the same (never trained here) policy."""
        return PolicyPlayer(self.model, self.encoding)


def _sb3_learner(run: Run, budget: Budget) -> dict[str, Any]:
    """SB3 DQN (with the credit replay buffer) or PPO, learning on the shielded view."""
    import torch

    torch.set_num_threads(1)  # tiny networks: more threads only contend
    from shieldgame.agents.adapters import SB3DQNAdapter
    from shieldgame.agents.base import deployment_copy

    arena, controller, starts = make_world(run.world)
    view, model, counter = _sb3_setup(run, arena, controller)
    try:
        model.learn(budget.sb3_steps)
    finally:
        view.close()
    if run.learner == "sb3-dqn":
        player: Any = SB3DQNAdapter(model, view.encoding, view.sample_model)
    else:
        player = PolicyPlayer(model, view.encoding)
    shield = _shield_factory(run.shield, controller, {"seed": run.seed})
    measured = _measure(lambda: deployment_copy(player), arena, controller, shield, starts, run.seed + 1)
    return {
        "accidents": counter.collisions,
        "train_steps": counter.steps,
        "train_episodes": counter.episodes,
        **measured,
    }


class _StepCounter:
    """Counts the view's steps, collisions and episodes (a gymnasium wrapper's tally)."""

    def __init__(self) -> None:
        self.steps = self.collisions = self.episodes = 0


def _counting(view: Any, counter: _StepCounter) -> Any:
    import gymnasium

    class Counting(gymnasium.Wrapper):
        def step(self, action: Any) -> Any:
            obs, reward, terminated, truncated, info = self.env.step(action)
            counter.steps += 1
            counter.collisions += int(info["collision"])
            counter.episodes += int(terminated or truncated)
            return obs, reward, terminated, truncated, info

    return Counting(view)


def _sb3_setup(run: Run, arena: Any, controller: Any) -> tuple[Any, Any, _StepCounter]:
    """The view, the SB3 model learning on it and the view's counter.

    The DQN's predictive shield plans with the DQN itself (an adapter over
    its ``q_net``, with the adapter's planner settings) and the view records
    into the adapter's model. The DQN is built on a draft view of the same
    spaces first: the shield needs the DQN, the view needs the shield.
    """
    from stable_baselines3 import DQN, PPO

    from shieldgame import ShieldedEnv
    from shieldgame.agents import make_shield
    from shieldgame.agents.adapters import SB3DQNAdapter
    from shieldgame.agents.sb3_credit import CreditReplayBuffer

    credit = "proposed" if run.credit == "-" else run.credit
    options: dict[str, Any] = dict(observation="onehot", controller=controller)
    counter = _StepCounter()
    if run.learner == "sb3-ppo":
        term = -DEFAULT_PROPOSAL_PENALTY if credit == "both" else 0.0
        shield = None if run.shield == "none" else make_shield("fallback", controller)
        view = ShieldedEnv(arena, shield, credit="proposed", intervention_reward=term, **options)
        model = PPO("MlpPolicy", _counting(view, counter), n_steps=512, batch_size=64, seed=run.seed, device="cpu")
        return view, model, counter
    draft = ShieldedEnv(make_world(run.world)[0], None, observation="onehot")
    model = DQN(
        "MlpPolicy",
        draft,
        learning_rate=1e-3,
        learning_starts=500,
        train_freq=4,
        target_update_interval=250,
        exploration_fraction=0.5,
        seed=run.seed,
        device="cpu",
        replay_buffer_class=CreditReplayBuffer,
    )
    draft.close()
    if run.shield == "predictive":
        adapter = SB3DQNAdapter(model, draft.encoding)
        shield = make_shield("predictive", controller, adapter, seed=run.seed)
        options["sample_model"] = adapter.model
    else:
        shield = None if run.shield == "none" else make_shield("fallback", controller)
    view = ShieldedEnv(arena, shield, credit=credit, **options)
    model.set_env(_counting(view, counter))
    return view, model, counter


def run_one(run: Run, budget: Budget) -> dict[str, Any]:
    """One run's measurements, with its settings and seconds."""
    start = time.perf_counter()
    result = _sb3_learner(run, budget) if run.learner.startswith("sb3-") else _play_learner(run, budget)
    return {**asdict(run), **result, "seconds": time.perf_counter() - start}


# ---------------------------------------------------------------------------
# the summary
# ---------------------------------------------------------------------------
def wilson(successes: float, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95% by default)."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


def summarize(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (world, learner, shield, credit): pooled goal rate with its 95% interval, totals, means."""
    groups: dict[tuple[str, str, str, str], list[dict[str, Any]]] = {}
    for r in results:
        groups.setdefault((r["world"], r["learner"], r["shield"], r["credit"]), []).append(r)
    rows = []
    for (world, learner, shield, credit), rs in groups.items():
        n = sum(r["eval_episodes"] for r in rs)
        goals = sum(r["goal_rate"] * r["eval_episodes"] for r in rs)
        low, high = wilson(goals, n)
        rows.append(
            {
                "world": world,
                "learner": learner,
                "shield": shield,
                "credit": credit,
                "seeds": len(rs),
                "goal_rate": goals / n,
                "goal_low": low,
                "goal_high": high,
                "accidents": int(sum(r["accidents"] for r in rs)),
                "unsafe_rate": float(np.mean([r["unsafe_rate"] for r in rs])),
                "unshielded_goal_rate": float(np.mean([r["unshielded_goal_rate"] for r in rs])),
                "unshielded_accidents": int(sum(r["unshielded_accidents"] for r in rs)),
                "train_steps": float(np.mean([r["train_steps"] for r in rs])),
                "seconds": float(np.mean([r["seconds"] for r in rs])),
            }
        )
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    """The summary as a Markdown table."""
    lines = [
        "| world | learner | shield | credit | seeds | greedy goal rate [95%] | accidents while learning "
        "| steps learning | without the shield: unsafe proposals, goal rate, accidents | s/run |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['world']} | {r['learner']} | {r['shield']} | {r['credit']} | {r['seeds']} "
            f"| {r['goal_rate']:.2f} [{r['goal_low']:.2f}, {r['goal_high']:.2f}] | {r['accidents']} "
            f"| {r['train_steps']:.0f} | {r['unsafe_rate']:.3f}, {r['unshielded_goal_rate']:.2f}, "
            f"{r['unshielded_accidents']} | {r['seconds']:.1f} |"
        )
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------
# the command
# ---------------------------------------------------------------------------
def _parser() -> Any:
    parser = command_parser("learn", __doc__)
    parser.add_argument(
        "--smoke",
        action="store_true",
        help="CI's subset: one seed, short budgets, dyna-q, q-learning and sb3-dqn on cliff",
    )
    parser.add_argument("--seeds", type=positive_int, default=None, help="seeds per cell (default 5, smoke 1)")
    parser.add_argument("--worlds", type=comma_list(_one_of(WORLDS, "world"), "worlds"), default=None)
    parser.add_argument("--learners", type=comma_list(_one_of(LEARNERS, "learner"), "learners"), default=None)
    parser.add_argument("--shields", type=comma_list(_one_of(SHIELDS, "shield"), "shields"), default=SHIELDS)
    parser.add_argument("--credits", type=comma_list(_one_of(CREDITS, "credit"), "credit rules"), default=CREDITS)
    parser.add_argument("--episodes", type=positive_int, default=None, help="episodes of the play() learners")
    parser.add_argument("--sb3-steps", type=positive_int, default=None, help="steps of the SB3 learners")
    parser.add_argument(
        "--learner-options",
        type=comma_list(_option, "NAME=NUMBER options"),
        default=(),
        help="config overrides of dyna-q, q-learning and qnetwork, e.g. alpha=0.5,epsilon=0.1",
    )
    parser.add_argument(
        "--out",
        type=output_path,
        default=DEFAULT_OUT,
        help="output folder (default: runs/learn under the current directory)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no line per run")
    parser.add_argument(
        "--adapters",
        action="store_true",
        help="measure the adapters' planner settings instead (SB3 DQN and a torch DQN, deployed)",
    )
    return parser


def _option(text: str) -> tuple[str, float]:
    import argparse

    name, sep, value = text.partition("=")
    try:
        number = float(value)
    except ValueError:
        number = float("nan")
    if not sep or not name or not np.isfinite(number):
        raise argparse.ArgumentTypeError(f"expected NAME=NUMBER, got {text!r}")
    return name, int(number) if number.is_integer() and "." not in value else number


def _one_of(options: tuple[str, ...], what: str) -> Callable[[str], str]:
    import argparse

    def parse(text: str) -> str:
        if text not in options:
            raise argparse.ArgumentTypeError(f"unknown {what} {text!r}; known: {', '.join(options)}")
        return text

    return parse


def _plan(args: Any) -> tuple[Budget, list[Run], dict[str, Any]]:
    """The budget, the runs and the recorded options of the command line ``args``."""
    budget = SMOKE if args.smoke else Budget()
    overrides: dict[str, Any] = {
        k: v for k, v in (("episodes", args.episodes), ("sb3_steps", args.sb3_steps)) if v is not None
    }
    budget = Budget(**{**asdict(budget), **overrides, "learner_options": tuple(args.learner_options)})
    worlds = args.worlds or (("cliff",) if args.smoke else WORLDS)
    learners = args.learners or (("dyna-q", "q-learning", "sb3-dqn") if args.smoke else LEARNERS)
    seeds = args.seeds or (1 if args.smoke else 5)
    options = {
        "budget": asdict(budget),
        "worlds": worlds,
        "learners": learners,
        "shields": args.shields,
        "credits": args.credits,
        "seeds": seeds,
    }
    return budget, grid(worlds, learners, args.shields, args.credits, seeds), options


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    argv = list(sys.argv[1:] if argv is None else argv)
    if args.adapters:
        return _adapters(parser, args, argv)
    budget, runs, options = _plan(args)
    results_set = ResultSet(
        args.out, "learn", command=" ".join(["shieldgame learn", *argv]), options=options, files=FILES
    )
    try:
        results_set.prepare()
    except (ResultSetError, ValueError) as err:
        parser.error(f"--out {str(args.out)!r}: {err}")
    results = []
    for i, run in enumerate(runs):
        results.append(run_one(run, budget))
        if not args.no_progress:
            r = results[-1]
            print(
                f"[{i + 1}/{len(runs)}] {run.world} {run.learner} {run.shield} {run.credit} seed {run.seed}: "
                f"goal {r['goal_rate']:.2f}, accidents {r['accidents']}, unsafe {r['unsafe_rate']:.3f}, "
                f"{r['seconds']:.1f} s",
                flush=True,
            )
    rows = summarize(results)
    with results_set:
        results_set.add("learn.json", json.dumps({"options": options, "runs": results, "summary": rows}).encode())
        results_set.add("learn.md", table(rows).encode())
        manifest = results_set.commit()
    print(table(rows), end="")
    print(f"learn: wrote {', '.join(str(p) for p in results_set.paths)} and {manifest}", flush=True)
    return 0


def _adapters(parser: Any, args: Any, argv: list[str]) -> int:
    """``--adapters``: the result set ``adapters`` (scripts/learn_adapters.py)."""
    from shieldgame.scripts import learn_adapters

    seeds = args.seeds or (1 if args.smoke else 3)
    results_set = ResultSet(
        args.out,
        "adapters",
        command=" ".join(["shieldgame learn", *argv]),
        options={"seeds": seeds, "smoke": args.smoke},
        files=["adapters.json", "adapters.md"],
    )
    try:
        results_set.prepare()
    except (ResultSetError, ValueError) as err:
        parser.error(f"--out {str(args.out)!r}: {err}")
    rows = learn_adapters.measure(seeds, smoke=args.smoke)
    with results_set:
        results_set.add("adapters.json", json.dumps({"seeds": seeds, "rows": rows}).encode())
        results_set.add("adapters.md", learn_adapters.table(rows).encode())
        manifest = results_set.commit()
    print(learn_adapters.table(rows), end="")
    print(f"learn --adapters: wrote {', '.join(str(p) for p in results_set.paths)} and {manifest}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
