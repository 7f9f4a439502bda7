"""Players by name, for scripts and the command line.

``make_learner("dyna-q", arena, seed=0, planning_steps=20)`` builds a learner
sized for ``arena``; keyword arguments other than ``seed`` override fields of
the learner's config dataclass. Unknown names raise a ``ValueError`` listing
the known ones.

The learner part is below; the shield part (``make_shield`` /
``shield_names``) lives in its own section at the end of this file.
"""

from __future__ import annotations

from typing import Any, Callable

from shieldgame.arenas.base import sizes_of

__all__ = ["make_learner", "learner_names", "make_shield", "shield_names", "VALUE_LEARNERS", "make_shielded_env"]


# ---------------------------------------------------------------------------
# learners
# ---------------------------------------------------------------------------
def _dyna_q(arena: Any, seed: int | None, overrides: dict[str, Any]) -> Any:
    from shieldgame.agents.dyna_q import DynaQ, DynaQConfig

    return DynaQ.for_arena(arena, DynaQConfig.from_dict(overrides), seed=seed)  # from_dict lists the known fields


def _q_learning(arena: Any, seed: int | None, overrides: dict[str, Any]) -> Any:
    from shieldgame.agents.dyna_q import QLEARNING_DEFAULTS, DynaQConfig, QLearning

    overrides = {**QLEARNING_DEFAULTS, **overrides}
    return QLearning.for_arena(arena, DynaQConfig.from_dict(overrides), seed=seed)


def _qnetwork(arena: Any, seed: int | None, overrides: dict[str, Any]) -> Any:
    from shieldgame.agents.qnetwork import QNetwork  # imports torch: only when asked for

    return QNetwork.for_arena(arena, seed=seed, **overrides)


def _random(arena: Any, seed: int | None, overrides: dict[str, Any]) -> Any:
    from shieldgame.agents.simple import RandomAgent

    return RandomAgent(sizes_of(arena)[1], seed=seed, **overrides)


def _adversarial(arena: Any, seed: int | None, overrides: dict[str, Any]) -> Any:
    from shieldgame.agents.simple import AdversarialAgent

    if overrides:
        raise ValueError(f"the adversarial agent takes no options, got {sorted(overrides)}")
    return AdversarialAgent.from_arena(arena)


def _keyboard(arena: Any, seed: int | None, overrides: dict[str, Any]) -> Any:
    from shieldgame.agents.simple import KeyboardAgent

    return KeyboardAgent(**overrides)


#: name -> factory(arena, seed, config overrides). Learners first (ValueLearners), then the simple players.
_LEARNERS: dict[str, Callable[[Any, int | None, dict[str, Any]], Any]] = {
    "dyna-q": _dyna_q,
    "q-learning": _q_learning,
    "qnetwork": _qnetwork,
    "random": _random,
    "adversarial": _adversarial,
    "keyboard": _keyboard,
}

#: The names that learn and expose q_values/model (usable by the predictive shield).
VALUE_LEARNERS = ("dyna-q", "q-learning", "qnetwork")


def learner_names() -> list[str]:
    """Every name :func:`make_learner` accepts."""
    return list(_LEARNERS)


def make_learner(name: str, arena: Any, *, seed: int | None = None, **config: Any) -> Any:
    """The learner (or simple player) ``name`` sized for ``arena``.

    ``config`` overrides the hyperparameters (``DynaQConfig`` fields for the
    tabular learners, ``QNetworkConfig`` fields for ``qnetwork``).
    """
    factory = _LEARNERS.get(name)
    if factory is None:
        raise ValueError(f"unknown learner {name!r}; known learners: {', '.join(_LEARNERS)}")
    return factory(arena, seed, dict(config))


# ---------------------------------------------------------------------------
# shields
# ---------------------------------------------------------------------------
# Every shield factory takes (controller, learner=None, **config) so callers
# can build any of them the same way; unused arguments are accepted, unknown
# config keys are refused.
def _pass_through(controller: Any = None, learner: Any = None, **config: Any) -> Any:
    from shieldgame.agents.shields import PassThroughShield

    if config:
        raise ValueError(f"the pass-through shield takes no options, got {sorted(config)}")
    return PassThroughShield()


def _fallback(controller: Any, learner: Any = None, **config: Any) -> Any:
    from shieldgame.agents.shields import FallbackShield

    if config:
        raise ValueError(
            f"the fallback shield takes no options (the fallback is the controller's), got {sorted(config)}"
        )
    return FallbackShield(controller)


def _predictive(controller: Any, learner: Any = None, **config: Any) -> Any:
    from shieldgame.agents.shields import PredictiveConfig, PredictiveShield

    if learner is None:
        raise ValueError("the predictive shield needs the learner whose q_values and model it plans with")
    # A learner that names its own planner settings (the adapters of third-party networks) gets them.
    settings = getattr(learner, "predictive_config", None)
    return PredictiveShield(
        controller, learner, settings(**config) if callable(settings) else PredictiveConfig(**config)
    )


