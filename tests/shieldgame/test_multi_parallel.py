"""The learners' Parallel API view of the k-learner game (shieldgame.multi_parallel_env)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pettingzoo.test import parallel_api_test

import shieldgame
from shieldgame import arenas
from shieldgame.agents.multi_shields import JointFallbackShield, fallback_shields
from shieldgame.arenas import STOP, MultiGridArena
from shieldgame.joint_controller import controller_for
from shieldgame.multi_game import raw_multi_env
from tests.helpers.multi_reference import Reference, brute_force_joint, multi_maps, reference_step

CORRIDOR = "XXXX.XXXX\n1b.....a2\nXXXXXXXXX\n"


def _view(world, **options):
    return shieldgame.multi_parallel_env(world, **options)


@pytest.mark.parametrize(("shared", "mask_in"), [(False, "observation"), (True, "observation"), (True, "info")])
def test_pettingzoos_parallel_api_test_passes(shared, mask_in):
    view = _view(
        arenas.make_multi("multi-crossroads"), structure="factored", shared_observation=shared, mask_in=mask_in
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(view, num_cycles=300)
    # parallel_api_test warns (instead of failing) when a live agent misses an entry or a dead one gets one.
    complaints = [
        str(w.message)
        for w in caught
        if "was not given" in str(w.message)
        or "dead last turn" in str(w.message)
        or "No agents present" in str(w.message)
    ]
    assert complaints == []
    assert view.max_cycles == 300  # parallel_api_test sets it; the view truncates by it


def test_every_learner_acts_at_once_and_the_shields_answer_inside():
    world = MultiGridArena(CORRIDOR)
    view = _view(world, structure="centralized")
    obs, infos = view.reset(options={"start": (12, 13)})
    assert view.agents == ["learner_0", "learner_1"] == view.possible_agents
    assert all(o["action_mask"].any() for o in obs.values())  # every learner is to move
    assert infos["learner_0"] == {"state": 12, "t": 0, "joint": (12, 13)}
    # Both walk into each other: a swap collides, so the shields change at least one of the proposals.
    obs, rewards, terminations, truncations, infos = view.step({"learner_0": arenas.RIGHT, "learner_1": arenas.LEFT})
    record = infos["learner_0"]
    assert record["joint_proposed"] == (arenas.RIGHT, arenas.LEFT)
    assert record["joint_applied"] != (arenas.RIGHT, arenas.LEFT) and record["verified_safe"]
    assert not any(i["collision"] for i in infos.values())
    assert set(rewards) == set(terminations) == set(truncations) == set(obs) == {"learner_0", "learner_1"}
    assert view.game.cycles == 1 and view.game.t == 1
    # The fallback rule: a safe proposal passes, an unsafe one becomes the controller's fallback answer.
    ctrl = view.controller
    expected_0 = (
        arenas.RIGHT if ctrl.answer_mask((12, 13), 0, [])[arenas.RIGHT] else ctrl.fallback_answer((12, 13), 0, [])
    )
    assert record["joint_applied"][0] == expected_0


@settings(max_examples=20)
@given(
    world=multi_maps(min_size=3, max_size=5, min_k=2, max_k=4),
    structure=st.sampled_from(["centralized", "factored"]),
    seed=st.integers(0, 2**16),
)
def test_the_view_plays_the_aec_games_cycle_with_the_fallback_shields(world, structure, seed):
    """Step for step the view equals the AEC game driven through its 2k step() calls by JointFallbackShield players."""
    if structure == "centralized" and world.n_learners > 3:
        structure = "factored"  # centralized tables grow as (S + 1) ** k
    controller = controller_for(world, structure)
    view = _view(world, controller=controller)
    twin = raw_multi_env(MultiGridArena(world.multi_layout.to_text()), controller=controller)
    shields = fallback_shields(controller)
    rng = np.random.default_rng(seed)
    obs, _ = view.reset(seed=seed)
    twin.reset(seed=seed)
    for _ in range(40):
        if not view.agents:
            assert not twin.agents
            break
        for name in view.agents:  # the view's learners see what the twin's see at their own turn (masks aside)
            _assert_same(obs[name], twin._learner_observation(twin._index[name], True))
        actions = {name: int(rng.choice(np.flatnonzero(obs[name]["action_mask"]))) for name in view.agents}
        obs, rewards, terminations, truncations, infos = view.step(actions)
        expected = _twin_cycle(twin, actions, shields)
        assert twin.last_step == view.game.last_step
        assert (rewards, terminations, truncations) == expected[:3]
        for name, info in infos.items():
            assert _record(info) == _record(expected[3][name])


@settings(max_examples=15)
@given(
    world=multi_maps(min_size=3, max_size=4, min_k=1, max_k=3),
    seed=st.integers(0, 2**16),
    encoding=st.sampled_from(["onehot", "rowcol", "index"]),
    mask_in=st.sampled_from(["observation", "info"]),
)
def test_the_views_shared_observation_is_the_games_at_each_learners_turn(world, seed, encoding, mask_in):
    """The view's shared vectors and masks are what the shared AEC game shows each learner at its own turn."""
    controller = controller_for(world, "factored")
    view = _view(world, controller=controller, shared_observation=True, encoding=encoding, mask_in=mask_in)
    twin = raw_multi_env(
        MultiGridArena(world.multi_layout.to_text()),
        controller=controller,
        shared_observation=True,
        encoding=encoding,
        mask_in=mask_in,
    )
    assert all(view.observation_space(name) == twin.observation_space(name) for name in view.possible_agents)
    rng = np.random.default_rng(seed)
    obs, infos = view.reset(seed=seed)
    twin.reset(seed=seed)
    applied = None
    for _ in range(30):
        if not view.agents:
            break
        actions = {}
        cycles = twin.cycles
        while twin.cycles == cycles:  # the twin's cycle: its learners at their turns, the view's answers replayed
            agent = twin.agent_selection
            if twin.terminations[agent] or twin.truncations[agent]:
                twin.step(None)
                continue
            if agent in twin.learners:
                seen = twin.observe(agent)
                _assert_same(obs[agent], seen)
                assert view.observation_space(agent).contains(obs[agent])
                mask = seen["action_mask"] if mask_in == "observation" else twin.infos[agent]["action_mask"]
                if mask_in == "info":
                    assert np.array_equal(infos[agent]["action_mask"], mask)
                actions[agent] = int(rng.choice(np.flatnonzero(mask)))
                twin.step(actions[agent])
                continue
            if applied is None:
                obs, _, _, _, infos = view.step(actions)
                applied = next(iter(infos.values()))["joint_applied"]
            twin.step(applied[twin._index[agent]])
        applied = None
        assert twin.last_step == view.game.last_step


