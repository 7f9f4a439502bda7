"""Bad input at every public entry: a clear error naming the problem, nothing executed, nothing half-written.

* The game: illegal actions follow PettingZoo's convention. ``raw_env`` raises
  ``ValueError`` and executes nothing; ``env()`` (PettingZoo's wrappers, as in
  its classic games) raises ``AssertionError`` for an action outside the action
  space (``AssertOutOfBoundsWrapper``) and ends the game for a move outside the
  mover's ``action_mask`` (``TerminateIllegalWrapper``: the mover gets
  ``illegal_reward``, nothing is executed).
* Players: observations and Q-tables of the wrong shape or type, NaN rewards.
* A custom arena returning NaN rewards or impossible states.
* Unknown arena / learner / shield names and options: the error lists the known ones.
* The command line of train / demo / soak / worlds / bench: an argparse
  error (exit status 2, usage line, no traceback) and no file written.
"""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces

import shieldgame
from shieldgame import SafetyController, arenas, raw_env
from shieldgame.agents import DynaQ, make_learner, make_shield
from shieldgame.agents.base import Outcome
from shieldgame.agents.dyna_q import QLearning
from shieldgame.agents.shields import PredictiveConfig
from shieldgame.agents.simple import AdversarialAgent, RandomAgent

GATE = "paper-gate"


@pytest.fixture
def arena():
    return arenas.make(GATE, phase="test")


def _at_shield(game, proposal: int):
    game.reset(seed=0, options={"start": 9})  # above the closed gate
    game.step(proposal)
    return game


# -- the game: PettingZoo's illegal-move convention -------------------------------
@pytest.mark.parametrize(
    "action, match",
    [
        (7, "outside 0..4"),
        (-1, "outside 0..4"),
        (2.5, "must be an integer"),
        ("up", "must be an integer"),
        (None, "must act now"),
    ],
)
def test_raw_env_refuses_malformed_learner_actions_and_executes_nothing(arena, action, match):
    game = raw_env(arena)
    game.reset(seed=0, options={"start": 3})
    with pytest.raises(ValueError, match=match):
        game.step(action)
    assert (game.state_index, game.t, game.cycles, game.agent_selection) == (3, 0, 0, "learner")


def test_raw_env_refuses_an_unsafe_shield_move_and_executes_nothing(arena):
    game = raw_env(arena)
    _at_shield(game, 1)  # down from cell 9 (0-based) at t=0 walks into the closed gate
    safe = np.flatnonzero(game.observe("shield")["action_mask"])
    unsafe = [a for a in range(5) if a not in safe]
    assert unsafe
    with pytest.raises(ValueError, match=r"illegal move by shield.*not in C_t\(s\).*not executed"):
        game.step(unsafe[0])
    assert (game.state_index, game.t, game.cycles, game.last_step) == (9, 0, 0, None)


@pytest.mark.parametrize("action", [7, -1, 2.5, "up"])
def test_env_asserts_on_actions_outside_the_space(arena, action):
    game = shieldgame.env(arena)
    game.reset(seed=0, options={"start": 3})
    with pytest.raises(AssertionError, match="action is not in action space"):
        game.step(action)
    assert game.unwrapped.cycles == 0


