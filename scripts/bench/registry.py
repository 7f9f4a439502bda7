"""The benchmark sections' registry and where their output goes.

Each section is a function ``section(quick: bool) -> dict`` registered in
:data:`SECTIONS` with :func:`section`, in the order the package imports the
section modules' place in the package's list of them (:func:`order_by_module`),
then in the order each module defines them: the order the command runs and
prints them.
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType
from typing import Any, Callable, Sequence

#: Default output file, relative to the current directory (never inside the installed package).
RESULTS = Path("runs") / "bench" / "bench.json"  # git-ignored; --out results/bench.json regenerates the committed file
#: where sections write their figures: beside the results file (main sets it from --out)
FIGURES_DIR = RESULTS.parent

SectionFn = Callable[[bool], dict[str, Any]]
#: name -> benchmark function; other engineers add theirs with @section("name").
SECTIONS: dict[str, SectionFn] = {}


def section(name: str) -> Callable[[SectionFn], SectionFn]:
    """Register a benchmark section under ``name``."""

    def register(fn: SectionFn) -> SectionFn:
        if name in SECTIONS:
            raise ValueError(f"benchmark section {name!r} is registered twice")
        SECTIONS[name] = fn
        return fn

    return register


def order_by_module(modules: Sequence[ModuleType]) -> None:
    """Reorder :data:`SECTIONS` in place: by their module's place in ``modules`` (others last), then as registered."""
    place = {module.__name__: i for i, module in enumerate(modules)}
    ordered = sorted(SECTIONS.items(), key=lambda item: place.get(item[1].__module__, len(place)))
    SECTIONS.clear()
    SECTIONS.update(ordered)
