"""The properties command: its result set, its table, and the optimum it divides by."""

from __future__ import annotations

import json

import pytest

from shieldgame import arenas
from shieldgame.arenas.paths import optimal_steps
from shieldgame.product import Product
from shieldgame.scripts import properties
from shieldgame.scripts.resultset import verify


@pytest.mark.parametrize("name", ["paper-obstacle", "paper-gate"])
def test_the_product_optimum_of_g_not_hazard_is_the_arenas_optimum(name: str) -> None:
    world = arenas.make(name, phase="test")
    product = Product(world, "G !hazard")
    for start in world.start_cells:
        assert properties.product_optimum(product, int(start)) == optimal_steps(world, int(start))


def test_the_smoke_run_writes_a_result_set_and_no_shield_violates(tmp_path, capsys) -> None:
    out = tmp_path / "props"
    assert properties.main(["--smoke", "--only", "property-keydoor", "--k", "300", "--out", str(out)]) == 0
    verify(out, "properties")  # the manifest names both files with their digests
    data = json.loads((out / "properties.json").read_text())
    rows = data["summary"]["property-keydoor"]
    assert list(rows) == list(properties.METHODS)
    for method in properties.METHODS[1:]:
        assert rows[method]["violations"] == 0  # the shields' guarantee
    assert all(r["property"] == "G (door -> O key)" for r in data["runs"])
    table = (out / "properties.md").read_text()
    assert table.count("\n") == 2 + len(properties.METHODS) and "property-keydoor" in capsys.readouterr().out
