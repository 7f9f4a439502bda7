"""The ``shieldgame`` command: one entry point for the experiment scripts.

    shieldgame reproduce [--full] ...   Table II and Figures 3-4 of the paper
    shieldgame multi ...                several learners in one world, k-learner shields
    shieldgame demo ...                 watch a shielded episode, save a GIF
    shieldgame train ...                train a learner, write a checkpoint
    shieldgame sweep GRID.toml ...      an experiment grid, locally or on Ray (resumable)
    shieldgame bench ...                the performance benchmark
    shieldgame worlds ...               shields on toy_text and MiniGrid worlds
    shieldgame learn [--smoke] ...      learners x shields x credit rules, learning under the shield
    shieldgame soak ...                 the long safety stress run
    shieldgame properties ...           safety properties over time on labelled worlds
    shieldgame play --html FILE         play against the shield in a browser

Every subcommand takes ``--help``; ``shieldgame --version`` prints the version.
"""

from __future__ import annotations

import importlib
import sys

COMMANDS = {
    "reproduce": "shieldgame.scripts.reproduce",
    "multi": "shieldgame.scripts.multi",
    "sweep": "shieldgame.scripts.sweep",
    "demo": "shieldgame.scripts.demo",
    "train": "shieldgame.scripts.train",
    "bench": "shieldgame.scripts.bench",
    "worlds": "shieldgame.scripts.worlds",
    "learn": "shieldgame.scripts.learn",
    "soak": "shieldgame.scripts.soak",
    "properties": "shieldgame.scripts.properties",
    "play": "shieldgame.scripts.play",
}


def usage() -> str:
    """The top-level help: the commands and what they do, as plain text."""
    from shieldgame.scripts.console import plain

    body = plain(__doc__.strip())
    return f"usage: shieldgame [--version] [-h] <command> [options]\n\n{body}\n"


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv:  # a command is required: the help, and the status of a usage error
        print(usage(), end="", file=sys.stderr)
        return 2
    if argv[0] in ("-h", "--help"):
        print(usage(), end="")
        return 0
    if argv[0] in ("-V", "--version"):
        from shieldgame import __version__

        print(f"shieldgame {__version__}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"shieldgame: unknown command {name!r}; known commands: {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[name])
    from shieldgame.scripts.console import MissingExtra

    try:
        return int(module.main(rest) or 0)
    except MissingExtra as stop:  # its one line is printed already
        return int(stop.code)


if __name__ == "__main__":
    raise SystemExit(main())
