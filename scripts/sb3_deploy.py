"""A Stable-Baselines3 DQN under the predictive shield: the Table II row beside Dyna-Q's.

    python -m shieldgame.scripts.sb3_deploy                  # 5 seeds, both paper arenas
    python -m shieldgame.scripts.sb3_deploy --seeds 2 --steps 4000 --out /tmp/sb3

For every seed, SB3's ``DQN`` trains in the training arena through the
unshielded :class:`shieldgame.ShieldedEnv` (one-hot observations, 100-step
episodes), which records every real transition in its sample model. The
trained network and that model become a
:class:`shieldgame.agents.adapters.SB3DQNAdapter`, deployed greedily from every paper
start cell of the test arena twice: unshielded (the pass-through shield,
collisions recorded) and under the predictive shield (N = 1, the
reproduction's K and ε), each run on its own copy of the model. The rows use
:func:`shieldgame.metrics.summarize`, the reproduction's definitions (success,
collisions, stuck, ratio over the optimum with a 95% bootstrap interval).

Writes ``sb3_dqn.json`` and ``sb3_dqn.md`` under ``--out`` (default
``runs/sb3``, git-ignored; ``--out results/sb3`` regenerates the committed set).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from shieldgame import arenas
from shieldgame.arenas.paths import optimal_steps
from shieldgame.scripts.options import output_path, positive_int
from shieldgame.scripts.reproduce_runs import (
    DEFAULT_EPSILON,
    DEFAULT_K,
    DEFAULT_MAX_STEPS,
    arena_key,
    derived_seed,
    start_cells,
    warm_up,
)

ARENAS = ("paper-obstacle", "paper-gate")
#: DQN settings for the paper's small grids (SB3 defaults where not named).
DQN_OPTIONS: dict[str, Any] = {
    "learning_rate": 1e-3,
    "buffer_size": 10_000,
    "learning_starts": 500,
    "batch_size": 64,
    "train_freq": 4,
    "target_update_interval": 250,
    "exploration_fraction": 0.5,
    "exploration_final_eps": 0.05,
    "policy_kwargs": {"net_arch": [64, 64]},
}
#: Seed keys of this script (distinct from the reproduction's method keys).
_TRAIN_KEY, _RUN_KEY = 101, 102


def train_dqn(name: str, seed: int, steps: int) -> tuple[Any, Any]:
    """An SB3 DQN trained for ``steps`` in arena ``name``'s training phase, and the view it trained in."""
    from stable_baselines3 import DQN

    from shieldgame import ShieldedEnv

    view = ShieldedEnv(name, None, phase="train", observation="onehot", arena_options={"max_steps": DEFAULT_MAX_STEPS})
    dqn = DQN("MlpPolicy", view, seed=seed, device="cpu", **DQN_OPTIONS)
    dqn.learn(steps)
    return dqn, view


def deploy(name: str, adapter: Any, seed: int) -> dict[str, list[Any]]:
    """RunOutcomes of the adapter from every start of the test arena: unshielded and under the predictive shield."""
    import shieldgame
    from shieldgame import SafetyController
    from shieldgame.agents import PassThroughShield, PredictiveConfig, PredictiveShield
    from shieldgame.agents.base import deployment_copy
    from shieldgame.metrics import outcome_of

    test = arenas.make(name, phase="test")
    controller = SafetyController.for_arena(test)
    out: dict[str, list[Any]] = {"sb3-dqn": [], "predictive-n1-sb3-dqn": []}
    for start in start_cells(name):
        run_seed = derived_seed(arena_key(name), seed, _RUN_KEY, start)
        optimal = optimal_steps(test, start)
        learner = deployment_copy(adapter)
        trace = shieldgame.play(
            shieldgame.env(test, enforce_safety=False),
            {"learner": learner, "shield": PassThroughShield()},
            episodes=1,
            seed=run_seed,
            starts=start,
            max_cycles=DEFAULT_MAX_STEPS,
        )
        out["sb3-dqn"].append(outcome_of(trace, optimal, seed=run_seed))
        learner = deployment_copy(adapter)
        shield = PredictiveShield(
            controller,
            learner,
            PredictiveConfig(horizon=1, planning_steps=DEFAULT_K, epsilon=DEFAULT_EPSILON, seed=run_seed),
        )
        trace = shieldgame.play(
            shieldgame.env(test),
            {"learner": learner, "shield": shield},
            episodes=1,
            seed=run_seed,
            starts=start,
            max_cycles=DEFAULT_MAX_STEPS,
        )
        out["predictive-n1-sb3-dqn"].append(outcome_of(trace, optimal, seed=run_seed))
    return out


