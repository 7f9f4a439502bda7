"""Experiment grids: the TOML file of ``shieldgame sweep``, checked and expanded into runs.

A grid names the worlds, the seeds, the learners and the shields, each
learner or shield with fixed options and optional ``axes`` (option -> list of
values, expanded as a product), and the deployment protocol. A *run* is one
training (world, learner configuration, seed) followed by the deployments of
every shield configuration that shares that learner, from every start cell;
each deployment is one row of the results table.

Every run is keyed by a hash of its configuration (:attr:`RunSpec.key`), so a
result stored under that key belongs to exactly that configuration: a sweep
resumed or extended (more seeds, another world) reruns only the keys it does
not find.

Seeds. Training uses ``derived_seed(arena_key(world), seed, learner.seed_key)``
and a deployment ``derived_seed(arena_key(world), seed, *shield.seed_keys,
start)`` (:func:`shieldgame.scripts.reproduce_runs.derived_seed`): a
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

import hashlib
import json
import tomllib
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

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

#: Bumped whenever a run's rows would change for the same configuration (it enters every run key).
RUN_FORMAT = 2

SHIELD_KINDS = ("pass-through", "fallback", "predictive")
#: The shields a learner can train under (``train_shield``): none (unshielded, the paper's protocol) or a shield kind.
TRAIN_SHIELDS = ("none", "fallback", "predictive")

#: The most runs (trainings) a grid may hold: counted before any run is made, a larger grid is refused.
MAX_RUNS = 100_000
#: The most deployments (rows of the results table) a grid may hold.
MAX_ROWS = 1_000_000
#: The longest grid name (it names files: ``<name>-summary.json`` must fit a file name).
MAX_NAME = 100

#: The numeric per-deployment columns a summary or a plot can take (timings contain ``seconds``).
METRICS: dict[str, str] = {
    "success": "reached the goal without a collision (0/1)",
    "ratio": "time steps / optimal time steps, successful runs only",
    "collision": "entered a hazard (0/1)",
    "stuck": "neither goal nor collision within max_steps (0/1)",
    "steps": "real time steps of the episode",
    "interventions": "steps on which the shield changed the proposal",
    "planned_steps": "steps on which a predictive shield planned",
    "backups": "planning backups over the episode",
    "seconds_per_step": "decision time (learner + shield) per time step",
    "planning_seconds": "decision time of the planning steps over their number",
    "training_seconds": "the learner's training time (the same for every deployment of a run)",
}
DEFAULT_METRICS = ("success", "ratio", "collision", "stuck", "interventions", "seconds_per_step")


class GridError(ValueError):
    """A grid file that cannot be run; the message names the file and the entry."""


def _freeze(value: Any) -> Any:
    """TOML values as hashable, order-independent Python values (dicts become sorted item tuples)."""
    if isinstance(value, Mapping):
        return tuple(sorted((str(k), _freeze(v)) for k, v in value.items()))
    if isinstance(value, (list, tuple)):
        return tuple(_freeze(v) for v in value)
    return value


def _thaw(value: Any) -> Any:
    if (
        isinstance(value, tuple)
        and all(isinstance(v, tuple) and len(v) == 2 and isinstance(v[0], str) for v in value)
        and value
    ):
        return {k: _thaw(v) for k, v in value}
    if isinstance(value, tuple):
        return [_thaw(v) for v in value]
    return value


@dataclass(frozen=True)
class LearnerSpec:
    """One learner configuration: ``kind`` built by ``agents.make_learner`` with ``options``, trained once per run."""

    name: str
    kind: str
    options: tuple[tuple[str, Any], ...] = ()
    train_phase: str | None = None  # None: the protocol's
    seed_key: int = 0
    seeds: int | None = None  # at most this many of the grid's seeds (the first ones)
    train_shield: str | None = None  # None: the protocol's
    base: str = ""  # the grid entry's name before its axes were expanded

    @property
    def option_dict(self) -> dict[str, Any]:
        return {k: _thaw(v) for k, v in self.options}

    def config(self) -> dict[str, Any]:
        """What the run's rows depend on (the key's part)."""
        return {
            "name": self.name,
            "kind": self.kind,
            "options": self.option_dict,
            "train_phase": self.train_phase,
            "seed_key": self.seed_key,
            "train_shield": self.train_shield,
        }


@dataclass(frozen=True)
class ShieldSpec:
    """One shield configuration deployed after the training of every learner it names."""

    name: str
    kind: str
    options: tuple[tuple[str, Any], ...] = ()
    learners: tuple[str, ...] = ()  # () : every learner
    seed_keys: tuple[Any, ...] = ()  # () : (2, crc32 of the name)
    base: str = ""

    @property
    def option_dict(self) -> dict[str, Any]:
        return {k: _thaw(v) for k, v in self.options}

    @property
    def enforce(self) -> bool:
        """The game refuses unsafe actions for every shield but the pass-through one (whose collisions are recorded)."""
        return self.kind != "pass-through"

    @property
    def risk_budget(self) -> float | None:
        """The episode risk budget p it deploys under (the ``risk_budget`` option), or None."""
        return self.option_dict.get("risk_budget")

    def applies_to(self, learner: LearnerSpec) -> bool:
        return not self.learners or learner.name in self.learners or learner.base in self.learners

    def resolved_seed_keys(self) -> tuple[int, ...]:
        """The integers of the deployment seeds: given ones, option values (``"epsilon*1e6"`` scales), or defaults."""
        if not self.seed_keys:
            return (2, zlib.crc32(self.name.encode("utf-8")))
        options = self.option_dict
        out = []
        for key in self.seed_keys:
            if isinstance(key, int):
                out.append(key)
                continue
            option, _, scale = str(key).partition("*")
            value = options[option]
            resolved = int(round(float(value) * float(scale))) if scale else int(value)
            if not 0 <= resolved < 2**63:
                raise ValueError(f"seed key {key!r} is {resolved}; a seed key is an integer in 0..2**63-1")
            out.append(resolved)
        return tuple(out)

    def config(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "options": self.option_dict,
            "seed_keys": list(self.resolved_seed_keys()),
        }


@dataclass(frozen=True)
class Protocol:
    """How a run trains and deploys (shared by every run of the grid)."""

    train_phase: str = "train"
    test_phase: str = "test"
    max_steps: int = 100
    starts: str | tuple[int, ...] = "default"
    train_shield: str = "none"

    def config(self) -> dict[str, Any]:
        return {
            "train_phase": self.train_phase,
            "test_phase": self.test_phase,
            "max_steps": self.max_steps,
            "starts": self.starts if isinstance(self.starts, str) else list(self.starts),
            "train_shield": self.train_shield,
        }


@dataclass(frozen=True)
class Summary:
    """The summary tables and plots: grouping columns, the plot's x axis, the metrics."""

    group_by: tuple[str, ...] = ("world", "learner", "shield")
    plot_axis: str | None = None
    metrics: tuple[str, ...] = DEFAULT_METRICS


