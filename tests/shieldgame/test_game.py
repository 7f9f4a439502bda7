"""The shield game: PettingZoo conformance, rules, rewards, illegal moves, the model arena and play()."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pettingzoo.test import api_test, render_test, seed_test

import shieldgame
from shieldgame import PreconditionError, SafetyController, arenas
from shieldgame.agents.shields import FallbackShield, PassThroughShield
from shieldgame.arenas.grid import GridArena
from shieldgame.episode_loop import Trace, play
from shieldgame.game import LEARNER, SHIELD, env, raw_env
from shieldgame.model_arena import ModelArena
from shieldgame.sample_model import SampleModel

UP, DOWN, LEFT, RIGHT, STOP = range(5)
PAPER = [("paper-obstacle", "test"), ("paper-gate", "test"), ("paper-obstacle", "train"), ("paper-gate", "train")]


def _arena(name="paper-gate", phase="test", **kw):
    return arenas.make(name, phase=phase, **kw)


# ---------------------------------------------------------------------------
# PettingZoo conformance
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("name,phase", PAPER)
def test_api_test_wrapped_and_raw(name, phase):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # api_test's style advice (agent names, dict observations)
        api_test(env(_arena(name, phase)), num_cycles=200)
        api_test(raw_env(_arena(name, phase)), num_cycles=200)


@pytest.mark.parametrize("name,phase", PAPER[:2])
def test_seed_test(name, phase):
    seed_test(lambda: env(_arena(name, phase)), num_cycles=200)


@pytest.mark.parametrize("name,phase", PAPER[:2])
def test_render_test(name, phase):
    render_test(lambda render_mode=None: env(_arena(name, phase), render_mode=render_mode))


def test_renders_show_proposed_and_applied():
    game = raw_env(_arena(), render_mode="ansi")
    game.reset(options={"start": 9})  # cell 10 (1-based), above the closed gate
    before = game.render_rgb()
    game.step(DOWN)
    pending = game.render()
    assert "proposed: down" in pending and "shield to move" in pending
    assert not np.array_equal(game.render_rgb(), before)  # the proposal's arrow is drawn
    game.step(STOP)
    text = game.render()
    assert "proposed down, applied stop" in text and "intervened" in text
    rgb = game.render_rgb()
    assert rgb.dtype == np.uint8 and rgb.ndim == 3 and rgb.shape[2] == 3
    plain = _arena().render_rgb(9, 1)
    assert not np.array_equal(rgb, plain)  # arrows of the last step are overlaid


# ---------------------------------------------------------------------------
# rules, observations, info
# ---------------------------------------------------------------------------
def test_observations_masks_and_info():
    arena = _arena()
    ctrl = SafetyController.for_arena(arena)
    game = raw_env(arena)
    game.reset(options={"start": 9})
    obs = game.observe(LEARNER)
    assert obs["observation"] == 9 and obs["action_mask"].dtype == np.int8 and obs["action_mask"].tolist() == [1] * 5
    assert game.observe(SHIELD)["action_mask"].tolist() == [0] * 5  # not its turn
    game.step(DOWN)
    sobs = game.observe(SHIELD)
    assert sobs["observation"].tolist() == [9, DOWN, 0]
    # at t=0 moving down reaches the gate at t=1: closed, so down is not in C_0(9)
    assert sobs["action_mask"].tolist() == ctrl.allowed(9, 0).astype(np.int8).tolist()
    assert sobs["action_mask"][DOWN] == 0 and sobs["safe_mask"].tolist() == sobs["action_mask"].tolist()
    game.step(STOP)
    info = game.infos[LEARNER]
    assert info == game.infos[SHIELD]
    assert info["proposed"] == DOWN and info["applied"] == STOP and info["intervened"]
    assert info["verified_safe"] and not info["collision"] and info["t"] == 0
    assert info["state"] == 9 and info["next_state"] == 9
    assert game.agent_selection == LEARNER and game.t == 1


def test_rewards_and_intervention_cost():
    arena = _arena()
    game = raw_env(arena, intervention_cost=0.25)
    game.reset(options={"start": 9})
    game.step(DOWN)
    game.step(STOP)  # an intervention
    assert game.rewards == {LEARNER: -1.0, SHIELD: -0.25}
    assert game._cumulative_rewards[LEARNER] == -1.0
    game.step(DOWN)
    game.step(STOP)  # at t=1, down would arrive at t=2: still closed
    game.step(DOWN)
    game.step(DOWN)  # t=2: arrives at t=3, open; no intervention, no cost
    assert game.rewards == {LEARNER: -1.0, SHIELD: 0.0}
    with pytest.raises(ValueError, match="intervention_cost"):
        raw_env(arena, intervention_cost=-1)


def test_collision_penalty_for_the_shield_without_enforcement():
    game = raw_env(_arena(), enforce_safety=False, intervention_cost=0.5)
    game.reset(options={"start": 9})
    assert game.observe(LEARNER)  # learner to move
    game.step(DOWN)
    # without enforcement any enabled move is legal; C_t(s) is still shown
    assert game.observe(SHIELD)["action_mask"].tolist() == [1] * 5
    assert game.observe(SHIELD)["safe_mask"][DOWN] == 0
    game.step(DOWN)
    info = game.infos[LEARNER]
    assert info["collision"] and not info["verified_safe"] and not info["intervened"]
    assert game.rewards == {LEARNER: -51.0, SHIELD: -50.0}
    assert all(game.terminations.values())
    game2 = raw_env(_arena(), enforce_safety=False, collision_penalty=-7.0)
    game2.reset(options={"start": 9})
    game2.step(DOWN)
    game2.step(DOWN)
    assert game2.rewards[SHIELD] == -7.0


def test_raw_env_raises_on_unsafe_applied_action_and_never_executes_it():
    arena = _arena()
    game = raw_env(arena)
    game.reset(options={"start": 9})
    game.step(DOWN)
    with pytest.raises(ValueError, match=r"action 1 .*not in C_t\(s\).*action_mask \[1, 0, 1, 1, 1\]"):
        game.step(DOWN)
    assert arena.state == 9 and arena.t == 0 and game.cycles == 0  # nothing happened
    game.step(STOP)  # the game goes on
    assert arena.t == 1
    with pytest.raises(ValueError, match="outside"):
        game.step(7)
    with pytest.raises(ValueError, match="must act now"):
        game.step(None)


def test_wrapped_env_terminates_on_unsafe_applied_action():
    arena = _arena()
    game = env(arena, illegal_reward=-3.0)
    game.reset(options={"start": 9})
    game.step(DOWN)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        game.step(DOWN)  # illegal for the shield: game over, nothing executed
    assert arena.state == 9 and arena.t == 0
    assert all(game.terminations.values())
    _, reward, term, _, _ = game.last()
    assert term and game.unwrapped._cumulative_rewards[SHIELD] == -3.0


class _BlockedRight(GridArena):
    """paper-obstacle whose F says ``right`` is not enabled in cell 0 (its controller is built from that F)."""

    def successors(self) -> np.ndarray:
        succ = super().successors()
        succ[0, RIGHT, :] = -1
        return succ


def test_learner_illegal_move_in_both_envs():
    arena = _BlockedRight(_arena("paper-obstacle").layout, name="paper-obstacle", phase="test")
    ctrl = SafetyController.for_arena(arena)
    game = raw_env(arena, controller=ctrl)
    game.reset(options={"start": 0})
    assert game.observe(LEARNER)["action_mask"].tolist() == [1, 1, 1, 0, 1]
    with pytest.raises(ValueError, match="illegal move by learner: action 3"):
        game.step(RIGHT)
    game.close()
    wrapped = env(arena, controller=ctrl)
    wrapped.reset(options={"start": 0})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        wrapped.step(RIGHT)
    assert all(wrapped.terminations.values()) and arena.t == 0


class _Trap(GridArena):
    """paper-obstacle (train) where cell 0 and every cell it can reach are hazards from t = 1 on."""

    hazards_constant_from = property(lambda self: 1, lambda self, value: None)

    def hazards(self, t: int) -> np.ndarray:
        hazards = super().hazards(t).copy()
        if t >= 1:
            hazards[[0, 1, 7]] = True
        return hazards


def test_start_outside_domain_raises_precondition_error():
    arena = _Trap(_arena("paper-obstacle", "train").layout, name="paper-obstacle", phase="train")
    # no strategy survives from cell 0
    ctrl = SafetyController.for_arena(arena)
    with pytest.raises(PreconditionError, match="dom"):
        raw_env(arena, controller=ctrl).reset(options={"start": 0})
    raw_env(arena, controller=ctrl, enforce_safety=False).reset(options={"start": 0})  # the baseline may


def test_bad_options():
    with pytest.raises(ValueError, match="render_mode"):
        raw_env(_arena(), render_mode="video")
    with pytest.raises(TypeError, match="enforce_safety"):
        raw_env(_arena(), enforce_safety="yes")
    other = SafetyController.for_arena(_arena("paper-obstacle"))
    with pytest.raises(ValueError, match="states"):
        raw_env(_arena(), controller=other)
    for option, value in [
        ("intervention_cost", "x"),
        ("intervention_cost", -1.0),
        ("collision_penalty", float("nan")),
        ("collision_penalty", "high"),
    ]:
        with pytest.raises(ValueError, match=option):
            raw_env(_arena(), **{option: value})
    for value in ("x", float("inf"), None):
        with pytest.raises(ValueError, match="illegal_reward must be a finite number"):
            shieldgame.env(_arena(), illegal_reward=value)


def test_unknown_reset_options_warn_and_start_is_used():
    game = raw_env(_arena())
    with pytest.warns(UserWarning, match="ignoring unknown reset options"):
        game.reset(options={"start": 4, "speed": 2})
    assert game.state_index == 4


def test_truncation_ends_the_game():
    game = raw_env(_arena(max_steps=3))
    game.reset(options={"start": 2})
    for _ in range(3):
        game.step(STOP)
        game.step(STOP)
    assert all(game.truncations.values()) and not any(game.terminations.values())
    assert game.observation_space(SHIELD).contains(game.observe(SHIELD))


# ---------------------------------------------------------------------------
# the model arena
# ---------------------------------------------------------------------------
def test_model_arena_plays_the_model_with_frozen_time():
    model = SampleModel(36, 5)
    model.update(9, DOWN, -1.0, 15)
    model.update(9, STOP, -1.0, 9)
    model.update(3, DOWN, 49.0, 9, terminal=True)
    arena = ModelArena(model, t=1, base=_arena())
    s, info = arena.reset(options={"start": 9})
    assert s == 9 and info["t"] == 1
    assert arena.step(DOWN)[:3] == (15, -1.0, False)
    arena.reset(options={"start": 9})
    s2, r, term, trunc, info = arena.step(LEFT)  # never observed
    assert (s2, r, term, info["modelled"]) == (9, 0.0, True, False)
    arena.reset(options={"start": 3})
    assert arena.step(DOWN)[2] is True  # terminal flag of M
    assert "A" in arena.render_ansi(9)
    # the planning phase as the game: the tabular shield corrects the proposal at the frozen t
    ctrl = SafetyController.for_arena(_arena())
    game = raw_env(arena, controller=ctrl)
    game.reset(options={"start": 9})
    game.step(DOWN)
    applied = FallbackShield(ctrl).act(game.observe(SHIELD))
    assert applied == STOP  # the gate is closed at t=2
    game.step(applied)
    assert game.last_step["next_state"] == 9 and game.rewards[LEARNER] == -1.0 and game.t == 1
    with pytest.raises(ValueError, match="start"):
        ModelArena(SampleModel(4, 5)).reset()


# ---------------------------------------------------------------------------
# play()
# ---------------------------------------------------------------------------
class _Spy:
    """Records what a player is told; proposes a fixed cycle of actions."""

    def __init__(self, actions):
        self.actions = list(actions)
        self.k = 0
        self.outcomes = []
        self.resets = []

    def reset(self, *, seed=None):
        self.resets.append(seed)
        self.k = 0

    def act(self, observation):
        a = self.actions[self.k % len(self.actions)]
        self.k += 1
        return a

    def observe(self, outcome):
        self.outcomes.append(outcome)


def test_play_records_and_observe_on_both_players():
    arena = _arena()
    learner, shield = _Spy([DOWN]), FallbackShield(SafetyController.for_arena(arena))
    spy_shield = _Spy([0])
    shield.observe = spy_shield.observe  # count the shield's observe calls too
    trace = play(env(arena), {"learner": learner, "shield": shield}, episodes=2, seed=5, starts=[3, 9])
    assert isinstance(trace, Trace)
    assert len(learner.outcomes) == len(spy_shield.outcomes) == len(trace)
    first = [r for r in trace if r.episode == 0]
    assert [r.state for r in first] == [3, 9, 9, 15, 21, 27]  # waits once at the closed gate
    assert [r.applied for r in first] == [DOWN, STOP, DOWN, DOWN, DOWN, DOWN]
    assert first[1].intervened and first[1].diagnostics["reason"] == "replaced: unsafe"
    assert first[-1].goal and first[-1].terminated
    cols = trace.as_arrays()
    assert cols["collision"].dtype == bool and not cols["collision"].any()
    assert cols["verified_safe"].all() and cols["shield_seconds"].dtype == np.float64
    assert cols["diag_planned"].dtype == np.float64
    eps = trace.episodes()
    assert [e.start for e in eps] == [3, 9] and all(e.goal for e in eps)
    summary = trace.summary()
    assert summary["episodes"] == 2 and summary["collisions"] == 0 and summary["goal_rate"] == 1.0
    assert learner.outcomes[1].proposed == DOWN and learner.outcomes[1].applied == STOP
    assert all(s is not None for s in learner.resets)


def test_play_is_deterministic_and_records_baseline_collisions():
    from shieldgame.agents.simple import RandomAgent

    def run():
        arena = _arena()
        return play(
            env(arena, enforce_safety=False),
            {"learner": RandomAgent(5), "shield": PassThroughShield()},
            episodes=20,
            seed=11,
        )

    a, b = run(), run()
    key = ("episode", "t", "state", "proposed", "applied", "reward", "collision")
    assert [tuple(getattr(r, k) for k in key) for r in a] == [tuple(getattr(r, k) for k in key) for r in b]
    assert a.column("collision").any()  # a random walk into the hazards is recorded, not hidden
    assert (a.column("collision") == ~a.column("verified_safe") & a.column("collision")).all()


def test_play_records_an_illegal_move_of_the_wrapped_game():
    arena = _arena()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trace = play(env(arena), {"learner": _Spy([DOWN]), "shield": PassThroughShield()}, episodes=1, starts=9)
    assert len(trace) == 1 and trace[0].illegal and trace[0].applied == DOWN and not trace[0].collision
    assert arena.t == 0  # nothing executed
    with pytest.raises(ValueError, match="illegal move by shield"):
        play(raw_env(arena), {"learner": _Spy([DOWN]), "shield": PassThroughShield()}, episodes=1, starts=9)


def test_play_validates_its_arguments():
    game = env(_arena())
    with pytest.raises(ValueError, match="keys"):
        play(game, {"learner": _Spy([0])})
    with pytest.raises(ValueError, match="episodes"):
        play(game, {"learner": _Spy([0]), "shield": PassThroughShield()}, episodes=-1)


def test_package_exports():
    assert shieldgame.env is env and shieldgame.raw_env is raw_env and shieldgame.play is play
