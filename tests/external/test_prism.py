"""PRISM models as arenas (``shieldgame.arenas.from_prism``), checked against Storm on the same programs.

Storm computes, on the model it builds from the file, the states with
``Pmax=? [G !"bad"] = 1`` (qualitatively, as the exact controller's domain
must be) and ``Pmax=? [G<=H !"bad"]`` as ``1 - Pmin=? [F<=H "bad"]`` (its
parser has no bounded G), which the δ-controller's best action value must
equal within 1e-9 (with ``goal=None``: Storm's formula counts no goal as
the end of a run). Then a PRISM model runs end to end in the game, the
shielded view and with Dyna-Q, and under a safety property over its labels.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import shieldgame
from shieldgame import ProbabilisticController, SafetyController, ShieldedEnv, arenas, play
from shieldgame.agents import DynaQ, DynaQConfig, FallbackShield, PredictiveConfig, PredictiveShield

stormpy = pytest.importorskip("stormpy")

LINE = arenas.MODELS_DIR / "slippery-line.prism"
WAREHOUSE = arenas.MODELS_DIR / "warehouse.prism"


def storm_values(path, constants, formula: str) -> np.ndarray:
    """Storm's value of ``formula`` at every state, in the state numbering of the model it builds (as the arena's)."""
    program = stormpy.parse_prism_program(str(path))
    if constants:
        program, _ = stormpy.instantiate_constants(program, constants)
    prop = stormpy.parse_properties(formula, program)[0]
    options = stormpy.BuilderOptions(build_full=True)
    options.set_build_choice_labels(True)
    options.set_build_choice_origins(True)
    options.set_build_state_valuations(True)
    model = stormpy.build_model(program, options=options)
    values = stormpy.model_checking(model, prop).get_value_vector()
    return np.array([float(v) for v in values], dtype=np.float64)


def random_program(draw_rng: np.random.Generator, n: int) -> str:
    """A random MDP over x in 0..n-1: each of three labels is a command with a random guard and 1-3 outcomes."""
    lines = ["mdp", "module m", f"  x : [0..{n - 1}] init 0;"]
    for action in ("a", "b", "c"):
        for x in range(n):
            if draw_rng.random() < 0.25:
                continue  # the label is not enabled at x
            targets = draw_rng.choice(n, size=int(draw_rng.integers(1, min(n, 3) + 1)), replace=False)
            weights = draw_rng.integers(1, 5, size=len(targets))
            total = int(weights.sum())
            branches = " + ".join(f"{w}/{total}:(x'={t})" for w, t in zip(weights, targets))
            lines.append(f"  [{action}] x={x} -> {branches};")
    bad = [int(x) for x in np.flatnonzero(draw_rng.random(n) < 0.25)]
    lines += ["endmodule", 'label "bad" = ' + (" | ".join(f"x={x}" for x in bad) if bad else "false") + ";"]
    return "\n".join(lines) + "\n"


OPEN_HALF = None  # the warehouse's own constants


@pytest.mark.parametrize(("path", "constants"), [(LINE, {"N": 6}), (WAREHOUSE, OPEN_HALF)])
def test_the_shipped_models_match_storm(path, constants) -> None:
    arena = arenas.from_prism(path, constants, goal=None)
    domain = SafetyController.for_arena(arena).domain(0)
    np.testing.assert_array_equal(domain, storm_values(path, constants, 'Pmax=? [ G !"bad" ]') >= 1 - 1e-9)
    for horizon in (1, 3, 8):
        best = ProbabilisticController.for_arena(arena, horizon=horizon).action_values().max(axis=1)
        storm = 1.0 - storm_values(path, constants, f'Pmin=? [ F<={horizon} "bad" ]')
        safe = ~arena.hazards(0)
        np.testing.assert_allclose(best[safe], storm[safe], rtol=0, atol=1e-9)


@settings(
    max_examples=20,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 7), horizon=st.integers(1, 6))
def test_random_models_match_storm(seed: int, n: int, horizon: int, tmp_path) -> None:
    path = tmp_path / "random.prism"
    path.write_text(random_program(np.random.default_rng(seed), n))
    arena = arenas.from_prism(path, goal=None)
    domain = SafetyController.for_arena(arena).domain(0)
    np.testing.assert_array_equal(domain, storm_values(path, None, 'Pmax=? [ G !"bad" ]') >= 1 - 1e-9)
    best = ProbabilisticController.for_arena(arena, horizon=horizon).action_values().max(axis=1)
    storm = 1.0 - storm_values(path, None, f'Pmin=? [ F<={horizon} "bad" ]')
    safe = ~arena.hazards(0)
    np.testing.assert_allclose(best[safe], storm[safe], rtol=0, atol=1e-9)


def test_actions_are_the_labels_and_a_label_not_offered_is_masked() -> None:
    arena = arenas.from_prism(LINE, {"N": 6})
    assert arena.action_names == ("left", "right", "wait")
    pit = int(np.flatnonzero(arena.hazards(0))[0])
    dock = int(np.flatnonzero(arena.goal_mask)[0])
    assert arena.state_names[pit] == "x=0" and arena.state_names[dock] == "x=6"
    enabled = (arena.successors() >= 0).any(axis=2)
    assert not enabled[pit, 0] and not enabled[dock, 1] and enabled[:, 2].all()  # no left at 0, no right at N
    controller = SafetyController.for_arena(arena)
    assert not controller.allowed_table(0)[~enabled].any()  # never allowed where not offered
    assert set(arena.state_labels()) == {"bad", "goal", "edge", "deadlock"}


def test_what_no_action_index_can_name_is_refused_by_line(tmp_path) -> None:
    unlabelled = tmp_path / "unlabelled.prism"
    unlabelled.write_text(
        "mdp\nmodule m\n  x : [0..1];\n  [go] x=0 -> (x'=1);\n  [] x=1 -> (x'=0);\nendmodule\nlabel \"bad\" = false;\n"
    )
    with pytest.raises(ValueError, match=r"unlabelled.prism, line 5: an unlabelled command"):
        arenas.from_prism(unlabelled)
    twice = tmp_path / "twice.prism"
    twice.write_text(
        "mdp\nmodule m\n  x : [0..1];\n  [go] x=0 -> (x'=1);\n  [go] true -> (x'=0);\nendmodule\n"
        'label "bad" = false;\n'
    )
    with pytest.raises(ValueError, match=r"twice.prism, line 5: a second command labelled \[go\] enabled in state x=0"):
        arenas.from_prism(twice)
    with pytest.raises(ValueError, match=r"no label 'danger' to avoid; its labels: \['bad'"):
        arenas.from_prism(WAREHOUSE, OPEN_HALF, avoid='"danger"')
    with pytest.raises(ValueError, match=r"leaves constants \['N'\] undefined"):
        arenas.from_prism(LINE)
    with pytest.raises(ValueError, match="no reward structure 'cost'"):
        arenas.from_prism(LINE, {"N": 3}, reward="cost")


def test_rewards_goal_and_episode_length_come_from_the_arguments() -> None:
    arena = arenas.from_prism(LINE, {"N": 3}, reward="time", max_steps=4)
    arena.reset(seed=0)
    _, reward, terminated, truncated, _ = arena.step(2)  # wait: the structure's 1
    assert reward == 1.0 and not terminated and not truncated
    for _ in range(3):
        _, _, terminated, truncated, _ = arena.step(2)
    assert truncated and not terminated
    plain = arenas.from_prism(LINE, {"N": 3})
    plain.reset(seed=0)
    rewards = []
    while True:
        _, reward, terminated, truncated, info = plain.step(1)  # right until the dock
        rewards.append(reward)
        if terminated or truncated:
            break
    assert info["goal"] and rewards[-1] == 49.0 and set(rewards[:-1]) <= {-1.0}
    free = arenas.from_prism(WAREHOUSE, avoid=None)  # nothing to avoid: a world to train in
    assert not free.hazards(0).any() and free.n_states == arenas.from_prism(WAREHOUSE).n_states


def test_a_prism_model_runs_end_to_end() -> None:
    arena = arenas.from_prism(WAREHOUSE, OPEN_HALF, max_steps=60)
    controller = SafetyController.for_arena(arena)
    learner = DynaQ.for_arena(arena, DynaQConfig(episodes=200, max_steps=60), seed=0)
    learner.train(arena, seed=0)  # Dyna-Q steps the arena itself
    shield = PredictiveShield(controller, learner, PredictiveConfig(horizon=1, seed=0, planning_steps=300))
    trace = play(
        shieldgame.env(arenas.from_prism(WAREHOUSE, OPEN_HALF, max_steps=60), controller=controller),
        {"learner": learner, "shield": shield},
        episodes=10,
        seed=0,
    )
    assert trace.summary()["collisions"] == 0
    env = ShieldedEnv(arenas.from_prism(WAREHOUSE, OPEN_HALF, max_steps=60), FallbackShield(controller))
    obs, info = env.reset(seed=1)
    rng = np.random.default_rng(1)
    for _ in range(200):  # any offered action (the view's mask: Enab_F); the shield corrects the unsafe ones
        obs, reward, terminated, truncated, info = env.step(int(rng.choice(np.flatnonzero(env.action_masks()))))
        assert not info["collision"]
        if terminated or truncated:
            env.reset()
    # a property over the model's labels: never on the shutter's cell two steps running
    prop = SafetyController.for_arena(arenas.from_prism(WAREHOUSE, OPEN_HALF), ltl="G !(shutter & Y shutter)")
    assert prop.n_states == arena.n_states * 3


def ambiguous_program(draw_rng: np.random.Generator, n: int) -> str:
    """A random MDP over x in 0..n-1 whose commands are unlabelled ([]) or share a label with overlapping guards."""
    lines = ["mdp", "module m", f"  x : [0..{n - 1}] init 0;"]
    for k in range(int(draw_rng.integers(2, 2 * n + 2))):
        label = str(draw_rng.choice(["", "a", "a", "b"]))
        cells = np.flatnonzero(draw_rng.random(n) < 0.5) if k else [0]  # the start offers a command
        guard = " | ".join(f"x={x}" for x in cells) or "true"
        targets = draw_rng.choice(n, size=int(draw_rng.integers(1, min(n, 3) + 1)), replace=False)
        weights = draw_rng.integers(1, 5, size=len(targets))
        branches = " + ".join(f"{w}/{int(weights.sum())}:(x'={t})" for w, t in zip(weights, targets))
        lines.append(f"  [{label}] {guard} -> {branches};")
    bad = [int(x) for x in np.flatnonzero(draw_rng.random(n) < 0.25)]
    lines += ["endmodule", 'label "bad" = ' + (" | ".join(f"x={x}" for x in bad) if bad else "false") + ";"]
    return "\n".join(lines) + "\n"


def by_line(label, lines) -> str:
    return f"{label or 'tau'}@{lines[0]}"


@settings(
    max_examples=8,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 6), horizon=st.integers(1, 5))
def test_choices_named_by_line_match_storm(seed: int, n: int, horizon: int, tmp_path) -> None:
    """Unlabelled commands and several commands of a label in a state, each its own action: Storm's values."""
    path = tmp_path / "ambiguous.prism"
    path.write_text(ambiguous_program(np.random.default_rng(seed), n))
    arena = arenas.from_prism(path, goal=None, choice_names=by_line)
    program = path.read_text().splitlines()
    written = {by_line(line.split("[")[1].split("]")[0], (i,)) for i, line in enumerate(program, 1) if "->" in line}
    assert arena.action_names and set(arena.action_names) <= written  # one action a command
    domain = SafetyController.for_arena(arena).domain(0)
    np.testing.assert_array_equal(domain, storm_values(path, None, 'Pmax=? [ G !"bad" ]') >= 1 - 1e-9)
    best = ProbabilisticController.for_arena(arena, horizon=horizon).action_values().max(axis=1)
    storm = 1.0 - storm_values(path, None, f'Pmin=? [ F<={horizon} "bad" ]')
    safe = ~arena.hazards(0)
    np.testing.assert_allclose(best[safe], storm[safe], rtol=0, atol=1e-9)


