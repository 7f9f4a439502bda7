"""Moving obstacles, shielded (docs/movers.md): the experiment and the stress run.

    shieldgame movers table [--smoke] [--seeds N]      Table II's methods on paper-patrol and paper-chaser
    shieldgame movers soak --steps 100000 --seed 0   the stress run: zero contacts, both shield models
    shieldgame movers minigrid [--smoke]             MiniGrid's Dynamic-Obstacles rooms, shielded and not

Each subcommand takes ``--help``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from shieldgame.scripts.console import parser as command_parser

__all__ = ["SUBCOMMANDS", "main"]

#: subcommand -> the module whose ``main(argv)`` runs it
SUBCOMMANDS = {
    "table": "shieldgame.scripts.mover_table",
    "soak": "shieldgame.scripts.mover_soak",
    "minigrid": "shieldgame.scripts.mover_minigrid",
}


def main(argv: list[str] | None = None) -> int:
    """``shieldgame movers <subcommand> ...``: run the subcommand with the rest of the arguments."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = command_parser("movers", __doc__)
    parser.add_argument("subcommand", choices=sorted(SUBCOMMANDS), help="what to run")
    parser.add_argument("rest", nargs=argparse.REMAINDER, help="its options (see shieldgame movers SUBCOMMAND --help)")
    args = parser.parse_args(argv[:1] if argv and not argv[0].startswith("-") else argv)
    return int(importlib.import_module(SUBCOMMANDS[args.subcommand]).main(argv[1:]) or 0)
