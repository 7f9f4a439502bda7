"""Determinism: the same seed gives the same trajectories, Q-tables and network weights, bit for bit.

Two runs with one seed must agree on everything but wall-clock timings: every
field of every ``play()`` record (and the shield's diagnostics), the Dyna-Q and
Q-learning Q-tables and sample models (whether trained by the compiled loop or
step by step in the game), the Q-network's state dicts (online and target
networks, optimizer), and a soak summary. A different seed must change the
result (so these tests can fail), and a fresh interpreter with another hash
seed must give the same digest (no dependence on set or dict iteration order).
(``scripts/reproduce.py --jobs 1`` vs ``--jobs 4`` is covered with that script.)
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import pytest

import shieldgame
from shieldgame import SafetyController, arenas, play
from shieldgame.agents import make_learner, make_shield

ROOT = Path(__file__).resolve().parents[2]
TIMING = ("learner_seconds", "shield_seconds")


def untimed(trace) -> list[dict]:
    """The records without their wall-clock fields (everything else must repeat exactly)."""
    out = []
    for record in trace:
        d = asdict(record)
        for key in TIMING:
            d.pop(key)
        d["diagnostics"] = {k: v for k, v in d["diagnostics"].items() if k != "seconds"}
        out.append(d)
    return out


def shielded_run(
    seed: int, shield: str = "predictive", learner_name: str = "dyna-q", *, learning: bool = True, wrapped: bool = False
):
    """Train in the gate arena's training phase, then play the test phase shielded (learning on, if asked)."""
    train_arena = arenas.make("paper-gate", phase="train")
    learner = make_learner(learner_name, train_arena, seed=seed)
    if hasattr(learner, "train"):
        learner.train(train_arena, seed=seed, episodes=60)
        learner.training = learning
    deploy = arenas.make("paper-gate", phase="test")
    controller = SafetyController.for_arena(deploy)
    if shield == "predictive":
        player = make_shield("predictive", controller, learner, horizon=1, planning_steps=200, seed=seed)
    else:
        player = make_shield(shield, controller, learner)
    make = shieldgame.env if wrapped else shieldgame.raw_env
    trace = play(
        make(deploy, controller=controller),
        {"learner": learner, "shield": player},
        episodes=4,
        seed=seed,
        max_cycles=40,
    )
    return trace, learner


@pytest.mark.parametrize(
    "shield, learner_name, wrapped",
    [
        ("predictive", "dyna-q", False),
        ("predictive", "q-learning", True),
        ("fallback", "random", True),
        ("fallback", "adversarial", False),
    ],
)
def test_play_traces_repeat_exactly(shield, learner_name, wrapped):
    a, la = shielded_run(5, shield, learner_name, wrapped=wrapped)
    b, lb = shielded_run(5, shield, learner_name, wrapped=wrapped)
    assert len(a) > 20
    assert untimed(a) == untimed(b)
    if hasattr(la, "q"):  # learning during play (shielded learning) repeats too
        assert la.q.tobytes() == lb.q.tobytes()
        assert la.model.next_state.tobytes() == lb.model.next_state.tobytes()


def test_a_predictive_trace_plans_and_another_seed_changes_it():
    a, _ = shielded_run(5)
    c, _ = shielded_run(6)
    assert any(r.diagnostics.get("planned") for r in a)  # the planning phase's draws are part of what repeats
    assert untimed(a) != untimed(c)


@pytest.mark.parametrize("name", ["dyna-q", "q-learning"])
def test_tabular_q_tables_and_models_repeat(name):
    arena = arenas.make("paper-obstacle", phase="train")
    runs = []
    for seed in (9, 9, 10):
        learner = make_learner(name, arena, seed=seed)
        learner.train(arena, seed=seed, episodes=150)
        runs.append((learner.q.tobytes(), *(v.tobytes() for v in learner.model.to_arrays().values())))
    assert runs[0] == runs[1]
    assert runs[0][0] != runs[2][0]


