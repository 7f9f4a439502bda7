"""The one config base (agents/config.py): rules by field, plain values, dicts both ways, the messages of the validators."""

from __future__ import annotations

import json
import re
from dataclasses import FrozenInstanceError, dataclass
from typing import ClassVar

import numpy as np
import pytest

from shieldgame.agents.config import Config, Rules, count, custom, flag, number, one_of, optional
from shieldgame.agents.dyna_q import DynaQConfig
from shieldgame.agents.qnetwork import QNetworkConfig
from shieldgame.arenas.base import MAX_COUNT, MAX_HORIZON, boolean, integer, real

MODES = ("fast", "slow")


@dataclass(frozen=True)
class TinyConfig(Config):
    """The shapes of rule PredictiveConfig needs: a horizon, reals, a choice shown as a list, an optional seed,
    a bound that depends on an earlier field, and a flag."""

    RULES: ClassVar[Rules] = {
        "horizon": count(maximum=MAX_HORIZON),
        "alpha": number(low=0.0, high=1.0, low_open=True),
        "mode": one_of(list(MODES)),
        "seed": optional(count(maximum=None)),
        "margin": custom(
            lambda value, config: integer(
                value,
                "margin (horizon + margin is at most MAX_HORIZON)",
                minimum=0,
                maximum=MAX_HORIZON - config.horizon,
            )
        ),
        "verbose": flag(),
        "sizes": custom(lambda value, config: tuple(integer(v, "size", minimum=1) for v in value)),
    }

    horizon: int = 1
    alpha: float = 0.1
    mode: str = "fast"
    seed: int | None = None
    margin: int = 0
    verbose: bool = False
    sizes: tuple[int, ...] = (2, 3)


def _message(call, *args, **kwargs) -> str:
    with pytest.raises((ValueError, TypeError)) as info:
        call(*args, **kwargs)
    return str(info.value)


def test_rules_store_plain_values_and_the_config_stays_frozen() -> None:
    c = TinyConfig(
        horizon=np.int64(3),
        alpha=np.float32(0.5),
        seed=np.int32(7),
        margin=2,
        verbose=np.bool_(True),
        sizes=[4, np.int64(5)],
    )
    assert (c.horizon, c.alpha, c.seed, c.margin, c.verbose, c.sizes) == (3, 0.5, 7, 2, True, (4, 5))
    assert [type(v) for v in (c.horizon, c.alpha, c.seed, c.verbose)] == [int, float, int, bool]
    with pytest.raises(FrozenInstanceError):
        c.horizon = 2  # type: ignore[misc]


@pytest.mark.parametrize(
    "field, value, expected",
    [
        (
            "horizon",
            MAX_HORIZON + 1,
            lambda: _message(integer, MAX_HORIZON + 1, "horizon", minimum=0, maximum=MAX_HORIZON),
        ),
        ("horizon", 1.5, lambda: _message(integer, 1.5, "horizon")),
        ("alpha", 0, lambda: _message(real, 0, "alpha", low=0.0, high=1.0, low_open=True)),
        ("alpha", float("nan"), lambda: _message(real, float("nan"), "alpha")),
        ("seed", -1, lambda: _message(integer, -1, "seed", minimum=0)),
        ("verbose", 1, lambda: _message(boolean, 1, "verbose")),
        ("mode", "medium", lambda: "mode must be one of ['fast', 'slow'], got 'medium'"),
        ("sizes", (1, 0), lambda: _message(integer, 0, "size", minimum=1)),
    ],
)
def test_a_bad_field_raises_the_shared_validators_message(field, value, expected) -> None:
    assert _message(TinyConfig, **{field: value}) == expected()


def test_a_bound_may_depend_on_an_earlier_field() -> None:
    assert TinyConfig(horizon=MAX_HORIZON - 2, margin=2).margin == 2
    with pytest.raises(ValueError, match=re.escape("margin (horizon + margin is at most MAX_HORIZON) must be <= 2")):
        TinyConfig(horizon=MAX_HORIZON - 2, margin=3)


def test_dicts_both_ways_and_unknown_keys_named() -> None:
    c = TinyConfig(horizon=2, seed=5, sizes=(7, 8))
    values = c.to_dict()
    assert values["sizes"] == [7, 8]
    assert TinyConfig.from_dict(json.loads(json.dumps(values))) == c
    with pytest.raises(ValueError, match=re.escape("unknown TinyConfig fields ['bogus', 'extra']; known: ['alpha',")):
        TinyConfig.from_dict({"bogus": 1, "extra": 2, "horizon": 1})


def test_the_learners_configs_keep_their_messages() -> None:
    assert _message(DynaQConfig, alpha=0) == "alpha (learning rate) must be in (0, 1], got 0"
    assert (
        _message(DynaQConfig, planning_steps=MAX_COUNT + 1)
        == f"planning_steps must be <= {MAX_COUNT}, got {MAX_COUNT + 1}"
    )
    assert _message(QNetworkConfig, encoding="pixels") == "encoding must be one of ('onehot', 'rowcol'), got 'pixels'"
    assert _message(QNetworkConfig, encoding="rowcol") == "encoding 'rowcol' needs shape=(rows, cols) of the grid"
    assert _message(QNetworkConfig, shape=(2, 3, 4)) == "shape must be (rows, cols), got (2, 3, 4)"
    assert _message(QNetworkConfig, hidden=(8, 0)) == "hidden layer width must be >= 1, got 0"
    assert _message(QNetworkConfig, tau=0) == "tau must be in (0, 1], got 0"


def test_qnetwork_config_stores_plain_numbers_so_its_dict_is_json() -> None:
    c = QNetworkConfig(batch_size=np.int64(8), learning_rate=np.float64(0.01), hidden=[np.int64(4)], shape=None)
    assert json.loads(json.dumps(c.to_dict()))["batch_size"] == 8
    assert QNetworkConfig.from_dict(c.to_dict()) == c


def test_predictive_config_keeps_its_messages_and_goes_through_dicts() -> None:
    from shieldgame.agents.predictive_config import PredictiveConfig

    assert _message(PredictiveConfig, alpha=0) == "alpha must be in (0.0, 1.0], got 0"
    assert _message(PredictiveConfig, gamma=1) == "gamma must be in [0.0, 1.0), got 1"
    assert (
        _message(PredictiveConfig, planning="fast") == "planning must be one of ['compiled', 'reference'], got 'fast'"
    )
    assert _message(PredictiveConfig, planner="exact") == "planner must be one of ['sampler', 'converged'], got 'exact'"
    assert _message(PredictiveConfig, seed=-1) == "seed must be >= 0, got -1"
    assert _message(PredictiveConfig, tolerance=0) == "tolerance must be > 0.0, got 0"
    assert _message(PredictiveConfig, horizon=MAX_HORIZON - 3, window_margin=4) == (
        f"window_margin (horizon + window_margin is at most MAX_HORIZON = {MAX_HORIZON}) must be <= 3, got 4"
    )
    c = PredictiveConfig(horizon=np.int64(3), seed=np.int32(7), epsilon=np.float32(0.5), planner="converged")
    assert [type(v) for v in (c.horizon, c.seed, c.epsilon)] == [int, int, float]
    assert PredictiveConfig.from_dict(json.loads(json.dumps(c.to_dict()))) == c
    with pytest.raises(ValueError, match=re.escape("unknown PredictiveConfig fields ['K']")):
        PredictiveConfig.from_dict({"K": 5})
