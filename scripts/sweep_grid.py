"""Experiment grids: the TOML file of ``shieldgame sweep``, checked and expanded into runs.

A grid names the worlds, the seeds, the learners and the shields, each
learner or shield with fixed options and optional ``axes`` (option -> list of
values, expanded as a product), and the deployment protocol. A *run* is one
training (world, learner configuration, seed) followed by the deployments of
every shield configuration that shares that learner, from every start cell;
each deployment is one row of the results table.

Every run is keyed by a hash of its configuration
(:attr:`~shieldgame.scripts.sweep_spec.RunSpec.key`), so a
result stored under that key belongs to exactly that configuration: a sweep
resumed or extended (more seeds, another world) reruns only the keys it does
not find.

Seeds. Training uses ``derived_seed(arena_key(world), seed, learner.seed_key)``
and a deployment ``derived_seed(arena_key(world), seed, *shield.seed_keys,
start)`` (:func:`shieldgame.scripts.reproduce_plan.derived_seed`): a
function of the configuration alone, never of the order in which runs
finish, so every backend and every ``--jobs`` give the same rows. The shipped
``table2.toml`` gives each method the keys the reproduction has always used.

The grid file (``shieldgame sweep --example`` prints a commented one)::

    name = "mine"                     # the result set's name (files mine.csv, ...)
    worlds = ["paper-obstacle", "CliffWalking-v1"]
    seeds = 10                        # 0..9, or a list [0, 4, 7]
    credit = ["applied", "both"]      # credit rules: an axis of every learner that learns by one
    proposal_penalty = 1.0            # under "both" (a number or a list: an axis too)

    [protocol]
    train_phase = "train"             # where learners train (a learner may override)
    test_phase = "test"               # where shields deploy
    max_steps = 100                   # a deployment episode's step limit (beyond it: stuck)
    starts = "default"                # the paper's cells, else the map's S cells; or a list of 0-based cells
    train_shield = "fallback"         # learners train inside the shield game under it (default "none")

    [[learner]]
    name = "dyna-q"
    kind = "dyna-q"                   # shieldgame.agents.registry.learner_names()
    options = { episodes = 2000 }     # the learner's config fields

    [[shield]]
    name = "predictive"
    kind = "predictive"               # pass-through | fallback | predictive
    options = { epsilon = 0.1 }       # PredictiveConfig fields
    axes = { horizon = [0, 1, 2], planning_steps = [300, 3000] }

    [[shield]]
    name = "budget-{risk_budget}"
    kind = "fallback"                 # over the episode risk budget's controller
    axes = { risk_budget = [0.01, 0.1] }

    [summary]
    group_by = ["world", "shield.horizon", "shield.planning_steps"]
    plot_axis = "shield.planning_steps"
    metrics = ["success", "ratio", "seconds_per_step"]

Credit and risk budgets. A learner's credit rule (:mod:`shieldgame.credit`)
says what it learns from a step whose proposal its shield replaced, so it
only matters where a learner learns under a shield: ``train_shield``
(``[protocol]``, or a ``[[learner]]``'s own) trains it inside the shield
game of its training phase (:func:`shieldgame.play` under that shield, the
learner's config episodes and step limit) instead of unshielded. The grid's
``credit`` and ``proposal_penalty`` are axes added to every learner whose
kind learns by a rule (``dyna-q``, ``q-learning``, ``qnetwork``); the
learner's default seed key leaves them out, so every rule trains from the
same seeds. A shield's ``risk_budget = p`` option deploys it over the test
world's :class:`~shieldgame.risk_budget.RiskBudgetController` (P(the episode
ever enters a hazard) <= p), the game carrying the remaining budget; its
rows' ``collision`` is the hazard, and the report gives each budget's
hazard rate with its Clopper-Pearson interval against p.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from shieldgame.scripts.sweep_parse import parse
from shieldgame.scripts.sweep_spec import (  # the grid's values, re-exported: where the sweep modules import them
    DEFAULT_METRICS,
    MAX_NAME,
    MAX_ROWS,
    MAX_RUNS,
    METRICS,
    RUN_FORMAT,
    SHIELD_KINDS,
    TRAIN_SHIELDS,
    Grid,
    GridError,
    LearnerSpec,
    Protocol,
    RunSpec,
    ShieldSpec,
    Summary,
)
from shieldgame.scripts.sweep_spec import _freeze as _freeze

__all__ = [
    "GridError",
    "LearnerSpec",
    "ShieldSpec",
    "Protocol",
    "Summary",
    "Grid",
    "RunSpec",
    "METRICS",
    "DEFAULT_METRICS",
    "SHIELD_KINDS",
    "TRAIN_SHIELDS",
    "load_grid",
    "parse_grid",
    "shipped_grid",
    "shipped_grid_path",
    "example_text",
    "RUN_FORMAT",
    "MAX_RUNS",
    "MAX_ROWS",
    "MAX_NAME",
]


def parse_grid(data: Mapping[str, Any], *, source: str = "<grid>") -> Grid:
    """A :class:`~shieldgame.scripts.sweep_spec.Grid` from the parsed TOML ``data``; GridError naming ``source``
    and the entry otherwise (the checks are :mod:`shieldgame.scripts.sweep_parse`'s)."""
    return parse(data, source=source)


def load_grid(path: str | Path) -> Grid:
    """The grid in the TOML file ``path`` (GridError naming the file for anything wrong in it)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise GridError(f"{path}: no such grid file (shieldgame sweep --example prints one)") from None
    except (OSError, UnicodeDecodeError) as err:
        raise GridError(f"{path}: cannot read the grid file: {err}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise GridError(f"{path}: not valid TOML: {err}") from None
    except RecursionError:
        raise GridError(f"{path}: not a grid: its tables or arrays are nested too deeply") from None
    try:
        return parse_grid(data, source=str(path))
    except RecursionError:
        raise GridError(f"{path}: not a grid: an option's value is nested too deeply") from None


def shipped_grid_path(name: str) -> Path:
    """The path of a grid shipped with the package (``table2``, ``sweep_k``, ``credit``, ``movers``, ``example``)."""
    return Path(str(resources.files("shieldgame.scripts") / "grids" / f"{name}.toml"))


def shipped_grid(name: str) -> Grid:
    """A grid shipped with the package, by name."""
    return load_grid(shipped_grid_path(name))


def example_text() -> str:
    """The commented example grid (``shieldgame sweep --example``)."""
    return shipped_grid_path("example").read_text(encoding="utf-8")
