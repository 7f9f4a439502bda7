"""Benchmarks: a section-based harness; every figure is a median of repeated runs.

    shieldgame bench                        # all sections
    shieldgame bench --quick                # fewer repetitions (CI smoke run)
    shieldgame bench --section dyna-q-training

Each section is a function ``section(quick: bool) -> dict`` registered in
:data:`~shieldgame.scripts.bench.registry.SECTIONS` with :func:`~shieldgame.scripts.bench.registry.section`; its dict is printed as a table and stored
under the section's name in the results file (``--out``, default
``runs/bench/bench.json``; ``--out results/bench.json`` updates the committed
one; other sections' entries already in the file are kept). Ratios are only ever formed between figures
measured in the same run on the same machine.

One module per section (or per pair of sections on one subject), in the
order they run: :mod:`.training`, :mod:`.latency`, :mod:`.decision_glue`,
:mod:`.deployment`, :mod:`.multi_synthesis`, :mod:`.probabilistic`,
:mod:`.game_overhead`, :mod:`.multi_game`, :mod:`.shielded_env`,
:mod:`.gated_world`, :mod:`.properties`, :mod:`.movers`, then ``sweep`` (:mod:`shieldgame.scripts.sweep_bench`).
Beside them: :mod:`.registry` (the sections and output paths),
:mod:`.timing` (medians, latency statistics, timed decisions),
:mod:`.fixtures` (the worlds and learners measured), :mod:`.reference_dyna_q`
(the pure-Python Dyna-Q) and :mod:`.report` (the tables and the results file).
"""

from __future__ import annotations

import platform
import sys
import time
from typing import Any

import numpy as np

from shieldgame.scripts.console import parser as command_parser

from . import (
    decision_glue,
    deployment,
    game_overhead,
    gated_world,
    latency,
    movers,
    multi_game,
    multi_synthesis,
    probabilistic,
    properties,
    registry,
    risk_budget,
    shielded_env,
    training,
)
from .registry import RESULTS, SECTIONS, order_by_module, section
from .report import print_table, read_results, results_set, write_results

__all__ = ["RESULTS", "SECTIONS", "section", "main"]

#: the section modules, in the order their sections run (this module's own, ``sweep``, last)
SECTION_MODULES = (
    training,
    latency,
    decision_glue,
    deployment,
    multi_synthesis,
    probabilistic,
    risk_budget,
    game_overhead,
    multi_game,
    shielded_env,
    gated_world,
    properties,
    movers,
)


@section("sweep")
def bench_sweep(quick: bool) -> dict[str, Any]:
    """The sweep engine against the reproduction's own loops, Ray against the local pool (scripts/sweep_bench.py)."""
    from shieldgame.scripts.sweep_bench import measure

    return measure(quick)


order_by_module(SECTION_MODULES)

#: why ``bench`` has no ``--memory-budget`` (its help's last line)
NO_MEMORY_BUDGET = (
    "No --memory-budget: every section measures the same built-in worlds and learners, so no option or input "
    "sizes what it allocates."
)


def main(argv: list[str] | None = None) -> int:
    """``shieldgame bench``: run the chosen sections, print each, merge them into the results file."""
    from shieldgame.scripts.options import output_path
    from shieldgame.scripts.resultset import ResultSetError, check_target

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = command_parser("bench", __doc__, epilog=NO_MEMORY_BUDGET)
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    parser.add_argument("--section", action="append", choices=sorted(SECTIONS), help="run only these (repeatable)")
    parser.add_argument(
        "--out",
        type=output_path,
        default=RESULTS,
        help="results file, merged with the sections already in it (default: %(default)s)",
    )
    args = parser.parse_args(argv)
    if args.out.is_dir():  # fail before the (minutes of) measuring, not at the write
        parser.error(f"--out {str(args.out)!r} is a directory; expected a results file")
    try:
        check_target(args.out)  # a device, FIFO or link is refused before it is read (a FIFO would block)
        read_results(args.out)  # the sections to keep must be readable now, not after the run
        results_set(args.out, argv).prepare()
    except (ResultSetError, ValueError) as err:
        parser.error(f"--out {str(args.out)!r}: {err}")
    registry.FIGURES_DIR = args.out.parent
    machine = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "processor": platform.processor(),
        "numpy": np.__version__,
    }
    results: dict[str, Any] = {}
    for name in args.section or list(SECTIONS):
        figures = SECTIONS[name](args.quick)
        figures["quick"] = args.quick
        figures["machine"] = machine
        figures["timestamp"] = time.strftime("%Y-%m-%dT%H:%M:%S")
        print_table(name, figures)
        results[name] = figures
    write_results(results, args.out, argv)
    print(f"\nwrote {args.out}")
    return 0
