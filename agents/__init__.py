"""The players of the shield game: learners and shields behind one protocol.

Names are imported lazily so that ``import agents`` stays cheap and the torch
learner only loads torch when it is asked for.
"""

from __future__ import annotations

import importlib
from typing import Any

from agents.base import (
    ACTION_NAMES, DOWN, LEFT, RIGHT, STOP, UP, Agent, Outcome, ValueLearner, deployment_copy, greedy_action,
)

_LAZY = {
    # learners
    "DynaQ": "agents.dyna_q",
    "DynaQConfig": "agents.dyna_q",
    "QLearning": "agents.dyna_q",
    "QNetwork": "agents.qnetwork",
    "QNetworkConfig": "agents.qnetwork",
    "RandomAgent": "agents.simple",
    "AdversarialAgent": "agents.simple",
    "KeyboardAgent": "agents.simple",
    # shields
    "PassThroughShield": "agents.shields",
    "FallbackShield": "agents.shields",
    "PredictiveShield": "agents.shields",
    "PredictiveConfig": "agents.shields",
    # registry by name
    "make_learner": "agents.registry",
    "make_shield": "agents.registry",
    "learner_names": "agents.registry",
    "shield_names": "agents.registry",
}

__all__ = [
    "ACTION_NAMES", "UP", "DOWN", "LEFT", "RIGHT", "STOP",
    "Agent", "Outcome", "ValueLearner", "deployment_copy", "greedy_action", *_LAZY,
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'agents' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
