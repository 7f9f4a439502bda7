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
