"""Durable training: an interrupted run resumes from its last checkpoint and ends bit-identical.

``scripts/train.py --checkpoint-every E`` writes the checkpoint (with the
learner's PRNG state, the planning list's order and the episodes done) every
E episodes; ``--resume`` continues from it. The result must equal, bit for bit,
an uninterrupted run with the same seed that wrote no intermediate checkpoints
at all: Q-table, sample model, planning order, PRNG state, counters, curves.
Interruptions are real (a subprocess killed with SIGKILL right after a
checkpoint) and simulated (an exception out of the n-th checkpoint write).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from shieldgame import arenas
from shieldgame.agents import checkpoint
from shieldgame.agents.checkpoint import CheckpointError
from shieldgame.agents.dyna_q import DynaQ, DynaQConfig, QLearning
from shieldgame.scripts import train

ROOT = Path(__file__).resolve().parents[2]
EPISODES = 120
EVERY = 30


def _argv(out: Path, learner: str = "dyna-q", *extra: str) -> list[str]:
    return [
        "--learner",
        learner,
        "--arena",
        "paper-gate",
        "--episodes",
        str(EPISODES),
        "--seed",
        "3",
        "--out",
        str(out),
        "--no-progress",
        *extra,
    ]


def _checkpoint(out: Path, learner: str = "dyna-q") -> Path:
    return out / f"{learner}-paper-gate-train-seed3.npz"


def assert_same_learner(a: DynaQ, b: DynaQ) -> None:
    assert a.q.tobytes() == b.q.tobytes()
    for (name, x), y in zip(a.model.to_arrays().items(), b.model.to_arrays().values()):
        assert x.tobytes() == y.tobytes(), name
    n = int(a._n_pairs[0])
    assert n == int(b._n_pairs[0]) and np.array_equal(a._pairs[:n], b._pairs[:n])
    assert a._rng.tobytes() == b._rng.tobytes()
    assert (a.env_steps, a.updates, a.trained_phase) == (b.env_steps, b.updates, b.trained_phase)
    ca, cb = a.resume_state["curves"], b.resume_state["curves"]
    assert sorted(ca) == sorted(cb) == ["returns", "steps"]
    for key in ca:
        assert ca[key].tobytes() == cb[key].tobytes()


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict[str, DynaQ]:
    """Uninterrupted runs without intermediate checkpoints (what a resumed run must reproduce)."""
    out = tmp_path_factory.mktemp("uninterrupted")
    refs = {}
    for learner in ("dyna-q", "q-learning"):
        assert train.main(_argv(out, learner)) == 0
        cls = DynaQ if learner == "dyna-q" else QLearning
        refs[learner] = cls.load(_checkpoint(out, learner))
    return refs


def test_a_killed_subprocess_resumes_to_the_same_result(tmp_path: Path, reference) -> None:
    out = tmp_path / "run"
    env = {**os.environ, train._KILL_AFTER_ENV: "2", "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(
        [sys.executable, "-m", "shieldgame.scripts.train", *_argv(out, "dyna-q", "--checkpoint-every", str(EVERY))],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    # killed after the second checkpoint: only that checkpoint exists (no curve, no temporary file)
    assert sorted(p.name for p in out.iterdir()) == [_checkpoint(out).name]
    interrupted = DynaQ.load(_checkpoint(out))
    assert interrupted.resume_state["progress"]["episodes_done"] == 2 * EVERY
    assert interrupted.q.tobytes() != reference["dyna-q"].q.tobytes()  # it really stopped early

    assert train.main(_argv(out, "dyna-q", "--checkpoint-every", str(EVERY), "--resume")) == 0
    resumed = DynaQ.load(_checkpoint(out))
    assert resumed.resume_state["progress"]["episodes_done"] == EPISODES
    assert_same_learner(resumed, reference["dyna-q"])
    assert (out / f"{_checkpoint(out).stem}-curve.png").is_file()


class Interrupted(Exception):
    pass


@pytest.mark.parametrize("learner", ["dyna-q", "q-learning"])
@pytest.mark.parametrize("stops", [[1], [3], [1, 1]])
def test_simulated_interruptions_resume_to_the_same_result(tmp_path, monkeypatch, reference, learner, stops) -> None:
    """An exception out of the n-th checkpoint write (after it landed), possibly again in the resumed run."""
    real_save = train._save
    out = tmp_path / "run"
    argv = _argv(out, learner, "--checkpoint-every", str(EVERY))
    for i, n in enumerate(stops):
        calls = []

        def failing_save(*args, **kwargs):
            real_save(*args, **kwargs)
            calls.append(1)
            if len(calls) == n:
                raise Interrupted

        monkeypatch.setattr(train, "_save", failing_save)
        with pytest.raises(Interrupted):
            train.main(argv + (["--resume"] if i else []))
    monkeypatch.setattr(train, "_save", real_save)
    assert train.main(argv + ["--resume"]) == 0
    cls = DynaQ if learner == "dyna-q" else QLearning
    assert_same_learner(cls.load(_checkpoint(out, learner)), reference[learner])


def test_resume_without_a_checkpoint_starts_from_scratch(tmp_path, reference, capsys) -> None:
    assert train.main(_argv(tmp_path, "dyna-q", "--resume")) == 0
    assert "no checkpoint" in capsys.readouterr().out
    assert_same_learner(DynaQ.load(_checkpoint(tmp_path)), reference["dyna-q"])


def test_resuming_a_finished_run_changes_nothing(tmp_path, reference) -> None:
    assert train.main(_argv(tmp_path)) == 0
    assert train.main(_argv(tmp_path, "dyna-q", "--resume")) == 0
    assert_same_learner(DynaQ.load(_checkpoint(tmp_path)), reference["dyna-q"])


@pytest.mark.parametrize("change, what", [(["--planning-steps", "3"], "config"), (["--episodes", "90"], "episodes")])
def test_resume_with_other_options_is_refused(tmp_path, capsys, change, what) -> None:
    argv = _argv(tmp_path, "dyna-q", "--checkpoint-every", str(EVERY))
    assert train.main(argv) == 0
    before = _checkpoint(tmp_path).read_bytes()
    new = list(argv)
    for flag, value in zip(change[::2], change[1::2]):
        if flag in new:
            new[new.index(flag) + 1] = value
        else:
            new += [flag, value]
    with pytest.raises(SystemExit) as exc:
        train.main(new + ["--resume"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "cannot resume" in err and what in err and "Traceback" not in err
    assert _checkpoint(tmp_path).read_bytes() == before  # nothing overwritten


def _write_old_style(path: Path, learner: DynaQ) -> None:
    """A checkpoint as written before the training state existed (format version 1 too)."""
    checkpoint.save_npz(
        path,
        kind=learner.kind,
        arena_name=learner.arena_name,
        config=learner.config.to_dict(),
        arrays={"q": learner.q, **learner.model.to_arrays()},
        extra={"env_steps": learner.env_steps, "updates": learner.updates, "trained_phase": "train"},
    )


def test_an_old_checkpoint_still_loads_but_cannot_be_resumed(tmp_path, capsys) -> None:
    arena = arenas.make("paper-gate", phase="train")
    learner = DynaQ.for_arena(arena, seed=3)
    learner.train(arena, episodes=20)
    path = _checkpoint(tmp_path)
    _write_old_style(path, learner)
    old = DynaQ.load(path, arena=arena)  # deployment use keeps working
    assert old.q.tobytes() == learner.q.tobytes() and old.resume_state is None
    assert int(old._n_pairs[0]) == len(learner.model)
    with pytest.raises(SystemExit) as exc:
        train.main(_argv(tmp_path, "dyna-q", "--resume"))
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "has no training progress" in err and "Traceback" not in err


def test_save_load_continue_is_bit_identical_in_the_api() -> None:
    """Below the script: train, save, load, train on == train without stopping (both driving paths)."""
    arena = arenas.make("paper-obstacle", phase="train")
    config = DynaQConfig(planning_steps=5)
    whole = DynaQ.for_arena(arena, config, seed=11)
    whole.train(arena, seed=11, episodes=60)
    first = DynaQ.for_arena(arena, config, seed=11)
    first.train(arena, seed=11, episodes=25)
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "half.npz"
        first.save(path)
        second = DynaQ.load(path, arena=arena)
    second.train(arena, episodes=35)
    assert second.q.tobytes() == whole.q.tobytes()
    assert second._rng.tobytes() == whole._rng.tobytes()
    # the protocol path continues the same stream too
    obs = {"observation": 3, "action_mask": np.ones(5, dtype=np.int8)}
    assert [whole.act(obs) for _ in range(50)] == [second.act(obs) for _ in range(50)]


def test_inconsistent_training_state_is_refused(tmp_path) -> None:
    arena = arenas.make("paper-gate", phase="train")
    learner = DynaQ.for_arena(arena, seed=0)
    learner.train(arena, episodes=10)
    path = tmp_path / "bad.npz"
    meta, arrays = None, None
    learner.save(path)
    meta, arrays = checkpoint.load_npz(path)
    for broken in (
        {"planning_pairs": arrays["planning_pairs"][:-1]},  # a pair missing from the list
        {"rng_state": np.zeros(2, dtype=np.uint64)},
        {"rng_state": None},
    ):
        payload = {**arrays, **broken}
        payload = {k: v for k, v in payload.items() if v is not None}
        checkpoint.save_npz(
            path,
            kind=meta["kind"],
            arena_name=meta["arena_name"],
            config=meta["config"],
            arrays=payload,
            extra=meta["extra"],
        )
        with pytest.raises(CheckpointError, match="planning_pairs|rng_state"):
            DynaQ.load(path)


def test_checkpoint_files_get_the_usual_permissions(tmp_path) -> None:
    """mkstemp's private 0600 is not kept: the file gets the mode open() would give it."""
    mask = os.umask(0o022)
    try:
        path = tmp_path / "q.npz"
        DynaQ(4, 5).save(path)
        assert path.stat().st_mode & 0o777 == 0o644
    finally:
        os.umask(mask)


