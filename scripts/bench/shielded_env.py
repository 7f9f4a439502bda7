"""The ``shielded-env`` section: the shielded Gymnasium view's step, and what it adds to MaskablePPO's training."""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from shieldgame import arenas

from .registry import section


def view_steps(env: Any, actions: list[int]) -> tuple[float, float]:
    """Mean (wall, CPU) seconds per ``env.step`` over ``actions`` (reset on episode end, resets not timed)."""
    env.reset(seed=0)
    wall = cpu = 0.0
    step = env.step
    i, n = 0, len(actions)
    while i < n:
        tic, cpu_tic = time.perf_counter(), time.process_time()
        while i < n:
            _, _, terminated, truncated, _ = step(actions[i])
            i += 1
            if terminated or truncated:
                break
        wall += time.perf_counter() - tic
        cpu += time.process_time() - cpu_tic
        env.reset()
    return wall / n, cpu / n


def _raw_cycles(actions: list[int]) -> tuple[float, float]:
    """Mean (wall, CPU) seconds per raw_env cycle (learner move, shield observation, fallback decision, shield move)."""
    import shieldgame
    from shieldgame import SafetyController
    from shieldgame.agents import FallbackShield

    arena = arenas.make("paper-obstacle", phase="test")
    shield = FallbackShield(SafetyController.for_arena(arena))
    game = shieldgame.raw_env(arena)
    game.reset(seed=0)
    tic, cpu_tic = time.perf_counter(), time.process_time()
    for a in actions:
        game.step(a)
        game.step(shield.act(game.observe("shield")))
        if game.terminations["learner"] or game.truncations["learner"]:
            game.reset()
    return (time.perf_counter() - tic) / len(actions), (time.process_time() - cpu_tic) / len(actions)


def _step_figures(actions: list[int], rounds: int) -> dict[str, Any]:
    """The view's step (fallback shield, default options) beside the raw game's cycle, rounds interleaved."""
    from shieldgame.agents import make_shielded_env

    view: list[tuple[float, float]] = []
    raw: list[tuple[float, float]] = []
    for _ in range(rounds):  # interleaved, so that load on the machine hits both alike
        view.append(view_steps(make_shielded_env("paper-obstacle", "fallback", phase="test"), actions))
        raw.append(_raw_cycles(actions))
    return {
        "step_us_median": 1e6 * statistics.median(w for w, _ in view),
        "step_us_rounds": [1e6 * w for w, _ in view],
        "step_cpu_us_median": 1e6 * statistics.median(c for _, c in view),
        "raw_env_cycle_us_median": 1e6 * statistics.median(w for w, _ in raw),
        "raw_env_cycle_cpu_us_median": 1e6 * statistics.median(c for _, c in raw),
        "step_over_raw_cycle": statistics.median(v[0] / r[0] for v, r in zip(view, raw)),
        "target_step_us": 40.0,
    }


def _mask_view_steps(actions: list[int], rounds: int, train_options: dict[str, Any]) -> dict[str, float]:
    """Median microseconds per step of the view as MaskablePPO drives it, shielded and unshielded."""
    from shieldgame.agents import make_shielded_env

    per_step: dict[str, list[float]] = {name: [] for name in ("shielded", "unshielded")}
    for _ in range(rounds):
        for name, shield in (("shielded", "fallback"), ("unshielded", None)):
            per_step[name].append(view_steps(make_shielded_env("paper-obstacle", shield, **train_options), actions)[0])
    return {name: 1e6 * statistics.median(v) for name, v in per_step.items()}


