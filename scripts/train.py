"""Train a learner in an arena; write a checkpoint and a learning-curve plot.

    python scripts/train.py --learner dyna-q --arena paper-obstacle --phase train --seed 0 --out runs/obstacle

Writes ``<out>/<learner>-<arena>-<phase>-seed<seed>.npz`` (``.pt`` for the
Q-network) and ``...-curve.png`` (episode return and steps per episode).
Built from the public API only: :func:`shieldgame.agents.make_learner` and :func:`shieldgame.arenas.make`. ``--arena`` also
takes Gymnasium toy_text and MiniGrid ids (``CliffWalking-v1``, ``MiniGrid-LavaGapS7-v0``).

Durable runs: ``--checkpoint-every E`` also writes the checkpoint
(atomically, over the previous one) after every E episodes, with the
learner's training state (PRNG state, planning order; for the Q-network also
the target network, Adam state and replay buffer) and the episodes done. After an interruption, the
same command with ``--resume`` continues from that checkpoint and ends with
the same Q-table (or network) and sample model, bit for bit, as a run that was never
interrupted (the options must match the interrupted run; a mismatch is refused).

    python scripts/train.py --learner dyna-q --episodes 2000 --checkpoint-every 100 --out runs/a
    python scripts/train.py --learner dyna-q --episodes 2000 --checkpoint-every 100 --out runs/a --resume
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path
from typing import Any

import numpy as np

from shieldgame.agents import make_learner
from shieldgame.agents.registry import learner_names
from shieldgame.scripts import arena_ids
from shieldgame.scripts.console import parser as command_parser
from shieldgame.scripts.console import require_extra
from shieldgame.scripts.options import (
    add_memory_budget,
    check_budgets,
    non_negative_int,
    output_path,
    positive_int,
    seed,
)
from shieldgame.scripts.resultset import ResultSet, ResultSetError, check_output

TRAINABLE = ("dyna-q", "q-learning", "qnetwork")
#: learners whose checkpoints carry the training state (--resume, --checkpoint-every)
RESUMABLE = ("dyna-q", "q-learning", "qnetwork")
#: fault injection for the tests: kill this process (SIGKILL, no clean-up) right after the n-th periodic checkpoint
_KILL_AFTER_ENV = "SHIELDGAME_TRAIN_KILL_AFTER_CHECKPOINTS"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = command_parser("train", __doc__)
    parser.add_argument(
        "--learner",
        choices=[n for n in TRAINABLE if n in learner_names()],
        default="dyna-q",
        help="the learner to train (default: %(default)s)",
    )
    parser.add_argument("--arena", default="paper-obstacle", help=f"{arena_ids.ARENA_HELP} (default: %(default)s)")
    parser.add_argument(
        "--phase",
        choices=["train", "test"],
        default="train",
        help="the arena's phase to train in (default: %(default)s)",
    )
    parser.add_argument("--seed", type=seed, default=0, help="seed of the learner and the arena (default: %(default)s)")
    parser.add_argument(
        "--episodes", type=positive_int, default=None, help="default: the learner's config (2000 for Dyna-Q)"
    )
    parser.add_argument(
        "--planning-steps", type=non_negative_int, default=None, help="Dyna-Q planning steps (default 10)"
    )
    parser.add_argument(
        "--out",
        type=output_path,
        default=Path("runs"),
        help="folder for the checkpoint and the curve (default: %(default)s)",
    )
    parser.add_argument(
        "--checkpoint-every",
        type=positive_int,
        default=None,
        metavar="E",
        help="also write the checkpoint every E episodes",
    )
    parser.add_argument(
        "--resume", action="store_true", help="continue from the checkpoint in --out written by the same command"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_memory_budget(parser)
    args = parser.parse_args(argv)
    problem = arena_ids.check(args.arena)
    if problem:
        parser.error(problem)
    if args.learner == "qnetwork":
        require_extra("torch", "torch", command="train", what="--learner qnetwork")
    if args.planning_steps is not None and args.learner != "dyna-q":
        parser.error("--planning-steps applies to --learner dyna-q only")
    if args.learner not in RESUMABLE and (args.resume or args.checkpoint_every is not None):
        parser.error(f"--resume and --checkpoint-every apply to {', '.join(RESUMABLE)} only")
    # the learning curves hold a float64 return and an int64 step count per episode
    check_budgets(parser, args, {"--episodes": (args.episodes, 16, "the learning curves")})
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {str(args.out)!r} exists and is not a directory")
    args.argv = list(sys.argv[1:] if argv is None else argv)
    try:  # fail now, not after the training
        result_set(args).prepare()
    except ResultSetError as err:
        parser.error(f"--out {str(args.out)!r}: {err}")
    return args


def result_set(args: argparse.Namespace) -> ResultSet:
    """The run's result set: the checkpoint and the curve, under the stem's name."""
    stem = _stem(args)
    options = {k: v for k, v in vars(args).items() if k != "argv"}
    return ResultSet(
        args.out,
        stem,
        command=" ".join(["shieldgame train", *args.argv]),
        options=options,
        files=[_checkpoint_name(args), f"{stem}-curve.png"],
    )


def _checkpoint_name(args: argparse.Namespace) -> str:
    return f"{_stem(args)}{'.pt' if args.learner == 'qnetwork' else '.npz'}"


def plot_curve(returns: np.ndarray, steps: np.ndarray, out: Any, title: str) -> None:
    """Episode return and steps per episode, raw and smoothed, one panel each, as PNG to ``out`` (a binary file)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    episodes = np.arange(1, len(returns) + 1)
    window = max(1, len(returns) // 50)
    kernel = np.ones(window) / window
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    for ax, values, label in ((top, returns, "episode return"), (bottom, steps, "steps per episode")):
        ax.plot(episodes, values, lw=0.5, alpha=0.4, color="tab:blue")
        if window > 1:
            ax.plot(
                episodes[window - 1 :],
                np.convolve(values, kernel, mode="valid"),
                color="tab:blue",
                label=f"mean of {window}",
            )
            ax.legend(loc="best")
        ax.set_ylabel(label)
    if len(steps) and np.min(steps) > 0:  # a log axis needs positive values
        bottom.set_yscale("log")
    bottom.set_xlabel("episode")
    top.set_title(title)
    fig.tight_layout()
    try:
        fig.savefig(out, format="png", dpi=120)
    finally:
        plt.close(fig)


def _stem(args: argparse.Namespace) -> str:
    return f"{args.learner}-{args.arena}-{args.phase}-seed{args.seed}"


def _progress(args: argparse.Namespace, learner: Any, done: int, total: int) -> dict[str, Any]:
    """What a resumed run must agree on, and how far the run got."""
    return {
        "learner": args.learner,
        "arena": args.arena,
        "phase": args.phase,
        "seed": args.seed,
        "config": learner.config.to_dict(),
        "episodes": total,
        "episodes_done": done,
    }


def _resume(
    args: argparse.Namespace, checkpoint: Path, arena: Any, fresh: Any, total: int
) -> tuple[Any, int, list, list]:
    """The learner and curves from ``checkpoint``; SystemExit(2) with the reason if it cannot be continued."""
    from shieldgame.agents.checkpoint import CheckpointError

    cls = type(fresh)
    try:
        # a checkpoint of a finished run must still match its set's manifest; one without a
        # manifest is an interrupted run's, which is what --resume is for
        check_output(checkpoint)
    except ResultSetError as err:
        _fail(f"cannot resume: {err}")
    try:
        learner = cls.load(checkpoint, arena=arena)
    except (CheckpointError, FileNotFoundError) as err:
        _fail(f"cannot resume: {err}")
    state = learner.resume_state
    progress = (state or {}).get("progress")
    if not isinstance(progress, dict):
        _fail(
            f"cannot resume: {checkpoint} has no training progress (written without --checkpoint-every "
            "or by an older version); start again without --resume"
        )
    expected = _progress(args, fresh, 0, total)
    diffs = [
        f"{k}: checkpoint {progress.get(k)!r}, now {v!r}"
        for k, v in expected.items()
        if k != "episodes_done" and progress.get(k) != v
    ]
    if diffs:
        _fail(f"cannot resume {checkpoint}: it was written with other options ({'; '.join(diffs)})")
    done = progress.get("episodes_done")
    curves = state.get("curves", {})
    returns, steps = curves.get("returns"), curves.get("steps")
    if (
        not isinstance(done, int)
        or not 0 <= done <= total
        or returns is None
        or steps is None
        or len(returns) != done
        or len(steps) != done
    ):
        _fail(f"cannot resume: {checkpoint} has inconsistent progress (episodes_done {done!r})")
    return learner, done, [np.asarray(returns, dtype=np.float64)], [np.asarray(steps, dtype=np.int64)]


def _fail(message: str) -> None:
    print(f"shieldgame train: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def _start(
    args: argparse.Namespace, checkpoint: Path, arena: Any, learner: Any, total: int
) -> tuple[Any, int, list[np.ndarray], list[np.ndarray]]:
    """The learner, episodes done and curves to go on from: the checkpoint's with ``--resume``, else a fresh start."""
    if args.resume and checkpoint.is_file():
        learner, done, returns, steps = _resume(args, checkpoint, arena, learner, total)
        print(f"resuming {checkpoint} at episode {done} of {total}")
        return learner, done, returns, steps
    if args.resume:
        print(f"no checkpoint at {checkpoint} to resume; starting from episode 0")
    return learner, 0, [], []


def _train(
    args: argparse.Namespace,
    learner: Any,
    arena: Any,
    results: ResultSet,
    checkpoint: Path,
    done: int,
    total: int,
    returns: list[np.ndarray],
    steps: list[np.ndarray],
) -> tuple[int, float]:
    """Train up to ``total`` episodes in segments of ``--checkpoint-every``, extending the curves; (done, seconds)."""
    every = args.checkpoint_every or total
    kill_after = int(os.environ.get(_KILL_AFTER_ENV, "0") or 0)
    written = 0
    seconds = 0.0
    while done < total:
        n = min(every, total - done)
        # The first segment seeds the learner; later ones (and a resumed run) continue its
        # PRNG stream, so segmenting never changes the result.
        result = learner.train(arena, seed=args.seed if done == 0 else None, episodes=n, progress=not args.no_progress)
        returns.append(result.returns)
        steps.append(result.steps)
        seconds += result.seconds
        done += n
        if args.checkpoint_every is not None and done < total:
            results.replace_now(checkpoint.name, lambda path: _save(learner, path, args, done, total, returns, steps))
            written += 1
            if kill_after and written >= kill_after:
                os.kill(os.getpid(), signal.SIGKILL)  # an interruption, not a shutdown: nothing else runs
    return done, seconds


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    arena = arena_ids.make(args.arena, phase=args.phase)
    options = {} if args.planning_steps is None else {"planning_steps": args.planning_steps}
    learner = make_learner(args.learner, arena, seed=args.seed, **options)
    total = learner.config.episodes if args.episodes is None else args.episodes
    stem = _stem(args)
    results = result_set(args)
    checkpoint = args.out / _checkpoint_name(args)
    curve = args.out / f"{stem}-curve.png"
    learner, done, returns, steps = _start(args, checkpoint, arena, learner, total)
    with results:
        done, seconds = _train(args, learner, arena, results, checkpoint, done, total, returns, steps)
        all_returns = np.concatenate(returns) if returns else np.zeros(0)
        all_steps = np.concatenate(steps) if steps else np.zeros(0, dtype=np.int64)
        results.add_file(checkpoint.name, lambda path: _save(learner, path, args, done, total, returns, steps))
        results.add(
            curve.name,
            lambda handle: plot_curve(
                all_returns, all_steps, handle, f"{args.learner} on {args.arena} ({args.phase}), seed {args.seed}"
            ),
            optional=True,
        )
        results.commit()
    last = f"last return {all_returns[-1]:.0f}, last steps {all_steps[-1]}" if len(all_returns) else "no episodes"
    env_steps = getattr(learner, "env_steps", getattr(learner, "global_step", 0))
    print(f"{len(all_returns)} episodes, {env_steps} env steps, {learner.updates} updates in {seconds:.3f} s; {last}")
    print(f"checkpoint: {checkpoint}\ncurve: {curve if curve.name not in results.failed else '(failed)'}")
    print(f"manifest: {results.manifest}")
    return 1 if results.failed else 0


def _save(
    learner: Any,
    path: Path,
    args: argparse.Namespace,
    done: int,
    total: int,
    returns: list[np.ndarray],
    steps: list[np.ndarray],
) -> None:
    if args.learner not in RESUMABLE:
        learner.save(path)
        return
    learner.save(
        path,
        progress=_progress(args, learner, done, total),
        curves={
            "returns": np.concatenate(returns) if returns else np.zeros(0),
            "steps": np.concatenate(steps) if steps else np.zeros(0, dtype=np.int64),
        },
    )


if __name__ == "__main__":
    sys.exit(main())
