"""The command line of ``shieldgame learn``: its options and the plan (budget, runs, recorded options) they make."""

from __future__ import annotations

import argparse
from dataclasses import asdict
from pathlib import Path
from typing import Any, Callable

import numpy as np

from shieldgame.credit import CREDITS
from shieldgame.scripts import learn_grid as learn
from shieldgame.scripts.console import parser as command_parser
from shieldgame.scripts.learn_worlds import WORLDS
from shieldgame.scripts.options import add_memory_budget, check_budgets, comma_list, output_path, positive_int

DEFAULT_OUT = Path("runs") / "learn"
#: the smoke subset: what CI runs (a few seconds of learning per run)
SMOKE_WORLDS = ("cliff",)
SMOKE_LEARNERS = ("dyna-q", "q-learning", "sb3-dqn")


def _parser(doc: str | None) -> argparse.ArgumentParser:
    parser = command_parser("learn", doc)
    parser.add_argument(
        "--smoke",
        action="store_true",
        help="CI's subset: one seed, short budgets, dyna-q, q-learning and sb3-dqn on cliff",
    )
    parser.add_argument("--seeds", type=positive_int, default=None, help="seeds per cell (default 5, smoke 1)")
    parser.add_argument("--worlds", type=comma_list(_one_of(WORLDS, "world"), "worlds"), default=None)
    parser.add_argument("--learners", type=comma_list(_one_of(learn.LEARNERS, "learner"), "learners"), default=None)
    parser.add_argument(
        "--shields", type=comma_list(_one_of(learn.SHIELDS, "shield"), "shields"), default=learn.SHIELDS
    )
    parser.add_argument("--credits", type=comma_list(_one_of(CREDITS, "credit"), "credit rules"), default=CREDITS)
    parser.add_argument(
        "--predictive-credits",
        type=comma_list(_one_of(CREDITS, "credit"), "credit rules"),
        default=None,
        help="the predictive shield's credit rules (default: --credits)",
    )
    parser.add_argument("--checkpoints", type=positive_int, default=None, help="greedy deployments while learning")
    parser.add_argument("--episodes", type=positive_int, default=None, help="episodes of the play() learners")
    parser.add_argument("--lake-episodes", type=positive_int, default=None, help="their episodes on the lake")
    parser.add_argument("--qnetwork-episodes", type=positive_int, default=None, help="episodes of the Q-network")
    parser.add_argument("--sb3-steps", type=positive_int, default=None, help="steps of the SB3 learners")
    parser.add_argument(
        "--learner-options",
        type=comma_list(_option, "NAME=NUMBER options"),
        default=(),
        help="config overrides of dyna-q, q-learning and qnetwork, e.g. alpha=0.5,epsilon=0.1",
    )
    parser.add_argument("--jobs", type=positive_int, default=1, help="processes running the runs (default 1)")
    parser.add_argument(
        "--out",
        type=output_path,
        default=DEFAULT_OUT,
        help="output folder (default: runs/learn under the current directory)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no line per run")
    parser.add_argument(
        "--from",
        dest="sources",
        type=comma_list(Path, "result set folders"),
        default=(),
        help="run nothing: one set of the runs of these learn result sets (their table and curves together); "
        "FOLDER@LEARNER takes one learner's runs of a set",
    )
    parser.add_argument(
        "--adapters",
        action="store_true",
        help="measure the adapters' planner settings instead (SB3 DQN and a torch DQN, deployed)",
    )
    add_memory_budget(parser)
    return parser


def parse(argv: list[str] | None, doc: str | None) -> tuple[argparse.ArgumentParser, argparse.Namespace]:
    """The parser (its help from ``doc``) and the parsed ``argv`` (an argparse error exits with status 2)."""
    parser = _parser(doc)
    args = parser.parse_args(argv)
    check_budgets(parser, args, {})
    return parser, args


def _option(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        number = float(value)
    except ValueError:
        number = float("nan")
    if not sep or not name or not np.isfinite(number):
        raise argparse.ArgumentTypeError(f"expected NAME=NUMBER, got {text!r}")
    return name, int(number) if number.is_integer() and "." not in value else number


def _one_of(options: tuple[str, ...], what: str) -> Callable[[str], str]:
    def parse_one(text: str) -> str:
        if text not in options:
            raise argparse.ArgumentTypeError(f"unknown {what} {text!r}; known: {', '.join(options)}")
        return text

    return parse_one


def plan(args: argparse.Namespace) -> tuple[Any, list[Any], dict[str, Any]]:
    """The budget, the runs and the recorded options of the command line ``args``."""
    budget = learn.SMOKE if args.smoke else learn.Budget()
    given = {
        "episodes": args.episodes,
        "lake_episodes": args.lake_episodes,
        "qnetwork_episodes": args.qnetwork_episodes,
        "sb3_steps": args.sb3_steps,
        "checkpoints": args.checkpoints,
    }
    overrides = {k: v for k, v in given.items() if v is not None}
    budget = learn.Budget(**{**asdict(budget), **overrides, "learner_options": tuple(args.learner_options)})
    worlds = args.worlds or (SMOKE_WORLDS if args.smoke else WORLDS)
    learners = args.learners or (SMOKE_LEARNERS if args.smoke else learn.LEARNERS)
    seeds = args.seeds or (1 if args.smoke else 5)
    options = {
        "budget": asdict(budget),
        "worlds": worlds,
        "learners": learners,
        "shields": args.shields,
        "credits": args.credits,
        "predictive_credits": args.predictive_credits,
        "seeds": seeds,
        "jobs": args.jobs,
    }
    return budget, learn.grid(worlds, learners, args.shields, args.credits, seeds, args.predictive_credits), options
