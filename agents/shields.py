"""The shield players: pass-through, fallback (post-posed) and predictive (Algorithm 1), in one import.

* :class:`~shieldgame.agents.PassThroughShield` and :class:`~shieldgame.agents.FallbackShield`:
  :mod:`shieldgame.agents.fallback`;
* :class:`~shieldgame.agents.PredictiveShield`: :mod:`shieldgame.agents.predictive`, its
  hyperparameters :class:`~shieldgame.agents.PredictiveConfig` in :mod:`shieldgame.agents.predictive_config`.
"""

from __future__ import annotations

from shieldgame.agents.fallback import FallbackShield, PassThroughShield
from shieldgame.agents.predictive import PredictiveShield
from shieldgame.agents.predictive_config import PLANNERS, PLANNING_MODES, PredictiveConfig

__all__ = ["PassThroughShield", "FallbackShield", "PredictiveShield", "PredictiveConfig", "PLANNING_MODES", "PLANNERS"]
