"""Stable-Baselines3 and sb3-contrib learners under the shield, trained for real (CPU, small).

MaskablePPO in mask mode and PPO in correct mode on the paper's obstacle
arena (test phase: the obstacles are there while they learn); SB3's DQN
trained in the training arena and deployed under the predictive shield in
the test arena through :class:`shieldgame.agents.adapters.SB3DQNAdapter`.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from sb3_contrib import MaskablePPO
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.callbacks import BaseCallback

import shieldgame
from shieldgame import SafetyController, ShieldedEnv, arenas
from shieldgame.agents import PassThroughShield, PredictiveConfig, PredictiveShield, make_shielded_env
from shieldgame.agents.adapters import SB3DQNAdapter, TorchQAdapter
from shieldgame.episode_loop import play

STEPS = 2048
OBSTACLE_STARTS = [arenas.paper_to_cell(c) for c in (1, 2, 3, 8, 9, 10)]


@pytest.fixture(autouse=True)
def _one_thread():
    # The nets are tiny; more threads only contend on the 2-core machine.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


class _Collisions(BaseCallback):
    """Counts collisions and steps from the infos SB3 hands its callbacks."""

    def __init__(self) -> None:
        super().__init__()
        self.collisions = self.steps = self.interventions = 0

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            self.collisions += bool(info["collision"])
            self.interventions += bool(info["intervened"])
            self.steps += 1
        return True


def _train(algo, shield: str | None, mode: str) -> _Collisions:
    env = make_shielded_env(
        "paper-obstacle", shield, phase="test", mode=mode, observation="onehot", arena_options={"max_steps": 100}
    )
    counter = _Collisions()
    model = algo("MlpPolicy", env, n_steps=256, batch_size=64, seed=0, device="cpu")
    model.learn(STEPS, callback=counter)
    assert counter.steps == STEPS
    return counter


@pytest.mark.parametrize(
    "algo, mode", [(MaskablePPO, "mask"), (PPO, "correct")], ids=["MaskablePPO-mask", "PPO-correct"]
)
def test_shielded_training_never_collides_and_unshielded_does(algo, mode: str) -> None:
    shielded = _train(algo, "fallback", mode)
    unshielded = _train(algo, None, mode)
    assert shielded.collisions == 0
    assert unshielded.collisions > 0
    if mode == "mask":
        assert shielded.interventions == 0  # MaskablePPO only proposes actions in C_t(s)
    else:
        assert shielded.interventions > 0


@pytest.fixture(scope="module")
def trained_dqn():
    """An SB3 DQN trained in the obstacle arena's training phase (no obstacles), and its view."""
    torch.set_num_threads(1)
    view = ShieldedEnv("paper-obstacle", None, phase="train", observation="onehot", arena_options={"max_steps": 100})
    dqn = DQN(
        "MlpPolicy",
        view,
        learning_rate=1e-3,
        buffer_size=10_000,
        learning_starts=500,
        batch_size=64,
        train_freq=4,
        target_update_interval=250,
        exploration_fraction=0.5,
        exploration_final_eps=0.05,
        seed=0,
        device="cpu",
        policy_kwargs={"net_arch": [64, 64]},
    )
    dqn.learn(5000)
    return dqn, view


def test_the_adapter_reads_the_dqns_q_net_and_the_views_model(trained_dqn) -> None:
    dqn, view = trained_dqn
    adapter = SB3DQNAdapter.from_view(dqn, view)
    states = np.arange(view.observation_space.shape[0])
    with torch.no_grad():
        expected = dqn.q_net(torch.as_tensor(view.encode_states(states))).double().numpy()
    np.testing.assert_allclose(adapter.q_values(states), expected)
    np.testing.assert_allclose(adapter.q_values(7), expected[7], rtol=1e-5)  # a batch of one: float32 rounding
    for s in states:
        action, _ = dqn.predict(view.encoding.encode(int(s)), deterministic=True)
        assert adapter.act(int(s)) == int(np.argmax(expected[s])) == int(action)
    assert np.array_equal(adapter.model.next_state, view.sample_model.next_state)
    assert adapter.model is not view.sample_model  # deployment must not write into the training record


def test_the_dqn_deployed_under_the_predictive_shield_never_collides(trained_dqn) -> None:
    dqn, view = trained_dqn
    adapter = SB3DQNAdapter.from_view(dqn, view)
    test = arenas.make("paper-obstacle", phase="test")
    controller = SafetyController.for_arena(test)
    shielded = unshielded = 0
    for start in OBSTACLE_STARTS:
        learner = copy.deepcopy(adapter)
        shield = PredictiveShield(controller, learner, PredictiveConfig(horizon=1, seed=start))
        trace = play(
            shieldgame.env(test),
            {"learner": learner, "shield": shield},
            episodes=1,
            seed=start,
            starts=start,
            max_cycles=100,
        )
        shielded += trace.summary()["collisions"]
        assert len(learner.model) >= len(adapter.model)  # the deployed copy keeps recording (line 16)
        baseline = play(
            shieldgame.env(test, enforce_safety=False),
            {"learner": copy.deepcopy(adapter), "shield": PassThroughShield()},
            episodes=1,
            seed=start,
            starts=start,
            max_cycles=100,
        )
        unshielded += baseline.summary()["collisions"]
    assert shielded == 0
    assert unshielded > 0  # the trained route runs through the new obstacles


