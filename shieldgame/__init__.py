"""shieldgame: the predictive safety shield for Dyna-Q as a PettingZoo game.

The safety core (this package's ``model``, ``spec`` and ``controller``
modules) follows Sections IV-V of Jin, Krasowski and Vanneaux, "Predictive
Safety Shield for Dyna-Q Reinforcement Learning". The game's contract (agent
names, player protocol, :class:`Outcome`, :class:`StepRecord`) is
:mod:`shieldgame.protocol`; the game is :mod:`shieldgame.game`, its one
episode loop :func:`play`.
"""

from shieldgame.controller import PreconditionError, SafetyController
from shieldgame.controller_protocol import Controller
from shieldgame.model import SafetyModel
from shieldgame.protocol import AGENTS, LEARNER, SHIELD, Agent, Outcome, StepRecord, ValueLearner
from shieldgame.probabilistic import ProbabilisticController
from shieldgame.sample_model import SampleModel
from shieldgame.spec import SafetySpec

__all__ = [
    "PreconditionError", "SafetyController", "ProbabilisticController", "Controller", "SafetyModel", "SafetySpec", "SampleModel",
    "AGENTS", "LEARNER", "SHIELD", "Agent", "Outcome", "StepRecord", "ValueLearner",
]
__version__ = "0.1.0"

# ``play`` is imported eagerly because the function shares its name with its
# module (a lazy import would be shadowed by the submodule). The game and the
# model arena load lazily, so ``import shieldgame`` does not import PettingZoo
# until they are used (the controller's compiled check does load numba).
from shieldgame.play import EpisodeSummary, Trace, play  # noqa: E402

_LAZY = {
    "env": "shieldgame.game",
    "raw_env": "shieldgame.game",
    "ModelArena": "shieldgame.model_arena",
    "ShieldedEnv": "shieldgame.shielded_env",
    "JointController": "shieldgame.joint_controller",
    "CentralizedController": "shieldgame.joint_controller",
    "FactoredController": "shieldgame.joint_controller",
    "multi_env": "shieldgame.multi_game",
    "raw_multi_env": "shieldgame.multi_game",
    "play_multi": "shieldgame.multi_play",
}
__all__ += ["play", "Trace", "EpisodeSummary", *_LAZY]


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'shieldgame' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value

# The shielded view is in Gymnasium's registry too (entry point string: nothing
# is imported until it is made): gymnasium.make("shieldgame/Shielded-v0", arena=..., ...).
# The entry point is the by-name factory of the players' layer, so the id is
# shielded by default (the fallback shield over the arena's maximal controller)
# and takes shield names ("fallback", "predictive", "none") as well as players.
import gymnasium as _gymnasium  # noqa: E402

if "shieldgame/Shielded-v0" not in _gymnasium.registry:
    _gymnasium.register(id="shieldgame/Shielded-v0", entry_point="shieldgame.agents.registry:make_shielded_env")
del _gymnasium
