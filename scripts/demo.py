"""Watch one shielded episode in the terminal and save it as a GIF.

    python scripts/demo.py --arena paper-obstacle --phase test --learner dyna-q \\
        --shield predictive --horizon 1 --start 1 --seed 0 --gif runs/demo.gif

``--arena`` also takes Gymnasium toy_text and MiniGrid ids (``CliffWalking-v1``,
``FrozenLake-v1``, ``MiniGrid-LavaGapS7-v0``), drawn by their own renderers.
One text frame per real step: the map (agent ``A``), what the learner
proposed, what the shield applied, and why ("verified safe", "replaced:
unsafe", "planned over 5 states, 3000 updates"). ``--html FILE`` also writes
the episode page: the same trained learner from the same start under each of
``--methods`` (default: unshielded, fallback, predictive N = 0, 1, 2), to step
through in a browser (:mod:`shieldgame.scripts.html_pages`). Without ``--checkpoint`` the
learner is first trained in the arena's training phase (Dyna-Q: under a
second). ``--start`` is a 0-based cell index (the paper's cell n is n-1).
Built from the public API only (:mod:`shieldgame.arenas`, :mod:`shieldgame.agents`, :mod:`shieldgame`);
the episode is :func:`shieldgame.play` with a per-step hook that prints.

``--checkpoint`` is checked before it is used: a file listed in a result-set
manifest must match it (see :mod:`shieldgame.scripts.resultset`), and a
checkpoint of an interrupted ``shieldgame train`` (fewer episodes done than
asked for) is refused as incomplete unless ``--allow-incomplete``. The GIF is a
result set of its own (``<name>.manifest.json`` beside it).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import shieldgame
from shieldgame import SafetyController
from shieldgame.agents import make_learner, make_shield
from shieldgame.agents.registry import VALUE_LEARNERS, learner_names, shield_names
from shieldgame.scripts import arena_ids
from shieldgame.scripts.console import parser as command_parser
from shieldgame.scripts.console import require_extra
from shieldgame.scripts.html_pages import DEFAULT_METHODS, method_list
from shieldgame.scripts.options import (
    add_memory_budget,
    check_budgets,
    horizon,
    non_negative_float,
    non_negative_int,
    output_path,
    planning_pairs,
    positive_int,
    probability,
)
from shieldgame.scripts.options import seed as seed_type
from shieldgame.scripts.resultset import ResultSet, ResultSetError, check_output


def _add_episode_options(parser: argparse.ArgumentParser) -> None:
    """Who plays where: the arena and its phase, the learner, the shield and its settings, the start, the seed."""
    parser.add_argument("--arena", default="paper-obstacle", help=f"{arena_ids.ARENA_HELP} (default: %(default)s)")
    parser.add_argument(
        "--phase",
        choices=["train", "test"],
        default="test",
        help="the arena's phase to deploy in (the learner trains in the train phase; default: %(default)s)",
    )
    parser.add_argument(
        "--learner",
        choices=learner_names(),
        default="dyna-q",
        help="who proposes the actions (keyboard: you, with w/a/s/d, space and q; default: %(default)s)",
    )
    parser.add_argument(
        "--shield",
        choices=shield_names(),
        default="predictive",
        help="who corrects them (pass-through: unshielded; default: %(default)s)",
    )
    parser.add_argument("--horizon", type=horizon, default=1, help="N of the predictive shield (default: %(default)s)")
    parser.add_argument(
        "--planning-steps",
        type=non_negative_int,
        default=3000,
        help="K of the predictive shield (default: %(default)s)",
    )
    parser.add_argument(
        "--epsilon", type=probability, default=0.1, help="ε of the predictive shield (default: %(default)s)"
    )
    parser.add_argument("--start", type=int, default=None, help="0-based start cell (default: the arena draws one)")
    parser.add_argument(
        "--seed",
        type=seed_type,
        default=0,
        help="seed of the training, the start draw and the shield (default: %(default)s)",
    )


def _add_run_options(parser: argparse.ArgumentParser) -> None:
    """The learner to load, the episode's length and pace, and what is written (GIF, episode page)."""
    parser.add_argument("--checkpoint", type=Path, default=None, help="a trained learner (else: train now)")
    parser.add_argument(
        "--allow-incomplete", action="store_true", help="load a --checkpoint of an interrupted training run anyway"
    )
    parser.add_argument(
        "--max-steps",
        type=positive_int,
        default=60,
        help="stop the episode after this many steps (default: %(default)s)",
    )
    parser.add_argument("--gif", type=output_path, default=None, help="save the episode as a GIF here")
    parser.add_argument(
        "--delay",
        type=non_negative_float,
        default=0.4,
        help="seconds between terminal frames (0: no pause) (default: %(default)s)",
    )
    parser.add_argument(
        "--html",
        type=output_path,
        default=None,
        help="also write the episode page here: one self-contained HTML file, every --methods run",
    )
    parser.add_argument(
        "--methods",
        type=method_list,
        default=None,
        help="comma-separated methods of the --html page (pass-through, fallback, predictive-N; "
        "default: pass-through,fallback,predictive-0,predictive-1,predictive-2)",
    )


