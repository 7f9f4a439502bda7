"""RLlib (new API stack, PPO with action masking) on the two-player game and on the k-learner parallel view.

Skipped unless RLlib imports: no RLlib release accepts the Gymnasium the
project is tested with (every ``ray[rllib]`` pins ``gymnasium==1.2.2``; see
docs/shared-observation.md), so there is no ``rllib`` extra and CI does not
run this file. It runs where RLlib is installed beside shieldgame, e.g.
``pip install 'ray[rllib]==2.58.0'`` into a separate environment (which
brings Gymnasium 1.2.2 with it).

The glue is the one docs/shared-observation.md shows: the shared
observation renamed to the keys RLlib's ``ActionMaskingTorchRLModule``
reads (``"observations"``, ``"action_mask"`` as float32).
"""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from pettingzoo.utils.wrappers import BaseParallelWrapper

pytest.importorskip("ray.rllib", reason="RLlib: pip install 'ray[rllib]' (pins gymnasium==1.2.2, see the docs)")
supersuit = pytest.importorskip("supersuit", reason="the supersuit extra: pip install 'shieldgame[supersuit]'")

import ray  # noqa: E402
from ray.rllib.algorithms.ppo import PPOConfig  # noqa: E402
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec  # noqa: E402
from ray.rllib.core.rl_module.rl_module import RLModuleSpec  # noqa: E402
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv, PettingZooEnv  # noqa: E402
from ray.rllib.examples.rl_modules.classes.action_masking_rlm import ActionMaskingTorchRLModule  # noqa: E402
from ray.tune.registry import register_env  # noqa: E402

import shieldgame  # noqa: E402
from shieldgame import arenas  # noqa: E402
from tests.helpers.multi_reference import Reference, reference_step  # noqa: E402

STEPS = 200  # env steps per training iteration; two iterations


def rllib_masked(game):
    """{"observation", "action_mask"} -> {"observations", "action_mask" as float32}: what RLlib's module reads."""

    def space(old):
        return gymnasium.spaces.Dict(
            {
                "observations": old["observation"],
                "action_mask": gymnasium.spaces.Box(0.0, 1.0, old["action_mask"].shape, np.float32),
            }
        )

    def rename(obs, old_space):
        return {"observations": obs["observation"], "action_mask": obs["action_mask"].astype(np.float32)}

    return supersuit.observation_lambda_v0(game, rename, space)


class _Collisions(gymnasium.Wrapper):
    """The arena's own collision reports, counted (the two-player game steps its arena through this wrapper)."""

    def __init__(self, env) -> None:
        super().__init__(env)
        self.steps = self.collisions = 0

    def step(self, action):
        out = super().step(action)
        self.steps += 1
        self.collisions += bool(out[4].get("collision", False))
        return out


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def _train(env_name: str, modules: dict[str, RLModuleSpec], mapping) -> list[dict]:
    config = (
        PPOConfig()
        .environment(env_name)
        .multi_agent(policies=set(modules), policy_mapping_fn=mapping)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs=modules))
        .env_runners(num_env_runners=0)  # the env lives in this process: the test reads its counters
        .learners(num_learners=0)
        .training(train_batch_size_per_learner=STEPS, minibatch_size=50, num_epochs=1)
        .debugging(seed=0)
    )
    algo = config.build_algo()
    try:
        return [algo.train() for _ in range(2)]
    finally:
        algo.stop()


def _module() -> RLModuleSpec:
    return RLModuleSpec(
        module_class=ActionMaskingTorchRLModule, model_config={"head_fcnet_hiddens": [32], "fcnet_hiddens": [32]}
    )


# Made by the env creators below, in this process (no env runners): Ray pickles a creator by reference when it
# is a module-level function, so these lists are the test's own.
MADE: dict[str, list] = {"two-player": [], "parallel": []}


def make_two_player(config):
    MADE["two-player"].append(_Collisions(arenas.make("paper-obstacle", phase="test", max_steps=60)))
    return PettingZooEnv(rllib_masked(shieldgame.env(MADE["two-player"][-1], shared_observation=True)))


def make_parallel(config):
    view = shieldgame.multi_parallel_env(
        arenas.make_multi("multi-crossroads"), structure="factored", shared_observation=True, max_cycles=50
    )
    MADE["parallel"].append(_ParallelWitness(view))
    return ParallelPettingZooEnv(rllib_masked(MADE["parallel"][-1]))


def test_rllib_ppo_with_action_masking_trains_on_the_two_player_game(local_ray):
    register_env("shieldgame-two-player", make_two_player)
    results = _train(
        "shieldgame-two-player", {"learner": _module(), "shield": _module()}, lambda agent_id, *args, **kwargs: agent_id
    )
    assert len(results) == 2
    arenas_made = MADE["two-player"]
    assert sum(a.steps for a in arenas_made) >= STEPS  # two moves a real step: 2 x 200 env steps, >= 200 real ones
    assert sum(a.collisions for a in arenas_made) == 0


class _ParallelWitness(BaseParallelWrapper):
    """Every joint action the view executes, checked by the rules read literally."""

    def __init__(self, env) -> None:
        super().__init__(env)
        self.ref = Reference(env.unwrapped.game._world.multi_layout.to_text())
        self.steps = self.collisions = 0

    def step(self, actions):
        out = super().step(actions)
        step = self.env.unwrapped.game.last_step
        self.steps += 1
        self.collisions += sum(reference_step(self.ref, step["joint"], step["joint_applied"], step["t"])[1])
        return out


def test_rllib_ppo_with_action_masking_trains_on_the_parallel_view(local_ray):
    register_env("shieldgame-parallel", make_parallel)
    # One policy for the four learners (parameter sharing): every learner seat has the same spaces.
    results = _train("shieldgame-parallel", {"learner": _module()}, lambda agent_id, *args, **kwargs: "learner")
    assert len(results) == 2
    witnesses = MADE["parallel"]
    assert sum(w.steps for w in witnesses) >= STEPS // 4  # an env step of RLlib counts each acting learner
    assert sum(w.collisions for w in witnesses) == 0
