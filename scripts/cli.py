"""The ``shieldgame`` command: one entry point for the experiment scripts.

    shieldgame reproduce [--full] ...   Table II and Figures 3-4 of the paper
    shieldgame demo ...                 watch a shielded episode, save a GIF
    shieldgame train ...                train a learner, write a checkpoint
    shieldgame bench ...                the performance benchmark
    shieldgame worlds ...               shields on toy_text and MiniGrid worlds
    shieldgame soak ...                 the long safety stress run

Every subcommand takes ``--help``.
"""

from __future__ import annotations

import importlib
import sys

COMMANDS = {
    "reproduce": "shieldgame.scripts.reproduce",
    "demo": "shieldgame.scripts.demo",
    "train": "shieldgame.scripts.train",
    "bench": "shieldgame.scripts.bench",
    "worlds": "shieldgame.scripts.worlds",
    "soak": "shieldgame.scripts.soak",
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"shieldgame: unknown command {name!r}; known commands: {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[name])
    return int(module.main(rest) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
