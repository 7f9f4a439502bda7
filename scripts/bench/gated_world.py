"""The ``gated-world`` section: planning decisions and memory where gates open late, a small map against a huge one."""

from __future__ import annotations

import time
from typing import Any, Callable

from shieldgame import arenas

from .fixtures import GATED_OPEN, gated_grid_text, synthetic_learner
from .registry import section
from .timing import stats_ms

#: The two map sides compared.
GATED_SIDES = (8, 1000)


class _RandomProposals:
    """The game's learner seat: uniformly random enabled proposals; every outcome goes to the deployed learner.

    A deployed Dyna-Q learner with random Q values proposes one fixed action
    per state and soon walks a short loop the shield never needs to plan for;
    random proposals keep the shield deciding all over the map, while the
    learner (whose Q and model the shield plans with) updates its model as in
    deployment (Algorithm 1, line 16).
    """

    def __init__(self, learner: Any, seed: int) -> None:
        from shieldgame.agents import RandomAgent

        self.learner = learner
        self.proposer = RandomAgent(learner.n_actions, seed=seed)

    def reset(self, *, seed: int | None = None) -> None:
        self.proposer.reset(seed=seed)
        self.learner.reset(seed=seed)

    def act(self, observation: Any) -> int:
        return self.proposer.act(observation)

    def observe(self, outcome: Any) -> None:
        self.learner.observe(outcome)


def _rss_bytes(field: str = "VmRSS") -> int | None:
    """This process's resident memory (``VmRSS``) or its peak since the last reset (``VmHWM``), Linux only."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def _reset_peak_rss() -> bool:
    """Restart the kernel's peak-RSS count (``VmHWM``) from the current RSS; False where it cannot."""
    try:
        with open("/proc/self/clear_refs", "w") as refs:
            refs.write("5")
        return True
    except OSError:
        return False


def _gated_world(side: int) -> dict[str, Any]:
    """The ``side`` x ``side`` gated world in the shield game, its players, and its counters (all zero)."""
    import shieldgame
    from shieldgame import SafetyController
    from shieldgame.agents.shields import PredictiveConfig, PredictiveShield

    tic = time.perf_counter()
    arena = arenas.from_map(gated_grid_text(side), name=f"gated-{side}")
    controller = SafetyController.for_arena(arena)
    learner = synthetic_learner(arena)
    shield = PredictiveShield(controller, learner, PredictiveConfig(horizon=2, planning_steps=3000, seed=0))
    game = shieldgame.raw_env(arena, controller=controller)
    return {
        "side": side,
        "game": game,
        "learner": _RandomProposals(learner, seed=0),
        "shield": shield,
        "planned": [],
        "steps": 0,
        "setup_seconds": time.perf_counter() - tic,
        "layers": controller.n_layers,
        "T": controller.horizon,
        "tracks_memory": side == GATED_SIDES[-1],
        "peak_reset": False,
        "rss_first_step": None,
        "rss_peak_sampled": 0,
        "chunks": 0,
        "max_t": 0,
    }


def _sample_memory(world: dict[str, Any]) -> None:
    """The resident set now, into the world's sampled peak; after the first step, restart the kernel's peak count."""
    rss = _rss_bytes()
    if world["rss_first_step"] is None:
        world["rss_first_step"] = rss
        world["peak_reset"] = _reset_peak_rss()
    if rss is not None:
        world["rss_peak_sampled"] = max(world["rss_peak_sampled"], rss)


def _on_step(world: dict[str, Any], stop_at: int) -> Callable[[Any, Any], bool]:
    """``shieldgame.play``'s step hook for ``world``: count, keep planning times, sample memory, stop at ``stop_at``."""

    def on_step(record: Any, outcome: Any) -> bool:
        world["steps"] += 1
        world["max_t"] = max(world["max_t"], int(record.t))
        if record.diagnostics.get("planned"):
            world["planned"].append(float(record.shield_seconds))
        if world["tracks_memory"]:
            _sample_memory(world)
        return world["steps"] >= stop_at

    return on_step


