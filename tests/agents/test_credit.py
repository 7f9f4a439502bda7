"""Credit rules: each rule updates what it says, the models record what happened, no rule unlocks an unsafe move.

The Q-learning updates are computed by hand here (the numbers in the
comments), not by the learner's kernels; the safety property is checked
against brute-force safe sets of random maps (tests.helpers.strategies).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shieldgame import Outcome, SafetyController, arenas, play, play_multi
from shieldgame.agents import DynaQ, DynaQConfig, FallbackShield, PredictiveConfig, PredictiveShield
from shieldgame.agents.dyna_q import QLearning
from shieldgame.agents.simple import RandomAgent
from shieldgame.credit import CREDITS, DEFAULT_CREDIT, credit_rule, credited_transitions
from shieldgame.game import raw_env
from tests.helpers.strategies import arena_from_map, brute_force_allowed, brute_force_domains, grid_as_system, grid_maps

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

#: state 0, proposed 1 (replaced), applied 2, reward -1, next state 3
REPLACED = Outcome(state=0, proposed=1, applied=2, reward=-1.0, next_state=3, terminated=False, truncated=False, t=0)


def _q_learner(credit: str, penalty: float = 2.0) -> QLearning:
    learner = QLearning(
        4, 4, DynaQConfig(planning_steps=0, alpha=0.5, gamma=0.9, credit=credit, proposal_penalty=penalty), seed=0
    )
    learner.q[3] = [0.0, 2.0, 4.0, 1.0]  # max Q(3, .) = 4
    learner.q[0, 1], learner.q[0, 2] = 1.0, -2.0
    return learner


# Hand-computed, alpha 0.5, gamma 0.9, target r + 0.9 * 4 = r + 3.6:
#   applied:  Q(0,2) = -2 + 0.5 * (-1 + 3.6 - (-2)) = 0.3;   Q(0,1) stays 1
#   proposed: Q(0,1) =  1 + 0.5 * (-1 + 3.6 - 1)    = 1.8;   Q(0,2) stays -2
#   both:     Q(0,2) = 0.3, then Q(0,1) = 1 + 0.5 * (-1 - 2 + 3.6 - 1) = 0.8
HAND = {"applied": (1.0, 0.3), "proposed": (1.8, -2.0), "both": (0.8, 0.3)}


@pytest.mark.parametrize("credit", CREDITS)
def test_a_q_learning_step_updates_what_its_credit_rule_says(credit: str) -> None:
    learner = _q_learner(credit)
    learner.observe(REPLACED)
    assert learner.q[0, 1] == pytest.approx(HAND[credit][0], abs=1e-12)
    assert learner.q[0, 2] == pytest.approx(HAND[credit][1], abs=1e-12)
    np.testing.assert_array_equal(learner.q[[1, 2, 3]], _q_learner(credit).q[[1, 2, 3]])  # nothing else moved
    # the model holds what happened, under every rule
    assert learner.model(0, 2) == (-1.0, 3) and learner.model(0, 1) is None and len(learner.model) == 1


@pytest.mark.parametrize("credit", CREDITS)
def test_a_terminal_step_does_not_bootstrap_under_any_rule(credit: str) -> None:
    learner = _q_learner(credit)
    learner.observe(Outcome(0, 1, 2, -1.0, 3, True, False, 0))
    # target r = -1 (and -1 - 2 = -3 for the proposal under "both")
    expected = {"applied": (1.0, -1.5), "proposed": (0.0, -2.0), "both": (-1.0, -1.5)}[credit]
    assert (learner.q[0, 1], learner.q[0, 2]) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("credit", CREDITS)
def test_without_an_intervention_every_rule_makes_the_one_applied_update(credit: str) -> None:
    learner = _q_learner(credit)
    learner.observe(Outcome(0, 2, 2, -1.0, 3, False, False, 0))
    assert (learner.q[0, 1], learner.q[0, 2]) == pytest.approx((1.0, 0.3), abs=1e-12)
    assert learner.updates == 1


def test_the_observe_keywords_and_play_override_the_config_rule() -> None:
    for credit in CREDITS:
        learner = _q_learner("applied", penalty=0.0)
        learner.observe(REPLACED, credit=credit, proposal_penalty=2.0)
        assert (learner.q[0, 1], learner.q[0, 2]) == pytest.approx(HAND[credit], abs=1e-12)
    arena = arenas.make("paper-obstacle", phase="test", max_steps=30)
    controller = SafetyController.for_arena(arena)
    tables = {}
    for name, config_credit, play_credit in (("config", "proposed", None), ("play", "applied", "proposed")):
        learner = QLearning.for_arena(arena, DynaQConfig(planning_steps=0, credit=config_credit), seed=3)
        game = raw_env(arena, controller=controller)
        trace = play(
            game, {"learner": learner, "shield": FallbackShield(controller)}, episodes=5, seed=1, credit=play_credit
        )
        game.close()
        assert sum(r.intervened for r in trace) > 0
        tables[name] = learner.q.copy()
    np.testing.assert_array_equal(tables["config"], tables["play"])


def test_the_default_rule_is_the_documented_one_and_bad_rules_are_named() -> None:
    assert DynaQConfig().credit == DEFAULT_CREDIT and DEFAULT_CREDIT in CREDITS
    with pytest.raises(ValueError, match=r"credit must be one of \['applied', 'proposed', 'both'\], got 'all'"):
        DynaQConfig(credit="all")
    with pytest.raises(ValueError, match="proposal_penalty"):
        DynaQConfig(proposal_penalty=-1.0)
    with pytest.warns(DeprecationWarning, match="credit='proposal' is deprecated.*credit='proposed'"):
        assert credit_rule("proposal") == "proposed"
    import shieldgame.shielded_env as shielded_env

    with pytest.warns(
        DeprecationWarning, match=r"shieldgame\.shielded_env\.CREDITS is deprecated.*shieldgame\.credit\.CREDITS"
    ):
        assert shielded_env.CREDITS is CREDITS
    assert "CREDITS" not in shielded_env.__all__
    arena = arenas.make("paper-obstacle", phase="test")
    game = raw_env(arena)
    players = {"learner": RandomAgent(5, seed=0), "shield": FallbackShield(game.controller)}
    with pytest.raises(ValueError, match="needs a learner whose observe takes credit="):
        play(game, players, credit="both")
    with pytest.raises(ValueError, match="credit must be one of"):
        play(game, {**players, "learner": DynaQ.for_arena(arena)}, credit="nope")
    game.close()


def test_credited_transitions_lists_the_rules_updates() -> None:
    assert credited_transitions(REPLACED, "applied", 2.0) == [(0, 2, -1.0, 3, False)]
    assert credited_transitions(REPLACED, "proposed", 2.0) == [(0, 1, -1.0, 3, False)]
    assert credited_transitions(REPLACED, "both", 2.0) == [(0, 2, -1.0, 3, False), (0, 1, -3.0, 3, False)]


@pytest.mark.parametrize("credit", CREDITS)
def test_dyna_q_planning_replays_the_applied_model_entries_never_a_replaced_proposal(credit: str) -> None:
    # alpha 1, gamma 0: a backup sets Q(s, a) to the reward it is given, so each value says who wrote it.
    learner = DynaQ(
        6, 4, DynaQConfig(planning_steps=40, alpha=1.0, gamma=0.0, credit=credit, proposal_penalty=2.0), seed=0
    )
    learner.observe(REPLACED)
    # the real step: the rule's backups; planning (40 draws of the one model pair) wrote Q(0, 2) = -1 under every rule
    assert learner.q[0, 2] == -1.0
    assert learner.q[0, 1] == {"applied": 0.0, "proposed": -1.0, "both": -3.0}[credit]
    learner.q[0, 1] = 5.0  # planning would overwrite it if it replayed the proposal
    learner.observe(Outcome(4, 0, 0, -7.0, 5, False, False, 1))
    assert learner.q[0, 1] == 5.0, "planning replayed a replaced proposal"
    assert learner.q[0, 2] == -1.0 and learner.q[4, 0] == -7.0
    assert sorted(zip(*np.nonzero(learner.model.known))) == [(0, 2), (4, 0)]


@pytest.mark.parametrize("credit", CREDITS)
def test_the_q_network_pushes_the_rules_transitions_and_models_what_happened(credit: str) -> None:
    pytest.importorskip("torch")
    from shieldgame.agents.qnetwork import QNetwork, QNetworkConfig

    learner = QNetwork(
        4, 4, QNetworkConfig(learning_starts=100, hidden=(8,), credit=credit, proposal_penalty=2.0), seed=0
    )
    learner.observe(REPLACED)
    buffer = learner.buffer
    rows = [
        (int(buffer.states[i]), int(buffer.actions[i]), float(buffer.rewards[i]), int(buffer.next_states[i]))
        for i in range(len(buffer))
    ]
    assert (
        rows
        == {"applied": [(0, 2, -1.0, 3)], "proposed": [(0, 1, -1.0, 3)], "both": [(0, 2, -1.0, 3), (0, 1, -3.0, 3)]}[
            credit
        ]
    )
    assert learner.model(0, 2) == (-1.0, 3) and learner.model(0, 1) is None
    assert learner.global_step == 1  # one real step, whatever was pushed


BAY = """
XX.XX
1b.a2
XXXXX
"""


def test_play_multi_passes_the_rule_to_every_learner() -> None:
    from shieldgame import multi_env
    from shieldgame.agents.multi_shields import fallback_shields
    from shieldgame.arenas import MultiGridArena
    from shieldgame.joint_controller import FactoredController

    controller = FactoredController.for_arena(MultiGridArena(BAY, max_steps=30))
    tables = {}
    for name, config_credit, play_credit in (("config", "proposed", None), ("play", "applied", "proposed")):
        game = multi_env(MultiGridArena(BAY, max_steps=30), controller=controller)
        raw = game.unwrapped
        learners = [
            QLearning(
                raw.n_cells, raw.n_actions, DynaQConfig(planning_steps=0, epsilon=0.9, credit=config_credit), seed=i
            )
            for i in range(raw.n_learners)
        ]
        players = dict(zip(raw.learners, learners)) | fallback_shields(raw.controller)
        trace = play_multi(game, players, episodes=4, seed=0, credit=play_credit)
        assert any(any(r.intervened) for r in trace)
        tables[name] = [learner.q.copy() for learner in learners]
    for a, b in zip(tables["config"], tables["play"]):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="play_multi\\(credit=..., proposal_penalty=...\\) needs a learner"):
        game = multi_env(MultiGridArena(BAY, max_steps=30), controller=controller)
        players = {name: RandomAgent(5, seed=0) for name in game.unwrapped.learners} | fallback_shields(controller)
        play_multi(game, players, credit="both")


class _Hostile(DynaQ):
    """A learner that proposes an unsafe action half the time and learns from every rule's credit."""

    def __init__(self, *args, allowed: np.ndarray, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.allowed, self.t, self.hostile_rng = allowed, 0, np.random.default_rng(0)

    def reset(self, *, seed=None) -> None:
        super().reset(seed=seed)
        self.t = 0

    def act(self, observation) -> int:
        state = int(observation["observation"])
        unsafe = np.flatnonzero(~self.allowed[min(self.t, len(self.allowed) - 1), state])
        if unsafe.size and self.hostile_rng.random() < 0.5:
            return int(self.hostile_rng.choice(unsafe))
        return super().act(observation)

    def observe(self, outcome, *, credit=None, proposal_penalty=None) -> None:
        super().observe(outcome, credit=credit, proposal_penalty=proposal_penalty)
        self.t = int(outcome.t) + 1


@settings(max_examples=30, **SETTINGS)
@given(
    grid=grid_maps(max_size=6),
    credit=st.sampled_from(CREDITS),
    kind=st.sampled_from(["fallback", "predictive"]),
    penalty=st.floats(0.0, 1e6),
    seed=st.integers(0, 2**16),
)
def test_no_credit_rule_lets_an_unsafe_action_be_applied(
    grid, credit: str, kind: str, penalty: float, seed: int
) -> None:
    system = grid_as_system(grid)
    allowed = brute_force_allowed(system, brute_force_domains(system))  # the oracle: (T+1, S, A)
    arena = arena_from_map(grid)
    controller = SafetyController.for_arena(arena)
    if not controller.domain(0)[np.asarray(arena.start_cells)].all():
        return  # a start with no safe strategy: the game refuses it, nothing to learn from
    learner = _Hostile(arena.n_states, arena.n_actions, DynaQConfig(planning_steps=3), seed=seed, allowed=allowed)
    shield = (
        FallbackShield(controller)
        if kind == "fallback"
        else PredictiveShield(controller, learner, PredictiveConfig(planning_steps=20, seed=seed))
    )
    game = raw_env(arena, controller=controller)
    trace = play(
        game,
        {"learner": learner, "shield": shield},
        episodes=3,
        seed=seed,
        max_cycles=25,
        credit=credit,
        proposal_penalty=penalty,
    )
    game.close()
    for r in trace:
        assert allowed[min(r.t, len(allowed) - 1), r.state, r.applied], f"applied {r.applied} in {r.state} at t={r.t}"
        assert not r.collision


# ---------------------------------------------------------------------------
# checkpoints
# ---------------------------------------------------------------------------
def _without_credit(to_dict):
    """A config writer of before the credit options: the same dict without them."""
    return lambda self: {k: v for k, v in to_dict(self).items() if k not in ("credit", "proposal_penalty")}


def test_dyna_q_checkpoints_keep_the_credit_and_old_ones_load_with_the_applied_rule(tmp_path, monkeypatch) -> None:
    arena = arenas.make("paper-obstacle", phase="test")
    learner = DynaQ.for_arena(arena, DynaQConfig(credit="proposed", proposal_penalty=3.5), seed=0)
    learner.observe(REPLACED)
    learner.save(tmp_path / "new.npz")
    loaded = DynaQ.load(tmp_path / "new.npz", arena=arena)
    assert (loaded.config.credit, loaded.config.proposal_penalty) == ("proposed", 3.5)
    assert loaded.config == learner.config
    np.testing.assert_array_equal(loaded.q, learner.q)
    monkeypatch.setattr(DynaQConfig, "to_dict", _without_credit(DynaQConfig.to_dict))
    learner.save(tmp_path / "old.npz")
    monkeypatch.undo()
    old = DynaQ.load(tmp_path / "old.npz", arena=arena)
    assert old.config.credit == "applied"  # what a learner of then learned from, not today's default
    assert old.config.alpha == learner.config.alpha


def test_q_network_checkpoints_keep_the_credit_and_old_ones_load_with_the_applied_rule(tmp_path, monkeypatch) -> None:
    pytest.importorskip("torch")
    from shieldgame.agents.qnetwork import QNetwork, QNetworkConfig

    learner = QNetwork(4, 4, QNetworkConfig(hidden=(8,), credit="both", proposal_penalty=0.25), seed=0)
    learner.save(tmp_path / "new.pt")
    loaded = QNetwork.load(tmp_path / "new.pt")
    assert (loaded.config.credit, loaded.config.proposal_penalty) == ("both", 0.25)
    monkeypatch.setattr(QNetworkConfig, "to_dict", _without_credit(QNetworkConfig.to_dict))
    learner.save(tmp_path / "old.pt")
    monkeypatch.undo()
    assert QNetwork.load(tmp_path / "old.pt").config.credit == "applied"
