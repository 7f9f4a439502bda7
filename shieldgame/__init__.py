"""shieldgame: the predictive safety shield for Dyna-Q as a PettingZoo game.

The safety core (this package's ``model``, ``spec`` and ``controller``
modules) follows Sections IV-V of Jin, Krasowski and Vanneaux, "Predictive
Safety Shield for Dyna-Q Reinforcement Learning". The game's contract (agent
names, player protocol, :class:`Outcome`, :class:`StepRecord`) is
:mod:`shieldgame.protocol`; the game is :mod:`shieldgame.game`, its one
episode loop :func:`play` (in :mod:`shieldgame.episode_loop`).

Every name below loads on first use, so ``import shieldgame`` (and
``shieldgame --help``) imports neither numba (the compiled arenas and
controllers) nor PettingZoo until they are used.
"""

from __future__ import annotations

import importlib
import importlib.util
import types

from shieldgame.deprecation import moved_module as _moved_module
from shieldgame.deprecation import moved_names as _moved_names

__version__ = "0.1.0"

#: public name -> the module that defines it (imported on first use); ``__all__`` is these names
_LAZY = {
    "env": "shieldgame.game",
    "raw_env": "shieldgame.game",
    "multi_env": "shieldgame.multi_game",
    "play": "shieldgame.episode_loop",
    "multi_parallel_env": "shieldgame.multi_parallel",
    "play_multi": "shieldgame.multi_play",
    **dict.fromkeys(("Agent", "Outcome", "StepRecord"), "shieldgame.protocol"),
    "SafetyModel": "shieldgame.model",
    "SafetySpec": "shieldgame.spec",
    "Controller": "shieldgame.controller_protocol",
    "SafetyController": "shieldgame.controller",
    "PreconditionError": "shieldgame.controller",
    "ProbabilisticController": "shieldgame.probabilistic",
    "ShieldedEnv": "shieldgame.shielded_env",
    "ProductArena": "shieldgame.product",
    "SafetyAutomaton": "shieldgame.safety_automaton",
}
__all__ = list(_LAZY)
#: name withdrawn from the package's top -> the module it is imported from now (each access warns for one release)
_MOVED = {
    **dict.fromkeys(("AGENTS", "LEARNER", "SHIELD", "ValueLearner"), "shieldgame.protocol"),
    "SampleModel": "shieldgame.sample_model",
    **dict.fromkeys(("Trace", "EpisodeSummary"), "shieldgame.episode_loop"),
    **dict.fromkeys(("JointController", "CentralizedController", "FactoredController"), "shieldgame.joint_controller"),
    "raw_multi_env": "shieldgame.multi_game",
    "ModelArena": "shieldgame.model_arena",
}

# The repository's folders are the package's subpackages (agents/ is
# shieldgame.agents, arenas/ shieldgame.arenas, scripts/ shieldgame.scripts),
# joined by the install. Imported from the clone's own shieldgame/ folder
# without the editable install (a plain ``pip install .`` run from the clone's
# root), the folder shadows the installed package and has no subpackages.
if importlib.util.find_spec("shieldgame.arenas") is None:
    raise ImportError(
        f"shieldgame was imported from the source folder {__path__[0]} without the editable install, "
        "so its subpackages (shieldgame.arenas, shieldgame.agents, shieldgame.scripts) are missing. "
        "Run `bash scripts/setup.sh` in the clone (an editable install into .venv that works from anywhere), "
        "or run your code from outside the clone so that the installed package is imported.",
        name="shieldgame.arenas",
    )


class _Package(types.ModuleType):
    """The package's module type, so that the package pickles by name."""

    def __reduce__(self) -> tuple:
        # Pickled by name, as cloudpickle pickles a plain module: Ray, RLlib and SuperSuit's vector envs
        # pickle closures that name the package (a module subclass is otherwise refused).
        return importlib.import_module, (self.__name__,)


def _lazy(name: str) -> object:
    """A public name, imported from its module on first use and kept; else a submodule."""
    module = _LAZY.get(name)
    if module is None:
        if name.startswith("__") or importlib.util.find_spec(f"shieldgame.{name}") is None:
            raise AttributeError(f"module 'shieldgame' has no attribute {name!r}")
        return importlib.import_module(f"shieldgame.{name}")  # a submodule, as after ``import shieldgame.<name>``
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


__getattr__ = _moved_names(__name__, _MOVED, otherwise=_lazy)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


import sys as _sys  # noqa: E402

_sys.modules[__name__].__class__ = _Package
# The episode loop's module was shieldgame.play, the name of the function: its old imports
# (``from shieldgame.play import Trace``) work for one release and warn.
_sys.modules.setdefault(f"{__name__}.play", _moved_module(f"{__name__}.play", f"{__name__}.episode_loop"))
del _sys

# The shielded view is in Gymnasium's registry too (entry point string: nothing
# is imported until it is made): gymnasium.make("shieldgame/Shielded-v0", arena=..., ...).
# The entry point is the by-name factory of the players' layer, so the id is
# shielded by default (the fallback shield over the arena's maximal controller)
# and takes shield names ("fallback", "predictive", "none") as well as players.
import gymnasium as _gymnasium  # noqa: E402

if "shieldgame/Shielded-v0" not in _gymnasium.registry:
    _gymnasium.register(id="shieldgame/Shielded-v0", entry_point="shieldgame.agents.registry:make_shielded_env")
del _gymnasium
