"""Learners: Dyna-Q / Q-learning (compiled and protocol paths), the simple players, the Q-network."""

from __future__ import annotations

import io
import subprocess
import sys

import numpy as np
import pytest

from shieldgame import Outcome, arenas
from shieldgame.agents._dyna_q_kernels import _rand_below
from shieldgame.agents.dyna_q import DynaQ, DynaQConfig, QLearning
from shieldgame.agents.registry import learner_names, make_learner
from shieldgame.agents.simple import AdversarialAgent, KeyboardAgent, RandomAgent
from shieldgame.arenas.dynamics import greedy_rollout
from shieldgame.arenas.paths import optimal_steps
from shieldgame.protocol import ValueLearner

PAPER_ARENAS = ("paper-obstacle", "paper-gate")


def start_cells(arena) -> list[int]:
    return [int(s) for s in arena.tabular_dynamics().start_cells]


# -- hyperparameters -----------------------------------------------------------
def test_config_defaults_are_table_one() -> None:
    c = DynaQConfig()
    assert (c.alpha, c.gamma, c.epsilon, c.planning_steps, c.episodes, c.max_steps) == (0.1, 0.99, 0.5, 10, 2000, 1000)


@pytest.mark.parametrize(
    ("field", "value", "words"),
    [
        ("alpha", 0.0, "alpha"),
        ("alpha", 1.5, "alpha"),
        ("alpha", float("nan"), "alpha"),
        ("gamma", 1.0, "gamma"),
        ("gamma", -0.1, "gamma"),
        ("epsilon", 1.01, "epsilon"),
        ("epsilon", -0.5, "epsilon"),
        ("planning_steps", -1, "planning_steps"),
        ("episodes", -3, "episodes"),
        ("max_steps", 0, "max_steps"),
    ],
)
def test_bad_hyperparameters_raise_naming_the_value(field: str, value: float, words: str) -> None:
    with pytest.raises(ValueError, match=words) as err:
        DynaQConfig(**{field: value})
    assert str(value)[:3] in str(err.value)


def test_non_integer_counts_are_type_errors() -> None:
    with pytest.raises(TypeError, match="planning_steps"):
        DynaQConfig(planning_steps=2.5)
    with pytest.raises(TypeError, match="episodes"):
        DynaQConfig(episodes=True)


def test_q_learning_is_dyna_q_without_planning() -> None:
    assert QLearning(10).config.planning_steps == 0
    with pytest.raises(ValueError, match="planning_steps must be 0"):
        QLearning(10, config=DynaQConfig(planning_steps=5))


# -- the must-shows ------------------------------------------------------------
@pytest.mark.parametrize("name", PAPER_ARENAS)
def test_dyna_q_paper_defaults_find_optimal_paths_from_every_start(name: str) -> None:
    arena = arenas.make(name, phase="train")
    learner = DynaQ.for_arena(arena, seed=0)
    result = learner.train(arena)
    assert result.episodes == 2000 and result.updates == 11 * result.env_steps
    policy = learner.greedy_policy()
    for start in start_cells(arena):
        steps, reached, collided = greedy_rollout(policy, arena, start)
        assert reached and not collided
        assert steps == optimal_steps(arena, start), f"start {start}"


def test_same_seed_same_q_table_bit_for_bit_and_other_seeds_differ() -> None:
    arena = arenas.make("paper-obstacle", phase="train")
    tables = []
    for seed in (7, 7, 8):
        learner = DynaQ.for_arena(arena)
        learner.train(arena, seed=seed, episodes=300)
        tables.append(learner.q.copy())
    assert tables[0].tobytes() == tables[1].tobytes()
    assert not np.array_equal(tables[0], tables[2])


def test_training_handles_time_varying_hazards() -> None:
    """Retrained Dyna-Q in the gate test arena: the closed gate is a collision early on."""
    arena = arenas.make("paper-gate", phase="test")
    learner = DynaQ.for_arena(arena, seed=1)
    learner.train(arena)
    policy = learner.greedy_policy()
    for start in start_cells(arena):
        steps, reached, collided = greedy_rollout(policy, arena, start)
        assert reached and not collided
        assert steps >= optimal_steps(arena, start)