# -- the Q-network ---------------------------------------------------------------------
def _torch_state(learner) -> dict:
    return {
        **{f"q.{k}": v for k, v in learner.q_network.state_dict().items()},
        **{f"target.{k}": v for k, v in learner.target_network.state_dict().items()},
        **{f"adam.{i}.{k}": v for i, s in learner.optimizer.state_dict()["state"].items() for k, v in s.items()},
    }


def test_qnetwork_save_load_continue_is_bit_identical() -> None:
    """Weights, target network, Adam state, replay buffer and generator all come back."""
    torch = pytest.importorskip("torch")
    import tempfile

    from shieldgame.agents.qnetwork import QNetwork

    arena = arenas.make("paper-gate", phase="train")
    kw = dict(hidden=(8,), learning_starts=16, batch_size=8, target_network_frequency=10, max_steps=25)
    whole = QNetwork.for_arena(arena, seed=4, **kw)
    whole.train(arena, seed=4, episodes=10)
    first = QNetwork.for_arena(arena, seed=4, **kw)
    first.train(arena, seed=4, episodes=4)
    assert first.updates > 0  # it stops with Adam state and a part-filled buffer to restore
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "half.pt"
        first.save(path)
        second = QNetwork.load(path, arena=arena)
    assert second.resume_state is not None and len(second.buffer) == len(first.buffer)
    second.train(arena, episodes=6)
    a, b = _torch_state(whole), _torch_state(second)
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key
    assert (whole.global_step, whole.updates) == (second.global_step, second.updates)
    assert whole.model.next_state.tobytes() == second.model.next_state.tobytes()
    assert whole.rng.bit_generator.state == second.rng.bit_generator.state