def run(seeds: int, steps: int, names: tuple[str, ...]) -> dict[str, Any]:
    """Every arena's rows: {arena: {method: summary dict}} plus the settings."""
    import torch

    from shieldgame.agents.adapters import SB3DQNAdapter
    from shieldgame.metrics import summarize

    torch.set_num_threads(1)  # the networks are tiny: more threads only contend
    warm_up()
    result: dict[str, Any] = {
        "settings": {
            "seeds": seeds,
            "dqn_steps": steps,
            "K": DEFAULT_K,
            "epsilon": DEFAULT_EPSILON,
            "horizon": 1,
            "max_steps": DEFAULT_MAX_STEPS,
            "dqn": DQN_OPTIONS,
        }
    }
    for name in names:
        runs: dict[str, list[Any]] = {}
        train_seconds = []
        for seed in range(seeds):
            tic = time.perf_counter()
            dqn, view = train_dqn(name, derived_seed(arena_key(name), seed, _TRAIN_KEY), steps)
            train_seconds.append(time.perf_counter() - tic)
            for method, outcomes in deploy(name, SB3DQNAdapter.from_view(dqn, view), seed).items():
                runs.setdefault(method, []).extend(outcomes)
        result[name] = {m: summarize(o, derived_seed(arena_key(name), 5)).to_dict() for m, o in runs.items()}
        result[name]["training_seconds_mean"] = sum(train_seconds) / len(train_seconds)
    return result


def _cell(row: dict[str, Any]) -> str:
    ratio = "—" if row["ratio_mean"] is None else f"{row['ratio_mean']:.3f}"
    if row["ratio_ci"] is not None and row["success_rate"] == 1.0:
        lo, hi = row["ratio_ci"]
        return f"{ratio} [{lo:.3f}, {hi:.3f}]"
    return f"∞ ({row['success_rate']:.0%} success, {row['collisions']} collisions, {row['stuck']} stuck, {ratio} over those)"


def markdown(result: dict[str, Any], command: str) -> str:
    names = [n for n in result if n != "settings"]
    lines = [
        f"`{command}`",
        "",
        "| Method | " + " | ".join(f"{n} ratio" for n in names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for method, label in (
        ("sb3-dqn", "SB3 DQN, unshielded"),
        ("predictive-n1-sb3-dqn", "Prediction N=1, SB3 DQN learner"),
    ):
        lines.append(f"| {label} | " + " | ".join(_cell(result[n][method]) for n in names) + " |")
    runs = result[names[0]]["sb3-dqn"]["runs"]
    lines += [
        "",
        f"{runs} runs per cell ({result['settings']['seeds']} seeds x the paper's start cells); "
        f"DQN {result['settings']['dqn_steps']} steps per seed.",
    ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m shieldgame.scripts.sb3_deploy",
        description="SB3 DQN trained in the training arena, deployed under the predictive shield",
    )
    parser.add_argument("--seeds", type=positive_int, default=5, help="training seeds per arena (default: 5)")
    parser.add_argument("--steps", type=positive_int, default=8000, help="DQN training steps per seed (default: 8000)")
    parser.add_argument(
        "--arena", action="append", choices=ARENAS, help="only these arenas (repeatable; default: both)"
    )
    parser.add_argument(
        "--out", type=output_path, default=Path("runs") / "sb3", help="output folder (default: %(default)s)"
    )
    args = parser.parse_args(argv)
    names = tuple(args.arena or ARENAS)
    result = run(args.seeds, args.steps, names)
    command = "python -m shieldgame.scripts.sb3_deploy " + " ".join(argv if argv is not None else sys.argv[1:])
    text = markdown(result, command.strip())
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sb3_dqn.json").write_text(json.dumps(result, indent=2, default=float) + "\n", encoding="utf-8")
    (args.out / "sb3_dqn.md").write_text(text, encoding="utf-8")
    print(text, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