# -- one algorithm, two paths ----------------------------------------------------
def play_protocol_episodes(learner: DynaQ, arena, episodes: int) -> None:
    """Drive ``learner`` through the gym env with act/observe, starts drawn like the compiled loop."""
    starts = arena.tabular_dynamics().start_cells
    mask = np.ones(5, dtype=bool)
    for _ in range(episodes):
        state, _ = arena.reset(options={"start": int(starts[_rand_below(learner._rng, len(starts))])})
        while True:
            action = learner.act({"observation": state, "action_mask": mask})
            nxt, reward, terminated, truncated, info = arena.step(action)
            learner.observe(Outcome(state, action, action, reward, nxt, terminated, truncated, info["t"], info))
            state = nxt
            if terminated or truncated:
                break


@pytest.mark.parametrize(
    ("name", "phase", "cls"), [("paper-gate", "test", DynaQ), ("paper-obstacle", "train", QLearning)]
)
def test_compiled_and_protocol_paths_agree_bit_for_bit(name: str, phase: str, cls: type) -> None:
    arena = arenas.make(name, phase=phase)
    compiled = cls.for_arena(arena, seed=3)
    result = compiled.train(arena, episodes=60)
    protocol = cls.for_arena(arena, seed=3)
    play_protocol_episodes(protocol, arena, 60)
    assert compiled.q.tobytes() == protocol.q.tobytes()
    assert compiled.model.next_state.tobytes() == protocol.model.next_state.tobytes()
    assert protocol.env_steps == result.env_steps and protocol.updates == result.updates


def test_scripted_transitions_update_q_by_the_rule() -> None:
    learner = QLearning(3, 2, DynaQConfig(alpha=0.5, gamma=0.9, planning_steps=0))
    learner.q[1] = [2.0, 4.0]
    learner.observe(Outcome(0, 1, 1, -1.0, 1, False, False, 0))
    assert learner.q[0, 1] == 0.5 * (-1.0 + 0.9 * 4.0)
    learner.observe(Outcome(1, 0, 0, 49.0, 2, True, False, 1))  # terminal: no bootstrap
    assert learner.q[1, 0] == 2.0 + 0.5 * (49.0 - 2.0)
    assert learner.model(0, 1) == (-1.0, 1) and learner.model(2, 0) is None


def test_deployment_keeps_q_fixed_but_the_model_learns() -> None:
    learner = DynaQ(4, 5, seed=0)
    learner.training = False
    learner.observe(Outcome(0, 3, 3, -1.0, 1, False, False, 0))
    assert not learner.q.any()
    assert learner.model(0, 3) == (-1.0, 1)


def test_act_honours_the_mask_and_is_greedy_when_not_training() -> None:
    learner = DynaQ(2, 5, DynaQConfig(epsilon=1.0), seed=0)
    mask = np.array([False, False, True, False, True])
    assert {learner.act({"observation": 0, "action_mask": mask}) for _ in range(50)} == {2, 4}
    learner.training = False
    learner.q[0] = [5, 5, 1, 1, 1]
    assert learner.act({"observation": 0, "action_mask": np.ones(5, bool)}) == 0  # tie: up before down
    assert learner.act({"observation": 0, "action_mask": mask}) == 2


def test_planning_sees_pairs_added_to_the_model_from_outside() -> None:
    learner = DynaQ(3, 1, DynaQConfig(planning_steps=20), seed=0)
    learner.model.update(2, 0, 10.0, 2, True)  # as a shield might do
    learner.observe(Outcome(0, 0, 0, 0.0, 1, False, False, 0))
    assert learner.q[2, 0] > 0


def test_q_values_and_protocol_conformance() -> None:
    learner = DynaQ(6, 5, seed=0)
    learner.q[:] = np.arange(30).reshape(6, 5)
    assert isinstance(learner, ValueLearner)
    assert learner.q_values(2).shape == (5,)
    assert learner.q_values(np.array([0, 5])).shape == (2, 5)
    assert learner.greedy_policy().tolist() == [4] * 6
    with pytest.raises(ValueError, match="outside"):
        learner.q_values(6)


def test_train_rejects_an_arena_of_another_size() -> None:
    with pytest.raises(ValueError, match="states, actions"):
        DynaQ(10).train(arenas.make("paper-gate"), episodes=1)