def _parser() -> argparse.ArgumentParser:
    parser = command_parser("demo", __doc__)
    _add_episode_options(parser)
    _add_run_options(parser)
    add_memory_budget(parser)
    return parser


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = _parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    # the predictive shield draws its K sampled pairs as one int64 array per planning decision
    check_budgets(parser, args, {"--planning-steps": planning_pairs(args.planning_steps)})
    # in this order: the first problem found is the one reported
    for check in (_check_learner, _check_checkpoint, _check_start, _check_html, _prepare_outputs):
        check(parser, args)
    return args


def _check_learner(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    problem = arena_ids.check(args.arena)
    if problem:
        parser.error(problem)
    if args.learner == "qnetwork":
        require_extra("torch", "torch", command="demo", what="--learner qnetwork")
    if args.shield == "predictive" and args.learner not in VALUE_LEARNERS:
        parser.error(f"the predictive shield plans with a learner's Q-values and model: use one of {VALUE_LEARNERS}")


def _check_checkpoint(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    if args.checkpoint is None:
        return
    if args.learner not in VALUE_LEARNERS:
        parser.error(f"--checkpoint loads a trained learner: one of {VALUE_LEARNERS}")
    if args.checkpoint.is_dir():
        parser.error(f"--checkpoint {str(args.checkpoint)!r} is a directory; expected a checkpoint file")
    if not args.checkpoint.is_file():
        parser.error(f"--checkpoint {str(args.checkpoint)!r}: no such file")
    try:
        check_output(args.checkpoint)
    except ResultSetError as err:
        parser.error(f"--checkpoint: {err}")


def _check_start(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    if args.methods is not None and args.html is None:
        parser.error("--methods chooses the runs of the --html page; give --html FILE too")
    if args.start is None:
        return
    deploy = arena_ids.make(args.arena, phase=args.phase)
    try:
        deploy.reset(options={"start": args.start})
    except ValueError as err:
        parser.error(f"--start {args.start}: {err}")
    if args.shield != "pass-through" and not SafetyController.for_arena(deploy).in_domain(args.start, 0):
        parser.error(
            f"--start {args.start} is not in dom(C_0): no strategy keeps it safe, so the shield's "
            "guarantee does not apply there (the pass-through baseline may start there)"
        )


def _check_html(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    if args.html is None:
        return
    from shieldgame.arenas.grid import GridArena

    if not isinstance(arena_ids.make(args.arena, phase=args.phase), GridArena):
        parser.error(f"--html draws grid arenas; {args.arena!r} is not one")
    methods = args.methods or DEFAULT_METHODS
    if any(m.startswith("predictive") for m in methods) and args.learner not in VALUE_LEARNERS:
        parser.error(f"the predictive methods plan with a learner's Q-values and model: use one of {VALUE_LEARNERS}")
    if (
        args.start is not None
        and any(m != "pass-through" for m in methods)
        and not SafetyController.for_arena(arena_ids.make(args.arena, phase=args.phase)).in_domain(args.start, 0)
    ):
        parser.error(
            f"--start {args.start} is not in dom(C_0), so the shielded methods of the --html page cannot start there"
        )


def _prepare_outputs(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    outputs = [(option, path) for option, path in (("--gif", args.gif), ("--html", args.html)) if path is not None]
    for option, path in outputs:  # last, before any work: it makes the folders
        try:
            output_set(args, path).prepare()
        except (ResultSetError, ValueError) as err:
            parser.error(f"{option} {str(path)!r}: {err}")


def output_set(args: argparse.Namespace, path: Path) -> ResultSet:
    """The result set that holds the output ``path``: one per folder, named after its first output (GIF, page)."""
    outputs = [p for p in (args.gif, args.html) if p is not None]
    mates = [p for p in outputs if p.parent == path.parent]
    options = {k: v for k, v in vars(args).items() if k != "argv"}
    return ResultSet(
        path.parent,
        mates[0].stem,
        command=" ".join(["shieldgame demo", *args.argv]),
        options=options,
        files=[p.name for p in mates],
    )


def check_complete(learner: Any, path: Path) -> None:
    """Refuse the checkpoint of an interrupted training run (CheckpointError naming how far it got)."""
    from shieldgame.agents.checkpoint import CheckpointError

    progress = (getattr(learner, "resume_state", None) or {}).get("progress") or {}
    done, total = progress.get("episodes_done"), progress.get("episodes")
    if isinstance(done, int) and isinstance(total, int) and done < total:
        raise CheckpointError(
            f"{path} is incomplete: an interrupted training run wrote it after {done} of {total} episodes "
            "(finish it with `shieldgame train ... --resume`, or pass --allow-incomplete to watch it anyway)"
        )


def build_learner(args: argparse.Namespace, train_arena: Any, deploy_arena: Any) -> Any:
    """The learner: loaded from ``--checkpoint`` or made and trained in the training phase."""
    if args.checkpoint is not None:
        from shieldgame import agents
        from shieldgame.agents.dyna_q import QLearning

        cls = {"dyna-q": agents.DynaQ, "q-learning": QLearning, "qnetwork": agents.QNetwork}[args.learner]
        learner = cls.load(args.checkpoint, arena=train_arena)
        if not args.allow_incomplete:
            check_complete(learner, args.checkpoint)
    else:
        # the keyboard learner prompts on the terminal (its key legend first)
        options = {"prompt_stream": sys.stdout} if args.learner == "keyboard" else {}
        learner = make_learner(args.learner, train_arena, seed=args.seed, **options)
        if hasattr(learner, "train") and args.learner in VALUE_LEARNERS:
            tic = time.perf_counter()
            learner.train(train_arena, seed=args.seed)
            print(
                f"trained {args.learner} in {getattr(train_arena, 'name', '?')} [train] in {time.perf_counter() - tic:.2f} s"
            )
    if hasattr(learner, "training"):
        learner.training = False  # deployment: greedy, the model keeps learning (Algorithm 1, line 16)
    return learner


def why(shield_name: str, step: dict[str, Any], diagnostics: dict[str, Any]) -> str:
    """The one-line reason for the applied action."""
    reason = diagnostics.get("reason", "")
    if shield_name == "pass-through":
        return "unshielded" + (": COLLISION" if step["collision"] else "")
    if reason == "safe":
        return "safe: passed"
    return reason


def caption(frame: np.ndarray, lines: list[str]) -> np.ndarray:
    """The frame with a text strip below it (for the GIF)."""
    from PIL import Image, ImageDraw

    height = 14 * len(lines) + 6
    width = max(frame.shape[1], 7 * max(len(line) for line in lines) + 8)
    canvas = Image.new("RGB", (width, frame.shape[0] + height), (255, 255, 255))
    canvas.paste(Image.fromarray(frame), (0, 0))
    draw = ImageDraw.Draw(canvas)
    for i, line in enumerate(lines):
        draw.text((4, frame.shape[0] + 3 + 14 * i), line, fill=(20, 20, 20))
    return np.asarray(canvas)


def run(args: argparse.Namespace) -> dict[str, Any]:
    phases = arena_ids.phases(args.arena)
    deploy = arena_ids.make(args.arena, phase=args.phase)
    train = arena_ids.make(args.arena, phase="train") if "train" in phases else deploy
    learner = build_learner(args, train, deploy)
    controller = SafetyController.for_arena(deploy)
    sets: dict[Path, ResultSet] = {}
    for path in (args.gif, args.html):
        if path is not None and path.parent not in sets:
            sets[path.parent] = output_set(args, path)
    try:
        result = _run(args, deploy, train, learner, controller, sets)
        for results in sets.values():
            manifest = results.commit()
            print(f"wrote {', '.join(str(p) for p in results.paths)} and {manifest}")
    finally:
        for results in sets.values():
            results.discard()
    return result


def _run(
    args: argparse.Namespace,
    deploy: Any,
    train: Any,
    learner: Any,
    controller: SafetyController,
    sets: dict[Path, ResultSet],
) -> dict[str, Any]:
    """The terminal episode (and the page before it), staging the outputs into ``sets``."""
    if args.html is not None:
        # Recorded before the terminal episode, which goes on updating the learner's model.
        write_html(args, deploy, controller, learner, sets[args.html.parent])
    if args.shield == "predictive":
        shield = make_shield(
            "predictive",
            controller,
            learner,
            horizon=args.horizon,
            planning_steps=args.planning_steps,
            epsilon=args.epsilon,
            seed=args.seed,
        )
    else:
        shield = make_shield(args.shield, controller, learner)
    # The unshielded baseline runs without enforcement, so its collisions happen (and are shown).
    game = shieldgame.env(deploy, enforce_safety=args.shield != "pass-through", render_mode="ansi")
    screen = _Screen(args, game.unwrapped)
    trace = shieldgame.play(
        game,
        {"learner": learner, "shield": shield},
        episodes=1,
        seed=lambda _: (args.seed, args.seed, args.seed),
        starts=args.start,
        max_cycles=args.max_steps,
        on_step=screen.show,
        on_episode=screen.first_frame,
    )
    frames = screen.frames
    executed = [r for r in trace if not r.illegal]
    steps, collisions = len(executed), sum(r.collision for r in executed)
    interventions, goal = sum(r.intervened for r in executed), any(r.goal for r in executed)
    verdict = "reached the goal" if goal else ("COLLIDED" if collisions else "did not reach the goal")
    print(f"\n{verdict} after {steps} steps; {interventions} interventions, {collisions} collisions")
    if args.gif:
        save_gif(frames, args, max(args.delay, 0.2), sets[args.gif.parent])
        print(f"gif: {args.gif} ({len(frames)} frames)")
    return {"steps": steps, "goal": goal, "collisions": collisions, "interventions": interventions}


class _Screen:
    """The terminal frames of the episode (and the GIF's, with ``--gif``): ``play``'s per-step and per-episode hooks."""

    def __init__(self, args: argparse.Namespace, raw: Any) -> None:
        self.args, self.raw, self.names = args, raw, raw.action_names
        self.frames: list[np.ndarray] = []
        self.clear = "\x1b[2J\x1b[H" if sys.stdout.isatty() and args.delay > 0 else ""

    def first_frame(self, episode: int, game_raw: Any) -> None:
        args = self.args
        if args.gif:
            self.frames.append(
                caption(game_raw.render_rgb(), [f"{args.arena} [{args.phase}]  {args.shield} shield  t=0"])
            )
        print(f"{self.clear}{game_raw.render_ansi()}", end="")

    def show(self, record: Any, outcome: Any) -> None:
        args, names = self.args, self.names
        if outcome is None:  # refused by the game: nothing was executed
            print(f"the game refused the shield's move {names[record.applied] if record.applied >= 0 else '-'}")
            return
        step = outcome.info
        reason = why(args.shield, step, dict(record.diagnostics))
        seconds = record.diagnostics.get("seconds")
        timing = f"  [{seconds * 1e3:.2f} ms]" if seconds is not None else ""
        if args.delay > 0:
            time.sleep(args.delay)
        # the game's frame already names proposed and applied
        print(f"{self.clear}{self.raw.render_ansi()}why: {reason}{timing}\n", end="")
        if args.gif:
            self.frames.append(
                caption(
                    self.raw.render_rgb(),
                    [f"t={step['t'] + 1}  {names[step['proposed']]} -> {names[step['applied']]}", reason],
                )
            )


def write_html(
    args: argparse.Namespace, deploy: Any, controller: SafetyController, learner: Any, results: ResultSet
) -> None:
    """The episode page of ``--methods`` from one start (the terminal run's start, else the seed's draw), staged in ``results``."""
    from shieldgame.scripts import html_pages

    start = args.start
    if start is None:  # the cell the terminal episode will start from: the arena's draw for this seed
        start = int(deploy.reset(seed=args.seed)[0])
    methods = args.methods or DEFAULT_METHODS
    episodes = html_pages.record_methods(
        deploy,
        learner,
        methods,
        start=start,
        seed=args.seed,
        controller=controller,
        planning_steps=args.planning_steps,
        epsilon=args.epsilon,
        max_steps=args.max_steps,
    )
    html = html_pages.episode_page(
        deploy,
        episodes,
        controller=controller,
        title=f"{args.arena} [{args.phase}], start cell {start}: {len(methods)} methods",
    )
    results.add(args.html.name, html.encode("utf-8"))
    print(f"html: {args.html} ({len(methods)} methods, {sum(len(e['steps']) for e in episodes)} steps)")


def gif_writer(frames: list[np.ndarray], seconds_per_frame: float) -> Callable[[Any], None]:
    """``write(binary_file)`` of the frames (padded to one size) as an animated GIF (Pillow), for a result set."""
    from PIL import Image

    height = max(f.shape[0] for f in frames)
    width = max(f.shape[1] for f in frames)
    images = []
    for f in frames:
        canvas = Image.new("RGB", (width, height), (255, 255, 255))
        canvas.paste(Image.fromarray(f), (0, 0))
        images.append(canvas)
    return lambda handle: images[0].save(
        handle, format="GIF", save_all=True, append_images=images[1:], duration=int(seconds_per_frame * 1000), loop=0
    )


def save_gif(frames: list[np.ndarray], args: argparse.Namespace, seconds_per_frame: float, results: ResultSet) -> None:
    """The frames as the GIF ``args.gif``, staged in ``results`` (an interrupted save never leaves half a GIF)."""
    results.add(args.gif.name, gif_writer(frames, seconds_per_frame))


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    from shieldgame.agents.checkpoint import CheckpointError
    from shieldgame.agents.simple import KeyboardQuit

    try:
        run(args)
    except CheckpointError as err:  # a file that exists but does not fit: a usage error, not a crash
        print(f"shieldgame demo: error: --checkpoint: {err}", file=sys.stderr)
        return 2
    except KeyboardQuit:  # q from the keyboard learner: a normal end
        print("\nshieldgame demo: quit")
        return 0
    except EOFError:
        if args.learner != "keyboard":
            raise
        print("\nshieldgame demo: keyboard input ended")
        return 0
    except KeyboardInterrupt:  # Ctrl-C
        print("\nshieldgame demo: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
