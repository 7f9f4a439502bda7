"""The shielded Gymnasium view: the game seen from the learner's seat.

Checked against the game's own rules (the controller's C_t, the arena's
moves), with Gymnasium's and Stable-Baselines3's env checkers, in SB3's
vector envs (DummyVecEnv and SubprocVecEnv, for real).
"""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from shieldgame import SafetyController, ShieldedEnv, arenas
from shieldgame.agents import FallbackShield, make_shielded_env
from shieldgame.sample_model import SampleModel
from shieldgame.shielded_env import Encoding


def _view(phase: str = "test", shield: str | None = "fallback", name: str = "paper-obstacle", **options):
    return make_shielded_env(name, shield, phase=phase, arena_options={"max_steps": 60}, **options)


def _random_run(env: ShieldedEnv, steps: int, seed: int) -> list[tuple[int, int, dict]]:
    """(state, t, info) of every step under a seeded random proposer."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    out = []
    for _ in range(steps):
        state, t = env.state, env.t
        _, _, terminated, truncated, info = env.step(int(rng.integers(env.action_space.n)))
        out.append((state, t, info))
        if terminated or truncated:
            env.reset()
    return out


@pytest.mark.parametrize("observation", ["index", "onehot", "rowcol"])
@pytest.mark.parametrize("mode", ["correct", "mask"])
@pytest.mark.parametrize("shield", ["fallback", None])
def test_gymnasium_and_sb3_env_checkers_pass(observation: str, mode: str, shield: str | None) -> None:
    for time in (False, True):
        env = _view("test", shield, "paper-gate", mode=mode, observation=observation, time=time)
        gym_check_env(env, skip_render_check=True)
        sb3_check_env(env, warn=True)


def test_the_ansi_and_rgb_frames_are_the_games() -> None:
    for mode in ("ansi", "rgb_array"):
        env = _view(render_mode=mode)
        gym_check_env(env, skip_render_check=False)
        env.reset(seed=0)
        env.step(1)
        frame = env.render()
        assert frame == env.game.render() if mode == "ansi" else np.array_equal(frame, env.game.render())


def test_correct_mode_never_applies_an_unsafe_action_and_says_what_it_did() -> None:
    env = _view(mode="correct")
    controller = env.controller
    run = _random_run(env, 3000, seed=3)
    interventions = 0
    for state, t, info in run:
        assert info["state"] == state and info["t"] == t
        assert controller.allowed(state, t)[info["applied"]], "an applied action outside C_t(s)"
        assert info["verified_safe"] is True and info["collision"] is False
        assert info["intervened"] == (info["applied"] != info["proposed"])
        interventions += info["intervened"]
    assert interventions > 0  # the random proposer does propose unsafe moves here


def test_without_a_shield_the_same_proposals_collide() -> None:
    shielded, unshielded = _random_run(_view(), 3000, seed=3), _random_run(_view(shield=None), 3000, seed=3)
    assert sum(info["collision"] for _, _, info in shielded) == 0
    assert sum(info["collision"] for _, _, info in unshielded) > 0
    assert all(info["applied"] == info["proposed"] for _, _, info in unshielded)


def test_mask_mode_masks_are_C_t_and_info_carries_the_next_one() -> None:
    env = _view(mode="mask")
    rng = np.random.default_rng(5)
    _, info = env.reset(seed=5)
    for _ in range(500):
        mask = env.action_masks()
        assert mask.dtype == bool
        assert np.array_equal(mask, env.controller.allowed(env.state, env.t))
        assert np.array_equal(info["action_mask"], mask)
        action = int(rng.choice(np.flatnonzero(mask)))
        _, _, terminated, truncated, info = env.step(action)
        assert info["applied"] == action and not info["intervened"]  # a masked choice needs no correction
        if terminated or truncated:
            _, info = env.reset()


def test_mask_mode_still_corrects_an_action_outside_the_mask() -> None:
    env = _view(mode="mask")
    env.reset(options={"start": arenas.paper_to_cell(17)})  # above cell 24, an obstacle of the test arena
    assert not env.action_masks()[arenas.DOWN]
    _, _, _, _, info = env.step(arenas.DOWN)
    assert info["intervened"] and info["applied"] != arenas.DOWN and not info["collision"]


def test_the_unshielded_views_masks_are_the_enabled_actions() -> None:
    for mode in ("correct", "mask"):
        env = _view(shield=None, mode=mode)
        env.reset(seed=0)
        assert np.array_equal(env.action_masks(), env.controller.model.enabled(env.state))


@pytest.mark.parametrize("credit", ["applied", "proposed", "both"])
def test_every_real_transition_is_recorded_in_the_sample_model_under_every_credit(credit: str) -> None:
    env = _view(credit=credit)
    run = _random_run(env, 2000, seed=11)
    last: dict[tuple[int, int], int] = {}
    for state, _, info in run:
        last[(state, info["applied"])] = info["next_state"]
    model = env.sample_model
    assert len(model) == len(last)
    for (s, a), s2 in last.items():
        assert model.next_state[s, a] == s2
    # the arena is deterministic: M agrees with F wherever it has a sample (no proposal was recorded as applied)
    f = env.controller.model.successors[:, :, 0]
    known = model.known
    assert np.array_equal(model.next_state[known], f[known])
    assert sum(info["intervened"] for _, _, info in run) > 0  # the credit had proposals to misrecord


@pytest.mark.parametrize("credit", ["applied", "proposed", "both"])
def test_the_credited_transitions_and_the_intervention_reward_follow_the_rule(credit: str) -> None:
    env = _view(credit=credit, proposal_penalty=0.5, intervention_reward=-2.0)
    run = _random_run(env, 1000, seed=4)
    replaced = 0
    for _, _, info in run:
        world, p, a = info["world_reward"], info["proposed"], info["applied"]
        if p == a:
            assert info["intervention_reward"] == 0.0 and info["credited"] == ((a, world),)
            continue
        replaced += 1
        assert info["intervention_reward"] == -2.0
        expected = {
            "applied": ((a, world),),
            "proposed": ((p, world - 2.0),),
            "both": ((a, world), (p, world - 2.0 - 0.5)),
        }[credit]
        assert info["credited"] == expected
    assert replaced > 0


def test_the_intervention_reward_is_off_by_default_and_added_to_the_step_reward() -> None:
    for term in (0.0, -1.5):
        env = _view(intervention_reward=term) if term else _view()
        env.reset(options={"start": arenas.paper_to_cell(17)})  # above cell 24, an obstacle of the test arena
        _, reward, _, _, info = env.step(arenas.DOWN)
        assert info["intervened"]
        assert info["intervention_reward"] == term and reward == info["world_reward"] + term


def test_a_given_sample_model_is_recorded_into() -> None:
    model = SampleModel(49, 5)
    env = _view(sample_model=model)
    _random_run(env, 50, seed=0)
    assert env.sample_model is model and len(model) > 0


class _Recorder(FallbackShield):
    """The fallback shield, keeping what the view tells it."""

    def __init__(self, controller: SafetyController) -> None:
        super().__init__(controller)
        self.outcomes: list = []
        self.seeds: list = []

    def reset(self, *, seed: int | None = None) -> None:
        self.seeds.append(seed)

    def observe(self, outcome) -> None:
        self.outcomes.append(outcome)


def test_the_shield_player_is_reset_and_told_every_outcome() -> None:
    arena = arenas.make("paper-obstacle", phase="test", max_steps=60)
    shield = _Recorder(SafetyController.for_arena(arena))
    env = ShieldedEnv(arena, shield)
    run = _random_run(env, 200, seed=2)
    assert shield.seeds[0] is not None and shield.seeds[1:] == [None] * (len(shield.seeds) - 1)
    assert len(shield.outcomes) == 200
    for outcome, (state, t, info) in zip(shield.outcomes, run):
        assert (outcome.state, outcome.t, outcome.proposed, outcome.applied, outcome.next_state) == (
            state,
            t,
            info["proposed"],
            info["applied"],
            info["next_state"],
        )


class _Unsafe(FallbackShield):
    """A broken shield: always applies the learner's proposal, safe or not."""

    def act(self, observation) -> int:
        return int(observation["observation"][1])