def test_progress_and_callback_do_not_change_the_result() -> None:
    arena = arenas.make("paper-gate")
    plain, chunked = DynaQ.for_arena(arena), DynaQ.for_arena(arena)
    plain.train(arena, seed=5, episodes=200)
    seen = []
    chunked.train(arena, seed=5, episodes=200, callback=lambda n, r, s: seen.append(n))
    assert plain.q.tobytes() == chunked.q.tobytes()
    assert seen[-1] == 200 and len(seen) > 1


# -- registry and simple players ---------------------------------------------------
def test_registry_builds_learners_and_lists_names_on_error() -> None:
    arena = arenas.make("paper-gate")
    learner = make_learner("dyna-q", arena, seed=0, planning_steps=3)
    assert isinstance(learner, DynaQ) and learner.config.planning_steps == 3
    assert make_learner("q-learning", arena).config.planning_steps == 0
    assert {"dyna-q", "q-learning", "qnetwork", "random"} <= set(learner_names())
    with pytest.raises(ValueError, match="dyna-q"):
        make_learner("sarsa", arena)


def test_import_agents_does_not_import_torch(tmp_path) -> None:
    # run outside the clone, so that only the installed package can be imported (not the source folder agents/)
    code = "import sys; from shieldgame import agents; agents.DynaQ; agents.make_learner; assert 'torch' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=tmp_path)


def test_random_agent_is_seeded_and_masked() -> None:
    mask = np.array([True, False, True, False, False])
    a, b = RandomAgent(seed=1), RandomAgent(seed=1)
    picks = [a.act({"observation": 0, "action_mask": mask}) for _ in range(30)]
    assert picks == [b.act({"observation": 0, "action_mask": mask}) for _ in range(30)]
    assert set(picks) == {0, 2}


def test_adversary_walks_into_the_obstacle_and_waits_for_the_gate() -> None:
    arena = arenas.make("paper-obstacle", phase="test")
    adversary = AdversarialAgent.from_arena(arena)
    state, _ = arena.reset(options={"start": 8})
    adversary.reset()
    for _ in range(5):
        action = adversary.act({"observation": state})
        state, _, terminated, _, info = arena.step(action)
        adversary.observe(None)
        if terminated:
            break
    assert info["collision"]
    # a masked-out dangerous move is not proposed
    mask = np.ones(5, dtype=bool)
    first = adversary.act({"observation": 15, "action_mask": mask})
    mask[first] = False
    assert adversary.act({"observation": 15, "action_mask": mask}) != first
    # the closed gate counts as a hazard at the time of arrival
    gate = arenas.make("paper-gate", phase="test")
    adv = AdversarialAgent.from_arena(gate)
    assert adv.danger(9, t=0)[1] == 0 and adv.danger(9, t=5)[1] > 0


def test_keyboard_agent_reads_wasd_and_space() -> None:
    out = io.StringIO()
    agent = KeyboardAgent(io.StringIO("w\nxa sd\n"), prompt_stream=out)
    assert [agent.act({"observation": 0}) for _ in range(5)] == [0, 2, 4, 1, 3]
    assert "state=0" in out.getvalue()
    masked = KeyboardAgent(io.StringIO("wd"), prompt_stream=io.StringIO())
    assert masked.act({"observation": 0, "action_mask": np.array([False, True, True, True, True])}) == 3
    with pytest.raises(EOFError):
        agent.act({"observation": 0})
    with pytest.raises(KeyboardInterrupt):
        KeyboardAgent(io.StringIO("q")).act(0)


# -- the Q-network (torch) ------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("name", PAPER_ARENAS)
def test_qnetwork_reaches_the_goal_from_every_start(name: str, tmp_path) -> None:
    pytest.importorskip("torch")
    from shieldgame.agents.qnetwork import QNetwork

    arena = arenas.make(name, phase="train")
    learner = QNetwork.for_arena(arena, seed=0)
    assert isinstance(learner, ValueLearner)
    result = learner.train(arena)
    assert len(learner.model) > 0 and result.env_steps > 0
    policy = learner.greedy_policy()
    for start in start_cells(arena):
        _, reached, collided = greedy_rollout(policy, arena, start)
        assert reached and not collided, f"start {start}"
    assert learner.q_values(np.array(start_cells(arena))).shape == (6, 5)
    path = tmp_path / "qnet.pt"
    learner.save(path)
    loaded = QNetwork.load(path, arena=arenas.make(name, phase="test"))
    assert np.array_equal(loaded.q_values(np.arange(learner.n_states)), learner.q_values(np.arange(learner.n_states)))
    assert np.array_equal(loaded.model.next_state, learner.model.next_state)


