"""The shielded view's fast paths do what the general code they stand in for does.

Equality only, never timing (timings live in ``scripts/bench/``):
``FallbackShield.act_on`` answers as ``controller.a_safe``;
``raw_env.step_cycle`` leaves the game (and raises) exactly as the two AEC
half-steps do; the grid arena's step is its dynamics' step; a shield whose
``act`` is its own is asked through ``act``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldgame import SafetyController, ShieldedEnv, arenas
from shieldgame.agents import FallbackShield, PassThroughShield
from shieldgame.game import raw_env
from tests.helpers.strategies import arena_from_map, grid_maps


def _outcome(call: Any) -> tuple[str, Any]:
    """("ok", result) or (exception type, message): what a call did, comparable."""
    try:
        return "ok", call()
    except Exception as error:  # noqa: BLE001 - the error itself is what is compared
        return type(error).__name__, str(error)


@settings(max_examples=25, deadline=None)
@given(grid=grid_maps(max_size=6))
def test_fallback_act_on_answers_as_a_safe(grid) -> None:
    arena = arena_from_map(grid)
    controllers = [SafetyController.for_arena(arena)]
    # A callable fallback is asked only where a proposal is unsafe, as a_safe asks it.
    controllers.append(
        SafetyController(
            controllers[0].model, controllers[0].spec, fallback=lambda s, t, allowed: int(np.flatnonzero(allowed)[-1])
        )
    )
    for ctrl in controllers:
        shield = FallbackShield(ctrl)
        for t in range(ctrl.horizon + 3):
            for s in range(ctrl.n_states):
                for a in range(ctrl.n_actions):
                    assert _outcome(lambda: shield.act_on(s, a, t)) == _outcome(lambda: ctrl.a_safe(s, a, t))
        # Bad input is refused with a_safe's own errors.
        for s, a, t in [
            (-1, 0, 0),
            (ctrl.n_states, 0, 0),
            (0, -1, 0),
            (0, ctrl.n_actions, 0),
            (0, 0, -1),
            (0, 1.5, 0),
            (np.int64(0), np.int64(1), np.int64(0)),
        ]:
            assert _outcome(lambda: shield.act_on(s, a, t)) == _outcome(lambda: ctrl.a_safe(s, a, t))


def test_act_on_is_what_act_answers_on_the_observation() -> None:
    arena = arenas.make("paper-gate", phase="test")
    ctrl = SafetyController.for_arena(arena)
    fallback, passthrough = FallbackShield(ctrl), PassThroughShield()
    for s in range(ctrl.n_states):
        for a in range(ctrl.n_actions):
            for t in (0, 2, 3, 7):
                obs = {"observation": np.array([s, a, t], dtype=np.int64)}
                assert _outcome(lambda: fallback.act_on(s, a, t)) == _outcome(lambda: fallback.act(obs))
                assert passthrough.act_on(s, a, t) == passthrough.act(obs) == a
    fallback.act_on(9, arenas.DOWN, 0)
    assert fallback.last_diagnostics["reason"] == "replaced: unsafe" and fallback.last_diagnostics["seconds"] >= 0


def _snapshot(game: raw_env) -> tuple:
    """Everything a caller can read from the game after a move."""
    outcome = game.last_outcome
    return (
        game.state_index,
        game.t,
        game.proposed,
        game.agent_selection,
        game.cycles,
        dict(game.rewards),
        dict(game._cumulative_rewards),
        dict(game.terminations),
        dict(game.truncations),
        {agent: dict(info) for agent, info in game.infos.items()},
        game.last_step,
        None
        if outcome is None
        else (
            outcome.state,
            outcome.proposed,
            outcome.applied,
            outcome.reward,
            outcome.next_state,
            outcome.terminated,
            outcome.truncated,
            outcome.t,
            dict(outcome.info),
        ),
    )


# What the shield answers: a_safe (legal), the proposal (unsafe at times), a fixed number
# (possibly out of range or illegal), a numpy integer, a bool.
_ANSWERS = st.one_of(st.sampled_from(["a_safe", "proposal", "numpy", "bool"]), st.integers(-1, 5))


def _answer(kind: Any, ctrl: SafetyController, state: int, proposed: int, t: int) -> Any:
    if kind == "a_safe":
        return ctrl.a_safe(state, proposed, t)
    if kind == "proposal":
        return proposed
    if kind == "numpy":
        return np.int64(proposed)
    if kind == "bool":
        return proposed == 1
    return kind


def _compare_cycles(games: list[raw_env], moves: list[tuple[Any, Any]], seed: int) -> int:
    """Drive ``games[0]`` by two half-steps and ``games[1]`` by step_cycle; they must agree. Returns the refusals."""
    ctrl = games[0].controller
    for game in games:
        game.reset(seed=seed)
    refused = 0
    for proposal, kind in moves:
        two, one = games

        def half_steps() -> None:
            two.step(proposal)
            two.step(_answer(kind, ctrl, two.state_index, two.proposed, two.t))

        def cycle() -> None:
            one.step_cycle(proposal, lambda s, p, t: _answer(kind, ctrl, s, p, t))

        result = _outcome(half_steps)
        assert result == _outcome(cycle)
        assert _snapshot(two) == _snapshot(one)
        refused += result[0] != "ok"
        if two.agent_selection != "learner" or two.terminations["learner"] or two.truncations["learner"]:
            for game in games:  # a refused shield move or the episode's end: start again, alike
                game.reset(seed=seed)
    return refused


@settings(max_examples=40, deadline=None)
@given(
    grid=grid_maps(max_size=6),
    enforce=st.booleans(),
    cost=st.sampled_from([0.0, 0.5]),
    seed=st.integers(0, 2**16),
    moves=st.lists(
        st.tuples(st.one_of(st.integers(-1, 5), st.just(np.int64(2)), st.just(True)), _ANSWERS), min_size=1, max_size=40
    ),
)
def test_step_cycle_is_the_two_half_steps(grid, enforce, cost, seed, moves) -> None:
    games = [raw_env(arena_from_map(grid), enforce_safety=enforce, intervention_cost=cost) for _ in range(2)]
    _compare_cycles(games, moves, seed)


@pytest.mark.parametrize("name", ["paper-obstacle", "paper-gate"])
@pytest.mark.parametrize("enforce", [True, False])
def test_step_cycle_is_the_two_half_steps_on_the_paper_arenas(name: str, enforce: bool) -> None:
    rng = np.random.default_rng(7)
    kinds: list[Any] = ["a_safe"] * 6 + ["proposal", "numpy", "bool", 5, -1]
    moves = [(int(rng.integers(5)), kinds[int(rng.integers(len(kinds)))]) for _ in range(3000)]
    moves += [(int(rng.integers(-1, 6)), "a_safe") for _ in range(200)]
    games = [
        raw_env(arenas.make(name, phase="test", max_steps=40), enforce_safety=enforce, intervention_cost=0.5)
        for _ in range(2)
    ]
    assert _compare_cycles(games, moves, seed=3) > 0  # refused moves were among them


def test_step_cycle_without_a_decision_applies_the_proposal() -> None:
    game = raw_env(arenas.make("paper-obstacle", phase="test"), enforce_safety=False)
    game.reset(options={"start": arenas.paper_to_cell(17)})
    game.step_cycle(arenas.DOWN)  # into the obstacle: unshielded, so executed and recorded
    assert game.last_step["applied"] == arenas.DOWN and game.last_step["collision"]


@settings(max_examples=25, deadline=None)
@given(
    grid=grid_maps(max_size=8), actions=st.lists(st.integers(0, 4), min_size=1, max_size=30), seed=st.integers(0, 100)
)
def test_grid_step_is_the_dynamics_step(grid, actions, seed) -> None:
    arena = arena_from_map(grid)
    dyn = arena.tabular_dynamics()
    state, _ = arena.reset(seed=seed)
    t = 0
    for a in actions:
        expected = dyn.step(state, a, t)
        next_state, reward, terminated, truncated, info = arena.step(a)
        assert (next_state, reward, terminated) == (expected.next_state, expected.reward, expected.terminated)
        assert (type(next_state), type(reward), type(terminated), type(truncated)) == (int, float, bool, bool)
        assert info["t"] == t + 1 and info["collision"] == expected.collision and info["goal"] == expected.goal
        np.testing.assert_array_equal(info["hazards"], arena.hazards(t + 1))
        info["hazards"][:] = ~info["hazards"]  # the caller's own copy: the arena's schedule stays as it is
        np.testing.assert_array_equal(arena.hazards(t + 1), dyn.hazards(t + 1))
        state, t = next_state, t + 1
        if terminated or truncated:
            break


class _Counting(FallbackShield):
    """The fallback shield, counting what it is asked through ``act``."""

    def __init__(self, controller: SafetyController) -> None:
        super().__init__(controller)
        self.acts = 0

    def act(self, observation) -> int:
        self.acts += 1
        return super().act(observation)


def test_a_shield_whose_act_is_its_own_is_asked_through_act() -> None:
    arena = arenas.make("paper-obstacle", phase="test")
    ctrl = SafetyController.for_arena(arena)
    counting = _Counting(ctrl)
    env = ShieldedEnv(arena, counting, controller=ctrl)
    env.reset(seed=0)
    for a in (1, 1, 3, 4):
        env.step(a)
    assert counting.acts == 4
    # An instance given its own act is asked through it too.
    other_arena = arenas.make("paper-obstacle", phase="test")
    patched = FallbackShield(SafetyController.for_arena(other_arena))
    calls: list = []
    patched.act = lambda observation: calls.append(observation) or 4
    env = ShieldedEnv(other_arena, patched, controller=patched.controller)
    env.reset(seed=0)
    _, _, _, _, info = env.step(1)
    assert len(calls) == 1 and info["applied"] == 4 and calls[0]["observation"].tolist() == [info["state"], 1, 0]


def test_one_encoder_serves_the_view_and_the_shared_observation() -> None:
    from shieldgame.encoding import Encoding as SharedEncoding
    from shieldgame.encoding import StateEncoder

    assert SharedEncoding is ShieldedEnv("paper-gate").encoding.__class__
    arena = arenas.make("paper-obstacle", phase="test")
    states = np.arange(arena.n_states)
    for kind in ("onehot", "rowcol"):
        vector = StateEncoder.for_arena(arena, kind)
        encoding = SharedEncoding.for_arena(arena, kind, time=True)
        batch = encoding.encode_batch(states, t=5)
        for s in states:
            # The view's observation is the shared observation's state part, then the clock.
            np.testing.assert_array_equal(encoding.encode(int(s), 5)[:-1], vector(int(s)))
            np.testing.assert_array_equal(batch[s], encoding.encode(int(s), 5))
        np.testing.assert_array_equal(vector.encode_batch(states), batch[:, :-1])
    # rowcol coordinates are the quotients rounded once to float32 (cell 40: row 5 of 7).
    assert StateEncoder(49, "rowcol", shape=(7, 7))(40).tolist() == [np.float32(5 / 6), np.float32(5 / 6)]


def test_one_hot_encodings_of_a_huge_world_need_no_table() -> None:
    from shieldgame.encoding import Encoding as SharedEncoding

    n = 3_000_000  # an S x S float32 identity would be 36 TB
    encoding = SharedEncoding("onehot", n)
    obs = encoding.encode(n - 1)
    assert obs.shape == (n,) and obs[n - 1] == 1.0 and obs.sum() == 1.0
    batch = encoding.encode_batch(np.array([0, 7]))
    assert batch.shape == (2, n) and batch[1, 7] == 1.0 and batch.sum() == 2.0


def test_a_late_gate_costs_the_fallback_shield_its_layers_not_its_times() -> None:
    arena = arenas.make("paper-gate", phase="test", gate_open=300, max_steps=400)
    ctrl = SafetyController.for_arena(arena)
    shield = FallbackShield(ctrl)
    for t in range(0, 305, 3):
        for s in (2, 9, 15):
            for a in range(ctrl.n_actions):
                assert _outcome(lambda: shield.act_on(s, a, t)) == _outcome(lambda: ctrl.a_safe(s, a, t))
    assert len({id(rows) for rows in shield._tables.values()}) <= 4  # the few distinct layers of C_t