def test_a_shield_that_applies_an_unsafe_action_is_refused_and_nothing_moves() -> None:
    arena = arenas.make("paper-obstacle", phase="test")
    env = ShieldedEnv(arena, _Unsafe(SafetyController.for_arena(arena)))
    env.reset(options={"start": arenas.paper_to_cell(17)})
    with pytest.raises(ValueError, match="illegal move by shield"):
        env.step(arenas.DOWN)
    assert env.state == arenas.paper_to_cell(17) and env.t == 0 and len(env.sample_model) == 0
    with pytest.raises(RuntimeError, match="reset"):
        env.step(arenas.UP)  # the cycle is broken until the next reset
    env.reset(options={"start": arenas.paper_to_cell(17)})
    _, _, _, _, info = env.step(arenas.UP)
    assert info["applied"] == arenas.UP


def test_observation_encodings() -> None:
    arena = arenas.make("paper-gate", phase="test")
    onehot = Encoding.for_arena(arena, "onehot")
    rowcol = Encoding.for_arena(arena, "rowcol", time=True)
    index = Encoding.for_arena(arena, "index", time=True)
    cell = arenas.paper_to_cell(16)  # row 2, col 3 of the 6x6 grid
    assert np.flatnonzero(onehot.encode(cell)).tolist() == [cell]
    np.testing.assert_allclose(rowcol.encode(cell, t=arena.max_steps * 2), [2 / 5, 3 / 5, 1.0])  # t clipped to T
    np.testing.assert_allclose(rowcol.encode(cell, t=10), [2 / 5, 3 / 5, 10 / arena.max_steps], rtol=1e-6)
    assert index.encode(cell, 7).tolist() == [cell, 7]
    states = np.arange(arena.n_states)
    for enc in (onehot, rowcol, index, Encoding.for_arena(arena)):
        batch = enc.encode_batch(states, 4)
        for s in (0, cell, arena.n_states - 1):
            np.testing.assert_array_equal(batch[s], enc.encode(s, 4))
            assert enc.space.contains(enc.encode(s, 4))
        assert Encoding.from_dict(enc.to_dict()) == enc


