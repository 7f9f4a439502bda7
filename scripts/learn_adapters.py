"""The adapters' planner settings, measured: third-party networks deployed under the predictive shield.

``shieldgame learn --adapters`` trains, per seed, the two networks of
docs/training.md's adapter examples in the obstacle arena's training phase
(no obstacles): Stable-Baselines3's DQN and a CleanRL-style torch DQN (the
same settings: 5,000 steps, replay, target network, epsilon from 1 to 0.05
over the first half). It then deploys each, greedily, in the test arena (the
obstacles on its route) under the predictive shield (N = 1), once from each
of the paper's six start cells, for every planner setting of
:data:`SETTINGS`. Measured: goals out of the starts, collisions, steps and
seconds. The adapters' ``TorchQAdapter.PREDICTIVE_DEFAULTS``
are the setting that reached the goal from every start, fastest.
"""

from __future__ import annotations

import copy
import time
from typing import Any

import numpy as np

#: (planner, window margin) pairs measured; the paper's sampler (K = 3000) and the converged planner
SETTINGS = (("sampler", 0), ("converged", 0), ("converged", 2), ("converged", 3), ("converged", 4))
SMOKE_SETTINGS = (("converged", 3),)
TRAIN_STEPS = 5000
MAX_CYCLES = 100
DQN_OPTIONS = dict(
    learning_rate=1e-3, learning_starts=500, train_freq=4, target_update_interval=250, exploration_fraction=0.5
)


def train_sb3_dqn(view: Any, steps: int, seed: int) -> Any:
    """The docs' SB3 DQN, trained on ``view``."""
    from stable_baselines3 import DQN

    dqn = DQN("MlpPolicy", view, seed=seed, device="cpu", **DQN_OPTIONS)
    dqn.learn(steps)
    return dqn


def train_torch_q(view: Any, steps: int, seed: int) -> Any:
    """A CleanRL-style DQN (``dqn.py``'s loop with SB3's DQN settings: Huber loss, batches of 32,
    gradients clipped at norm 10) on ``view``; returns its Q-module."""
    import torch
    from torch import nn

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    n_in, n_actions = view.observation_space.shape[0], int(view.action_space.n)
    q = nn.Sequential(nn.Linear(n_in, 64), nn.ReLU(), nn.Linear(64, 64), nn.ReLU(), nn.Linear(64, n_actions))
    target = copy.deepcopy(q)
    optimizer = torch.optim.Adam(q.parameters(), lr=1e-3)
    memory: list[tuple[np.ndarray, int, float, np.ndarray, bool]] = []
    obs, _ = view.reset(seed=seed)
    for step in range(steps):
        epsilon = max(0.05, 1.0 - 0.95 * step / (0.5 * steps))
        if rng.random() < epsilon:
            action = int(rng.integers(n_actions))
        else:
            with torch.no_grad():
                action = int(q(torch.as_tensor(obs)).argmax())
        next_obs, reward, terminated, truncated, _ = view.step(action)
        memory.append((obs, action, float(reward), next_obs, bool(terminated)))
        obs = view.reset()[0] if terminated or truncated else next_obs
        if step >= 500 and step % 4 == 0:
            batch = [memory[i] for i in rng.integers(len(memory), size=32)]
            s, a, r, s2, done = (torch.as_tensor(np.array(column)) for column in zip(*batch))
            with torch.no_grad():
                goal = r.float() + 0.99 * target(s2).max(dim=1).values * (1.0 - done.float())
            loss = nn.functional.smooth_l1_loss(q(s).gather(1, a[:, None]).squeeze(1), goal)
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(q.parameters(), 10.0)
            optimizer.step()
        if step % 250 == 0:
            target.load_state_dict(q.state_dict())
    return q


def deploy(adapter: Any, planner: str, margin: int, seed: int, horizon: int = 1) -> dict[str, Any]:
    """As the docs' examples deploy: a copy of the adapter, greedy under the predictive shield, one episode per start."""
    import shieldgame
    from shieldgame import SafetyController, arenas
    from shieldgame.agents import PredictiveConfig, PredictiveShield

    test = arenas.make("paper-obstacle", phase="test")
    starts = [int(c) for c in test.start_cells]
    learner = copy.deepcopy(adapter)
    config = PredictiveConfig(horizon=horizon, seed=seed, planner=planner, window_margin=margin)
    shield = PredictiveShield(SafetyController.for_arena(test), learner, config)
    tic = time.perf_counter()
    trace = shieldgame.play(
        shieldgame.env(test),
        {"learner": learner, "shield": shield},
        episodes=len(starts),
        seed=seed,
        starts=starts,
        max_cycles=MAX_CYCLES,
    )
    seconds = time.perf_counter() - tic
    summary = trace.summary()
    return {
        "planner": planner,
        "window_margin": margin,
        "horizon": horizon,
        "starts": len(starts),
        "goals": sum(e.goal for e in trace.episodes()),
        "collisions": summary["collisions"],
        "steps": summary["steps"],
        "seconds": seconds,
    }


def measure(seeds: int, smoke: bool = False) -> list[dict[str, Any]]:
    """Every (network, seed, planner setting): one row of :func:`deploy`."""
    import torch

    from shieldgame import ShieldedEnv
    from shieldgame.agents.adapters import SB3DQNAdapter, TorchQAdapter

    torch.set_num_threads(1)  # tiny networks: more threads only contend
    rows = []
    for seed in range(seeds):
        for network in ("sb3-dqn", "torch-q"):
            view = ShieldedEnv(
                "paper-obstacle", None, phase="train", observation="onehot", arena_options={"max_steps": 100}
            )
            steps = 1000 if smoke else TRAIN_STEPS
            if network == "sb3-dqn":
                adapter: Any = SB3DQNAdapter.from_view(train_sb3_dqn(view, steps, seed), view)
            else:
                adapter = TorchQAdapter.from_view(train_torch_q(view, steps, seed), view)
            view.close()
            for planner, margin in SMOKE_SETTINGS if smoke else SETTINGS:
                rows.append({"network": network, "seed": seed, **deploy(adapter, planner, margin, seed)})
                print(
                    f"adapters: {network} seed {seed} {planner} margin {margin}: {rows[-1]['goals']}/"
                    f"{rows[-1]['starts']} goals, {rows[-1]['collisions']} collisions, {rows[-1]['steps']} steps, "
                    f"{rows[-1]['seconds']:.1f} s",
                    flush=True,
                )
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    """Per network and planner setting: goals, collisions, steps and seconds over the seeds."""
    groups: dict[tuple[str, str, int], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["network"], r["planner"], r["window_margin"]), []).append(r)
    lines = [
        "| network | planner | window margin | seeds | goals / starts | collisions | steps | s per deployment |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (network, planner, margin), rs in groups.items():
        lines.append(
            f"| {network} | {planner} | {margin} | {len(rs)} | {sum(r['goals'] for r in rs)} / "
            f"{sum(r['starts'] for r in rs)} | {sum(r['collisions'] for r in rs)} | "
            f"{sum(r['steps'] for r in rs)} | {np.mean([r['seconds'] for r in rs]):.1f} |"
        )
    return "\n".join(lines) + "\n"
