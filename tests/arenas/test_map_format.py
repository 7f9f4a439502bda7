"""The grid modules' seams: names stay importable from ``shieldgame.arenas.grid``, and the map header is table-driven."""

from __future__ import annotations

import pytest

from shieldgame import arenas
from shieldgame.arenas import grid, layout, map_format, paths

HOMES = (layout, map_format, paths)


@pytest.mark.parametrize("name", [*grid.__all__, "FREE", "START", "GOAL", "HAZARD", "GATE", "WALL", "GateOpen"])
def test_grid_names_are_the_objects_of_their_homes(name: str) -> None:
    homes = [m for m in HOMES if hasattr(m, name)]
    assert all(getattr(m, name) is getattr(grid, name) for m in homes)
    if name in arenas.__all__:
        assert getattr(arenas, name) is getattr(grid, name)


def test_an_unknown_directive_names_the_directives_of_the_table(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(
        ValueError,
        match=r"line 1: unknown directive 'colour'; expected 'gate_open' or 'labels' or 'property' or 'timed'$",
    ):
        map_format.parse_map("@colour: red\nSG")
    seen: list[str] = []
    monkeypatch.setitem(map_format.DIRECTIVES, "colour", seen.append)
    with pytest.raises(
        ValueError,
        match=r"unknown directive 'size'; expected 'gate_open' or 'labels' or 'property' or 'timed' or 'colour'$",
    ):
        map_format.parse_map("@size: 3\nSG")
    assert map_format.parse_map("@colour: red\nSG").symbols == ("SG",)
    assert seen == []  # a directive's value is read only where the parser uses it


def test_the_gate_open_argument_replaces_the_directive_unread() -> None:
    text = "@gate_open: not a schedule\nSDG"
    with pytest.raises(ValueError, match="bad gate_open directive"):
        map_format.parse_map(text)
    assert dict(map_format.parse_map(text, gate_open=2).gate_open) == {1: 2}
    assert dict(map_format.parse_map("@gate_open: 1=4\nSDG").gate_open) == {1: 4}
