"""A Stable-Baselines3 replay buffer that stores what the shielded view credits, not only the proposal.

An off-policy SB3 learner (DQN) stores each step as (observation, *its own
action*, reward, next observation): proposal credit, whatever the view's
``credit`` says. :class:`CreditReplayBuffer` stores the view's
``info["credited"]`` instead (:class:`shieldgame.ShieldedEnv`, "Reward and
credit"): under ``"both"`` an intervened step becomes two transitions, the
applied action with the world's reward and the proposal under the view's
``proposal_penalty`` (Alshiekh et al. 2018); under ``"applied"`` the applied
action replaces the proposal. Pass the class to the learner::

    view = ShieldedEnv("paper-obstacle", FallbackShield(controller), phase="test", credit="both")
    dqn = DQN("MlpPolicy", view, replay_buffer_class=CreditReplayBuffer)

It takes one env (SB3's default for DQN): every ``add`` writes one row per
env, and a second row for one env's intervened step would need filler rows
for the others. It refuses ``optimize_memory_usage`` (that layout reads the
next observation from the following row). This module imports
stable-baselines3; a missing install is a one-line ImportError.
"""

from __future__ import annotations

from typing import Any

import numpy as np

try:
    from stable_baselines3.common.buffers import ReplayBuffer
except ModuleNotFoundError:
    raise ImportError("CreditReplayBuffer needs stable_baselines3: pip install 'shieldgame[sb3]'") from None

__all__ = ["CreditReplayBuffer"]


class CreditReplayBuffer(ReplayBuffer):
    """SB3's ``ReplayBuffer`` storing the transitions of each step's ``info["credited"]``.

    Arguments are ``ReplayBuffer``'s; ``n_envs`` must be 1 and
    ``optimize_memory_usage`` False (module docstring).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if self.n_envs != 1:
            raise ValueError(f"CreditReplayBuffer stores one env's steps (n_envs=1), got n_envs={self.n_envs}")
        if self.optimize_memory_usage:
            raise ValueError("CreditReplayBuffer needs optimize_memory_usage=False: it may store two rows for one step")

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Store the step's credited transitions (same observations and ending, their own action and reward)."""
        info = infos[0]
        credited = info.get("credited")
        if credited is None:
            raise ValueError(
                "CreditReplayBuffer needs the info['credited'] of a shieldgame.ShieldedEnv step; "
                "this env's info has none"
            )
        taken = int(np.asarray(action).reshape(-1)[0])
        if taken != int(info["proposed"]):
            raise ValueError(
                f"the learner's action {taken} is not the view's proposal {info['proposed']}: "
                "an action wrapper between them changes what the credit refers to"
            )
        for credited_action, credited_reward in credited:
            super().add(
                obs, next_obs, np.array([[credited_action]]), np.array([credited_reward], dtype=np.float32), done, infos
            )
