"""Measuring a policy of ``shieldgame learn``: greedy deployments under a shield or none, and what they count."""

from __future__ import annotations

from typing import Any, Callable

from shieldgame.scripts.learn_worlds import World

#: a checkpoint's greedy episode stops after this many steps (the final deployment runs to the world's cap)
CHECKPOINT_STEPS = 100


class Tally:
    """A play() hook counting steps, hazards, goals, return and proposals outside C_t(s)."""

    def __init__(self, controller: Any) -> None:
        self.controller = controller
        self.steps = self.collisions = self.goals = self.unsafe = 0
        self.ret = 0.0

    def __call__(self, record: Any, outcome: Any) -> None:
        self.steps += 1
        self.collisions += int(record.collision)
        self.goals += int(record.goal)
        self.ret += float(outcome.reward)
        self.unsafe += int(not self.controller.allowed(record.state, record.t)[record.proposed])


def evaluate(
    player: Callable[[], Any],
    world: World,
    shield: Callable[[Any], Any] | None,
    seed: int,
    repeats: int,
    max_steps: int | None = None,
) -> Tally:
    """``repeats`` greedy episodes of ``player()`` (a fresh deployment copy each) from every start,
    under ``shield(player)`` or none."""
    from shieldgame import play
    from shieldgame.game import raw_env

    tally = Tally(world.controller)
    game = raw_env(world.arena, controller=world.controller, enforce_safety=shield is not None)
    try:
        for i, start in enumerate(s for s in world.starts for _ in range(repeats)):
            learner = player()
            play(
                game,
                {"learner": learner, "shield": guard(shield, learner)},
                episodes=1,
                seed=seed * 1000 + i,
                starts=start,
                on_step=tally,
                keep_trace=False,
                max_cycles=max_steps,
            )
    finally:
        game.close()  # the arena is free for the next game
    return tally


def checkpoint(player: Callable[[], Any], world: World, shield: Any, seed: int, episodes: int) -> list[float]:
    """One point of the learning curve: [training episodes so far, mean greedy return, greedy goal rate]."""
    repeats = max(1, world.repeats // 5)
    tally = evaluate(player, world, shield, seed, repeats, CHECKPOINT_STEPS)
    n = len(world.starts) * repeats
    return [float(episodes), tally.ret / n, tally.goals / n]


def measure(player: Callable[[], Any], world: World, shield: Any, seed: int) -> dict[str, float]:
    """The trained policy's goal rate under its shield, and its proposals and goals without one."""
    shielded = evaluate(player, world, shield, seed, world.repeats)
    bare = evaluate(player, world, None, seed, world.repeats)
    episodes = len(world.starts) * world.repeats
    return {
        "goal_rate": shielded.goals / episodes,
        "eval_episodes": episodes,
        "eval_accidents": shielded.collisions,
        "unsafe_rate": bare.unsafe / max(bare.steps, 1),
        "unshielded_goal_rate": bare.goals / episodes,
        "unshielded_accidents": bare.collisions,
    }


def episodes_to(curve: list[list[float]], optimum: float, share: float = 0.95) -> float | None:
    """The first checkpoint's episodes whose greedy return is within ``1 - share`` of ``|optimum|`` of it."""
    goal = optimum - (1 - share) * abs(optimum)
    return next((point[0] for point in curve if point[1] >= goal - 1e-9), None)


def shield_factory(kind: str, controller: Any, seed: int) -> Callable[[Any], Any] | None:
    """``learner -> shield`` for the shield ``kind``; None for no shield."""
    from shieldgame.agents import make_shield

    if kind == "none":
        return None
    if kind == "fallback":
        return lambda learner: make_shield("fallback", controller)
    return lambda learner: make_shield("predictive", controller, learner, seed=seed)


def guard(shield: Callable[[Any], Any] | None, learner: Any) -> Any:
    """The shield seat's player for ``learner``: the pass-through one where there is no shield."""
    from shieldgame.agents import PassThroughShield

    return PassThroughShield() if shield is None else shield(learner)
