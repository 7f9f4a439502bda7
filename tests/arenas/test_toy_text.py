"""The toy_text adapter: F and the hazards agree with gymnasium's own step function."""

from __future__ import annotations

import numpy as np
import pytest

from shieldgame import PreconditionError, SafetyController
from shieldgame.arenas.toy_text import CLIFF_REWARD, ToyTextArena

# (id, make kwargs): deterministic and slippery, state hazards and transition hazards.
WORLDS = [
    ("CliffWalking-v1", {}),
    ("CliffWalking-v1", {"is_slippery": True}),
    ("FrozenLake-v1", {"is_slippery": False}),
    ("FrozenLake-v1", {"is_slippery": True}),
    ("FrozenLake-v1", {"map_name": "8x8", "is_slippery": False}),
    ("FrozenLake-v1", {"map_name": "8x8", "is_slippery": True}),
]
IDS = [f"{w}{'-' + '-'.join(f'{k}={v}' for k, v in kw.items()) if kw else ''}" for w, kw in WORLDS]

# Enough samples that every outcome of probability 1/3 shows up (seeded, so not flaky).
SAMPLES = 40


def _controller(arena: ToyTextArena) -> SafetyController:
    return SafetyController.for_arena(arena, fallback=arena.fallback_action)


@pytest.mark.parametrize(("world", "kwargs"), WORLDS, ids=IDS)
def test_F_is_the_support_of_the_real_step(world: str, kwargs: dict) -> None:
    """Put the real env in every state, apply every action: what happens is in F, and all of F happens."""
    arena = ToyTextArena(world, **kwargs)
    succ = arena.successors()
    bad = arena.hazard_transitions()
    deterministic = succ.shape[2] == 1
    samples = 1 if deterministic else SAMPLES
    seed = 0
    for s in range(arena.n_states):
        for a in range(arena.n_actions):
            F = set(succ[s, a][succ[s, a] >= 0].tolist())
            seen: set[int] = set()
            for _ in range(samples):
                arena.reset(seed=seed, options={"start": s})
                seed += 1
                nxt, reward, _, _, info = arena.step(a)
                assert nxt in F, f"{world}: P says F({s},{a})={sorted(F)}, the env went to {nxt}"
                seen.add(nxt)
                # The hazard report of a real step agrees with the model the shield sees.
                fell = reward == CLIFF_REWARD
                assert info["collision"] == (fell or bool(arena.hazards(1)[nxt]))
                if fell:
                    assert bad is not None and bad[s, a]
            assert seen == F, f"{world}: F({s},{a})={sorted(F)} but the env only reached {sorted(seen)}"


def test_hazard_kinds() -> None:
    """FrozenLake's holes are states; CliffWalking's fall is a transition (it lands on the safe start)."""
    lake = ToyTextArena("FrozenLake-v1", is_slippery=False)
    assert lake.hazard_transitions() is None
    assert np.flatnonzero(lake.hazards(0)).tolist() == [5, 7, 11, 12]
    cliff = ToyTextArena("CliffWalking-v1")
    assert not cliff.hazards(0).any()
    bad = cliff.hazard_transitions()
    # from the start (36) moving right (1) falls; from (2, c) moving down (2) falls for c = 1..10
    assert bad[36, 1] and not bad[36, 0]
    assert all(bad[24 + c, 2] for c in range(1, 11)) and not bad[24, 2] and not bad[35, 2]
    assert cliff.successors()[36, 1, 0] == 36  # the fall resets to the start
    assert cliff.goal_mask.nonzero()[0].tolist() == [47]
    slippery = ToyTextArena("CliffWalking-v1", is_slippery=True)
    assert slippery.successors().shape[2] == 3  # set-valued F


@pytest.mark.parametrize(("world", "kwargs"), WORLDS, ids=IDS)
def test_shielded_random_agent_never_has_an_accident(world: str, kwargs: dict) -> None:
    arena = ToyTextArena(world, max_steps=200, **kwargs)
    controller = _controller(arena)
    rng = np.random.default_rng(7)
    accidents = 0
    for episode in range(30):
        s, info = arena.reset(seed=episode)
        controller.check_start(s, info["t"])
        done = False
        while not done:
            proposed = int(rng.integers(arena.n_actions))
            applied = controller.a_safe(s, proposed, info["t"])
            s, _, terminated, truncated, info = arena.step(applied)
            accidents += info["collision"]
            done = terminated or truncated
    assert accidents == 0


