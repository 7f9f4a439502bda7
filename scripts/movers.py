"""``shieldgame movers``: moving obstacles, shielded (docs/movers.md).

    shieldgame movers soak --steps 100000 --seed 0   the stress run: zero contacts, both shield models

Every subcommand takes ``--help``.
"""

from __future__ import annotations

import sys

#: subcommand -> the module whose ``main(argv)`` runs it
SUBCOMMANDS = {"soak": "shieldgame.scripts.mover_soak"}


def main(argv: list[str] | None = None) -> int:
    """Dispatch ``shieldgame movers <subcommand> ...``."""
    import importlib

    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        return 0 if argv else 2
    if argv[0] not in SUBCOMMANDS:
        print(f"shieldgame movers: unknown subcommand {argv[0]!r}; known: {', '.join(SUBCOMMANDS)}", file=sys.stderr)
        return 2
    return int(importlib.import_module(SUBCOMMANDS[argv[0]]).main(argv[1:]) or 0)
