"""shieldgame.arenas: the worlds of shieldgame, discrete MDPs as gymnasium Envs.

Every arena implements :class:`shieldgame.arenas.base.SafetyRelevant` (``successors()``,
``hazards(t)``, ``hazards_constant_from``, ``hazard_transitions()``, and it names
its actions, ``action_names``, and its ``fallback_action``) besides the gymnasium API. Grid arenas are data: a map file
``arenas/maps/<name>-<phase>.txt`` (or ``<name>.txt`` for an arena that is the
same in every phase) is all it takes to add one; :func:`names` and
:func:`make` find it and importing ``shieldgame.arenas`` registers it with gymnasium as
``arenas/<CamelName>-v0``. Arenas that are not map files (adapters) join with
:func:`register_arena`.

| arena            | grid | start cells (1-based) | goal | test phase                     |
|------------------|------|-----------------------|------|--------------------------------|
| ``paper-obstacle`` | 7x7 | 1-3, 8-10            | 47   | hazards in cells 23-26         |
| ``paper-gate``     | 6x6 | 3-5, 9-11            | 34   | gate in cell 16 closed for t<3 |

See :mod:`shieldgame.arenas.map_format` for the map format and :mod:`shieldgame.arenas.grid`
for the spaces, rewards and termination.

Worlds shared by several learners (:mod:`shieldgame.arenas.multi`) are map files
in ``arenas/maps/multi/``: :func:`multi_names` lists them, :func:`make_multi`
(or :func:`make`) builds a :class:`MultiGridArena`; they are not single-learner
gymnasium Envs, so :func:`names` and gymnasium's registry leave them out.

| arena              | grid | learners | what they must do                                |
|--------------------|------|----------|--------------------------------------------------|
| ``multi-corridor``   | 3x9  | 2        | swap the ends of a corridor (one may back off)   |
| ``multi-passing``    | 3x9  | 2        | pass each other in a corridor, one in its bay    |
| ``multi-crossroads`` | 8x8  | 4        | cross one junction from the four directions      |

>>> from shieldgame import arenas
>>> env = arenas.make("paper-gate", phase="test")
>>> obs, info = env.reset(seed=0, options={"start": arenas.paper_to_cell(4)})
>>> env.step(arenas.DOWN)[0], env.step(arenas.DOWN)[4]["collision"]
(9, True)
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium

from .base import (
    ACTION_NAMES,
    DOWN,
    LEFT,
    MOVES,
    RIGHT,
    STOP,
    UP,
    SafetyRelevant,
    action_names_of,
    fallback_action_of,
    transition_probabilities,
)
from .dynamics import (
    COLLISION_REWARD,
    DEFAULT_MAX_STEPS,
    GOAL_REWARD,
    STEP_REWARD,
    StepResult,
    TabularDynamics,
    greedy_rollout,
    tabular_dynamics_of,
)
from .grid import GridArena
from .layout import LEGEND, GridLayout, cell_to_paper, paper_to_cell
from .map_format import parse_map
from .paths import optimal_path, optimal_steps
from .multi import MultiGridArena, MultiLayout, parse_multi_map, random_multi_map

__all__ = [
    "SafetyRelevant",
    "transition_probabilities",
    "GridArena",
    "GridLayout",
    "TabularDynamics",
    "StepResult",
    "tabular_dynamics_of",
    "greedy_rollout",
    "action_names_of",
    "fallback_action_of",
    "UP",
    "DOWN",
    "LEFT",
    "RIGHT",
    "STOP",
    "ACTION_NAMES",
    "MOVES",
    "LEGEND",
    "DEFAULT_MAX_STEPS",
    "STEP_REWARD",
    "GOAL_REWARD",
    "COLLISION_REWARD",
    "PHASES",
    "MAPS_DIR",
    "make",
    "names",
    "phases",
    "map_path",
    "from_map",
    "load_map",
    "parse_map",
    "register_arena",
    "gym_id",
    "paper_to_cell",
    "cell_to_paper",
    "optimal_steps",
    "optimal_path",
    "MultiGridArena",
    "MultiLayout",
    "parse_multi_map",
    "random_multi_map",
    "MULTI_MAPS_DIR",
    "multi_names",
    "make_multi",
    "from_prism",
]

PHASES: tuple[str, ...] = ("train", "test")
MAPS_DIR: Path = Path(__file__).resolve().parent / "maps"
MULTI_MAPS_DIR: Path = MAPS_DIR / "multi"
#: the shipped PRISM models (``slippery-line.prism``, ``warehouse.prism``), for :func:`from_prism`
MODELS_DIR: Path = Path(__file__).resolve().parent / "models"

#: name -> factory(phase, **options) for arenas that are not map files
_FACTORIES: dict[str, Callable[..., gymnasium.Env]] = {}
_PHASE_SUFFIX = re.compile(r"^(?P<name>.+)-(?P<phase>" + "|".join(PHASES) + r")$")


def _check_phase(phase: str) -> str:
    if phase not in PHASES:
        raise ValueError(f"phase must be one of {list(PHASES)}, got {phase!r}")
    return phase


def _map_files() -> dict[str, dict[str | None, Path]]:
    """{name: {phase or None (all phases): path}} of the shipped map files."""
    out: dict[str, dict[str | None, Path]] = {}
    for path in sorted(MAPS_DIR.glob("*.txt")):
        m = _PHASE_SUFFIX.match(path.stem)
        name, phase = (m["name"], m["phase"]) if m else (path.stem, None)
        out.setdefault(name, {})[phase] = path
    return out


def names() -> list[str]:
    """Sorted names of every known arena (map files and registered factories)."""
    return sorted(set(_map_files()) | set(_FACTORIES))


def phases(name: str) -> list[str]:
    """The phases arena ``name`` offers."""
    if name in _FACTORIES:
        return list(PHASES)
    files = _map_files().get(name)
    if files is None:
        raise ValueError(f"unknown arena {name!r}; known arenas: {names()}")
    return list(PHASES) if None in files else [p for p in PHASES if p in files]


def map_path(name: str, phase: str = "train") -> Path:
    """The map file of arena ``name`` in ``phase``."""
    _check_phase(phase)
    files = _map_files().get(name)
    if files is None:
        raise ValueError(f"unknown map arena {name!r}; known map arenas: {sorted(_map_files())}")
    path = files.get(phase, files.get(None))
    if path is None:
        raise ValueError(f"arena {name!r} has no {phase!r} phase; it has {phases(name)}")
    return path


def from_map(text: str, **options: Any) -> GridArena:
    """A :class:`GridArena` from map text.

    Options: ``name``, ``phase``, ``gate_open``, ``max_steps``, ``render_mode``,
    ``cell_px`` (see :class:`GridArena`).
    """
    return GridArena(text, **options)


def load_map(path: str | os.PathLike[str], **options: Any) -> GridArena:
    """A :class:`GridArena` from a map file; the name defaults to the file's stem."""
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"map file {str(p)!r} is a directory; expected a path to a .txt map")
    if not p.is_file():
        raise ValueError(f"map file {str(p)!r} does not exist; expected a path to a .txt map")
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise ValueError(f"map file {str(p)!r} is not UTF-8 text ({err.reason} at byte {err.start}); "
                         "expected an ASCII map") from None
    except OSError as err:
        raise ValueError(f"map file {str(p)!r} cannot be read: {err.strerror or err}") from None
    options.setdefault("name", p.stem)
    return GridArena(text, **options)


