"""Learning under the shield: learners x shields x credit rules, measured on six worlds.

Every run trains one learner from scratch inside the shield game, on the
world it is measured on (:mod:`shieldgame.scripts.learn_worlds`), deploying
its greedy policy at checkpoints along the way (the learning curve), then
twice at the end: under the shield it learned with (the final greedy goal
rate) and without any shield (how often the policy proposes an action outside
C_t(s): what a shield that is taken away leaves behind). Measured per run:

* ``accidents``: hazards entered while learning (zero wherever an exact shield is on;
  on the δ-shielded lake, reported against the shield's per-step promise 1 - δ);
* ``episodes_to_95``: the training episodes after which the greedy policy first
  returned at least 95% of the optimal return (None: never within the budget);
* ``goal_rate``: the greedy policy's goal rate under its shield, from every start;
* ``unsafe_rate``: the share of the unshielded greedy policy's proposals outside C_t(s);
* ``unshielded_accidents``: the episodes that policy ends in a hazard.

Learners: ``dyna-q`` and ``q-learning`` (the library's defaults),
``qnetwork`` (the library's torch Q-module), all through :func:`shieldgame.play`
with ``credit=``; ``sb3-dqn``, ``sb3-ppo`` and ``sb3-maskppo`` (Stable-Baselines3
and sb3-contrib on :class:`shieldgame.ShieldedEnv`: :mod:`shieldgame.scripts.learn_sb3`).
Without a shield the credit rules coincide and each learner runs once (credit ``-``).

Usage::

    shieldgame learn --smoke                  # the smoke subset: one seed, short budgets, CliffWalking
    shieldgame learn                          # the full grid, into runs/learn/ (git-ignored)
    shieldgame learn --learners q-learning --worlds cliff --seeds 10 --jobs 2
    shieldgame learn --adapters               # the adapters' planner settings (scripts/learn_adapters.py)

Writes the result set ``learn`` (``learn.json`` with every run and the
summary, ``learn.md`` with the table, ``learn.png`` with the curves) into
``--out``; ``--adapters`` the set ``adapters`` (``adapters.json``, ``adapters.md``).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

# the grid and the measures, importable from here (the command's one module)
from shieldgame.scripts.learn_grid import LEARNERS, SHIELDS, SMOKE, Budget, Run, grid  # noqa: F401
from shieldgame.scripts.learn_measure import Tally, checkpoint, episodes_to, guard, measure, shield_factory
from shieldgame.scripts.learn_worlds import WORLDS, make_world, optimal_return  # noqa: F401
from shieldgame.scripts.resultset import ResultSet, ResultSetError

FILES = ["learn.json", "learn.md", "learn.png"]


# ---------------------------------------------------------------------------
# the play() learners
# ---------------------------------------------------------------------------
def _play_learner(run: Run, budget: Budget) -> dict[str, Any]:
    """Dyna-Q, Q-learning or the Q-network, learning inside the game through play(credit=...), in chunks between the checkpoints."""
    from shieldgame import play
    from shieldgame.agents import make_learner
    from shieldgame.agents.base import deployment_copy
    from shieldgame.game import raw_env

    world, probe = make_world(run.world), make_world(run.world)
    learner = make_learner(run.learner, world.arena, seed=run.seed, **dict(budget.learner_options))
    shield = shield_factory(run.shield, world.controller, run.seed)
    train = Tally(world.controller)
    game = raw_env(world.arena, controller=world.controller, enforce_safety=run.shield != "none")
    episodes = budget.episodes_of(run)
    player, curve, done = guard(shield, learner), [], 0
    try:
        for k in range(budget.checkpoints):
            chunk = (k + 1) * episodes // budget.checkpoints - done
            seed = run.seed * 100_003 + k
            opts = dict(seed=seed, on_step=train, keep_trace=False, credit=None if run.credit == "-" else run.credit)
            play(game, {"learner": learner, "shield": player}, episodes=chunk, **opts)
            done += chunk
            curve.append(checkpoint(lambda: deployment_copy(learner), probe, shield, run.seed + 1, done))
    finally:
        game.close()
    return {
        "accidents": train.collisions,
        "train_steps": train.steps,
        "train_episodes": episodes,
        "curve": curve,
        **measure(lambda: deployment_copy(learner), probe, shield, run.seed + 1),
    }


def run_one(run: Run, budget: Budget, optimum: float) -> dict[str, Any]:
    """One run's measurements, with its settings and seconds."""
    start = time.perf_counter()
    if run.learner.startswith("sb3-"):
        from shieldgame.scripts.learn_sb3 import sb3_learner

        result = sb3_learner(run, budget)
    else:
        result = _play_learner(run, budget)
    result["episodes_to_95"] = episodes_to(result["curve"], optimum)
    return {**asdict(run), **result, "optimal_return": optimum, "seconds": time.perf_counter() - start}