def _twin_cycle(twin, actions, shields):
    """One cycle of the AEC twin through step(): (rewards, terminations, truncations, infos) of the acting learners."""
    cycles = twin.cycles
    while twin.cycles == cycles:
        agent = twin.agent_selection
        twin.step(actions[agent] if agent in actions else shields[agent].act(twin.observe(agent)))
    out = tuple(
        {name: source[name] for name in actions}
        for source in (twin.rewards, twin.terminations, twin.truncations, twin.infos)
    )
    while twin.agents and (twin.terminations[twin.agent_selection] or twin.truncations[twin.agent_selection]):
        twin.step(None)
    return out


def _record(info):
    return {k: v for k, v in info.items() if k not in ("action_mask", "safe_mask")}


def _assert_same(a, b):
    if isinstance(a, dict):
        assert set(a) == set(b)
        for key in a:
            assert np.array_equal(a[key], b[key]), key
    else:
        assert np.array_equal(a, b)


def _hostile_actions(ref: Reference, joint: tuple, t: int, n_actions: int) -> list[list[int]]:
    """Per learner, the actions that collide by the rules read literally (the others standing still)."""
    out = []
    for i, cell in enumerate(joint):
        if cell < 0:
            out.append([])
            continue
        bad = []
        for a in range(n_actions):
            actions = tuple(a if j == i else STOP for j in range(len(joint)))
            _, collided = reference_step(ref, joint, actions, t)
            if any(collided):
                bad.append(a)
        out.append(bad)
    return out


def test_hostile_learners_never_get_an_unsafe_joint_action_executed():
    """Learners that propose a colliding move whenever one exists: every executed joint action is in the brute-force
    safe set (the maximal one, from the rules in plain Python) and collides with nothing by the rules."""
    changed: list[int] = []

    @settings(max_examples=25)
    @given(
        world=multi_maps(min_size=2, max_size=4, min_k=2, max_k=2),
        structure=st.sampled_from(["centralized", "factored"]),
        seed=st.integers(0, 2**16),
    )
    def run(world, structure, seed):
        changed.append(_hostile_run(world, structure, seed))

    run()
    assert sum(changed) > 0, "the hostile proposals were never unsafe: the test checked nothing"


def _hostile_run(world, structure: str, seed: int) -> int:
    """Three episodes of hostile proposals; the number of proposals the shields changed."""
    ref = Reference(world.multi_layout.to_text())
    domains, allowed = brute_force_joint(ref)
    view = _view(world, structure=structure)
    rng = np.random.default_rng(seed)
    changed = 0
    for episode in range(3):
        view.reset(seed=seed + episode)
        for _ in range(25):
            if not view.agents:
                break
            game = view.game
            joint, t = game.joint, game.t
            bad = _hostile_actions(ref, joint, t, game.n_actions)
            actions = {}
            for name in view.agents:
                i = game._index[name]
                actions[name] = int(rng.choice(bad[i])) if bad[i] and rng.random() < 0.8 else int(rng.integers(5))
            _, _, _, _, infos = view.step(actions)
            applied = next(iter(infos.values()))["joint_applied"]
            layer = min(t, ref.horizon)
            assert joint in domains[layer]
            assert tuple(applied) in allowed[layer][joint], (joint, t, applied)
            _, collided = reference_step(ref, joint, tuple(applied), t)
            assert not any(collided)
            changed += sum(info["intervened"] for info in infos.values())
    return changed


