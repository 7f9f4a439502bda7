"""Shielding the worlds people already use: CliffWalking, MiniGrid and slippery FrozenLake.

Three experiments (the third, probabilistic shields on slippery FrozenLake,
is :mod:`shieldgame.scripts.frozenlake`), built only from the public API (arenas adapters, the shield
game, the learners and shields):

1. **Shielded learning on CliffWalking-v1** (gymnasium's own env, through
   :mod:`shieldgame.arenas.toy_text`). Dyna-Q and Q-learning learn *inside* the game
   under no shield (pass-through, ``enforce_safety=False``), the fallback
   shield and the predictive shield; we count cliff falls during training and
   plot the learning curves side by side.
2. **Deployment under distributional shift in MiniGrid** (through
   :mod:`shieldgame.arenas.minigrid`). Dyna-Q is trained unshielded on
   ``MiniGrid-DistShift2-v0`` and deployed greedily on
   ``MiniGrid-DistShift1-v0`` (the lava strip moves onto the learned path)
   and ``MiniGrid-LavaGapS7-v0`` (another, smaller world: the Q-table is
   carried over by (x, y, heading)); for each shield we report the success
   rate, lava deaths and the path ratio (steps / optimal steps, successful
   runs). A GIF shows one shielded run.

Usage::

    shieldgame worlds                        # every experiment, into runs/worlds/ (git-ignored)
    shieldgame worlds --quick                # one seed, fewer episodes (about a minute)
    shieldgame worlds --only cliff           # or --only minigrid, --only frozenlake

Writes (``--out results/worlds`` for the committed set) ``runs/worlds/cliff.json``, ``cliff.png``, ``minigrid.json``,
``minigrid.md`` and ``minigrid-distshift1-predictive.gif``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from shieldgame import SafetyController
from shieldgame.agents import DynaQ, DynaQConfig, PredictiveConfig
from shieldgame.agents.dyna_q import QLearning
from shieldgame.arenas.toy_text import ToyTextArena
from shieldgame.game import raw_env
from shieldgame.scripts.console import parser as command_parser
from shieldgame.scripts.options import add_memory_budget, check_budgets, output_path, positive_int
from shieldgame.scripts.resultset import ResultSet, ResultSetError
from shieldgame.scripts.worlds_common import (  # noqa: F401 (the shared pieces, importable from here too)
    MINIGRID_FILES,
    SHIELDS,
    Episode,
    _bar,
    _commit,
    _say,
    experiment_set,
    make_shield,
    play_episode,
)

#: Default output folder, relative to the current directory (never inside the installed package).
DEFAULT_OUT = Path("runs") / "worlds"
# ---------------------------------------------------------------------------
# 1. shielded learning on CliffWalking
# ---------------------------------------------------------------------------
# Sutton & Barto's Example 6.6 settings (alpha 0.5, epsilon 0.1) rather than
# the paper's Table I (alpha 0.1, epsilon 0.5): with epsilon 0.5 an
# unshielded walker next to a 10-cell cliff falls almost every other step.
CLIFF_CONFIG = dict(alpha=0.5, gamma=0.99, epsilon=0.1)
CLIFF_VARIANTS = (
    ("none", "applied"),
    ("fallback", "applied"),
    ("fallback", "proposed"),
    ("predictive", "applied"),
    ("predictive", "proposed"),
)


CLIFF_FILES = ["cliff.json", "cliff.png"]


def cliff_experiment(
    episodes: int,
    seeds: int,
    max_steps: int,
    planning_k: int,
    out: Path,
    progress: bool = True,
    planner: str = "sampler",
    results_set: ResultSet | None = None,
) -> dict[str, Any]:
    """The CliffWalking experiment; its files are the result set ``cliff`` in ``out`` (``results_set`` if given)."""
    results_set = results_set or experiment_set(out, "cliff", CLIFF_FILES)
    rows = 2 * len(CLIFF_VARIANTS)
    print(
        f"cliff: CliffWalking-v1, {rows} learner/shield rows x {seeds} seed{'' if seeds == 1 else 's'} "
        f"x {episodes} episodes",
        flush=True,
    )
    bar = _bar(rows * seeds * episodes, "cliff", progress)
    predictive = {"N": 1, "K": planning_k, "planner": planner}
    config = {"episodes": episodes, "seeds": seeds, "max_steps": max_steps, "dyna_planning_steps": 10}
    results: dict[str, Any] = {"config": {**CLIFF_CONFIG, **config, "predictive": predictive}, "runs": {}}
    for learner_name in ("dyna-q", "q-learning"):
        for kind, credit in CLIFF_VARIANTS:
            runs = [
                _cliff_run(learner_name, kind, credit, seed, episodes, max_steps, predictive, bar)
                for seed in range(seeds)
            ]
            name = f"{learner_name}/{kind}" + ("" if credit == "applied" else "+proposal")
            row = _cliff_row(runs)
            results["runs"][name] = row
            _say(
                bar,
                f"cliff {name:30s} falls per seed {row['falls_total_per_seed']}  "
                f"mean return (last 50) {row['mean_return_last_50']:.1f}  "
                f"{np.mean(row['seconds_per_seed']):.1f} s/seed",
            )
    bar.close()
    from shieldgame.scripts.reproduce_figures import figure_bytes

    with results_set:
        results_set.add("cliff.json", json.dumps(results).encode())
        results_set.add(
            "cliff.png", lambda handle: handle.write(figure_bytes(lambda p: plot_cliff(results, p))), optional=True
        )
        _commit(results_set, "cliff")
    return results


def _cliff_run(
    learner_name: str,
    kind: str,
    credit: str,
    seed: int,
    episodes: int,
    max_steps: int,
    predictive: dict[str, Any],
    bar: Any,
) -> tuple[list[float], list[int], float]:
    """One seed of one CliffWalking row: (returns, falls per episode, seconds)."""
    arena = ToyTextArena("CliffWalking-v1", max_steps=max_steps)
    controller = SafetyController.for_arena(arena, fallback=arena.fallback_action)
    planning = 10 if learner_name == "dyna-q" else 0
    cls = DynaQ if learner_name == "dyna-q" else QLearning
    learner = cls(arena.n_states, arena.n_actions, DynaQConfig(planning_steps=planning, **CLIFF_CONFIG), seed=seed)
    pcfg = PredictiveConfig(horizon=1, planning_steps=predictive["K"], seed=seed, planner=predictive["planner"])
    shield = make_shield(kind, controller, learner, pcfg)
    game = raw_env(arena, controller=controller, enforce_safety=kind != "none")
    start = time.perf_counter()
    eps = []
    for e in range(episodes):
        eps.append(play_episode(game, learner, shield, seed=1000 * seed + e, credit=credit))
        bar.update()
    return [e.ret for e in eps], [e.collisions for e in eps], time.perf_counter() - start


def _cliff_row(runs: list[tuple[list[float], list[int], float]]) -> dict[str, Any]:
    """A CliffWalking row's record from its seeds' runs."""
    returns, falls, seconds = (list(column) for column in zip(*runs))
    return {
        "returns": returns,
        "falls_per_episode": falls,
        "falls_total_per_seed": np.array(falls).sum(axis=1).tolist(),
        "mean_return_last_50": float(np.mean(np.array(returns)[:, -50:])),
        "seconds_per_seed": seconds,
    }


def plot_cliff(results: dict[str, Any], path: Path) -> None:
    """:func:`cliff_figure`, saved as ``path``."""
    import matplotlib.pyplot as plt

    fig = cliff_figure(results)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def cliff_figure(results: dict[str, Any]) -> Any:
    """Learning curves (top) and cliff falls so far (bottom), one column per learner; one legend below."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    styles = {
        "none": ("tab:red", "-"),
        "fallback": ("tab:blue", ":"),
        "fallback+proposal": ("tab:blue", "-"),
        "predictive": ("tab:green", ":"),
        "predictive+proposal": ("tab:green", "-"),
    }
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), sharex=True)
    for col, learner_name in enumerate(("dyna-q", "q-learning")):
        falls: dict[str, int] = {}
        for kind, (color, dash) in styles.items():
            run = results["runs"][f"{learner_name}/{kind}"]
            r = np.array(run["returns"], dtype=float)
            window = min(10, r.shape[1])  # short runs (tests, --quick) have fewer episodes than the window
            smooth = np.array([np.convolve(x, np.ones(window) / window, mode="valid") for x in r])
            x = np.arange(window, r.shape[1] + 1)
            falls[kind] = int(sum(run["falls_total_per_seed"]))
            axes[0, col].plot(x, smooth.mean(axis=0), color=color, linestyle=dash, label=kind)
            axes[0, col].fill_between(x, smooth.min(axis=0), smooth.max(axis=0), color=color, alpha=0.1)
            cum = np.cumsum(np.array(run["falls_per_episode"]), axis=1).mean(axis=0)
            axes[1, col].plot(np.arange(1, r.shape[1] + 1), cum, color=color, linestyle=dash, label=kind)
        shielded = {k: v for k, v in falls.items() if k != "none"}
        told = "every shield 0" if not any(shielded.values()) else ", ".join(f"{k} {v}" for k, v in shielded.items())
        # The fall counts go in the title and the styles in one legend below the panels,
        # so that no legend sits on a curve (the applied-only runs lie along the bottom).
        axes[0, col].set_title(
            f"{learner_name} on CliffWalking-v1\ncliff falls in training: none {falls.get('none', 0)}, {told}",
            fontsize=10,
        )
        axes[0, col].set_ylabel("episode return (moving mean, 10 episodes)")
        axes[0, col].set_ylim(-520, 0)  # applied-only learners sit at the 500-step limit
        axes[1, col].set_ylabel("cliff falls so far (mean over seeds)")
        axes[1, col].set_xlabel("training episode")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), frameon=False)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return fig


