"""Train a learner in an arena; write a checkpoint and a learning-curve plot.

    python scripts/train.py --learner dyna-q --arena paper-obstacle --phase train --seed 0 --out runs/obstacle

Writes ``<out>/<learner>-<arena>-<phase>-seed<seed>.npz`` (``.pt`` for the
Q-network) and ``...-curve.png`` (episode return and steps per episode).
Built from the public API only: :func:`agents.make_learner` and :func:`arenas.make`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import arenas
from agents import learner_names, make_learner

TRAINABLE = ("dyna-q", "q-learning", "qnetwork")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--learner", choices=[n for n in TRAINABLE if n in learner_names()], default="dyna-q")
    parser.add_argument("--arena", default="paper-obstacle", help=f"one of: {', '.join(arenas.names())}")
    parser.add_argument("--phase", choices=["train", "test"], default="train")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=None, help="default: the learner's config (2000 for Dyna-Q)")
    parser.add_argument("--planning-steps", type=int, default=None, help="Dyna-Q planning steps (default 10)")
    parser.add_argument("--out", type=Path, default=Path("runs"))
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    if args.arena not in arenas.names():
        parser.error(f"unknown arena {args.arena!r}; known arenas: {', '.join(arenas.names())}")
    if args.episodes is not None and args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.planning_steps is not None and args.learner != "dyna-q":
        parser.error("--planning-steps applies to --learner dyna-q only")
    return args


def plot_curve(returns: np.ndarray, steps: np.ndarray, path: Path, title: str) -> None:
    """Episode return and steps per episode, raw and smoothed, one panel each."""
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
            ax.plot(episodes[window - 1:], np.convolve(values, kernel, mode="valid"), color="tab:blue",
                    label=f"mean of {window}")
            ax.legend(loc="best")
        ax.set_ylabel(label)
    bottom.set_yscale("log")
    bottom.set_xlabel("episode")
    top.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    arena = arenas.make(args.arena, phase=args.phase)
    options = {} if args.planning_steps is None else {"planning_steps": args.planning_steps}
    learner = make_learner(args.learner, arena, seed=args.seed, **options)
    result = learner.train(arena, seed=args.seed, episodes=args.episodes, progress=not args.no_progress)
    args.out.mkdir(parents=True, exist_ok=True)
    stem = f"{args.learner}-{args.arena}-{args.phase}-seed{args.seed}"
    checkpoint = args.out / f"{stem}{'.pt' if args.learner == 'qnetwork' else '.npz'}"
    learner.save(checkpoint)
    curve = args.out / f"{stem}-curve.png"
    plot_curve(result.returns, result.steps, curve, f"{args.learner} on {args.arena} ({args.phase}), seed {args.seed}")
    print(
        f"{result.episodes} episodes, {result.env_steps} env steps, {result.updates} updates in {result.seconds:.3f} s; "
        f"last return {result.returns[-1]:.0f}, last steps {result.steps[-1]}"
    )
    print(f"checkpoint: {checkpoint}\ncurve: {curve}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
