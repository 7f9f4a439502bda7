"""The game owns its arena, stays in step with it, and takes only controllers built for it.

Each misuse below once let an unsafe move be applied while safety was
enforced (a collision reported as verified safe); each now raises before
anything is executed.
"""

from __future__ import annotations

import copy
import gc
import pickle

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import shieldgame
from shieldgame import PreconditionError, ProbabilisticController, SafetyController, SafetyModel, SafetySpec, arenas
from shieldgame.agents import FallbackShield, PassThroughShield
from shieldgame.arenas import DOWN, STOP
from shieldgame.arenas.fingerprint import arena_fingerprint, safety_fingerprint
from shieldgame.arenas.grid import GridArena
from shieldgame.game import raw_env
from shieldgame.shielded_env import ShieldedEnv

# Cell 9 (0-based) of paper-gate is right above the gate (cell 15), closed for t < 3.
ABOVE_GATE, GATE = 9, 15


def _gate() -> GridArena:
    return arenas.make("paper-gate", phase="test")


def _wait(game, steps: int) -> None:
    for _ in range(steps):
        game.step(STOP)
        game.step(STOP)


# -- one arena, one game ------------------------------------------------------
def test_second_game_over_a_held_arena_is_refused_and_the_first_stays_safe():
    """The reproducer: game 2 would have reset the shared arena to t = 0 under game 1 at t = 3."""
    arena = _gate()
    first = shieldgame.env(arena)
    first.reset(options={"start": ABOVE_GATE})
    _wait(first, 3)  # the gate is open now
    for build in (shieldgame.env, raw_env, lambda a: ShieldedEnv(a, FallbackShield(SafetyController.for_arena(a)))):
        with pytest.raises(ValueError, match="already held by another shield game"):
            build(arena)
    assert (arena.state, arena.t) == (ABOVE_GATE, 3)  # nothing reset the arena
    assert first.unwrapped.safe_mask()[DOWN] == 1  # C_3(9): the gate is open
    first.step(DOWN)
    first.step(DOWN)
    step = first.unwrapped.last_step
    assert step["applied"] == DOWN and not step["collision"] and step["next_state"] == GATE


def test_closing_or_collecting_a_game_frees_its_arena():
    arena = _gate()
    game = raw_env(arena)
    game.close()
    second = shieldgame.env(arena)  # a closed game does not hold its arena
    del second
    gc.collect()
    third = raw_env(arena)  # nor does a collected one
    cycle = raw_env(_gate())
    cycle.self_reference = cycle  # only the cycle collector frees this one
    held = cycle.arena
    del cycle
    raw_env(held)  # the refusal collects first, so an unreachable game does not count
    third.close()


def test_a_closed_game_takes_its_arena_back_on_reset_unless_another_holds_it():
    arena = _gate()
    game = raw_env(arena)
    game.reset(options={"start": ABOVE_GATE})
    game.close()
    game.step(STOP)  # the learner's proposal touches nothing
    with pytest.raises(ValueError, match="closed game"):
        game.step(STOP)
    assert arena.t == 0
    other = raw_env(arena)
    with pytest.raises(ValueError, match="already held"):
        game.reset()
    other.close()
    game.reset(options={"start": ABOVE_GATE})
    with pytest.raises(ValueError, match="already held"):
        raw_env(arena)


def test_a_wrapped_arena_and_its_base_are_one_arena():
    import gymnasium

    wrapped = gymnasium.make("arenas/PaperGate-v0", phase="test")
    game = raw_env(wrapped)
    with pytest.raises(ValueError, match="already held"):
        raw_env(wrapped.unwrapped)
    game.close()


def test_shallow_copies_are_refused_deep_copies_and_pickles_own_their_arena():
    arena = _gate()
    game = raw_env(arena)
    game.reset(options={"start": ABOVE_GATE})
    with pytest.raises(ValueError, match="copy.copy"):
        copy.copy(game)
    for clone in (copy.deepcopy(game), pickle.loads(pickle.dumps(game))):
        assert clone.arena is not arena
        clone.step(DOWN)
        clone.step(STOP)
        assert (clone.arena.t, arena.t) == (1, 0)  # the clone moved its own arena
        with pytest.raises(ValueError, match="already held"):
            raw_env(clone.arena)
        clone.close()
    game.close()
    wrapped = shieldgame.env(arena)
    with pytest.raises(ValueError, match="copy.copy"):
        copy.copy(wrapped)
    clone = copy.deepcopy(wrapped)
    assert clone.unwrapped.arena is not arena
    clone.reset(options={"start": 2})
    clone.step(STOP)
    clone.step(STOP)
    assert (clone.unwrapped.arena.state, clone.unwrapped.arena.t) == (2, 1)
    assert (arena.state, arena.t) == (ABOVE_GATE, 0)  # the original arena did not move