class _UnsafeShield:
    """A shield player that answers the proposal whatever its mask says."""

    def reset(self, *, seed=None):
        pass

    def observe(self, outcome):
        pass

    def act(self, observation):
        return int(observation["observation"][1])


def test_an_unsafe_answer_is_refused_and_nothing_of_the_cycle_is_executed():
    world = MultiGridArena(CORRIDOR)
    controller = controller_for(world, "centralized")
    shields = {"shield_0": JointFallbackShield(controller, 0), "shield_1": _UnsafeShield()}
    view = _view(world, controller=controller, shields=shields)
    view.reset(options={"start": (12, 13)})
    before = (world.state, world.t, view.game.cycles)
    with pytest.raises(ValueError, match="illegal move by shield_1"):
        view.step({"learner_0": STOP, "learner_1": arenas.LEFT})  # learner 1 walks into learner 0
    assert (world.state, world.t, view.game.cycles) == before
    assert view.game.proposals == [-1, -1] and view.game.agent_selection == "learner_0"
    # The view is still playable: a safe proposal passes through the same shields.
    _, _, _, _, infos = view.step({"learner_0": STOP, "learner_1": arenas.RIGHT})
    assert infos["learner_1"]["applied"] == arenas.RIGHT and infos["learner_1"]["verified_safe"]


def test_bad_actions_are_refused_before_anything_is_played():
    world = MultiGridArena(CORRIDOR)
    view = _view(world, structure="factored")
    view.reset()
    before = (world.state, world.t)
    for actions, message in [
        ({"learner_0": STOP}, "no action for \\['learner_1'\\]"),
        ({"learner_0": STOP, "learner_1": STOP, "learner_9": STOP}, "learner_9"),
        ({"learner_0": 7, "learner_1": STOP}, "outside 0..4"),
        ({"learner_0": "up", "learner_1": STOP}, "must be an integer"),
    ]:
        with pytest.raises(ValueError, match=message):
            view.step(actions)
        assert (world.state, world.t) == before
    with pytest.raises(TypeError, match="dict of learner"):
        view.step([STOP, STOP])
    with pytest.raises(ValueError, match="every shield seat"):
        _view(MultiGridArena(CORRIDOR), structure="factored", shields={"shield_0": _UnsafeShield()})
    with pytest.raises(ValueError, match="before reset"):
        _view(MultiGridArena(CORRIDOR), structure="factored").step({})


def test_learners_leave_and_the_episode_ends():
    world = MultiGridArena("1..a\n2..b\n", max_steps=50)
    view = _view(world, structure="factored", max_cycles=40)
    view.reset()
    ended = set()
    for _ in range(40):
        if not view.agents:
            break
        _, _, terminations, truncations, infos = view.step({name: arenas.RIGHT for name in view.agents})
        ended |= {name for name in terminations if terminations[name] or truncations[name]}
        assert all(name not in ended for name in view.agents)
    assert view.agents == [] and ended == {"learner_0", "learner_1"}
    assert all(info["goal"] for info in infos.values())
    with pytest.raises(ValueError, match="episode ended"):
        view.step({})


def test_max_cycles_truncates_and_the_view_renders():
    view = _view(MultiGridArena(CORRIDOR), structure="factored", render_mode="ansi")
    view.max_cycles = 2
    view.reset()
    view.step({"learner_0": STOP, "learner_1": STOP})
    _, _, _, truncations, _ = view.step({"learner_0": STOP, "learner_1": STOP})
    assert all(truncations.values()) and view.agents == []
    frame = view.render()
    assert "t=2" in frame and "applied" in frame
    with pytest.raises(ValueError, match="max_cycles"):
        view.max_cycles = 0


def test_shield_players_are_reset_seeded_and_told_every_outcome():
    world = MultiGridArena(CORRIDOR)
    controller = controller_for(world, "factored")

    class Recording(JointFallbackShield):
        def __init__(self, *args):
            super().__init__(*args)
            self.seeds, self.outcomes = [], []

        def reset(self, *, seed=None):
            self.seeds.append(seed)

        def observe(self, outcome):
            self.outcomes.append(outcome)

    shields = {f"shield_{i}": Recording(controller, i) for i in range(2)}
    view = _view(world, controller=controller, shields=shields)
    view.reset(seed=5)
    view.step({"learner_0": STOP, "learner_1": STOP})
    view.reset(seed=5)
    assert shields["shield_0"].seeds[0] == shields["shield_0"].seeds[1] is not None
    assert shields["shield_0"].seeds[0] != shields["shield_1"].seeds[0]
    assert [o.applied for o in shields["shield_1"].outcomes] == [STOP]


def test_a_closure_that_builds_the_view_survives_cloudpickle_as_ray_and_supersuit_pickle_it():
    import pickle

    import cloudpickle

    def make():
        return shieldgame.multi_parallel_env(MultiGridArena(CORRIDOR), structure="factored")

    rebuilt = cloudpickle.loads(cloudpickle.dumps(make))
    view = rebuilt()
    obs, _ = view.reset()
    assert set(obs) == {"learner_0", "learner_1"}
    assert pickle.loads(pickle.dumps(shieldgame)) is shieldgame  # the package pickles by name