def test_env_ends_the_game_on_a_masked_out_move(arena):
    game = shieldgame.env(arena, illegal_reward=-7.0)
    _at_shield(game, 1)
    unsafe = int(np.flatnonzero(game.observe("shield")["action_mask"] == 0)[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # PettingZoo warns "Illegal move made, game terminating"
        game.step(unsafe)
    raw = game.unwrapped
    assert raw.cycles == 0 and raw.state_index == 9  # nothing executed
    assert all(game.terminations.values())
    assert game.rewards["shield"] == -7.0 and game.rewards["learner"] == 0


# -- players: observations, Q-tables, rewards ----------------------------------------
def _players(arena):
    from shieldgame.agents.qnetwork import QNetwork

    return [
        make_learner("dyna-q", arena, seed=0),
        make_learner("q-learning", arena, seed=0),
        QNetwork.for_arena(arena, seed=0, hidden=(4,)),
        RandomAgent(5, seed=0),
        AdversarialAgent.from_arena(arena),
    ]


@pytest.mark.parametrize(
    "observation, match",
    [
        ({"observation": [1, 2], "action_mask": np.ones(5)}, "one integer"),
        ({"observation": 1.7}, "one integer"),
        ({"observation": "3"}, "one integer"),
        ({"action_mask": np.ones(5)}, "got keys"),
        ({"observation": 999}, "outside 0..35"),
        ({"observation": -1}, "outside 0..35"),
        ({"observation": 1, "action_mask": np.ones(3)}, r"shape \(5,\), got \(3,\)"),
        ({"observation": 1, "action_mask": np.ones((5, 1))}, r"shape \(5,\)"),
        ({"observation": 1, "action_mask": np.zeros(5)}, "allows no action"),
    ],
)
def test_learners_refuse_malformed_observations(arena, observation, match):
    for player in _players(arena):
        if isinstance(player, RandomAgent) and "outside" in match:
            continue  # the random walker needs no state (it never reads one)
        with pytest.raises(ValueError, match=match):
            player.act(observation)


def test_learners_accept_numpy_states_and_masks(arena):
    for player in _players(arena):
        a = player.act({"observation": np.int64(3), "action_mask": np.ones(5, dtype=np.int8)})
        assert 0 <= a < 5
        assert 0 <= player.act({"observation": np.array(3)}) < 5


def test_shields_refuse_malformed_observations(arena):
    controller = SafetyController.for_arena(arena)
    learner = make_learner("dyna-q", arena, seed=0)
    for shield in (
        make_shield("fallback", controller),
        make_shield("pass-through"),
        make_shield("predictive", controller, learner, planning_steps=10),
    ):
        with pytest.raises(ValueError, match=r"\[state, proposed, t\]"):
            shield.act({"observation": [1, 2]})
        with pytest.raises(ValueError):
            shield.act({"action_mask": np.ones(5)})
    fallback = make_shield("fallback", controller)
    with pytest.raises(ValueError, match="action 9"):
        fallback.act({"observation": [3, 9, 0]})
    with pytest.raises(ValueError, match="state 999"):
        fallback.act({"observation": [999, 1, 0]})


@pytest.mark.parametrize(
    "table",
    [np.zeros((3, 5)), np.zeros((36, 4)), np.zeros((36, 5), dtype=np.float32), np.zeros((5, 36)).T, [[0.0] * 5] * 36],
)
def test_a_replaced_q_table_of_the_wrong_shape_or_type_is_refused(arena, table):
    """The compiled kernels index q without bounds checks; a wrong table must never reach them."""
    learner = make_learner("dyna-q", arena, seed=0)
    learner.q = table
    for call in (
        lambda: learner.act({"observation": 20}),
        lambda: learner.observe(Outcome(20, 0, 0, -1.0, 14, False, False, 0)),
        lambda: learner.train(arena, episodes=2),
    ):
        with pytest.raises(ValueError, match=r"q must be a writable C-contiguous float64 array of shape \(36, 5\)"):
            call()


def test_policies_of_the_wrong_shape_are_refused(arena):
    from shieldgame.arenas.dynamics import greedy_rollout

    controller = SafetyController.for_arena(arena)
    with pytest.raises(ValueError, match="policy must be"):
        controller.is_verified_safe(np.zeros(7, dtype=np.int64), 3, 0, 2)
    with pytest.raises(ValueError, match="outside 0..4"):
        controller.is_verified_safe(np.full(36, 9), 3, 0, 2)
    with pytest.raises(ValueError, match=r"shape \(36,\)"):
        greedy_rollout(np.zeros(5, dtype=np.int64), arena, 3)


@pytest.mark.parametrize("reward", [np.nan, np.inf, -np.inf])
def test_learners_refuse_non_finite_rewards_and_keep_their_tables(arena, reward):
    from shieldgame.agents.qnetwork import QNetwork

    for learner in (make_learner("dyna-q", arena, seed=0), QNetwork.for_arena(arena, seed=0, hidden=(4,))):
        before = learner.model.reward.copy()
        with pytest.raises(ValueError, match="reward must be finite"):
            learner.observe(Outcome(3, 1, 1, reward, 9, False, False, 0))
        assert np.array_equal(learner.model.reward, before) and np.isfinite(learner.q_values(np.arange(36))).all()


def test_training_refuses_an_arena_with_non_finite_rewards(arena):
    import dataclasses

    dyn = arena.unwrapped.tabular_dynamics
    dyn = dyn() if callable(dyn) else dyn
    bad = dataclasses.replace(dyn, step_reward=float("nan"))
    learner = DynaQ.for_arena(arena, seed=0)
    with pytest.raises(ValueError, match="rewards .* must be finite"):
        learner.train(bad, episodes=3)
    assert not learner.q.any()


class CustomArena(gymnasium.Env):
    """A user's own arena around a GridArena, whose step can be made to misbehave."""

    def __init__(self, inner, *, reward=None, next_state=None):
        self.inner, self._reward, self._next = inner, reward, next_state
        self.observation_space = spaces.Discrete(inner.n_states)
        self.action_space = spaces.Discrete(5)

    def reset(self, *, seed=None, options=None):
        return self.inner.reset(seed=seed, options=options)

    def step(self, action):
        s2, r, term, trunc, info = self.inner.step(action)
        return (
            (s2 if self._next is None else self._next),
            (r if self._reward is None else self._reward),
            term,
            trunc,
            info,
        )


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"reward": float("nan")}, r"reward=nan.*finite reward"),
        ({"reward": float("inf")}, r"reward=inf.*finite reward"),
        ({"reward": "lots"}, r"reward='lots'"),
        ({"next_state": 999}, r"next_state=999.*a state in 0..35"),
        ({"next_state": 2.5}, r"next_state=2.5"),
    ],
)
def test_the_game_refuses_a_custom_arenas_bad_step(arena, kw, match):
    controller = SafetyController.for_arena(arena)
    game = raw_env(CustomArena(arena, **kw), controller=controller)
    game.reset(seed=0, options={"start": 3})
    game.step(4)
    with pytest.raises(ValueError, match=match):
        game.step(4)
    assert game.last_step is None and game.rewards["learner"] == 0.0 and game.state_index == 3