# -- the arena where the game thinks it is -------------------------------------
@pytest.mark.parametrize("meddle", ["reset", "step"])
def test_an_arena_moved_behind_the_games_back_stops_the_next_step(meddle):
    """The reproducer: a direct arena.reset() mid-episode put the gate back to closed under the game."""
    arena = _gate()
    game = raw_env(arena)
    game.reset(options={"start": ABOVE_GATE})
    _wait(game, 3)
    if meddle == "reset":
        arena.reset(options={"start": ABOVE_GATE})  # t = 0 again: the gate is closed
    else:
        arena.step(STOP)
    before = (arena.state, arena.t)
    game.step(DOWN)  # proposing touches nothing
    with pytest.raises(PreconditionError, match="behind the game's back"):
        game.step(DOWN)  # C_3(9) allows down; the arena is not at t = 3
    assert (arena.state, arena.t) == before  # nothing was executed
    assert game.last_step["applied"] == STOP
    game.reset(options={"start": ABOVE_GATE})  # a reset brings them together again
    game.step(DOWN)
    game.step(STOP)
    assert arena.t == 1


def test_the_planning_model_arena_keeps_its_exemption_from_f():
    from shieldgame.model_arena import ModelArena
    from shieldgame.sample_model import SampleModel

    model = SampleModel(4, 2)
    model.update(0, 1, -1.0, 3, False)  # F of the controller below says (0, 1) stays at 0
    controller = SafetyController(
        SafetyModel(np.zeros((4, 2, 1), dtype=np.int64)), SafetySpec.static(np.ones(4, dtype=bool)), 0
    )
    game = raw_env(ModelArena(model), controller=controller)
    game.reset(options={"start": 0})
    game.step(1)
    game.step(1)
    assert game.last_step["next_state"] == 3


# -- collisions under an exact controller ---------------------------------------
class _GateWithoutHazards(GridArena):
    """paper-gate's test dynamics (the gate collides while closed) with hazards() that say it never does."""

    def hazards(self, t: int) -> np.ndarray:
        return np.zeros(self.n_states, dtype=bool)

    hazards_constant_from = property(lambda self: 0, lambda self, value: None)


def _lying_gate() -> _GateWithoutHazards:
    return _GateWithoutHazards(_gate().layout, name="paper-gate", phase="test")


def test_a_collision_under_an_exact_controller_is_a_broken_precondition():
    arena = _lying_gate()
    game = raw_env(arena, controller=SafetyController.for_arena(arena))
    game.reset(options={"start": ABOVE_GATE})
    game.step(DOWN)
    with pytest.raises(PreconditionError, match="collision .* exact controller allowed"):
        game.step(DOWN)
    assert game.last_step is None  # never recorded, let alone as verified safe


def test_a_collision_under_a_probabilistic_controller_is_recorded():
    arena = _lying_gate()
    controller = ProbabilisticController.for_arena(arena, delta=0.9, horizon=3)
    game = raw_env(arena, controller=controller)
    game.reset(options={"start": ABOVE_GATE})
    game.step(DOWN)
    game.step(DOWN)
    assert game.last_step["collision"] and game.last_step["verified_safe"]


def test_an_unshielded_collision_is_recorded_as_before():
    game = raw_env(_gate(), enforce_safety=False)
    game.reset(options={"start": ABOVE_GATE})
    game.step(DOWN)
    game.step(DOWN)
    assert game.last_step["collision"] and not game.last_step["verified_safe"]


# -- a controller bound to its arena ---------------------------------------------
def test_the_other_phases_controller_is_refused():
    """The reproducer: the train controller on the test gate allowed 4 collisions, each 'verified safe'."""
    train, test = arenas.make("paper-gate", phase="train"), _gate()
    wrong = SafetyController.for_arena(train)
    for build in (
        lambda: shieldgame.env(test, controller=wrong),
        lambda: raw_env(test, controller=wrong),
        lambda: ShieldedEnv(test, FallbackShield(wrong)),
        lambda: ShieldedEnv(test, FallbackShield(SafetyController.for_arena(test)), controller=wrong),
        lambda: raw_env(test, controller=ProbabilisticController.for_arena(train, delta=0.9, horizon=3)),
    ):
        with pytest.raises(ValueError, match="not synthesised for the arena"):
            build()
    assert test.state is None  # no game was ever built over it
    raw_env(test, controller=SafetyController.for_arena(test)).close()