def test_protocol_path_learning_repeats():
    """Dyna-Q learning step by step inside the shield game (its act/observe path), twice."""

    def run(seed):
        arena = arenas.make("paper-obstacle", phase="test")
        learner = make_learner("dyna-q", arena, seed=seed, planning_steps=5)
        game = shieldgame.raw_env(arena)
        trace = play(
            game,
            {"learner": learner, "shield": make_shield("fallback", game.controller)},
            episodes=3,
            seed=seed,
            max_cycles=80,
        )
        return untimed(trace), learner.q.tobytes()

    assert run(2) == run(2)
    assert run(2) != run(3)


def test_qnetwork_state_dicts_repeat():
    torch = pytest.importorskip("torch")
    from shieldgame.agents.qnetwork import QNetwork

    arena = arenas.make("paper-gate", phase="train")

    def run(seed):
        learner = QNetwork.for_arena(
            arena,
            seed=seed,
            episodes=3,
            hidden=(8,),
            learning_starts=16,
            batch_size=8,
            target_network_frequency=10,
            max_steps=25,
        )
        learner.train(arena, seed=seed)
        return {
            **{f"q.{k}": v for k, v in learner.q_network.state_dict().items()},
            **{f"target.{k}": v for k, v in learner.target_network.state_dict().items()},
            **{f"adam.{i}.{k}": v for i, s in learner.optimizer.state_dict()["state"].items() for k, v in s.items()},
        }, learner.model.next_state.tobytes()

    (a, ma), (b, mb), (c, _) = run(1), run(1), run(2)
    assert a.keys() == b.keys() and any(k.startswith("adam.") for k in a)  # gradient steps were taken
    for key in a:
        assert torch.equal(a[key], b[key]), key
    assert ma == mb
    assert not all(torch.equal(a[k], c[k]) for k in a if k.startswith("q."))


def test_soak_summaries_repeat():
    from shieldgame.scripts import soak

    def run(seed):
        s = soak.run_soak(1500, seed=seed, steps_per_map=250, planning_steps=5)
        s.pop("seconds")
        return s

    a = run(4)
    assert a == run(4)
    assert a != run(5)


_DIGEST = """
import hashlib, sys
sys.path.insert(0, {root!r})
from tests.shieldgame.test_determinism import shielded_run, untimed
trace, learner = shielded_run(5)
h = hashlib.sha256(repr(untimed(trace)).encode())
h.update(learner.q.tobytes())
print(h.hexdigest())
"""


def test_a_fresh_interpreter_with_another_hash_seed_agrees():
    trace, learner = shielded_run(5)
    h = hashlib.sha256(repr(untimed(trace)).encode())
    h.update(learner.q.tobytes())
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    out = subprocess.run(
        [sys.executable, "-c", _DIGEST.format(root=str(ROOT))],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == h.hexdigest()


def test_train_script_outputs_repeat(tmp_path):
    """``shieldgame train`` twice with one seed: the same checkpoint contents and the same curve, byte for byte."""
    from shieldgame.agents import checkpoint
    from shieldgame.scripts import train

    outs = []
    for run in ("a", "b", "c"):
        seed = "2" if run != "c" else "3"
        assert (
            train.main(
                [
                    "--learner",
                    "q-learning",
                    "--arena",
                    "paper-gate",
                    "--episodes",
                    "40",
                    "--seed",
                    seed,
                    "--out",
                    str(tmp_path / run),
                    "--no-progress",
                ]
            )
            == 0
        )
        stem = tmp_path / run / f"q-learning-paper-gate-train-seed{seed}"
        meta, arrays = checkpoint.load_npz(stem.with_suffix(".npz"))
        outs.append(
            (
                json.dumps(meta, sort_keys=True),
                {k: v.tobytes() for k, v in arrays.items()},
                Path(f"{stem}-curve.png").read_bytes(),
            )
        )
    assert outs[0] == outs[1]
    assert outs[0][1]["q"] != outs[2][1]["q"]