def test_qnetwork_is_seeded_and_validates_its_config() -> None:
    pytest.importorskip("torch")
    from shieldgame.agents.qnetwork import QNetwork, QNetworkConfig

    arena = arenas.make("paper-gate")
    a = QNetwork.for_arena(arena, seed=4, episodes=5, learning_starts=16)
    b = QNetwork.for_arena(arena, seed=4, episodes=5, learning_starts=16)
    a.train(arena), b.train(arena)
    assert np.array_equal(a.q_values(np.arange(36)), b.q_values(np.arange(36)))
    rowcol = QNetwork.for_arena(arena, encoding="rowcol", seed=0)
    assert rowcol.config.shape == (6, 6) and rowcol.q_values(3).shape == (5,)
    with pytest.raises(ValueError, match="shape"):
        QNetworkConfig(encoding="rowcol")
    with pytest.raises(ValueError, match="encoding"):
        QNetworkConfig(encoding="pixels")
    with pytest.raises(ValueError, match="gamma"):
        QNetworkConfig(gamma=1.0)


# -- scripts ----------------------------------------------------------------------------
def test_train_script_writes_a_checkpoint_and_a_curve(tmp_path) -> None:
    from shieldgame.scripts.train import main

    assert (
        main(
            [
                "--learner",
                "q-learning",
                "--arena",
                "paper-gate",
                "--episodes",
                "50",
                "--seed",
                "2",
                "--out",
                str(tmp_path),
                "--no-progress",
            ]
        )
        == 0
    )
    checkpoint = tmp_path / "q-learning-paper-gate-train-seed2.npz"
    assert checkpoint.is_file() and (tmp_path / "q-learning-paper-gate-train-seed2-curve.png").is_file()
    assert QLearning.load(checkpoint, arena=arenas.make("paper-gate", phase="test")).env_steps > 0
    with pytest.raises(SystemExit):
        main(["--arena", "nowhere", "--out", str(tmp_path)])


def test_bench_sections_merge_into_the_results_file(tmp_path, monkeypatch) -> None:
    import json

    from shieldgame.scripts import bench

    out = tmp_path / "bench.json"
    out.write_text(json.dumps({"someone-elses-section": {"x": 1}}))
    monkeypatch.setitem(bench.SECTIONS, "tiny", lambda quick: {"value": 1.5})
    assert bench.main(["--quick", "--section", "tiny", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["someone-elses-section"] == {"x": 1} and data["tiny"]["value"] == 1.5


def test_bench_sections_run_in_module_order_then_definition_order() -> None:
    """The package imports its section modules in any order; SECTIONS follows SECTION_MODULES, then each module's lines."""
    import inspect

    from shieldgame.scripts import bench

    place = {module.__name__: i for i, module in enumerate(bench.SECTION_MODULES)}
    found = [(place.get(fn.__module__, len(place)), inspect.getsourcelines(fn)[1]) for fn in bench.SECTIONS.values()]
    assert len(bench.SECTIONS) >= len(place) + 1 and found == sorted(found)
    assert {fn.__module__ for fn in bench.SECTIONS.values()} == {*place, bench.__name__}  # every module has one
    assert list(bench.SECTIONS)[0] == "dyna-q-training" and list(bench.SECTIONS)[-1] == "sweep"


def test_deployment_copy_is_greedy_and_independent():
    from shieldgame.agents.base import deployment_copy

    arena = arenas.make("paper-gate", phase="train")
    trained = DynaQ.for_arena(arena, seed=0)
    trained.train(arena, seed=0, episodes=20)
    deployed = deployment_copy(trained)
    assert trained.training and not deployed.training
    assert np.array_equal(deployed.q, trained.q)
    deployed.q[:] = 0.0
    deployed.model.next_state[:] = -1  # deployment updates its own model (Algorithm 1, line 16)
    assert trained.q.any() and (trained.model.next_state >= 0).any()