def test_a_mapping_names_the_commands_on_its_lines(tmp_path) -> None:
    twice = tmp_path / "twice.prism"
    twice.write_text(
        "mdp\nmodule m\n  x : [0..1];\n  [go] x=0 -> (x'=1);\n  [go] true -> (x'=0);\n  [] x=1 -> (x'=1);\n"
        'endmodule\nlabel "bad" = false;\nrewards "cost"\n  [go] true : 2;\nendrewards\n'
    )
    arena = arenas.from_prism(twice, choice_names={5: "back", 6: "idle"}, reward="cost")
    assert arena.action_names == ("go", "back", "idle")  # in the order of their first lines
    x0, x1 = arena.state_names.index("x=0"), arena.state_names.index("x=1")
    succ = arena.successors()
    assert succ[x0, 0, 0] == x1 and succ[x0, 1, 0] == x0 and (succ[x0, 2] < 0).all()  # idle only at x=1
    assert (succ[x1, 0] < 0).all() and succ[x1, 1, 0] == x0 and succ[x1, 2, 0] == x1
    assert arena._rewards[x0, 1] == 2.0 and arena._rewards[x1, 2] == 0.0  # the [go] command's reward follows it
    with pytest.raises(ValueError, match=r"twice.prism, line 6: an unlabelled command; .* choice_names="):
        arenas.from_prism(twice, choice_names={5: "back"})
    with pytest.raises(ValueError, match=r"line 5: a second command named \[go\] enabled in state x=0"):
        arenas.from_prism(twice, choice_names={5: "go", 6: "idle"})
    with pytest.raises(ValueError, match=r"names line 7, which holds no command \(commands: \[4, 5, 6\]\)"):
        arenas.from_prism(twice, choice_names={7: "x"})
    with pytest.raises(ValueError, match=r"choice_names gave 3, expected an action name"):
        arenas.from_prism(twice, choice_names=lambda label, lines: 3)
    with pytest.raises(TypeError, match="choice_names must be a mapping"):
        arenas.from_prism(twice, choice_names=["back"])


def test_synchronised_commands_are_one_choice_and_named_as_one() -> None:
    text = WAREHOUSE.read_text().splitlines()
    robot = next(i for i, line in enumerate(text, 1) if line.strip().startswith("[north] r > 0"))
    shutter = next(i for i, line in enumerate(text, 1) if line.strip().startswith("[north] true"))
    renamed = arenas.from_prism(WAREHOUSE, choice_names={robot: "up"})
    plain = arenas.from_prism(WAREHOUSE)
    assert renamed.action_names == ("up",) + plain.action_names[1:]
    np.testing.assert_array_equal(renamed.successors(), plain.successors())
    np.testing.assert_array_equal(renamed.transition_probabilities()[1], plain.transition_probabilities()[1])
    with pytest.raises(ValueError, match=rf"names the synchronised commands of lines \({robot}, {shutter}\) apart"):
        arenas.from_prism(WAREHOUSE, choice_names={robot: "up", shutter: "n"})