def _maskable_ppo_pairs(
    maskable_ppo: Any, torch: Any, train_steps: int, pairs: int, train_options: dict[str, Any]
) -> list[dict[str | None, tuple[float, float]]]:
    """(wall, CPU) seconds of ``train_steps`` MaskablePPO steps per shield (None, "fallback"), pair by pair.

    A warm-up pair first (torch's and the policy's first calls, both views),
    then ``pairs`` pairs in alternating order, on one torch thread.
    """
    from shieldgame.agents import make_shielded_env

    def train(shield: str | None) -> tuple[float, float]:
        env = make_shielded_env("paper-obstacle", shield, **train_options)
        model = maskable_ppo("MlpPolicy", env, n_steps=256, batch_size=64, seed=0, device="cpu")
        tic, cpu_tic = time.perf_counter(), time.process_time()
        model.learn(train_steps)
        return time.perf_counter() - tic, time.process_time() - cpu_tic

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        train(None), train("fallback")
        runs: list[dict[str | None, tuple[float, float]]] = []
        for r in range(pairs):
            order = (None, "fallback") if r % 2 == 0 else ("fallback", None)
            runs.append({shield: train(shield) for shield in order})
    finally:
        torch.set_num_threads(threads)
    return runs


def _training_figures(
    runs: list[dict[str | None, tuple[float, float]]], train_steps: int, view_step_us: dict[str, float]
) -> dict[str, Any]:
    """The shielded over unshielded training time (median of the pairs' ratios) and what the view's step predicts."""
    wall_ratios = [run["fallback"][0] / run[None][0] for run in runs]
    cpu_ratios = [run["fallback"][1] / run[None][1] for run in runs]
    unshielded = statistics.median(run[None][0] for run in runs)
    view_extra = (view_step_us["shielded"] - view_step_us["unshielded"]) * 1e-6 * train_steps
    return {
        "maskable_ppo_unshielded_seconds": unshielded,
        "maskable_ppo_shielded_seconds": statistics.median(run["fallback"][0] for run in runs),
        "maskable_ppo_ratio": statistics.median(wall_ratios),
        "maskable_ppo_ratios": wall_ratios,
        "maskable_ppo_cpu_ratio": statistics.median(cpu_ratios),
        "maskable_ppo_step_ms_unshielded": 1e3 * unshielded / train_steps,
        # 1 + (what the shielded view's step costs beyond the unshielded one) / the unshielded training time
        "ratio_from_view_step": 1.0 + view_extra / unshielded,
        "target_ratio": 1.05,
    }


@section("shielded-env")
def bench_shielded_env(quick: bool) -> dict[str, Any]:
    """ShieldedEnv.step with the fallback shield (paper-obstacle, test) and MaskablePPO's wall time in mask mode.

    The step target: under 40 us mean over 100,000 random proposals, beside
    the game's own two-call cycle on the same proposals (raw_env, the shield's
    observation, FallbackShield.act), rounds interleaved, wall and CPU time
    (CPU time is what a loaded machine distorts least). The training target:
    MaskablePPO on the shielded mask-mode view within 1.05x of the same
    training (seed, steps) on the unshielded mask-mode view: a warm-up pair,
    then pairs in alternating order, the median of the per-pair ratios. The
    view's own step in the training configuration (one-hot, mask mode),
    shielded and unshielded, says how much of a ratio the view itself explains.
    """
    import torch
    from sb3_contrib import MaskablePPO

    steps = 20_000 if quick else 100_000
    rounds = 3 if quick else 5
    actions = np.random.default_rng(0).integers(5, size=steps).tolist()
    out: dict[str, Any] = {"steps": steps, "rounds": rounds, **_step_figures(actions, rounds)}
    out["meets_step_target"] = out["step_us_median"] < 40.0

    # The view as MaskablePPO drives it: what the shield adds to a training step.
    train_options = dict(phase="test", mode="mask", observation="onehot", arena_options={"max_steps": 100})
    out["mask_view_step_us"] = _mask_view_steps(actions[: steps // 4], rounds, train_options)
    train_steps = 2048 if quick else 8192
    pairs = 2 if quick else 5
    runs = _maskable_ppo_pairs(MaskablePPO, torch, train_steps, pairs, train_options)
    out.update(
        {
            "maskable_ppo_steps": train_steps,
            "maskable_ppo_pairs": pairs,
            **_training_figures(runs, train_steps, out["mask_view_step_us"]),
        }
    )
    out["meets_training_target"] = out["maskable_ppo_ratio"] <= 1.05
    return out