def test_qnetwork_training_resumes_through_the_script(tmp_path, monkeypatch) -> None:
    torch = pytest.importorskip("torch")
    from shieldgame.agents.qnetwork import QNetwork

    def argv(out, *extra):
        return [
            "--learner",
            "qnetwork",
            "--arena",
            "paper-gate",
            "--episodes",
            "30",
            "--seed",
            "1",
            "--out",
            str(out),
            "--no-progress",
            *extra,
        ]

    path = "qnetwork-paper-gate-train-seed1.pt"
    assert train.main(argv(tmp_path / "whole")) == 0
    real_save = train._save
    calls = []

    def failing_save(*args, **kwargs):
        real_save(*args, **kwargs)
        calls.append(1)
        if len(calls) == 2:
            raise Interrupted

    monkeypatch.setattr(train, "_save", failing_save)
    with pytest.raises(Interrupted):
        train.main(argv(tmp_path / "cut", "--checkpoint-every", "10"))
    monkeypatch.setattr(train, "_save", real_save)
    assert QNetwork.load(tmp_path / "cut" / path).resume_state["progress"]["episodes_done"] == 20
    assert train.main(argv(tmp_path / "cut", "--checkpoint-every", "10", "--resume")) == 0
    whole, resumed = QNetwork.load(tmp_path / "whole" / path), QNetwork.load(tmp_path / "cut" / path)
    assert whole.updates > 0
    a, b = _torch_state(whole), _torch_state(resumed)
    for key in a:
        assert torch.equal(a[key], b[key]), key
    for key in ("returns", "steps"):
        assert whole.resume_state["curves"][key].tobytes() == resumed.resume_state["curves"][key].tobytes()