def _play_in_turns(worlds: list[dict[str, Any]], total_steps: int, chunk: int) -> None:
    """Play every world ``total_steps`` steps, ``chunk`` steps each in turn (a new seed for each chunk)."""
    import shieldgame

    while any(w["steps"] < total_steps for w in worlds):
        for world in worlds:
            if world["steps"] >= total_steps:
                continue
            stop_at = min(total_steps, world["steps"] + chunk)
            shieldgame.play(
                world["game"],
                {"learner": world["learner"], "shield": world["shield"]},
                episodes=None,
                seed=world["chunks"],
                on_step=_on_step(world, stop_at),
                keep_trace=False,
            )
            world["chunks"] += 1


def _peak_rss(world: dict[str, Any]) -> int | None:
    """The world's peak resident set: the kernel's count where it was restarted, else (or if lower) the sampled one."""
    rss_peak = _rss_bytes("VmHWM") if world["peak_reset"] else None
    if rss_peak is None or world["rss_peak_sampled"] > rss_peak:
        rss_peak = world["rss_peak_sampled"] or None
    return rss_peak


def _gated_targets(rows: list[dict[str, Any]], big: dict[str, Any]) -> dict[str, Any]:
    """The decision ratio (large map over small, medians) and the large map's memory ratio (peak over first step)."""
    rss_peak = _peak_rss(big)
    small_ms, big_ms = rows[0]["planning"]["median_ms"], rows[-1]["planning"]["median_ms"]
    ratio = big_ms / small_ms if small_ms and big_ms else None
    first = big["rss_first_step"]
    memory_ratio = rss_peak / first if rss_peak and first else None
    return {
        f"planning_median_ms_{GATED_SIDES[0]}": small_ms,
        f"planning_median_ms_{GATED_SIDES[-1]}": big_ms,
        "decision_ratio": ratio,
        "decision_ratio_target": 2.0,
        "meets_decision_target": ratio is not None and ratio <= 2.0,
        "rss_after_first_step_mib": first / 2**20 if first else None,
        "rss_peak_mib": rss_peak / 2**20 if rss_peak else None,
        "peak_measured_by": "VmHWM" if big["peak_reset"] else "VmRSS sampled after every step",
        "memory_ratio": memory_ratio,
        "memory_ratio_target": 1.2,
        "meets_memory_target": memory_ratio is not None and memory_ratio <= 1.2,
    }


@section("gated-world")
def bench_gated_world(quick: bool) -> dict[str, Any]:
    """Planning decisions and memory in a world whose gates open at T = 100: 8 x 8 against 1000 x 1000.

    Each world is played in the shield game (``shieldgame.play``) with the
    predictive shield (N = 2, K = 3000) planning with a deployed Dyna-Q
    learner whose model knows every pair and whose Q is random, and
    uniformly random proposals in the learner's seat (see
    ``_RandomProposals``), so proposals often fail the N-step check and
    the shield plans. Episodes last the arenas' 1,000
    steps, so every episode's times cross T. The two worlds are played in
    turns, 1,000 steps at a time, so a change of load on the machine falls
    on both alike. The decision figures are the shield's decision seconds
    of the steps where it planned.

    Memory is the large world's resident set: after its first step, and the
    peak over all its steps (the kernel's high-water mark, restarted after
    the first step, so the world's construction does not count).

    Targets: the large map's median planning decision within 2x of the small
    map's, and the peak memory within 1.2x of the memory after the first step.
    """
    total_steps = 10_000
    chunk = 1_000
    worlds = [_gated_world(side) for side in GATED_SIDES]
    _play_in_turns(worlds, total_steps, chunk)
    rows = [
        {
            "side": world["side"],
            "states": world["side"] ** 2,
            "T": world["T"],
            "controller_layers": world["layers"],
            "setup_seconds": world["setup_seconds"],
            "steps": world["steps"],
            "max_t": world["max_t"],
            "planning": stats_ms(world["planned"]),
        }
        for world in worlds
    ]
    return {
        "N": 2,
        "K": 3000,
        "gate_open": GATED_OPEN,
        "steps_each": total_steps,
        "chunk": chunk,
        "targets": _gated_targets(rows, worlds[-1]),
        "rows": rows,
    }
