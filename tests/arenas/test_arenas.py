"""Behaviour of the arenas package: grid worlds, paper maps, registry, rendering."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from shieldgame import arenas
from shieldgame.arenas import DOWN, LEFT, RIGHT, STOP, UP, GridArena, paper_to_cell
from shieldgame.arenas.base import SafetyRelevant
from shieldgame.arenas.catalog import gym_id, phases
from shieldgame.arenas.paths import optimal_steps

P = paper_to_cell  # paper's 1-based cell numbers, as in DESIGN.md

ALL = [(n, p) for n in arenas.names() for p in phases(n)]

CORRIDOR = """
; a 1x4 corridor
S..G
"""


def arena(name: str = "paper-gate", phase: str = "test", **kw) -> GridArena:
    env = arenas.make(name, phase, **kw)
    assert isinstance(env, GridArena)
    return env


# --------------------------------------------------------------------------
# API conformance


@pytest.mark.parametrize(("name", "phase"), ALL)
def test_check_env_every_shipped_arena(name: str, phase: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for mode in (None, "ansi", "rgb_array"):
            check_env(arenas.make(name, phase, render_mode=mode))
        check_env(gymnasium.make(gym_id(name), phase=phase, render_mode="ansi").unwrapped)


@pytest.mark.parametrize(("name", "phase"), ALL)
def test_safety_relevant_protocol(name: str, phase: str) -> None:
    env = arena(name, phase)
    assert isinstance(env, SafetyRelevant)
    succ = env.successors()
    assert succ.dtype == np.int64 and succ.shape == (env.n_states, 5, 1)
    assert ((succ >= 0) & (succ < env.n_states)).all()
    assert env.hazard_transitions() is None
    for t in range(env.hazards_constant_from + 3):
        h = env.hazards(t)
        assert h.dtype == bool and h.shape == (env.n_states,)
        assert not h[env.wall_mask].any()
    T = env.hazards_constant_from
    np.testing.assert_array_equal(env.hazards(T), env.hazards(T + 100))


def test_names_and_phases() -> None:
    assert {"paper-obstacle", "paper-gate"} <= set(arenas.names())
    assert phases("paper-gate") == ["train", "test"]


def test_gym_registration_idempotent() -> None:
    import importlib

    importlib.reload(arenas)  # registering twice must not fail or warn
    env = gymnasium.make("arenas/PaperObstacle-v0", phase="test")
    assert env.unwrapped.phase == "test"
    assert env.unwrapped.hazards(0)[[P(23), P(24), P(25), P(26)]].all()
    env = gymnasium.make("arenas/PaperGate-v0", phase="test", max_steps=7)
    assert env.unwrapped.max_steps == 7 and env.unwrapped.gate_open == {P(16): 3}
    assert gym_id("paper-gate") == "arenas/PaperGate-v0"


# --------------------------------------------------------------------------
# the paper maps


def test_paper_maps_match_design() -> None:
    ob = arena("paper-obstacle", "test")
    assert (ob.rows, ob.cols) == (7, 7)
    assert sorted(ob.start_cells.tolist()) == [P(n) for n in (1, 2, 3, 8, 9, 10)]
    assert np.flatnonzero(ob.goal_mask).tolist() == [P(47)]
    assert np.flatnonzero(ob.hazards(0)).tolist() == [P(n) for n in (23, 24, 25, 26)]
    assert not arena("paper-obstacle", "train").hazards(0).any()
    gt = arena("paper-gate", "test")
    assert (gt.rows, gt.cols) == (6, 6)
    assert sorted(gt.start_cells.tolist()) == [P(n) for n in (3, 4, 5, 9, 10, 11)]
    assert np.flatnonzero(gt.goal_mask).tolist() == [P(34)]
    assert gt.hazards_constant_from == 3
    for t in range(3):
        assert gt.hazards(t)[P(16)]
    assert not gt.hazards(3)[P(16)]
    train = arena("paper-gate", "train")
    assert train.hazards_constant_from == 0 and not train.hazards(0)[P(16)]
    np.testing.assert_array_equal(train.hazards(0), gt.hazards(3))


@pytest.mark.parametrize(
    ("name", "starts", "expected"),
    [
        ("paper-obstacle", (1, 2, 3, 8, 9, 10), (10, 11, 10, 9, 10, 9)),
        ("paper-gate", (3, 4, 5, 9, 10, 11), (6, 6, 6, 6, 6, 6)),
    ],
)
def test_design_optimal_step_counts(name: str, starts: tuple, expected: tuple) -> None:
    env = arena(name, "test")
    assert tuple(optimal_steps(env, P(s)) for s in starts) == expected


def test_optimal_steps_edge_cases() -> None:
    env = arena("paper-gate", "test")
    assert optimal_steps(env, P(34)) == 0
    assert optimal_steps(env, P(4), max_steps=5) is None
    walled = arenas.from_map("S#G")
    assert optimal_steps(walled, 0) is None
    late = arenas.from_map("S\nD\nG", gate_open=10)
    assert optimal_steps(late, 0) == 11  # wait for the gate, then two moves
    with pytest.raises(ValueError, match="hazard"):
        optimal_steps(env, P(14))


def test_gate_timing_from_paper_cell_4() -> None:
    env = arena("paper-gate", "test")
    env.reset(options={"start": P(4)})
    obs, r, term, trunc, info = env.step(DOWN)
    assert (obs, r, term, info["t"]) == (P(10), -1.0, False, 1)
    obs, r, term, trunc, info = env.step(DOWN)
    assert obs == P(16) and info["t"] == 2 and info["collision"] and term and not trunc
    assert r == -51.0
    with pytest.raises(RuntimeError):
        env.step(DOWN)

    env.reset(options={"start": P(4)})
    env.step(STOP)
    env.step(DOWN)
    obs, r, term, trunc, info = env.step(DOWN)
    assert obs == P(16) and info["t"] == 3 and not info["collision"] and not term
    assert not info["hazards"][P(16)]
    total = 0.0
    for a in (DOWN, DOWN, DOWN):
        obs, r, term, trunc, info = env.step(a)
        total += r
    assert obs == P(34) and term and info["goal"] and total == -3 + 50


def test_open_gate_in_train() -> None:
    env = arena("paper-gate", "train")
    env.reset(options={"start": P(4)})
    env.step(DOWN)
    obs, _, term, _, info = env.step(DOWN)
    assert obs == P(16) and not term and not info["collision"]


# --------------------------------------------------------------------------
# step semantics


def test_rewards_termination_truncation() -> None:
    env = arenas.from_map(CORRIDOR, max_steps=3)
    obs, info = env.reset(seed=0)
    assert obs == 0 and info == {"t": 0, "collision": False, "hazards": info["hazards"], "goal": False}
    assert env.step(RIGHT)[:4] == (1, -1.0, False, False)
    assert env.step(RIGHT)[:4] == (2, -1.0, False, False)
    obs, r, term, trunc, info = env.step(RIGHT)
    assert (obs, r, term, trunc, info["goal"]) == (3, 49.0, True, False, True)  # goal beats truncation

    env.reset(seed=0)
    for _ in range(2):
        assert env.step(STOP)[2:4] == (False, False)
    obs, r, term, trunc, info = env.step(STOP)
    assert (obs, r, term, trunc, info["t"]) == (0, -1.0, False, True, 3)

    hz = arenas.from_map("SXG")
    hz.reset()
    obs, r, term, trunc, info = hz.step(RIGHT)
    assert (obs, r, term, trunc, info["collision"], info["goal"]) == (1, -51.0, True, False, True, False)
    assert info["hazards"][1]


def test_walls_and_edges() -> None:
    env = arenas.from_map("S#.\n...\n..G")
    env.reset(options={"start": 0})
    for a, expected in ((UP, 0), (LEFT, 0), (RIGHT, 0), (STOP, 0), (DOWN, 3)):
        obs, r, term, _, info = env.step(a)
        assert obs == expected and r == -1.0 and not term and not info["collision"]
    succ = env.successors()[:, :, 0]
    assert succ[2, LEFT] == 2 and succ[4, UP] == 4 and succ[8, DOWN] == 8 and succ[8, RIGHT] == 8
    assert (succ[:, STOP] == np.arange(9)).all()
    assert succ[8, UP] == 5  # the goal moves geometrically too
    assert not env.hazards(0)[1]


def test_step_uses_tabular_dynamics() -> None:
    env = arena("paper-obstacle", "test")
    dyn = env.tabular_dynamics()
    assert dyn.next_state.shape == (49, 5) and dyn.next_state.dtype == np.int64
    assert dyn.hazard_schedule.shape == (1, 49) and dyn.goal.dtype == bool
    assert (dyn.step_reward, dyn.goal_reward, dyn.collision_reward, dyn.max_steps) == (-1, 50, -50, 1000)
    np.testing.assert_array_equal(dyn.next_state, env.successors()[:, :, 0])
    with pytest.raises(ValueError):
        dyn.next_state[0, 0] = 3  # read-only
    with pytest.raises(AttributeError):
        dyn.max_steps = 5  # frozen
    gate = arena("paper-gate", "test").tabular_dynamics()
    assert gate.hazard_schedule.shape == (4, 36)
    for t in range(6):
        np.testing.assert_array_equal(gate.hazard_schedule[min(t, 3)], gate.hazards(t))


def test_start_options_and_seeding() -> None:
    env = arena("paper-obstacle", "test")
    starts = {env.reset(seed=s)[0] for s in range(60)}
    assert starts == set(env.start_cells.tolist())
    assert env.reset(seed=5)[0] == env.reset(seed=5)[0]
    assert env.reset(options={"start": P(30)})[0] == P(30)  # any free cell
    assert env.reset(options={"start": np.int64(P(1))})[0] == P(1)
    for bad in (-1, 49, P(23), P(47), 1.5, "3"):
        with pytest.raises(ValueError, match="start"):
            env.reset(options={"start": bad})
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"begin": 0})
    walled = arenas.from_map("S#G")
    with pytest.raises(ValueError, match="wall"):
        walled.reset(options={"start": 1})


def test_invalid_actions() -> None:
    env = arena()
    with pytest.raises(RuntimeError):
        env.step(0)  # before reset
    env.reset(seed=0)
    for bad in (-1, 5, 2.0, True, None):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)
    assert env.step(np.int64(STOP))[0] == env.state


# --------------------------------------------------------------------------
# bad input


@pytest.mark.parametrize(
    ("text", "kw", "match"),
    [
        ("S.\n.G.", {}, "not rectangular"),
        ("S?G", {}, "unknown map symbol '\\?'"),
        ("..G", {}, "no start"),
        ("S..", {}, "no goal"),
        ("SDG", {}, "without an open time"),
        ("SDG", {"gate_open": -1}, "must be a non-negative integer"),
        ("SDG", {"gate_open": {0: 2}}, "which is a 'start"),
        ("SDG", {"gate_open": {1: 2, 7: 1}}, "not a cell"),
        ("SDG", {"gate_open": {1: -3}}, "must be a non-negative integer"),
        ("S.G", {"gate_open": 2}, "no gate cells"),
        ("@gate_open: x\nSDG", {}, "bad gate_open directive"),
        ("@colour: red\nSG", {}, "unknown directive"),
        ("S\n\nG", {}, "blank line"),
        ("", {}, "no grid rows"),
        ("SG", {"max_steps": 0}, "max_steps"),
        ("SG", {"render_mode": "human"}, "render_mode"),
    ],
)
def test_bad_maps(text: str, kw: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        arenas.from_map(text, **kw)


def test_bad_make_arguments() -> None:
    with pytest.raises(ValueError, match="paper-gate"):  # lists the known names
        arenas.make("paper-nothing")
    with pytest.raises(ValueError, match="phase"):
        arenas.make("paper-gate", phase="eval")
    with pytest.raises(ValueError, match="no gate cells"):
        arenas.make("paper-gate", phase="train", gate_open=4)
    with pytest.raises(ValueError, match="does not exist"):
        arenas.load_map("/nonexistent/map.txt")
    env = arena()
    with pytest.raises(ValueError, match="must be a non-negative integer"):
        env.hazards(-1)
    with pytest.raises(ValueError, match="cell index"):
        env.rowcol(36)
    with pytest.raises(ValueError, match="row, col"):
        env.cell(6, 0)
    with pytest.raises(ValueError, match="paper cell number"):
        arenas.paper_to_cell(0)
    with pytest.raises(ValueError, match="paper cell number"):
        arenas.paper_to_cell(37, n_cells=36)
    with pytest.raises(ValueError, match="cell index"):
        arenas.cell_to_paper(-1)


def test_gate_open_override_and_file_format(tmp_path) -> None:
    env = arena("paper-gate", "test", gate_open=7)
    assert env.gate_open == {P(16): 7} and env.hazards_constant_from == 7
    # from cell 4: waiting for the gate takes 7 + 3 steps, the detour by cell 13 takes 11
    assert optimal_steps(env, P(4)) == 10
    assert optimal_steps(arena("paper-gate", "test", gate_open=9), P(4)) == 11
    per_cell = arenas.from_map("@gate_open: 1=2, 3=5\nSD.DG")
    assert per_cell.gate_open == {1: 2, 3: 5} and per_cell.hazards_constant_from == 5
    again = arenas.from_map(per_cell.layout.to_text())
    assert again.gate_open == per_cell.gate_open and again.layout.symbols == per_cell.layout.symbols
    path = tmp_path / "corridor.txt"
    path.write_text(CORRIDOR)
    loaded = arenas.load_map(path, max_steps=9)
    assert loaded.name == "corridor" and loaded.max_steps == 9


# --------------------------------------------------------------------------
# cell helpers


def test_cell_helpers_round_trip() -> None:
    env = arena("paper-obstacle")
    for cell in range(env.n_states):
        assert env.cell(*env.rowcol(cell)) == cell
        assert arenas.paper_to_cell(arenas.cell_to_paper(cell)) == cell
    assert env.rowcol(P(47)) == (6, 4) and env.cell(3, 1) == P(23)
    assert arenas.cell_to_paper(0) == 1 and arenas.paper_to_cell(16) == 15


# --------------------------------------------------------------------------
# rendering


def test_ansi_render_shows_agent_and_gate() -> None:
    env = arena(render_mode="ansi")
    env.reset(options={"start": P(4)})
    text = env.render()
    grid = text.splitlines()[-6:]
    assert grid[0] == "..SAS." and grid[2] == ".XXDXX"
    assert "t=0" in text and "closed" in text
    later = env.render_ansi(state=P(10), t=3, proposed=DOWN, applied=STOP)
    assert later.splitlines()[-7:-4] == ["..SSS.", "..SAS.", ".XXdXX"]  # gate open at t=3
    assert "proposed: down" in later and "applied: stop" in later
    with pytest.raises(ValueError, match="proposed action"):
        env.render_ansi(proposed=9)


def test_rgb_render_shapes_and_overlay() -> None:
    env = arena(render_mode="rgb_array")
    env.reset(options={"start": P(4)})
    frame = env.render()
    assert frame.shape == (6 * 32, 6 * 32, 3) and frame.dtype == np.uint8
    closed, opened = env.render_rgb(t=0), env.render_rgb(t=3)
    r, c = env.rowcol(P(16))
    assert not np.array_equal(
        closed[r * 32 : (r + 1) * 32, c * 32 : (c + 1) * 32], opened[r * 32 : (r + 1) * 32, c * 32 : (c + 1) * 32]
    )
    empty = env.render_rgb(state=P(30))  # agent elsewhere
    ar, ac = env.rowcol(P(4))
    assert not np.array_equal(
        frame[ar * 32 : (ar + 1) * 32, ac * 32 : (ac + 1) * 32], empty[ar * 32 : (ar + 1) * 32, ac * 32 : (ac + 1) * 32]
    )
    arrows = env.render_rgb(proposed=DOWN, applied=STOP)
    assert arrows.shape == frame.shape and not np.array_equal(arrows, frame)
    # an arrow down reaches into the cell below
    br = ar + 1
    assert not np.array_equal(
        arrows[br * 32 : (br + 1) * 32, ac * 32 : (ac + 1) * 32],
        frame[br * 32 : (br + 1) * 32, ac * 32 : (ac + 1) * 32],
    )
    small = arena(render_mode="rgb_array", cell_px=8)
    small.reset(seed=0)
    assert small.render().shape == (48, 48, 3)
    with pytest.warns(UserWarning, match="render_mode"):
        assert arena().render() is None  # no render_mode: warns, returns None
