"""The players of the shield game: learners and shields behind one protocol.

The protocol (:class:`shieldgame.Agent`, :class:`shieldgame.Outcome`, ...) is
:mod:`shieldgame.protocol` and the action vocabulary :mod:`shieldgame.arenas.base`.
Players are imported lazily so that ``import shieldgame.agents`` stays cheap and
the torch learner only loads torch when it is asked for. Specialised players
and helpers are imported from their modules (:mod:`shieldgame.agents.adapters`,
:mod:`shieldgame.agents.simple`, :mod:`shieldgame.agents.registry`, ...).
"""

from __future__ import annotations

import importlib
from typing import Any

from shieldgame.deprecation import moved_names as _moved_names

#: public name -> the module that defines it (imported on first use); ``__all__`` is these names
_LAZY = {
    # learners
    "DynaQ": "shieldgame.agents.dyna_q",
    "DynaQConfig": "shieldgame.agents.dyna_q",
    "QNetwork": "shieldgame.agents.qnetwork",
    "QNetworkConfig": "shieldgame.agents.qnetwork",
    "RandomAgent": "shieldgame.agents.simple",
    # shields
    "PassThroughShield": "shieldgame.agents.fallback",
    "FallbackShield": "shieldgame.agents.fallback",
    "PredictiveShield": "shieldgame.agents.predictive",
    "PredictiveConfig": "shieldgame.agents.predictive_config",
    # by name
    "make_learner": "shieldgame.agents.registry",
    "make_shield": "shieldgame.agents.registry",
    "make_shielded_env": "shieldgame.agents.registry",
}
__all__ = list(_LAZY)
#: name withdrawn from the package's top -> the module it is imported from now (each access warns for one release)
_MOVED = {
    **dict.fromkeys(("UP", "DOWN", "LEFT", "RIGHT", "STOP"), "shieldgame.arenas"),
    "ACTION_NAMES": "shieldgame.arenas.base",
    **dict.fromkeys(("Agent", "Outcome"), "shieldgame"),
    "ValueLearner": "shieldgame.protocol",
    **dict.fromkeys(("deployment_copy", "greedy_action"), "shieldgame.agents.base"),
    "QLearning": "shieldgame.agents.dyna_q",
    **dict.fromkeys(("AdversarialAgent", "KeyboardAgent"), "shieldgame.agents.simple"),
    **dict.fromkeys(("learner_names", "shield_names"), "shieldgame.agents.registry"),
    **dict.fromkeys(("TorchQAdapter", "SB3DQNAdapter"), "shieldgame.agents.adapters"),
}


def _lazy(name: str) -> Any:
    """A public name, imported from its module on first use and kept."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'shieldgame.agents' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


__getattr__ = _moved_names(__name__, _MOVED, otherwise=_lazy)