def from_prism(path: str | os.PathLike[str], constants: Any = None, **options: Any) -> gymnasium.Env:
    """A PRISM MDP as an arena, built by Storm (the ``verify`` extra): :func:`shieldgame.arenas.prism.from_prism`.

    Options: ``avoid`` (the label to avoid, default ``'"bad"'``), ``goal``,
    ``reward``, ``max_steps``, ``fallback``, ``name``.
    """
    from .prism import from_prism as build

    return build(path, constants, **options)


def multi_names() -> list[str]:
    """Sorted names of the shipped multi-learner maps (``arenas/maps/multi/*.txt``)."""
    return sorted(p.stem for p in MULTI_MAPS_DIR.glob("*.txt"))


def make_multi(name: str, phase: str = "test", **options: Any) -> MultiGridArena:
    """The multi-learner arena ``name`` (see :func:`multi_names`).

    Options: ``max_steps``, ``gate_open``, ``render_mode`` (see
    :class:`MultiGridArena`); ``phase`` is a label, passed on to each
    learner's :meth:`MultiGridArena.learner_arena`.
    """
    _check_phase(phase)
    path = MULTI_MAPS_DIR / f"{name}.txt"
    if not isinstance(name, str) or not path.is_file():
        raise ValueError(f"unknown multi-learner arena {name!r}; known: {multi_names()}")
    options.setdefault("name", name)
    return MultiGridArena(path.read_text(encoding="utf-8"), phase=phase, **options)


def make(name: str, phase: str = "train", **options: Any) -> gymnasium.Env:
    """Arena ``name`` in ``phase`` (``"train"`` or ``"test"``).

    Options for map arenas: ``max_steps``, ``render_mode``, ``gate_open``
    (overrides the file's schedule), ``cell_px``. A multi-learner map's name
    gives its :class:`MultiGridArena` (:func:`make_multi`).
    """
    _check_phase(phase)
    if name in multi_names() and name not in _FACTORIES and name not in _map_files():
        return make_multi(name, phase, **options)
    if name in _FACTORIES:
        return _FACTORIES[name](phase, **options)
    path = map_path(name, phase)
    options.setdefault("name", name)
    options.setdefault("phase", phase)
    return load_map(path, **options)


def gym_id(name: str) -> str:
    """The gymnasium id of arena ``name``: ``paper-gate`` -> ``arenas/PaperGate-v0``."""
    camel = "".join(part[:1].upper() + part[1:] for part in re.split(r"[-_ ]+", name) if part)
    return f"arenas/{camel}-v0"


def _gym_entry(name: str, phase: str = "train", **options: Any) -> gymnasium.Env:
    """gymnasium entry point: ``gymnasium.make(gym_id(name), phase=..., **options)``."""
    return make(name, phase, **options)


_gym_entry.metadata = GridArena.metadata  # type: ignore[attr-defined]


def _register_gym(name: str) -> None:
    env_id = gym_id(name)
    if env_id not in gymnasium.registry:
        gymnasium.register(id=env_id, entry_point="shieldgame.arenas:_gym_entry", kwargs={"name": name})


def register_arena(name: str, factory: Callable[..., gymnasium.Env], *, replace: bool = False) -> None:
    """Add an arena that is not a map file (an adapter).

    ``factory(phase, **options)`` must return a gymnasium Env implementing
    :class:`SafetyRelevant`. The arena is also registered with gymnasium as
    :func:`gym_id` ``(name)``. Registering a known name needs ``replace=True``.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"arena name must be a non-empty str, got {name!r}")
    if not callable(factory):
        raise ValueError(f"factory for {name!r} must be callable, got {factory!r}")
    if not replace and (name in _FACTORIES or name in _map_files()):
        raise ValueError(f"arena {name!r} is already known; pass replace=True to replace it")
    _FACTORIES[name] = factory
    _register_gym(name)


for _name in names():
    _register_gym(_name)
del _name