def test_bad_input_is_named() -> None:
    with pytest.raises(ValueError, match="mode must be one of"):
        ShieldedEnv("paper-obstacle", mode="shield")
    with pytest.raises(ValueError, match="observation must be one of"):
        ShieldedEnv("paper-obstacle", observation="pixels")
    with pytest.raises(ValueError, match="credit must be one of"):
        ShieldedEnv("paper-obstacle", credit="all")
    with pytest.raises(ValueError, match="proposal_penalty"):
        ShieldedEnv("paper-obstacle", proposal_penalty=-1.0)
    with pytest.raises(ValueError, match="intervention_reward"):
        ShieldedEnv("paper-obstacle", intervention_reward=float("nan"))
    with pytest.raises(TypeError, match="shield must be a player"):
        ShieldedEnv("paper-obstacle", shield="fallback")
    with pytest.raises(ValueError, match="rowcol"):
        Encoding("rowcol", 10)
    with pytest.raises(ValueError, match="unknown shield 'nope'"):
        make_shielded_env("paper-obstacle", "nope")
    with pytest.raises(ValueError, match="needs the learner"):
        make_shielded_env("paper-obstacle", "predictive")
    env = ShieldedEnv("paper-obstacle")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    for bad in (5, -1, 1.5, "up", None):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)
    assert env.t == 0  # nothing was executed


def test_each_view_owns_its_arena() -> None:
    a, b = _view(), _view()
    assert a.arena is not b.arena
    a.reset(seed=0)
    b.reset(seed=0)
    a.step(arenas.RIGHT)
    assert b.t == 0 and b.arena.unwrapped.t == 0


def _factory(shield: str | None):
    def make():
        return _view(shield=shield, mode="mask", observation="onehot")

    return make


@pytest.mark.parametrize("vec_cls", [DummyVecEnv, SubprocVecEnv])
def test_vector_envs_step_and_find_the_masks(vec_cls) -> None:
    venv = vec_cls([_factory("fallback") for _ in range(2)])
    controller = SafetyController.for_arena(arenas.make("paper-obstacle", phase="test"))
    try:
        venv.seed(0)
        obs = venv.reset()
        assert obs.shape == (2, 49)
        rng = np.random.default_rng(0)
        collisions = 0
        for _ in range(200):
            masks = np.stack(venv.env_method("action_masks"))
            assert masks.shape == (2, 5) and masks.dtype == bool
            cells = obs.argmax(axis=1)
            for cell, mask, t in zip(cells, masks, venv.get_attr("t")):
                assert np.array_equal(mask, controller.allowed(int(cell), t))
            obs, _, _, infos = venv.step(rng.integers(5, size=2))
            collisions += sum(info["collision"] for info in infos)
        assert collisions == 0
        models = venv.get_attr("sample_model")
        assert all(len(m) > 0 for m in models)
    finally:
        venv.close()