#: name -> factory(controller, learner=None, **PredictiveConfig fields)
_SHIELDS: dict[str, Callable[..., Any]] = {
    "pass-through": _pass_through,
    "fallback": _fallback,
    "predictive": _predictive,
}


def shield_names() -> list[str]:
    """Every name :func:`make_shield` accepts."""
    return list(_SHIELDS)


def make_shield(name: str, *args: Any, **kwargs: Any) -> Any:
    """The shield ``name`` (see :mod:`shieldgame.agents.shields`).

    ``make_shield("predictive", controller, learner, horizon=2, planning_steps=3000)``;
    keyword arguments of ``predictive`` are :class:`~shieldgame.agents.PredictiveConfig` fields,
    over the learner's own ``predictive_config()`` where it has one (the adapters).
    """
    factory = _SHIELDS.get(name)
    if factory is None:
        known = ", ".join(_SHIELDS) or "none registered yet"
        raise ValueError(f"unknown shield {name!r}; known shields: {known}")
    return factory(*args, **kwargs)


# ---------------------------------------------------------------------------
# the shielded Gymnasium view, by shield name
# ---------------------------------------------------------------------------
#: Shield names that leave the view's shield seat empty (the unshielded baseline).
_UNSHIELDED = (None, "none", "pass-through")


def make_shielded_env(
    arena: Any,
    shield: Any = "fallback",
    *,
    learner: Any = None,
    phase: str = "train",
    shield_options: dict[str, Any] | None = None,
    arena_options: dict[str, Any] | None = None,
    **view_options: Any,
) -> Any:
    """A :class:`shieldgame.ShieldedEnv` whose shield seat holds the shield named ``shield``.

    This is the entry point of ``gymnasium.make("shieldgame/Shielded-v0",
    arena=...)``, so the registered id is shielded by default (the fallback
    shield over the arena's maximal controller). ``arena`` is an arena name
    (built in ``phase``) or an arena object (the view owns it). ``shield`` is
    a name of :func:`~shieldgame.agents.registry.shield_names`, or a shield player object (put in the seat
    as it is); ``None``, ``"none"`` and ``"pass-through"`` give the unshielded
    baseline (the view applies the proposal itself). ``"predictive"`` needs ``learner`` (for
    example a :class:`shieldgame.agents.adapters.SB3DQNAdapter`); the view then records
    into the learner's sample model, so the shield plans with every real
    transition (Algorithm 1, line 16). ``shield_options`` are the shield's
    (``PredictiveConfig`` fields); ``view_options`` those of ``ShieldedEnv``
    (``mode``, ``observation``, ``time``, ``credit``, ``proposal_penalty``,
    ``intervention_reward``, ``render_mode``, ``risk_budget``: the named shield then decides over the arena's
    :class:`~shieldgame.risk_budget.RiskBudgetController`). Call it
    once per env in a vector-env factory: each call builds its own arena.
    """
    from shieldgame.shielded_env import ShieldedEnv

    if isinstance(arena, str):
        from shieldgame import arenas

        arena = arenas.make(arena, phase=phase, **dict(arena_options or {}))
    elif arena_options:
        raise ValueError("arena_options apply to a named arena; configure an arena object when building it")
    if shield in _UNSHIELDED:
        if shield_options:
            raise ValueError(f"the unshielded view takes no shield options, got {sorted(shield_options)}")
        if view_options.get("risk_budget") is not None:
            raise ValueError("risk_budget is kept by a shield; the unshielded view ('none') has none")
        return ShieldedEnv(arena, None, **view_options)
    if not isinstance(shield, str):  # a shield player: ShieldedEnv checks it has reset, act and observe
        if shield_options:
            raise ValueError(f"shield_options configure a shield given by name, got a {type(shield).__name__} object")
        return ShieldedEnv(arena, shield, **view_options)
    if shield not in _SHIELDS:
        raise ValueError(
            f"unknown shield {shield!r}; known shields: {', '.join(_SHIELDS)}, or 'none' (None) for the unshielded view"
        )
    controller = _controller_for(arena, view_options.pop("risk_budget", None))
    player = make_shield(shield, controller, learner, **dict(shield_options or {}))
    if learner is not None and "sample_model" not in view_options and shield == "predictive":
        view_options["sample_model"] = learner.model
    return ShieldedEnv(arena, player, controller=controller, **view_options)


def _controller_for(arena: Any, risk_budget: float | None) -> Any:
    """The named shield's controller: the arena's maximal one, or its risk-budget controller for p = ``risk_budget``."""
    if risk_budget is None:
        from shieldgame import SafetyController

        return SafetyController.for_arena(arena)
    from shieldgame.risk_budget import RiskBudgetController

    return RiskBudgetController.for_arena(arena, risk_budget)