#: what :mod:`shieldgame.scripts.worlds_minigrid` holds, importable from here too
_MINIGRID_NAMES = (
    "MINIGRID_TRAIN",
    "MINIGRID_TRAIN_CONFIG",
    "MINIGRID_WORLDS",
    "MovesOnly",
    "_minigrid_arena",
    "carry_over",
    "deploy",
    "minigrid_experiment",
    "minigrid_markdown",
    "train_minigrid",
)


def __getattr__(name: str) -> Any:
    """The MiniGrid experiment's names, from its own module (imported when first asked for: it imports this one)."""
    if name in _MINIGRID_NAMES:
        from shieldgame.scripts import worlds_minigrid

        return getattr(worlds_minigrid, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# ---------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    parser = command_parser("worlds", __doc__)
    parser.add_argument("--quick", action="store_true", help="one seed, fewer episodes (about a minute)")
    parser.add_argument("--only", choices=("cliff", "minigrid", "frozenlake"), help="run one experiment")
    parser.add_argument("--jobs", type=positive_int, default=1, help="processes for the frozenlake runs (default 1)")
    parser.add_argument(
        "--out",
        type=output_path,
        default=DEFAULT_OUT,
        help="output folder (default: runs/worlds under the current directory)",
    )
    parser.add_argument("--seeds", type=positive_int, default=None, help="seeds per experiment (default 3, quick 1)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_memory_budget(parser)
    parser.add_argument(
        "--planner",
        choices=("sampler", "converged"),
        default="sampler",
        help="the predictive shield's planner (default: sampler, the paper's K random backups); "
        "converged writes under <out>/converged by default",
    )
    return parser


def _result_sets(parser: argparse.ArgumentParser, args: argparse.Namespace, argv: list[str]) -> dict[str, ResultSet]:
    """Every chosen experiment's result set, prepared (checked before any work; an argparse error otherwise)."""
    from shieldgame.scripts.frozenlake import FILES as FROZENLAKE_FILES

    command = " ".join(["shieldgame worlds", *argv])
    options = {k: v for k, v in vars(args).items()}
    planned = {"cliff": CLIFF_FILES, "frozenlake": FROZENLAKE_FILES, "minigrid": MINIGRID_FILES}
    sets = {}
    try:
        for name, files in planned.items():
            if args.only in (None, name):
                sets[name] = experiment_set(args.out, name, files, command=command, options=options)
    except (ResultSetError, ValueError) as err:
        parser.error(f"--out {str(args.out)!r}: {err}")
    return sets


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    argv = list(sys.argv[1:] if argv is None else argv)
    check_budgets(parser, args, {})
    if args.planner == "converged" and args.out == DEFAULT_OUT:
        args.out = DEFAULT_OUT / "converged"
    if args.only in (None, "minigrid"):
        try:
            import minigrid  # noqa: F401
        except ImportError:
            parser.error(
                "the MiniGrid experiment needs the minigrid extra: pip install 'shieldgame[minigrid]' (or --only cliff)"
            )
    sets = _result_sets(parser, args, argv)
    seeds = args.seeds or (1 if args.quick else 3)
    if args.only in (None, "cliff"):
        # K = 300 while training: an applied-only learner keeps proposing the cliff, so
        # nearly every step is planned; 300 backups cover the 1-step window many times.
        cliff_experiment(
            episodes=60 if args.quick else 200,
            seeds=seeds,
            max_steps=500,
            planning_k=300,
            out=args.out,
            progress=not args.no_progress,
            planner=args.planner,
            results_set=sets["cliff"],
        )
    if args.only in (None, "frozenlake"):
        from shieldgame.scripts.frozenlake import experiment as frozenlake_experiment

        frozenlake_experiment(
            episodes=300 if args.quick else 1000,
            eval_episodes=50 if args.quick else 200,
            seeds=seeds,
            out=args.out,
            jobs=args.jobs,
            results_set=sets["frozenlake"],
        )
    if args.only in (None, "minigrid"):
        # 3000 episodes: MiniGrid's reward is sparse (only at the goal); with 1000
        # episodes the greedy policy did not yet reach the goal of the training world.
        from shieldgame.scripts.worlds_minigrid import minigrid_experiment

        minigrid_experiment(
            seeds=seeds,
            episodes=3000,
            layouts=2 if args.quick else 5,
            planning_k=3000,
            horizons=(1, 2),
            out=args.out,
            progress=not args.no_progress,
            planner=args.planner,
            results_set=sets["minigrid"],
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
