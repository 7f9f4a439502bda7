"""The shield game with one observation space for both seats, PettingZoo's max_cycles and bombardment tests.

SuperSuit and PettingZoo run for real; Tianshou's client is in test_tianshou.py.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pettingzoo.test import api_test, bombardment_test, seed_test

import shieldgame
from shieldgame import arenas
from shieldgame.encoding import StateEncoder
from shieldgame.game import LEARNER, SHARED_INTERVENTION_COST, SHIELD, env, raw_env

UP, DOWN, LEFT, RIGHT, STOP = range(5)


def _gate(**kw):
    return arenas.make("paper-gate", phase="test", **kw)


# ---------------------------------------------------------------------------
# the observation
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("mask_in", ["observation", "info"])
def test_both_seats_have_one_equal_box_space(mask_in):
    game = env(_gate(), shared_observation=True, mask_in=mask_in)
    learner_space, shield_space = game.observation_space(LEARNER), game.observation_space(SHIELD)
    assert learner_space == shield_space
    box = learner_space if mask_in == "info" else learner_space["observation"]
    n_states, n_actions = 36, 5
    assert box.shape == (n_states + n_actions + 1,) and box.dtype == np.float32
    assert np.all(box.low == 0) and np.all(box.high == 1)


def test_the_vector_is_state_proposal_and_clock():
    game = raw_env(_gate(max_steps=8), shared_observation=True)
    game.reset(options={"start": 9})
    obs = game.observe(LEARNER)
    vec, n = obs["observation"], 36
    assert vec[9] == 1 and vec[:n].sum() == 1  # one-hot state
    assert not vec[n : n + 5].any()  # no proposal on the learner's turn
    assert vec[-1] == 0.0
    assert obs["action_mask"].tolist() == [1, 1, 1, 1, 1]
    game.step(DOWN)
    for seat in (LEARNER, SHIELD):  # the same vector for both seats; only the masks differ
        vec = game.observe(seat)["observation"]
        assert vec[n : n + 5].tolist() == [0, 1, 0, 0, 0]
    assert game.observe(SHIELD)["action_mask"].tolist() == game.safe_mask().tolist()
    assert not game.observe(SHIELD)["action_mask"][DOWN]  # the gate below is closed at t=0
    assert not game.observe(LEARNER)["action_mask"].any()  # not the learner's move
    game.step(STOP)
    assert game.observe(LEARNER)["observation"][-1] == pytest.approx(1 / 8)
    for _ in range(10):  # the clock saturates at 1 instead of leaving the space
        if game.terminations[LEARNER] or game.truncations[LEARNER]:
            break
        game.step(STOP)
        game.step(STOP)
    assert game.truncations[LEARNER]
    assert game.observation_space(LEARNER).contains(game.observe(LEARNER))


def test_mask_in_info_gives_the_box_itself_and_masks_in_info():
    game = env(_gate(), shared_observation=True, mask_in="info")
    game.reset(seed=0, options={"start": 9})
    obs, _, _, _, info = game.last()
    assert isinstance(obs, np.ndarray) and obs.dtype == np.float32
    assert info["action_mask"].tolist() == [1, 1, 1, 1, 1]
    game.step(DOWN)
    obs, _, _, _, info = game.last()
    assert info["action_mask"].tolist() == info["safe_mask"].tolist() == game.unwrapped.safe_mask().tolist()
    game.step(DOWN)  # unsafe: PettingZoo's TerminateIllegalWrapper reads the mask from info and refuses it
    assert game.unwrapped.cycles == 0 and game.terminations[SHIELD]


@pytest.mark.parametrize("encoding,size", [("onehot", 49), ("rowcol", 2), ("index", 1)])
def test_encodings(encoding, size):
    arena = arenas.make("paper-obstacle", phase="test")
    game = raw_env(arena, shared_observation=True, encoding=encoding)
    game.reset(options={"start": 10})
    vec = game.observe(LEARNER)["observation"]
    assert vec.shape == (size + 5 + 1,)
    assert np.allclose(vec[:size], StateEncoder.for_arena(arena, encoding)(10))
    assert game.observation_space(LEARNER).contains(game.observe(LEARNER))


def test_state_encoder_values():
    assert StateEncoder(4, "onehot")(2).tolist() == [0, 0, 1, 0]
    assert StateEncoder(4, "index")(3).tolist() == [3.0]
    assert StateEncoder(6, "rowcol", shape=(2, 3))(5).tolist() == [1.0, 1.0]
    assert StateEncoder(3, "rowcol", shape=(1, 3))(1).tolist() == [0.0, 0.5]
    with pytest.raises(ValueError, match="encoding must be one of"):
        StateEncoder(4, "pixels")
    with pytest.raises(ValueError, match="needs the grid's shape"):
        StateEncoder(4, "rowcol")
    with pytest.raises(ValueError, match="does not have 5 cells"):
        StateEncoder(5, "rowcol", shape=(2, 3))
    with pytest.raises(ValueError, match="state must be an integer in 0..3"):
        StateEncoder(4)(4)


def test_intervention_cost_defaults_to_a_small_positive_value_in_shared_mode():
    assert SHARED_INTERVENTION_COST > 0
    assert raw_env(_gate(), shared_observation=True).intervention_cost == SHARED_INTERVENTION_COST
    assert raw_env(_gate(), shared_observation=True, intervention_cost=0).intervention_cost == 0.0
    assert raw_env(_gate()).intervention_cost == 0.0  # the default game is unchanged
    game = raw_env(_gate(), shared_observation=True)
    game.reset(options={"start": 9})
    game.step(DOWN)
    game.step(STOP)
    assert game.rewards[SHIELD] == -SHARED_INTERVENTION_COST


def test_the_learners_intervention_reward_is_off_by_default_and_reported_apart_from_the_worlds():
    for term in (0.0, -1.5):
        game = raw_env(_gate(), shared_observation=True, **({"intervention_reward": term} if term else {}))
        game.reset(options={"start": 9})
        game.step(DOWN)
        game.step(STOP)  # the shield replaces the proposal
        world = game.last_outcome.reward  # the learner's Outcome keeps the world's reward
        assert game.last_step["intervened"]
        assert game.rewards[LEARNER] == world + term
        assert game.infos[LEARNER].get("intervention_reward", 0.0) == term
        assert ("intervention_reward" in game.infos[LEARNER]) == bool(term)
        game.step(STOP)
        game.step(STOP)  # not replaced: no term
        assert not game.last_step["intervened"] and game.rewards[LEARNER] == game.last_outcome.reward
        assert game.infos[LEARNER].get("intervention_reward", 0.0) == 0.0


@pytest.mark.parametrize(
    "kwargs,error,match",
    [
        ({"intervention_reward": float("inf")}, ValueError, "intervention_reward"),
        ({"shared_observation": 1}, TypeError, "shared_observation must be a bool"),
        ({"shared_observation": True, "mask_in": "obs"}, ValueError, "mask_in must be one of"),
        ({"mask_in": "info"}, ValueError, "apply to shared_observation=True only"),
        ({"encoding": "rowcol"}, ValueError, "apply to shared_observation=True only"),
        ({"shared_observation": True, "encoding": "pixels"}, ValueError, "encoding must be one of"),
        ({"max_cycles": 0}, ValueError, "max_cycles must be >= 1, got 0"),
        ({"max_cycles": True}, TypeError, "max_cycles must be an integer, got True"),
        ({"max_cycles": 2.5}, TypeError, "max_cycles must be an integer, got 2.5"),
    ],
)
def test_bad_options_are_named(kwargs, error, match):
    with pytest.raises(error, match=match):
        raw_env(_gate(), **kwargs)


def test_rowcol_needs_a_grid():
    from shieldgame.arenas.minigrid import MiniGridArena

    arena = MiniGridArena("MiniGrid-LavaGapS5-v0")  # states are (cell, heading), not grid cells
    controller = shieldgame.SafetyController.for_arena(arena, fallback=arena.fallback_action)
    with pytest.raises(ValueError, match="needs the grid's shape"):
        raw_env(arena, shared_observation=True, encoding="rowcol", controller=controller)
    vec = raw_env(arena, shared_observation=True, controller=controller)
    vec.reset()
    assert vec.observe(LEARNER)["observation"].shape == (arena.observation_space.n + 4 + 1,)


# ---------------------------------------------------------------------------
# PettingZoo's own tests
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("mask_in", ["observation", "info"])
@pytest.mark.parametrize("phase", ["train", "test"])
def test_api_test_and_seed_test_in_shared_mode(mask_in, phase):
    make = lambda: env(arenas.make("paper-gate", phase=phase), shared_observation=True, mask_in=mask_in)  # noqa: E731
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # api_test's style advice (agent names)
        api_test(make(), num_cycles=200)
        api_test(
            raw_env(arenas.make("paper-gate", phase=phase), shared_observation=True, mask_in=mask_in), num_cycles=200
        )
    seed_test(make, num_cycles=100)


def test_bombardment_test_passes_with_the_box_observation():
    # PettingZoo's bombardment_test compares every observation with the first as arrays, so
    # it needs an array observation (mask_in="info"); random actions that are illegal end
    # the game through TerminateIllegalWrapper, and the test goes on.
    game = env(_gate(), shared_observation=True, mask_in="info")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bombardment_test(game, cycles=300)


def test_max_cycles_aec_half_of_pettingzoos_test():
    # pettingzoo.test.max_cycles_test's AEC half, as it is written there (its parallel half
    # needs a parallel_env, which a turn-based game has not): random actions from the
    # action space, every agent steps max_cycles times and once more when it is done.
    max_cycles = 4
    game = env(arenas.make("paper-obstacle", phase="train"), max_cycles=max_cycles)  # no hazards: any move is safe
    game.reset()
    agent_counts = np.zeros(len(game.possible_agents))
    for a in game.agent_iter():
        agent_counts[game.possible_agents.index(a)] += 1
        action = game.action_space(a).sample() if not (game.terminations[a] or game.truncations[a]) else None
        game.step(action)
    assert max_cycles == np.max(agent_counts) - 1
    assert max_cycles == np.median(agent_counts) - 1


def test_max_cycles_truncates_after_that_many_cycles():
    game = raw_env(_gate(), max_cycles=3, shared_observation=True)
    game.reset(options={"start": 2})
    for _ in range(3):
        assert not game.truncations[LEARNER]
        game.step(STOP)
        game.step(STOP)
    assert game.cycles == 3 and game.truncations == {LEARNER: True, SHIELD: True}
    assert not any(game.terminations.values())
    game.reset(options={"start": 2})  # a new episode counts again
    assert not game.truncations[LEARNER] and game.cycles == 0


# ---------------------------------------------------------------------------
# SuperSuit's wrappers, for real
# ---------------------------------------------------------------------------
def test_supersuits_box_wrappers_accept_the_game():
    supersuit = pytest.importorskip("supersuit", reason="the supersuit extra: pip install 'shieldgame[supersuit]'")
    wrappers = {
        "dtype_v0": lambda g: supersuit.dtype_v0(g, np.float64),
        "flatten_v0": supersuit.flatten_v0,
        "normalize_obs_v0": lambda g: supersuit.normalize_obs_v0(g, env_min=-1.0, env_max=1.0),
        "frame_stack_v1": lambda g: supersuit.frame_stack_v1(g, 2),
    }
    for name, wrap in wrappers.items():
        game = wrap(env(_gate(), shared_observation=True, mask_in="info"))
        assert game.observation_space(LEARNER) == game.observation_space(SHIELD), name
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            api_test(game, num_cycles=50)
        game.reset(seed=0, options={"start": 9})
        game.step(DOWN)
        obs, _, _, _, info = game.last()
        assert game.observation_space(SHIELD).contains(obs), name
        assert not info["action_mask"][DOWN], name  # the wrapped game still carries the shield's mask


def test_the_rllib_renaming_of_docs_multi_agent_gives_what_rllibs_masking_module_reads():
    # docs/shared-observation.md's rllib_masked_view, as written there (RLlib itself is not installed in CI).
    import gymnasium

    supersuit = pytest.importorskip("supersuit", reason="the supersuit extra: pip install 'shieldgame[supersuit]'")

    def rllib_masked_view(game):
        def space(old):
            return gymnasium.spaces.Dict(
                {
                    "observations": old["observation"],
                    "action_mask": gymnasium.spaces.Box(0.0, 1.0, old["action_mask"].shape, np.float32),
                }
            )

        def rename(obs, old):
            return {"observations": obs["observation"], "action_mask": obs["action_mask"].astype(np.float32)}

        return supersuit.observation_lambda_v0(game, rename, space)

    game = rllib_masked_view(env(_gate(), shared_observation=True))
    assert game.observation_space(LEARNER) == game.observation_space(SHIELD)
    game.reset(seed=0, options={"start": 9})
    game.step(DOWN)
    obs = game.observe(SHIELD)
    assert set(obs) == {"observations", "action_mask"} and obs["action_mask"].dtype == np.float32
    assert game.observation_space(SHIELD).contains(obs)
    assert obs["action_mask"][DOWN] == 0.0 and obs["action_mask"][STOP] == 1.0