def test_an_arena_that_moves_outside_f_voids_the_precondition_and_is_stopped(arena):
    """F must over-approximate the arena: a move F does not allow is a PreconditionError while safety is enforced."""
    from shieldgame import PreconditionError

    controller = SafetyController.for_arena(arena)
    teleport = CustomArena(arena, next_state=35)  # "stop" at cell 9 lands in the far corner
    game = raw_env(teleport, controller=controller)
    game.reset(seed=0, options={"start": 9})
    game.step(4)
    with pytest.raises(PreconditionError, match=r"F\(s, a\) = \[9\] does not allow.*does not over-approximate"):
        game.step(4)
    assert game.last_step is None
    game.close()
    baseline = raw_env(teleport, controller=controller, enforce_safety=False)  # the baseline records, never judges
    baseline.reset(seed=0, options={"start": 9})
    baseline.step(4)
    baseline.step(4)
    assert baseline.state_index == 35


def test_an_arena_that_is_not_safety_relevant_is_named(arena):
    with pytest.raises(TypeError, match="not a SafetyRelevant arena"):
        raw_env(CustomArena(arena))  # no controller given, and it cannot be derived
    with pytest.raises(TypeError, match="not a SafetyRelevant arena"):
        SafetyController.for_arena(object())


# -- names ---------------------------------------------------------------------------
def test_unknown_names_list_the_known_ones(arena):
    with pytest.raises(ValueError, match="unknown map arena 'nowhere'.*paper-gate.*paper-obstacle"):
        arenas.make("nowhere")
    with pytest.raises(ValueError, match=r"phase must be one of \['train', 'test'\]"):
        arenas.make(GATE, phase="prod")
    with pytest.raises(ValueError, match="unknown learner 'sarsa'; known learners: dyna-q, q-learning, qnetwork"):
        make_learner("sarsa", arena)
    with pytest.raises(ValueError, match="unknown shield 'magic'; known shields: pass-through, fallback, predictive"):
        make_shield("magic", None)
    with pytest.raises(ValueError, match=r"unknown DynaQConfig fields \['bogus'\]; known: \['alpha'"):
        make_learner("dyna-q", arena, bogus=1)
    with pytest.raises(ValueError, match="unknown QNetworkConfig fields"):
        make_learner("qnetwork", arena, bogus=1)
    with pytest.raises(ValueError, match=r"planning must be one of \['compiled', 'reference'\]"):
        PredictiveConfig(planning="fast")
    with pytest.raises(ValueError, match="takes no options"):
        make_shield("fallback", SafetyController.for_arena(arena), horizon=2)
    with pytest.raises(ValueError, match="planning_steps must be 0"):
        QLearning(36, 5, config=make_learner("dyna-q", arena).config)


