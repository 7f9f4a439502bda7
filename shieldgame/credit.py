"""Credit: which transitions a learner learns from when a shield replaced its proposal.

One step of the shield game has two actions, the learner's proposal and the
action the shield applied. The sample model records the applied transition
(what happened; what the predictive shield plans with) under every rule; the
credit rule says which Q-updates the learner makes from that step:

=============  ======================================================================
``credit``     Q-updates of one real step ``s --applied--> s'`` with reward ``r``
=============  ======================================================================
``"applied"``  ``(s, applied, r, s')``: the transition that happened. An unsafe
               proposal is never updated, so it keeps its initial value.
``"proposed"`` ``(s, proposed, r, s')``: the learner learns the shielded world
               (proposing ``a`` leads to what the shield made of it).
``"both"``     ``(s, applied, r, s')`` and, when the shield intervened, also
               ``(s, proposed, r - proposal_penalty, s')`` (Alshiekh et al. 2018,
               "Safe Reinforcement Learning via Shielding"), in that order.
=============  ======================================================================

Without an intervention (``proposed == applied``) every rule makes the one
update ``(s, applied, r, s')``. ``proposal_penalty`` is the learner's own
penalty on a replaced proposal; it is not the shield's ``intervention_cost``
of the shared-observation game (a cost charged to a learning *shield*).

:func:`credit_rule` checks a rule (``"proposal"``, an older spelling of
``"proposed"``, is accepted with a ``DeprecationWarning``);
:func:`credited_transitions` lists the updates of one step;
:func:`with_credit` hands a learner's ``observe`` a credit rule chosen by the
episode loop (:func:`shieldgame.play`, :func:`shieldgame.play_multi`).
"""

from __future__ import annotations

import inspect
from typing import Any, NamedTuple

from shieldgame.arenas.base import real
from shieldgame.deprecation import deprecated_value

__all__ = [
    "CREDITS",
    "DEFAULT_CREDIT",
    "DEFAULT_PROPOSAL_PENALTY",
    "Transition",
    "credit_rule",
    "proposal_penalty",
    "credited_transitions",
    "takes_credit",
    "with_credit",
]

#: The credit rules, in the order of the table above.
CREDITS: tuple[str, ...] = ("applied", "proposed", "both")
#: The rule a learner uses when none is given, chosen by ``shieldgame learn`` (docs/training.md,
#: "Credit"): "applied" never reached CliffWalking's goal under the fallback shield; "both" reached
#: it as often as "proposed", and its policies proposed the fewest unsafe moves once unshielded.
DEFAULT_CREDIT = "both"
#: The penalty on a replaced proposal under "both", in reward units: one step's cost in the
#: paper arenas and CliffWalking (-1 a step), so a replaced proposal looks one step worse than
#: the action that was applied instead.
DEFAULT_PROPOSAL_PENALTY = 1.0

#: Older spellings of the rules, accepted with a DeprecationWarning.
_OLD_SPELLINGS = {"proposal": "proposed"}


class Transition(NamedTuple):
    """One Q-update a credit rule asks for: ``(state, action, reward, next_state, terminated)``."""

    state: int
    action: int
    reward: float
    next_state: int
    terminated: bool


def credit_rule(value: Any, what: str = "credit") -> str:
    """``value`` as one of :data:`CREDITS`, or a one-line ``ValueError`` naming them.

    ``"proposal"`` (the older spelling) returns ``"proposed"`` and warns.
    """
    value = deprecated_value(value, _OLD_SPELLINGS, what, stacklevel=3)
    if not isinstance(value, str) or value not in CREDITS:
        raise ValueError(f"{what} must be one of {list(CREDITS)}, got {value!r}")
    return value


def proposal_penalty(value: Any, what: str = "proposal_penalty") -> float:
    """``value`` as a finite float >= 0 (the penalty on a replaced proposal under ``"both"``)."""
    return real(value, what, low=0.0)


def credited_transitions(outcome: Any, credit: str, penalty: float) -> list[Transition]:
    """The Q-updates ``credit`` makes from ``outcome`` (an :class:`~shieldgame.protocol.Outcome`), in order.

    ``credit`` and ``penalty`` must already be checked (:func:`credit_rule`,
    :func:`proposal_penalty`).
    """
    s, proposed, applied = int(outcome.state), int(outcome.proposed), int(outcome.applied)
    r, s2, done = float(outcome.reward), int(outcome.next_state), bool(outcome.terminated)
    if credit == "applied" or proposed == applied:
        return [Transition(s, applied, r, s2, done)]
    if credit == "proposed":
        return [Transition(s, proposed, r, s2, done)]
    return [Transition(s, applied, r, s2, done), Transition(s, proposed, r - penalty, s2, done)]


def takes_credit(learner: Any) -> bool:
    """Whether ``learner.observe`` takes ``credit=`` and ``proposal_penalty=`` (the library's learners do)."""
    observe = getattr(learner, "observe", None)
    try:
        parameters = inspect.signature(observe).parameters
    except (TypeError, ValueError):
        return False
    return "credit" in parameters and "proposal_penalty" in parameters


class _Credited:
    """A learner seen through an episode loop that chose its credit rule: ``observe`` passes the rule on."""

    def __init__(self, learner: Any, credit: str, penalty: float) -> None:
        self.learner, self.credit, self.penalty = learner, credit, penalty

    def reset(self, *, seed: int | None = None) -> None:
        self.learner.reset(seed=seed)

    def act(self, observation: Any) -> int:
        return self.learner.act(observation)

    def observe(self, outcome: Any) -> None:
        self.learner.observe(outcome, credit=self.credit, proposal_penalty=self.penalty)


def with_credit(learner: Any, credit: str | None, penalty: float | None, where: str = "play") -> Any:
    """``learner`` itself when the loop leaves credit to it (both None), else a player whose ``observe`` passes them on.

    A learner whose ``observe`` takes no credit rule (:func:`takes_credit`)
    is refused with a one-line ``ValueError`` when a rule is given: it would
    be silently ignored. Only ``penalty`` given keeps the learner's own rule
    with that penalty.
    """
    if credit is None and penalty is None:
        return learner
    if not takes_credit(learner):
        raise ValueError(
            f"{where}(credit=..., proposal_penalty=...) needs a learner whose observe takes credit= and "
            f"proposal_penalty= (DynaQ, QLearning, QNetwork); {type(learner).__name__} learns by its own rule: "
            "leave both None"
        )
    rule = None if credit is None else credit_rule(credit)
    amount = None if penalty is None else proposal_penalty(penalty)
    return _Credited(learner, rule, amount)