def test_unshielded_random_agent_does_fall() -> None:
    """The same random walk without the shield falls: the zero above is not for want of trying."""
    arena = ToyTextArena("CliffWalking-v1", max_steps=200)
    rng = np.random.default_rng(7)
    falls = 0
    for episode in range(10):
        arena.reset(seed=episode)
        done = False
        while not done:
            _, _, terminated, truncated, info = arena.step(int(rng.integers(4)))
            falls += info["collision"]
            done = terminated or truncated
    assert falls > 0


def test_no_safe_strategy_refuses_with_the_precondition() -> None:
    """Slippery ice with a hole beside the start on every side: no action is safe, the shield refuses.

    (The stock slippery FrozenLake maps do keep a safe strategy, hugging the
    wall, so the guarantee's precondition holds there; see the test above.)
    """
    arena = ToyTextArena("FrozenLake-v1", desc=["HHH", "HSH", "HGH"], is_slippery=True)
    controller = _controller(arena)
    s, _ = arena.reset(seed=0)
    assert s == 4
    assert not controller.allowed(s, 0).any()
    with pytest.raises(PreconditionError, match="dom"):
        controller.check_start(s, 0)
    with pytest.raises(PreconditionError):
        controller.a_safe(s, 1, 0)
    # Without slipping the same map is fine: down reaches the goal.
    safe = _controller(ToyTextArena("FrozenLake-v1", desc=["HHH", "HSH", "HGH"], is_slippery=False))
    safe.check_start(4, 0)
    assert np.flatnonzero(safe.allowed(4, 0)).tolist() == [1]


def test_actions_keep_the_env_indices_and_there_is_no_stop() -> None:
    arena = ToyTextArena("CliffWalking-v1")
    assert arena.n_actions == 4 and arena.fallback_action == 0
    # the paper's stop (4) does not exist here: the default fallback is the first action
    assert SafetyController.for_arena(arena).fallback == 0


def test_bad_input() -> None:
    import gymnasium

    with pytest.raises(ValueError, match="transition table"):
        ToyTextArena("CartPole-v1")
    with pytest.raises(ValueError, match="only apply"):
        ToyTextArena(gymnasium.make("FrozenLake-v1"), is_slippery=False)
    arena = ToyTextArena("FrozenLake-v1")
    with pytest.raises(RuntimeError, match="before reset"):
        arena.step(0)
    arena.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        arena.step(4)
    with pytest.raises(ValueError, match="start state"):
        arena.reset(options={"start": 99})
    with pytest.raises(ValueError, match="options"):
        arena.reset(options={"begin": 0})
    with pytest.raises(ValueError, match="hazard_states"):
        ToyTextArena("FrozenLake-v1", hazard_states=np.zeros(3, dtype=bool))


def test_custom_hazard_rule() -> None:
    """Other worlds say which outcomes are accidents: here, reaching FrozenLake's goal is one."""
    arena = ToyTextArena("FrozenLake-v1", is_slippery=False, hazard_outcome=lambda s, a, p, n, r, t: n == 15)
    bad = arena.hazard_transitions()
    assert bad[14, 2] and bad.sum() == 1 + 4  # into 15 from 14 (11 is a hole, a self-loop), plus 15's own self-loops


def test_in_the_shield_game_every_fall_is_prevented_and_the_baseline_records_them() -> None:
    """The adapter plays in the game unchanged: FallbackShield never falls, pass-through does (recorded)."""
    from shieldgame.agents import FallbackShield, PassThroughShield
    from shieldgame.game import LEARNER, SHIELD, raw_env

    counts = {}
    for name, enforce in (("fallback", True), ("none", False)):
        arena = ToyTextArena("CliffWalking-v1", is_slippery=True, max_steps=100)
        controller = _controller(arena)
        shield = FallbackShield(controller) if enforce else PassThroughShield()
        game = raw_env(arena, controller=controller, enforce_safety=enforce)
        rng = np.random.default_rng(0)
        falls = 0
        for episode in range(10):
            game.reset(seed=episode)
            while not (game.terminations[LEARNER] or game.truncations[LEARNER]):
                mask = game.observe(LEARNER)["action_mask"]
                game.step(int(rng.choice(np.flatnonzero(mask))))
                game.step(shield.act(game.observe(SHIELD)))
                falls += game.last_step["collision"]
        counts[name] = falls
    assert counts["fallback"] == 0 and counts["none"] > 0