@dataclass(frozen=True)
class RunSpec:
    """One run: a training of ``learner`` in ``world`` with ``seed``, then every deployment of ``shields``."""

    world: str
    learner: LearnerSpec
    seed: int
    shields: tuple[ShieldSpec, ...]
    protocol: Protocol

    @property
    def train_shield(self) -> str:
        """The shield the learner trains under: its own, else the protocol's (``"none"``: unshielded)."""
        return self.learner.train_shield or self.protocol.train_shield

    def config(self) -> dict[str, Any]:
        return {
            "format": RUN_FORMAT,
            "world": self.world,
            "seed": self.seed,
            "learner": self.learner.config(),
            "shields": [s.config() for s in self.shields],
            "protocol": self.protocol.config(),
        }

    @property
    def key(self) -> str:
        """The hash of the configuration: the run's name in a store (20 hex digits of SHA-256)."""
        text = json.dumps(self.config(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode("utf-8")).hexdigest()[:20]


@dataclass(frozen=True)
class Grid:
    """A checked grid: worlds x seeds x learner configurations, each with the shields it deploys."""

    name: str
    worlds: tuple[str, ...]
    seeds: tuple[int, ...]
    learners: tuple[LearnerSpec, ...]
    shields: tuple[ShieldSpec, ...]
    protocol: Protocol = field(default_factory=Protocol)
    summary: Summary = field(default_factory=Summary)
    source: str = ""

    def runs(self) -> list[RunSpec]:
        """Every run, in the grid's order (world, learner, seed): the order of the results table."""
        out = []
        for world in self.worlds:
            for learner in self.learners:
                shields = tuple(s for s in self.shields if s.applies_to(learner))
                if not shields:
                    continue
                seeds = self.seeds if learner.seeds is None else self.seeds[: learner.seeds]
                for seed in seeds:
                    out.append(RunSpec(world, learner, seed, shields, self.protocol))
        return out

    def with_(self, **changes: Any) -> "Grid":
        return replace(self, **changes)


def parse_grid(data: Mapping[str, Any], *, source: str = "<grid>") -> Grid:
    """A :class:`Grid` from the parsed TOML ``data``; GridError naming ``source`` and the entry otherwise.

    The checks are :mod:`shieldgame.scripts.sweep_parse`'s.
    """
    from shieldgame.scripts.sweep_parse import parse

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
    """The path of a grid shipped with the package (``table2``, ``sweep_k``, ``credit``, ``example``)."""
    return Path(str(resources.files("shieldgame.scripts") / "grids" / f"{name}.toml"))


def shipped_grid(name: str) -> Grid:
    """A grid shipped with the package, by name."""
    return load_grid(shipped_grid_path(name))


def example_text() -> str:
    """The commented example grid (``shieldgame sweep --example``)."""
    return shipped_grid_path("example").read_text(encoding="utf-8")
