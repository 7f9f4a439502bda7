"""The k-learner game's optional intervention reward: paid only when a shield replaced the proposal, told apart
from the world's reward, which stays what it was; no unsafe joint action is executed under it."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import shieldgame
from shieldgame.arenas import STOP, MultiGridArena
from shieldgame.multi_game import raw_multi_env
from tests.helpers.multi_reference import Reference, brute_force_joint, multi_maps, reference_step

TERM = -1.5
BAY = "XX.XX\n1b.a2\nXXXXX\n"


def _hostile(ref: Reference, joint: tuple, t: int, i: int, n_actions: int) -> list[int]:
    """Learner i's moves that collide by the rules read literally (the others standing still)."""
    bad = []
    for a in range(n_actions):
        _, collided = reference_step(ref, joint, tuple(a if j == i else STOP for j in range(len(joint))), t)
        if any(collided):
            bad.append(a)
    return bad


def _play_twins(world, structure: str, seed: int) -> tuple[int, int]:
    """The same hostile moves in the shared-observation game with and without the term; (steps, interventions)."""
    ref = Reference(world.multi_layout.to_text())
    domains, allowed = brute_force_joint(ref)
    games = [  # a game holds its world: the twin plays a copy of it
        raw_multi_env(w, structure=structure, shared_observation=True, intervention_reward=term)
        for w, term in ((world, TERM), (copy.deepcopy(world), 0.0))
    ]
    rng = np.random.default_rng(seed)
    steps = interventions = 0
    for episode in range(3):
        for game in games:
            game.reset(seed=seed + episode)
        proposals: dict[int, int] = {}
        with_term, plain = games
        for agent in with_term.agent_iter(max_iter=200):
            assert plain.agent_selection == agent
            if with_term.terminations[agent] or with_term.truncations[agent]:
                for game in games:
                    game.step(None)
                continue
            i = with_term._index[agent]
            joint, t = with_term.joint, with_term.t
            mask = with_term.legal_mask(agent)
            if agent in with_term.learners:
                bad = _hostile(ref, joint, t, i, with_term.n_actions)
                enabled = np.flatnonzero(mask)
                action = int(rng.choice(bad)) if bad and rng.random() < 0.8 else int(rng.choice(enabled))
                proposals[i] = action
            else:  # the fallback rule: the proposal when safe, else stop or the first safe answer
                action = proposals[i] if mask[proposals[i]] else (STOP if mask[STOP] else int(np.argmax(mask)))
            cycles = with_term.cycles
            for game in games:
                game.step(action)
            if with_term.cycles == cycles:
                continue
            steps += 1
            layer = min(t, ref.horizon)
            applied = with_term.last_step["joint_applied"]
            assert tuple(applied) in allowed[layer][joint] and joint in domains[layer]
            assert not any(reference_step(ref, joint, tuple(applied), t)[1])
            interventions += _check_rewards(games, proposals, applied)
    return steps, interventions


def _check_rewards(games, proposals: dict[int, int], applied) -> int:
    """Each learner's reward is the world's plus TERM where its proposal was replaced; the plain game's is the world's."""
    with_term, plain = games
    count = 0
    for i, (outcome, twin) in enumerate(zip(with_term.last_outcomes, plain.last_outcomes)):
        if outcome is None:
            continue
        name = with_term.learners[i]
        replaced = applied[i] != proposals[i]  # the test's own moves, not the game's record
        count += replaced
        assert outcome.reward == twin.reward  # the world's reward is unchanged by the option
        assert plain.rewards[name] == twin.reward and "intervention_reward" not in plain.infos[name]
        info = with_term.infos[name]
        assert info["intervention_reward"] == (TERM if replaced else 0.0)
        assert info["world_reward"] == outcome.reward
        assert with_term.rewards[name] == outcome.reward + (TERM if replaced else 0.0)
    return count


def test_hostile_learners_get_the_term_exactly_when_replaced_and_never_an_unsafe_joint_action():
    totals = []

    @settings(max_examples=8)
    @given(
        world=multi_maps(min_size=2, max_size=4, min_k=2, max_k=2),
        structure=st.sampled_from(["centralized", "factored"]),
        seed=st.integers(0, 2**16),
    )
    def run(world, structure, seed):
        totals.append(_play_twins(world, structure, seed))

    run()
    assert sum(n for _, n in totals) > 0, "no proposal was ever replaced: the test checked nothing"


def test_the_parallel_view_reports_the_term_beside_the_worlds_reward():
    view = shieldgame.multi_parallel_env(MultiGridArena(BAY, max_steps=20), intervention_reward=TERM)
    plain = shieldgame.multi_parallel_env(MultiGridArena(BAY, max_steps=20))
    seen = 0
    for v in (view, plain):
        v.reset(seed=0)
    while view.agents:
        # both learners head for the one corridor cell at once: the shields must replace a proposal
        actions = {name: 0 for name in view.agents}  # up
        _, rewards, _, _, infos = view.step(actions)
        _, plain_rewards, _, _, plain_infos = plain.step(actions)
        for name in rewards:
            replaced = infos[name]["applied"] != infos[name]["proposed"]
            seen += replaced
            assert infos[name]["world_reward"] == plain_rewards[name]
            assert rewards[name] == plain_rewards[name] + (TERM if replaced else 0.0)
            assert infos[name]["intervention_reward"] == (TERM if replaced else 0.0)
            assert "intervention_reward" not in plain_infos[name]
    assert seen > 0


def test_play_multi_learners_learn_the_same_with_and_without_the_term():
    """The term is for learners that read the game's rewards; the library's learners learn from the world's reward
    by their credit rule (``play_multi(credit=...)`` as ``play``), so their tables do not change with it."""
    from shieldgame.agents.dyna_q import DynaQConfig, QLearning
    from shieldgame.agents.multi_shields import fallback_shields

    tables = []
    for term in (0.0, TERM):
        game = shieldgame.multi_env(MultiGridArena(BAY, max_steps=30), intervention_reward=term)
        raw = game.unwrapped
        learners = [
            QLearning(raw.n_cells, raw.n_actions, DynaQConfig(planning_steps=0, epsilon=0.9), seed=i)
            for i in range(raw.n_learners)
        ]
        players = dict(zip(raw.learners, learners)) | fallback_shields(raw.controller)
        trace = shieldgame.play_multi(game, players, episodes=4, seed=0, credit="both", proposal_penalty=0.5)
        assert any(any(r.intervened) for r in trace)
        tables.append([learner.q.copy() for learner in learners])
    for a, b in zip(*tables):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), "x"])
def test_a_bad_intervention_reward_is_refused(bad):
    with pytest.raises((ValueError, TypeError), match="intervention_reward"):
        raw_multi_env(MultiGridArena(BAY, max_steps=20), intervention_reward=bad)
