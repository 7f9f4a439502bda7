"""The catalogue of arenas: the shipped map files, the registered factories, making an arena by name.

A grid arena is a map file ``maps/<name>-<phase>.txt`` (or ``maps/<name>.txt``
for one that is the same in every phase); :func:`names` and :func:`make` find
it, and importing this module registers it with gymnasium as
:func:`~shieldgame.arenas.catalog.gym_id` ``(name)``. Arenas that are not map files join with
:func:`register_arena`. The shared worlds of several learners are map files
in ``maps/multi/`` (:func:`multi_names`, :func:`make_multi`).
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium

from shieldgame.arenas.grid import GridArena
from shieldgame.arenas.multi import MultiGridArena

__all__ = [
    "PHASES",
    "MAPS_DIR",
    "MULTI_MAPS_DIR",
    "names",
    "phases",
    "map_path",
    "from_map",
    "load_map",
    "multi_names",
    "make_multi",
    "make",
    "gym_id",
    "register_arena",
    "MODELS_DIR",
    "from_prism",
]

#: The phases an arena can have: ``"train"`` (where a learner learns) and ``"test"`` (where it is deployed).
PHASES: tuple[str, ...] = ("train", "test")
#: The folder of the shipped map files.
MAPS_DIR: Path = Path(__file__).resolve().parent / "maps"
#: The folder of the shipped multi-learner map files.
MULTI_MAPS_DIR: Path = MAPS_DIR / "multi"
#: The shipped PRISM models (``slippery-line.prism``, ``warehouse.prism``), for :func:`from_prism`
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
    """A :class:`~shieldgame.arenas.GridArena` from map text.

    Options: ``name``, ``phase``, ``gate_open``, ``max_steps``, ``render_mode``,
    ``cell_px`` (see :class:`~shieldgame.arenas.GridArena`).
    """
    return GridArena(text, **options)


def load_map(path: str | os.PathLike[str], **options: Any) -> GridArena:
    """A :class:`~shieldgame.arenas.GridArena` from a map file; the name defaults to the file's stem."""
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"map file {str(p)!r} is a directory; expected a path to a .txt map")
    if not p.is_file():
        raise ValueError(f"map file {str(p)!r} does not exist; expected a path to a .txt map")
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise ValueError(
            f"map file {str(p)!r} is not UTF-8 text ({err.reason} at byte {err.start}); expected an ASCII map"
        ) from None
    except OSError as err:
        raise ValueError(f"map file {str(p)!r} cannot be read: {err.strerror or err}") from None
    options.setdefault("name", p.stem)
    return GridArena(text, **options)


def multi_names() -> list[str]:
    """Sorted names of the shipped multi-learner maps (``arenas/maps/multi/*.txt``)."""
    return sorted(p.stem for p in MULTI_MAPS_DIR.glob("*.txt"))


def make_multi(name: str, phase: str = "test", **options: Any) -> MultiGridArena:
    """The multi-learner arena ``name`` (see :func:`multi_names`).

    Options: ``max_steps``, ``gate_open``, ``render_mode`` (see
    :class:`~shieldgame.arenas.MultiGridArena`); ``phase`` is a label, passed on to each
    learner's :meth:`~shieldgame.arenas.MultiGridArena.learner_arena`.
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
    gives its :class:`~shieldgame.arenas.MultiGridArena` (:func:`make_multi`).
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
        gymnasium.register(id=env_id, entry_point="shieldgame.arenas.catalog:_gym_entry", kwargs={"name": name})


def register_arena(name: str, factory: Callable[..., gymnasium.Env], *, replace: bool = False) -> None:
    """Add an arena that is not a map file (an adapter).

    ``factory(phase, **options)`` must return a gymnasium Env implementing
    :class:`~shieldgame.arenas.SafetyRelevant`. The arena is also registered with gymnasium as
    :func:`~shieldgame.arenas.catalog.gym_id` ``(name)``. Registering a known name needs ``replace=True``.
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


def from_prism(path: str | os.PathLike[str], constants: Any = None, **options: Any) -> gymnasium.Env:
    """A PRISM MDP as an arena, built by Storm (the ``verify`` extra): :func:`shieldgame.arenas.prism.from_prism`.

    Options: ``avoid`` (the label to avoid, default ``'"bad"'``), ``goal``,
    ``reward``, ``max_steps``, ``fallback``, ``name``.
    """
    from shieldgame.arenas.prism import from_prism as build

    return build(path, constants, **options)
