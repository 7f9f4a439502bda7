"""A sweep grid as values: the learner, shield, protocol and summary configurations, the runs and their keys.

:mod:`shieldgame.scripts.sweep_grid` reads them from a grid file (the file's
format is described there) and :mod:`shieldgame.scripts.sweep_parse` checks
each section; everything else (the check against the worlds, the runs, the
store, the report) reads these values.
"""

from __future__ import annotations

import hashlib
import json
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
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