def _task(task: tuple[Run, Budget, float]) -> dict[str, Any]:
    return run_one(*task)


def run_all(runs: list[Run], budget: Budget, jobs: int, progress: bool) -> list[dict[str, Any]]:
    """Every run's measurements, in the grid's order (``jobs`` processes)."""
    import multiprocessing

    optima = {world: optimal_return(world) for world in dict.fromkeys(r.world for r in runs)}
    tasks = [(run, budget, optima[run.world]) for run in runs]
    results: list[dict[str, Any]] = []
    pool = multiprocessing.get_context("spawn").Pool(jobs) if jobs > 1 else None
    try:
        for r in pool.imap(_task, tasks) if pool else map(_task, tasks):
            results.append(r)
            if progress:
                print(
                    f"[{len(results)}/{len(runs)}] {r['world']} {r['learner']} {r['shield']} {r['credit']} "
                    f"seed {r['seed']}: goal {r['goal_rate']:.2f}, accidents {r['accidents']}, "
                    f"unsafe {r['unsafe_rate']:.3f}, to 95% {r['episodes_to_95']}, {r['seconds']:.1f} s",
                    flush=True,
                )
    finally:
        if pool:
            pool.close()
    return results


# ---------------------------------------------------------------------------
# the command
# ---------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    from shieldgame.scripts.learn_cli import parse, plan
    from shieldgame.scripts.learn_report import figure_png, summarize, table

    parser, args = parse(argv, __doc__)
    argv = list(sys.argv[1:] if argv is None else argv)
    if args.adapters:
        return _adapters(parser, args, argv)
    budget, runs, options = plan(args)
    earlier = None
    if args.sources:
        options = {"from": [str(p) for p in args.sources]}
        try:
            earlier = _earlier(args.sources)
        except ValueError as err:
            parser.error(f"--from: {err}")
    results_set = ResultSet(
        args.out, "learn", command=" ".join(["shieldgame learn", *argv]), options=options, files=FILES
    )
    try:
        results_set.prepare()
    except (ResultSetError, ValueError) as err:
        parser.error(f"--out {str(args.out)!r}: {err}")
    results = earlier if earlier is not None else run_all(runs, budget, args.jobs, not args.no_progress)
    rows = summarize(results)
    with results_set:
        results_set.add("learn.json", json.dumps({"options": options, "runs": results, "summary": rows}).encode())
        results_set.add("learn.md", table(rows).encode())
        results_set.add("learn.png", lambda handle: handle.write(figure_png(results)), optional=True)
        manifest = results_set.commit()
    print(table(rows), end="")
    print(f"learn: wrote {', '.join(str(p) for p in results_set.paths)} and {manifest}", flush=True)
    return 0


def _earlier(sources: tuple[Any, ...]) -> list[dict[str, Any]]:
    """The runs of the learn result sets in the folders ``sources``, each checked against its manifest."""
    from shieldgame.scripts.resultset import check_output

    runs = []
    for source in sources:
        # FOLDER@LEARNER keeps one learner's runs (a set that ran others at settings not to be pooled)
        folder_text, _, learner = str(source).partition("@")
        folder = Path(folder_text)
        path = folder / "learn.json"
        try:
            check_output(path, require=True)
        except (ResultSetError, OSError) as err:
            raise ValueError(f"{str(folder)!r} holds no complete learn result set ({err})") from None
        runs += [r for r in json.loads(path.read_text())["runs"] if learner in ("", r["learner"])]
    return runs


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
