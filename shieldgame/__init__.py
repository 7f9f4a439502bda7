"""shieldgame: the predictive safety shield for Dyna-Q as a PettingZoo game.

The safety core (this package's ``model``, ``spec`` and ``controller``
modules) follows Sections IV-V of Jin, Krasowski and Vanneaux, "Predictive
Safety Shield for Dyna-Q Reinforcement Learning".
"""

from shieldgame.controller import PreconditionError, SafetyController
from shieldgame.model import SafetyModel
from shieldgame.sample_model import SampleModel
from shieldgame.spec import SafetySpec

__all__ = ["PreconditionError", "SafetyController", "SafetyModel", "SafetySpec", "SampleModel"]
__version__ = "0.1.0"

# The game and the runner (issue 4). ``play`` is imported eagerly because the
# function shares its name with its module (a lazy import would be shadowed by
# the submodule); the rest lazily, so ``import shieldgame`` does not load
# PettingZoo or numba until they are used.
from shieldgame.play import EpisodeSummary, StepRecord, Trace, play  # noqa: E402

_LAZY = {
    "env": "shieldgame.game",
    "raw_env": "shieldgame.game",
    "LEARNER": "shieldgame.game",
    "SHIELD": "shieldgame.game",
    "ModelArena": "shieldgame.model_arena",
}
__all__ += ["play", "Trace", "StepRecord", "EpisodeSummary", *_LAZY]


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'shieldgame' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