def test_the_dqn_deployed_through_the_view_never_collides(trained_dqn) -> None:
    dqn, view = trained_dqn
    adapter = SB3DQNAdapter.from_view(dqn, view)
    test_view = make_shielded_env(
        "paper-obstacle",
        "predictive",
        learner=adapter,
        phase="test",
        observation="onehot",
        shield_options={"horizon": 1, "seed": 0},
        arena_options={"max_steps": 100},
    )
    assert test_view.sample_model is adapter.model  # the view records what the shield plans with
    obs, _ = test_view.reset(seed=0)
    collisions = 0
    for _ in range(100):
        action, _ = dqn.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = test_view.step(action)
        collisions += info["collision"]
        if terminated or truncated:
            obs, _ = test_view.reset()
    assert collisions == 0


def test_saved_and_loaded_adapters_give_the_same_values_and_model(trained_dqn, tmp_path) -> None:
    dqn, view = trained_dqn
    adapter = SB3DQNAdapter.from_view(dqn, view)
    adapter.save(tmp_path / "dqn-adapter.zip")
    loaded = SB3DQNAdapter.load(tmp_path / "dqn-adapter.zip")
    states = np.arange(49)
    np.testing.assert_allclose(loaded.q_values(states), adapter.q_values(states))
    assert np.array_equal(loaded.model.next_state, adapter.model.next_state)
    assert np.array_equal(loaded.model.reward, adapter.model.reward)
    assert loaded.encoding == adapter.encoding
    with pytest.raises(ValueError, match="expected 'torch-q'"):
        TorchQAdapter.load(tmp_path / "dqn-adapter.zip", torch.nn.Linear(49, 5))


def test_a_torch_module_adapter_round_trips(tmp_path) -> None:
    view = ShieldedEnv("paper-gate", None, observation="rowcol", time=True)
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(3, 16), torch.nn.ReLU(), torch.nn.Linear(16, 5))
    view.reset(seed=0, options={"start": arenas.paper_to_cell(4)})  # above the training arena's gap
    for a in (arenas.DOWN, arenas.DOWN, arenas.DOWN, arenas.RIGHT):
        assert not view.step(a)[4]["collision"]
    adapter = TorchQAdapter.from_view(net, view, reward_scale=0.1)
    adapter.t = 2
    states = np.arange(36)
    with torch.no_grad():
        expected = net(torch.as_tensor(view.encode_states(states, 2))).double().numpy() / 0.1
    np.testing.assert_allclose(adapter.q_values(states), expected)
    adapter.save(tmp_path / "net.zip")
    fresh = torch.nn.Sequential(torch.nn.Linear(3, 16), torch.nn.ReLU(), torch.nn.Linear(16, 5))
    loaded = TorchQAdapter.load(tmp_path / "net.zip", fresh)
    loaded.t = 2
    np.testing.assert_allclose(loaded.q_values(states), expected)
    assert len(loaded.model) == 4 and loaded.reward_scale == 0.1


def test_adapter_bad_input_is_named(trained_dqn) -> None:
    dqn, view = trained_dqn
    with pytest.raises(TypeError, match="ShieldedEnv"):
        SB3DQNAdapter.from_view(dqn, view.arena)
    with pytest.raises(ValueError, match="trained on observations"):
        SB3DQNAdapter.from_view(dqn, ShieldedEnv("paper-obstacle", observation="rowcol"))
    with pytest.raises(TypeError, match="torch.nn.Module"):
        TorchQAdapter.from_view(lambda x: x, view)
    with pytest.raises(ValueError, match="returned shape"):
        TorchQAdapter.from_view(torch.nn.Linear(49, 3), view).q_values(0)


def test_the_sb3_deploy_script_writes_its_row(tmp_path) -> None:
    import json

    from shieldgame.scripts import sb3_deploy

    assert sb3_deploy.main(["--seeds", "1", "--steps", "600", "--arena", "paper-gate", "--out", str(tmp_path)]) == 0
    result = json.loads((tmp_path / "sb3_dqn.json").read_text())
    row = result["paper-gate"]["predictive-n1-sb3-dqn"]
    assert row["runs"] == 6 and row["collisions"] == 0
    assert "Prediction N=1, SB3 DQN learner" in (tmp_path / "sb3_dqn.md").read_text()
