"""The quick reproduction, now a run of the shipped grid, makes the committed table: results/table2.json.

``shieldgame reproduce`` (20 seeds, the Q-network row over 3) runs
``grids/table2.toml`` through the sweep engine and renders the table from its
rows; once the timing keys are dropped it must equal the committed file, the
one the README shows.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from shieldgame.metrics import without_timing
from shieldgame.scripts import reproduce

COMMITTED = Path(__file__).resolve().parents[2] / "results" / "table2.json"


@pytest.mark.slow
def test_the_quick_reproduction_through_its_grid_is_the_committed_table(tmp_path: Path) -> None:
    assert reproduce.main(["--no-progress", "--out", str(tmp_path)]) == 0
    produced = without_timing(json.loads((tmp_path / "table2.json").read_text(encoding="utf-8")))
    committed = without_timing(json.loads(COMMITTED.read_text(encoding="utf-8")))
    assert produced == committed
    # not vacuous: every method of both arenas, the Q-network row included
    assert committed["paper-obstacle"]["predictive-n1-qnetwork"]["runs"] == 18
    assert committed["paper-gate"]["predictive-n2"]["runs"] == 120
