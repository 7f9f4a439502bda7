"""The Stable-Baselines3 learners of ``shieldgame learn``, learning on :class:`shieldgame.ShieldedEnv`.

* ``sb3-dqn``: DQN with :class:`shieldgame.agents.sb3_credit.CreditReplayBuffer`
  (the view's credit rule decides what its replay buffer stores); under the
  predictive shield it plans with the DQN itself, through
  :class:`shieldgame.agents.adapters.SB3DQNAdapter`;
* ``sb3-ppo``: on-policy PPO stores its own proposal, so its credit rules are
  ``"proposed"`` and ``"both"``, the latter as the view's intervention reward
  ``-proposal_penalty``; no Q-values, so no predictive shield;
* ``sb3-maskppo``: sb3-contrib's MaskablePPO on the view in ``mode="mask"``:
  the shield's C_t(s) is its action mask (credit ``"mask"``); unshielded, the
  mask is every enabled action.

The learning curve's checkpoints come from a callback at even shares of the
steps; their x-axis is the training episodes finished so far.
"""

from __future__ import annotations

from typing import Any

from shieldgame.credit import DEFAULT_PROPOSAL_PENALTY
from shieldgame.scripts.learn_grid import Budget, Run
from shieldgame.scripts.learn_measure import checkpoint, measure, shield_factory
from shieldgame.scripts.learn_worlds import make_world

DQN_OPTIONS = dict(learning_rate=1e-3, learning_starts=500, train_freq=4, target_update_interval=250)


class PolicyPlayer:
    """A trained SB3 policy as a greedy player of the game (``predict(..., deterministic=True)``).

    ``masked``: pass the observation's action mask (a MaskablePPO policy); under
    no shield that mask is every enabled action, so the unshielded measure stays honest.
    """

    def __init__(self, model: Any, encoding: Any, masked: bool = False) -> None:
        self.model, self.encoding, self.masked, self.t = model, encoding, masked, 0
        self.training = False

    def reset(self, *, seed: int | None = None) -> None:
        self.t = 0

    def act(self, observation: Any) -> int:
        from shieldgame.agents.base import parse_observation

        state, mask = parse_observation(observation, int(self.model.action_space.n))
        extra = {"action_masks": mask} if self.masked else {}
        action, _ = self.model.predict(self.encoding.encode(state, self.t), deterministic=True, **extra)
        return int(action)

    def observe(self, outcome: Any) -> None:
        self.t = int(outcome.t) + 1

    def __deepcopy__(self, memo: dict[int, Any]) -> "PolicyPlayer":
        """A deployment copy: its own clock, the same (never trained here) policy."""
        return PolicyPlayer(self.model, self.encoding, self.masked)


class _StepCounter:
    """Counts the view's steps, hazards and episodes (a gymnasium wrapper's tally)."""

    def __init__(self) -> None:
        self.steps = self.collisions = self.episodes = 0


def _counting(view: Any, counter: _StepCounter) -> Any:
    import gymnasium

    class Counting(gymnasium.Wrapper):
        def step(self, action: Any) -> Any:
            obs, reward, terminated, truncated, info = self.env.step(action)
            counter.steps += 1
            counter.collisions += int(info["collision"])
            counter.episodes += int(terminated or truncated)
            return obs, reward, terminated, truncated, info

        def action_masks(self) -> Any:
            return self.env.action_masks()

    return Counting(view)


def _player(run: Run, model: Any, view: Any) -> Any:
    from shieldgame.agents.adapters import SB3DQNAdapter

    if run.learner == "sb3-dqn":
        return SB3DQNAdapter(model, view.encoding, view.sample_model)
    return PolicyPlayer(model, view.encoding, masked=run.learner == "sb3-maskppo")


def sb3_learner(run: Run, budget: Budget) -> dict[str, Any]:
    """SB3 DQN, PPO or MaskablePPO, learning on the shielded view, deployed at the checkpoints and at the end."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    from shieldgame.agents.base import deployment_copy

    torch.set_num_threads(1)  # tiny networks: more threads only contend
    world, probe = make_world(run.world), make_world(run.world)
    view, model, counter = _setup(run, world)
    shield = shield_factory(run.shield, world.controller, run.seed)
    curve: list[list[float]] = []
    every = max(1, budget.sb3_steps // budget.checkpoints)

    class Checkpoints(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % every == 0 and len(curve) < budget.checkpoints:
                player = _player(run, model, view)
                curve.append(checkpoint(lambda: deployment_copy(player), probe, shield, run.seed + 1, counter.episodes))
            return True

    try:
        model.learn(budget.sb3_steps, callback=Checkpoints())
    finally:
        view.close()
    player = _player(run, model, view)
    return {
        "accidents": counter.collisions,
        "train_steps": counter.steps,
        "train_episodes": counter.episodes,
        "curve": curve,
        **measure(lambda: deployment_copy(player), probe, shield, run.seed + 1),
    }


def _setup(run: Run, world: Any) -> tuple[Any, Any, _StepCounter]:
    """The view, the SB3 model learning on it and the view's counter."""
    from stable_baselines3 import PPO

    from shieldgame import ShieldedEnv
    from shieldgame.agents import make_shield

    options: dict[str, Any] = dict(observation="onehot", controller=world.controller)
    counter = _StepCounter()
    shield = None if run.shield == "none" else make_shield("fallback", world.controller)
    if run.learner == "sb3-maskppo":
        from sb3_contrib import MaskablePPO

        view = ShieldedEnv(world.arena, shield, mode="mask", **options)
        model = MaskablePPO(
            "MlpPolicy", _counting(view, counter), n_steps=512, batch_size=64, seed=run.seed, device="cpu"
        )
        return view, model, counter
    if run.learner == "sb3-ppo":
        term = -DEFAULT_PROPOSAL_PENALTY if run.credit == "both" else 0.0
        view = ShieldedEnv(world.arena, shield, credit="proposed", intervention_reward=term, **options)
        model = PPO("MlpPolicy", _counting(view, counter), n_steps=512, batch_size=64, seed=run.seed, device="cpu")
        return view, model, counter
    return _dqn_setup(run, world, options, counter)


def _dqn_setup(run: Run, world: Any, options: dict[str, Any], counter: _StepCounter) -> tuple[Any, Any, _StepCounter]:
    """The DQN and its view.

    Its predictive shield plans with the DQN itself (an adapter over its
    ``q_net``, with the adapter's planner settings) and the view records into
    the adapter's model. The DQN is built on a draft view of the same spaces
    first: the shield needs the DQN, the view needs the shield.
    """
    from stable_baselines3 import DQN

    from shieldgame import ShieldedEnv
    from shieldgame.agents import make_shield
    from shieldgame.agents.adapters import SB3DQNAdapter
    from shieldgame.agents.sb3_credit import CreditReplayBuffer

    credit = "proposed" if run.credit == "-" else run.credit
    draft = ShieldedEnv(make_world(run.world).arena, None, observation="onehot")
    model = DQN(
        "MlpPolicy",
        draft,
        exploration_fraction=0.5,
        seed=run.seed,
        device="cpu",
        replay_buffer_class=CreditReplayBuffer,
        **DQN_OPTIONS,
    )
    draft.close()
    if run.shield == "predictive":
        adapter = SB3DQNAdapter(model, draft.encoding)
        shield = make_shield("predictive", world.controller, adapter, seed=run.seed)
        options["sample_model"] = adapter.model
    else:
        shield = None if run.shield == "none" else make_shield("fallback", world.controller)
    view = ShieldedEnv(world.arena, shield, credit=credit, **options)
    model.set_env(_counting(view, counter))
    return view, model, counter
