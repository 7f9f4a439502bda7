"""The reproduction's decisions are pinned: a small run's table equals the committed one once timings are dropped.

``tests/data/table2-seeds2.json`` is ``shieldgame reproduce --seeds 2
--qnetwork-seeds 0`` (K = 3000, ε = 0.1, the paper's arenas) without its
timing keys, written before the performance work on the decision path. Any
change to training, to a shield's decisions or to the statistics shows here
as a difference; a pure speed-up does not. (The full quick run,
``results/table2.json``, is compared the same way by hand: docs/performance.md.)
"""

from __future__ import annotations

import json
from pathlib import Path

from shieldgame.metrics import without_timing
from shieldgame.scripts import reproduce
from shieldgame.scripts.reproduce_runs import ARENAS

PINNED = Path(__file__).resolve().parents[1] / "data" / "table2-seeds2.json"


def test_a_two_seed_reproduction_makes_the_pinned_decisions(tmp_path: Path) -> None:
    argv = ["--seeds", "2", "--qnetwork-seeds", "0", "--jobs", "1", "--no-progress", "--out", str(tmp_path)]
    assert reproduce.main(argv) == 0
    produced = without_timing(json.loads((tmp_path / "table2.json").read_text()))
    pinned = json.loads(PINNED.read_text(encoding="utf-8"))
    assert produced == pinned
    # the comparison is not vacuous: both arenas, every method, runs that planned
    assert set(pinned) == set(ARENAS)
    assert pinned["paper-obstacle"]["predictive-n2"]["runs"] == 12