def test_the_command_names_its_subcommands(capsys):
    from shieldgame.scripts import cli

    assert cli.main(["frobnicate"]) == 2
    err = capsys.readouterr().err
    assert "unknown command 'frobnicate'" in err and "train" in err and "soak" in err


# -- the command line ------------------------------------------------------------------
BAD_OPTIONS = [
    ("train", ["--seed", "-1"]),
    ("train", ["--seed", "x"]),
    ("train", ["--episodes", "0"]),
    ("train", ["--planning-steps", "-3"]),
    ("train", ["--planning-steps", "3", "--learner", "q-learning"]),
    ("train", ["--arena", "nowhere"]),
    ("train", ["--learner", "sarsa"]),
    ("train", ["--phase", "prod"]),
    ("train", ["--checkpoint-every", "0"]),
    ("train", ["--resume", "--checkpoint-every", "-5"]),
    ("train", ["--out", "{file}"]),
    ("train", ["--bogus"]),
    ("demo", ["--seed", "-1"]),
    ("demo", ["--epsilon", "2"]),
    ("demo", ["--horizon", "-1"]),
    ("demo", ["--horizon", "1048577"]),  # one past MAX_HORIZON
    ("demo", ["--horizon", "9223372036854775807"]),
    (
        "demo",
        [
            "--learner",
            "random",
            "--shield",
            "fallback",
            "--html",
            "{tmp}/p.html",
            "--methods",
            "predictive-9223372036854775807",
        ],
    ),
    ("demo", ["--max-steps", "0"]),
    ("demo", ["--start", "999"]),
    (
        "demo",
        [
            "--start",
            "3",
            "--arena",
            "paper-gate",
            "--phase",
            "test",
            "--shield",
            "fallback",
            "--learner",
            "random",
            "--max-steps",
            "1",
            "--gif",
            "{tmp}",
        ],
    ),
    ("demo", ["--checkpoint", "{tmp}/missing.npz"]),
    ("demo", ["--arena", "nowhere"]),
    ("demo", ["--shield", "predictive", "--learner", "random"]),
    ("demo", ["--learner", "random", "--checkpoint", "{file}"]),
    ("soak", ["--steps", "0"]),
    ("soak", ["--seed", "-1"]),
    ("soak", ["--planning-steps", "zero"]),
    ("worlds", ["--seeds", "0"]),
    ("worlds", ["--only", "moon"]),
    ("worlds", ["--only", "cliff", "--out", "{file}"]),
    ("bench", ["--section", "nope"]),
    ("bench", ["--out", "{tmp}", "--section", "dyna-q-training"]),
    ("bench", ["--bogus"]),
]


@pytest.mark.parametrize("command, argv", BAD_OPTIONS, ids=[f"{c} {' '.join(a)}" for c, a in BAD_OPTIONS])
def test_bad_command_line_options_are_usage_errors(command, argv, tmp_path, monkeypatch, capsys):
    import importlib

    work = tmp_path / "work"
    work.mkdir()
    a_file = tmp_path / "a-file"
    a_file.write_text("not a directory, not a checkpoint\n")
    monkeypatch.chdir(work)
    argv = [a.format(tmp=work, file=a_file) for a in argv]
    if command in ("train", "worlds") and "--out" not in argv:
        argv += ["--out", str(work / "out")]
    if command == "bench" and "--out" not in argv:
        argv += ["--out", str(work / "bench.json")]
    module = importlib.import_module(f"shieldgame.scripts.{command}")
    with pytest.raises(SystemExit) as exc:
        module.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "usage:" in err and "error:" in err and "Traceback" not in err
    assert list(work.iterdir()) == [], "nothing may be written by a refused command"
    assert a_file.read_text() == "not a directory, not a checkpoint\n"


def test_demo_reports_a_checkpoint_that_does_not_fit(tmp_path, capsys):
    """A file that exists but is no checkpoint is found after parsing: exit status 2 and the reason, no traceback."""
    from shieldgame.scripts import demo

    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"PK\x03\x04 truncated")
    assert demo.main(["--checkpoint", str(bad), "--delay", "0", "--max-steps", "1"]) == 2
    err = capsys.readouterr().err
    assert "not a readable checkpoint" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.npz"]
