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

from shieldgame.deprecation import moved_names as _moved_names

from .base import DOWN, LEFT, RIGHT, STOP, UP, SafetyRelevant
from .catalog import MODELS_DIR, from_map, from_prism, load_map, make, make_multi, multi_names, names, register_arena
from .grid import GridArena
from .layout import cell_to_paper, paper_to_cell
from .multi import MultiGridArena

__all__ = [
    "make",
    "names",
    "make_multi",
    "multi_names",
    "register_arena",
    "load_map",
    "from_map",
    "from_prism",
    "GridArena",
    "MultiGridArena",
    "SafetyRelevant",
    "UP",
    "DOWN",
    "LEFT",
    "RIGHT",
    "STOP",
    "paper_to_cell",
    "cell_to_paper",
]

#: name withdrawn from the package's top -> the module it is imported from now (each access warns for one release)
_MOVED = {
    **dict.fromkeys(
        ("ACTION_NAMES", "MOVES", "transition_probabilities", "action_names_of", "fallback_action_of"),
        "shieldgame.arenas.base",
    ),
    **dict.fromkeys(
        (
            "TabularDynamics",
            "StepResult",
            "tabular_dynamics_of",
            "greedy_rollout",
            "DEFAULT_MAX_STEPS",
            "STEP_REWARD",
            "GOAL_REWARD",
            "COLLISION_REWARD",
        ),
        "shieldgame.arenas.dynamics",
    ),
    **dict.fromkeys(("GridLayout", "LEGEND"), "shieldgame.arenas.layout"),
    "parse_map": "shieldgame.arenas.map_format",
    **dict.fromkeys(("optimal_steps", "optimal_path"), "shieldgame.arenas.paths"),
    **dict.fromkeys(("MultiLayout", "parse_multi_map", "random_multi_map"), "shieldgame.arenas.multi"),
    **dict.fromkeys(
        ("PHASES", "MAPS_DIR", "MULTI_MAPS_DIR", "phases", "map_path", "gym_id"), "shieldgame.arenas.catalog"
    ),
}

__getattr__ = _moved_names(__name__, _MOVED)
