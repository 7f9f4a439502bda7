"""The players of the shield game: learners and shields behind one protocol.

The protocol (:class:`Agent`, :class:`Outcome`, ...) is :mod:`shieldgame.protocol`
and the action vocabulary :mod:`shieldgame.arenas.base`; both are re-exported
here. Players are imported lazily so that ``import shieldgame.agents`` stays
cheap and the torch learner only loads torch when it is asked for.
"""

from __future__ import annotations

import importlib
from typing import Any

from shieldgame.agents.base import deployment_copy, greedy_action
from shieldgame.arenas.base import ACTION_NAMES, DOWN, LEFT, RIGHT, STOP, UP
from shieldgame.protocol import Agent, Outcome, ValueLearner

_LAZY = {
    # learners
    "DynaQ": "shieldgame.agents.dyna_q",
    "DynaQConfig": "shieldgame.agents.dyna_q",
    "QLearning": "shieldgame.agents.dyna_q",
    "QNetwork": "shieldgame.agents.qnetwork",
    "QNetworkConfig": "shieldgame.agents.qnetwork",
    "RandomAgent": "shieldgame.agents.simple",
    "AdversarialAgent": "shieldgame.agents.simple",
    "KeyboardAgent": "shieldgame.agents.simple",
    # shields
    "PassThroughShield": "shieldgame.agents.fallback",
    "FallbackShield": "shieldgame.agents.fallback",
    "PredictiveShield": "shieldgame.agents.predictive",
    "PredictiveConfig": "shieldgame.agents.predictive_config",
    # third-party learners under the predictive shield
    "TorchQAdapter": "shieldgame.agents.adapters",
    "SB3DQNAdapter": "shieldgame.agents.adapters",
    # registry by name
    "make_learner": "shieldgame.agents.registry",
    "make_shield": "shieldgame.agents.registry",
    "learner_names": "shieldgame.agents.registry",
    "shield_names": "shieldgame.agents.registry",
    "make_shielded_env": "shieldgame.agents.registry",
}

__all__ = [
    "ACTION_NAMES", "UP", "DOWN", "LEFT", "RIGHT", "STOP",
    "Agent", "Outcome", "ValueLearner", "deployment_copy", "greedy_action", *_LAZY,
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'shieldgame.agents' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
