"""Play against the shield in a browser: write the play page.

    shieldgame play --html play.html --arena paper-obstacle --phase test
    shieldgame play --html play.html --map my-map.txt --no-record

The student is the learner: on the page they propose moves with the arrow
keys or buttons, and the fallback shield answers at once, in the browser
(the page carries the arena's dynamics and the controller's a_safe tables for
every time step up to the constant tail; no server). The predictive shield
needs the planner and a learner's sample model, so the page shows its
answers for recorded episodes only: a Dyna-Q learner trained in the arena's
training phase (or in the arena itself when it has none), deployed greedily
from each start cell under each of ``--record`` (default: predictive-1).
Grid arenas: the shipped maps and mover arenas (``--arena``) or any map
file (``--map``, movers and timed hazards included); the page draws the
movers and the timed hazards at every step.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from shieldgame import arenas
from shieldgame.agents import make_learner
from shieldgame.arenas.catalog import phases
from shieldgame.scripts.console import parser as command_parser
from shieldgame.scripts.html_pages import method_list, play_page, record_methods
from shieldgame.scripts.options import (
    add_memory_budget,
    check_budgets,
    non_negative_int,
    output_path,
    planning_pairs,
    positive_int,
    probability,
    seed,
)
from shieldgame.scripts.page_worlds import PageWorld
from shieldgame.scripts.resultset import ResultSet, ResultSetError


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = command_parser("play", __doc__)
    parser.add_argument(
        "--html", type=output_path, required=True, help="write the play page here (one self-contained file)"
    )
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--arena",
        default=None,
        help=f"a shipped grid arena, one of: {', '.join(arenas.names())} (default: paper-obstacle)",
    )
    where.add_argument("--map", type=Path, default=None, help="a map file (the arenas.from_map format)")
    parser.add_argument("--phase", choices=["train", "test"], default="test", help="the phase of --arena to play")
    parser.add_argument(
        "--record",
        type=method_list,
        default=("predictive-1",),
        help="methods recorded from each start cell (default: predictive-1)",
    )
    parser.add_argument("--no-record", action="store_true", help="no recorded episodes (the live game only)")
    parser.add_argument(
        "--planning-steps", type=non_negative_int, default=3000, help="K of the recorded predictive shields"
    )
    parser.add_argument("--epsilon", type=probability, default=0.1, help="ε of the recorded predictive shields")
    parser.add_argument("--max-steps", type=positive_int, default=60, help="step limit of the recorded episodes")
    parser.add_argument("--seed", type=seed, default=0, help="seeds training and the recorded episodes")
    add_memory_budget(parser)
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    # the recorded predictive shields draw their K sampled pairs as one int64 array per planning decision
    check_budgets(parser, args, {"--planning-steps": planning_pairs(args.planning_steps)})
    from shieldgame import movers

    known = [*arenas.names(), *movers.names()]
    if args.arena is not None and args.arena not in known:
        parser.error(f"unknown arena {args.arena!r}; known arenas: {', '.join(known)}")
    if args.map is not None and not args.map.is_file():
        parser.error(f"--map {str(args.map)!r}: no such file")
    try:
        args.deploy, args.train = _arenas(args)
    except ValueError as err:
        parser.error(str(err))
    from shieldgame.arenas.grid import GridArena

    if not isinstance(getattr(args.deploy, "world", args.deploy), GridArena):
        parser.error(f"the play page draws grid arenas; {args.deploy!r} is not one")
    try:  # last, before any work: it makes the folder
        page_set(args).prepare()
    except (ResultSetError, ValueError) as err:
        parser.error(f"--html {str(args.html)!r}: {err}")
    return args


def page_set(args: argparse.Namespace) -> ResultSet:
    """The page's result set: the one HTML file, named after it."""
    options = {k: v for k, v in vars(args).items() if k not in ("argv", "deploy", "train")}
    return ResultSet(
        args.html.parent,
        args.html.stem,
        command=" ".join(["shieldgame play", *args.argv]),
        options=options,
        files=[args.html.name],
    )


def _arenas(args: argparse.Namespace) -> tuple[Any, Any]:
    """(the arena to play, the arena the recorded learner trains in): a grid, or a mover world and its grid."""
    from shieldgame import movers

    if args.map is not None:
        text = _map_text(args.map)
        deploy = movers.from_map(text, name=args.map.stem)
        return deploy, getattr(deploy, "world", deploy)
    name = args.arena or "paper-obstacle"
    if name in movers.names():
        return movers.make(name, args.phase), movers.make(name, "train")
    deploy = arenas.make(name, phase=args.phase)
    train = arenas.make(name, phase="train") if "train" in phases(name) else deploy
    return deploy, train


def _map_text(path: Path) -> str:
    """The text of map file ``path`` (a one-line error where it cannot be read)."""
    if not path.is_file():
        raise ValueError(f"map file {str(path)!r} does not exist; expected a path to a .txt map")
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"map file {str(path)!r} cannot be read as UTF-8 text: {err}") from None


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Write the page; returns what it holds (starts, recorded episodes)."""
    world = PageWorld(args.deploy)
    starts = world.starts()
    recorded: list[dict[str, Any]] = []
    if not args.no_record and starts:
        tic = time.perf_counter()
        learner = make_learner("dyna-q", args.train, seed=args.seed)
        learner.train(args.train, seed=args.seed)
        for start in starts:
            for episode in record_methods(
                world,
                learner,
                args.record,
                start=start,
                seed=args.seed,
                planning_steps=args.planning_steps,
                epsilon=args.epsilon,
                max_steps=args.max_steps,
            ):
                episode["label"] = f"{episode['label']}, start {start}"
                recorded.append(episode)
        print(f"recorded {len(recorded)} episodes in {time.perf_counter() - tic:.2f} s")
    html = play_page(world, recorded=recorded)
    world.close()
    with page_set(args) as page:
        page.add(args.html.name, html.encode("utf-8"))
        manifest = page.commit()
    print(
        f"html: {args.html} ({len(html) / 1024:.0f} KiB; fallback shield live, {len(recorded)} recorded episodes; manifest {manifest})"
    )
    return {"starts": starts, "recorded": recorded}


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        run(args)
    except ValueError as err:  # e.g. a map where no start cell is in dom(C_0)
        print(f"play: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
