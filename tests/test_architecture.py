"""The layers import only downward and no modules import each other in a circle (read with ``ast``).

Floors, bottom up: ``shieldgame.arenas`` (the worlds), ``shieldgame`` (the
rules: safety core, game, protocol, episode loop), ``shieldgame.agents`` (the
players), ``shieldgame.scripts`` (the command line and experiments). Below
them the ground: modules that import no project module at all (the
deprecated-alias helpers), which every floor may use. Every
import statement counts, also the ones inside functions (a lazy import is
still a dependency).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: source folder -> the installed package it is (pyproject's package-dir)
PACKAGES = {
    "shieldgame": "shieldgame",
    "agents": "shieldgame.agents",
    "arenas": "shieldgame.arenas",
    "scripts": "shieldgame.scripts",
}
#: layer -> the layers it must not import
FORBIDDEN = {
    "ground": ("shieldgame.arenas", "shieldgame", "shieldgame.agents", "shieldgame.scripts"),
    "shieldgame.arenas": ("shieldgame", "shieldgame.agents", "shieldgame.scripts"),
    "shieldgame": ("shieldgame.agents", "shieldgame.scripts"),
    "shieldgame.agents": ("shieldgame.scripts",),
    "shieldgame.scripts": (),
}


def _modules() -> dict[str, Path]:
    out = {}
    for folder, package in PACKAGES.items():
        for path in sorted((ROOT / folder).rglob("*.py")):  # subpackages too (``scripts/bench/``)
            parts = path.relative_to(ROOT / folder).with_suffix("").parts
            out[".".join((package, *(parts[:-1] if parts[-1] == "__init__" else parts)))] = path
    return out


MODULES = _modules()


#: the ground's modules (they import nothing of the project, so that every floor may import them)
GROUND = ("shieldgame.deprecation",)


def _layer(module: str) -> str:
    if module in GROUND:
        return "ground"
    for layer in ("shieldgame.arenas", "shieldgame.agents", "shieldgame.scripts"):
        if module == layer or module.startswith(layer + "."):
            return layer
    return "shieldgame"


def _imports(module: str, path: Path) -> set[str]:
    """The project modules ``module`` imports (a ``from pkg import name`` of a submodule counts as that submodule)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = module if path.stem == "__init__" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            targets = [
                f"{source}.{alias.name}" if f"{source}.{alias.name}" in MODULES else source for alias in node.names
            ]
        else:
            continue
        for target in targets:
            while target and target not in MODULES:  # ``import shieldgame.arenas.grid as g`` -> that module
                target = target.rpartition(".")[0]
            if target and target != module:
                found.add(target)
    return found


GRAPH = {module: _imports(module, path) for module, path in MODULES.items()}


def test_every_layer_is_read() -> None:
    assert {_layer(m) for m in MODULES} == set(FORBIDDEN)
    assert "shieldgame.protocol" in MODULES and "shieldgame.arenas.base" in MODULES


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_point_down(module: str) -> None:
    layer = _layer(module)
    upward = sorted(t for t in GRAPH[module] if _layer(t) in FORBIDDEN[layer])
    assert not upward, f"{module} ({layer}) imports {upward}, a layer above it"


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import cycles of ``graph`` found by a depth-first search (each as a closed path)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    cycles: list[list[str]] = []

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                cycles.append(path[path.index(nxt) :] + [nxt])
            elif nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    return cycles


def test_no_import_cycles() -> None:
    cycles = find_cycles(GRAPH)
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_the_checker_sees_a_planted_cycle_and_resolves_imports() -> None:
    planted = {**GRAPH, "shieldgame.arenas.render": GRAPH["shieldgame.arenas.render"] | {"shieldgame.arenas.grid"}}
    cycles = find_cycles(planted)
    assert len(cycles) == 1 and set(cycles[0]) == {"shieldgame.arenas.grid", "shieldgame.arenas.render"}
    assert "shieldgame.arenas.grid" in GRAPH["shieldgame.arenas"]  # ``from .grid import ...`` resolved
    assert "shieldgame.protocol" in GRAPH["shieldgame.episode_loop"]
    assert "shieldgame.arenas" in GRAPH["shieldgame.scripts.bench.fixtures"]  # ``from shieldgame import arenas``
    assert "shieldgame.scripts.bench.training" in GRAPH["shieldgame.scripts.bench"]  # ``from . import training``