def test_play_refuses_a_shield_of_another_arena():
    train, test = arenas.make("paper-gate", phase="train"), _gate()
    game = raw_env(test)
    with pytest.raises(ValueError, match="not synthesised for the arena"):
        shieldgame.play(
            game, {"learner": _Still(), "shield": FallbackShield(SafetyController.for_arena(train))}, episodes=1, seed=0
        )
    assert test.state is None
    trace = shieldgame.play(
        game, {"learner": _Still(), "shield": PassThroughShield()}, episodes=1, seed=0, max_cycles=2
    )
    assert trace.summary()["steps"] == 2


class _Still:
    def reset(self, seed=None):
        pass

    def act(self, observation):
        return STOP

    def observe(self, outcome):
        pass


def test_fingerprints_agree_between_controller_and_arena():
    for name in arenas.names():
        for phase in ("train", "test"):
            arena = arenas.make(name, phase=phase)
            assert SafetyController.for_arena(arena).fingerprint == arena_fingerprint(arena)
    train, test = arenas.make("paper-obstacle", phase="train"), arenas.make("paper-obstacle", phase="test")
    assert arena_fingerprint(train) != arena_fingerprint(test)
    lake = arenas.make("frozenlake-4x4-slippery") if "frozenlake-4x4-slippery" in arenas.names() else None
    if lake is not None:
        assert ProbabilisticController.for_arena(lake, delta=0.9, horizon=3).fingerprint == arena_fingerprint(lake)


@given(st.integers(1, 4), st.integers(1, 3), st.integers(1, 3), st.integers(0, 3), st.randoms(use_true_random=False))
def test_the_fingerprint_reads_sets_and_the_last_change(n_states, n_actions, branching, extra_t, rnd):
    """Padding, order and repeats inside F's rows, and a T declared late, do not change it; any real change does."""
    succ = np.array(
        [[[rnd.randrange(-1, n_states) for _ in range(branching)] for _ in range(n_actions)] for _ in range(n_states)],
        dtype=np.int64,
    )
    schedule = [np.array([rnd.random() < 0.3 for _ in range(n_states)]) for _ in range(rnd.randrange(1, 4))]
    transitions = np.array([[rnd.random() < 0.2 for _ in range(n_actions)] for _ in range(n_states)])
    base = safety_fingerprint(succ, schedule, transitions, n_states, n_actions)
    shuffled = succ.copy()
    for row in shuffled.reshape(-1, branching):
        rnd.shuffle(row)
    padded = np.concatenate([shuffled, shuffled, np.full((n_states, n_actions, 1), -1)], axis=2)
    late = schedule + [schedule[-1]] * extra_t
    assert safety_fingerprint(padded, late, transitions, n_states, n_actions) == base
    if transitions.any():
        assert safety_fingerprint(succ, schedule, None, n_states, n_actions) != base
    else:
        assert safety_fingerprint(succ, schedule, None, n_states, n_actions) == base
    flipped = [mask.copy() for mask in schedule]
    flipped[0][0] = not flipped[0][0]
    assert safety_fingerprint(succ, flipped, transitions, n_states, n_actions) != base
    other = succ.copy()
    other[0, 0] = -1 if (succ[0, 0] >= 0).any() else 0  # F(0, 0) emptied, or made {0} where it was empty
    assert safety_fingerprint(other, schedule, transitions, n_states, n_actions) != base


def test_a_hand_built_controller_of_the_same_world_is_accepted():
    arena = _gate()
    model = SafetyModel(arena.successors()[:, :, 0])  # (S, A) instead of (S, A, 1), no hazard transitions
    spec = SafetySpec.from_sequence([~arena.hazards(t) for t in range(arena.hazards_constant_from + 5)])
    game = raw_env(arena, controller=SafetyController(model, spec))
    game.reset(options={"start": ABOVE_GATE})
    _wait(game, 3)
    game.step(DOWN)
    game.step(DOWN)
    assert game.last_step["applied"] == DOWN and game.last_step["next_state"] == GATE
