"""Checkpoints: round trips, atomic writes, and clear errors for files that do not fit."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from shieldgame import arenas
from shieldgame.agents import checkpoint
from shieldgame.agents.checkpoint import CheckpointError
from shieldgame.agents.dyna_q import DynaQ, DynaQConfig, QLearning


@pytest.fixture(scope="module")
def trained() -> DynaQ:
    arena = arenas.make("paper-obstacle", phase="train")
    learner = DynaQ.for_arena(arena, DynaQConfig(planning_steps=5), seed=0)
    learner.train(arena, episodes=200)
    return learner


def test_round_trip_keeps_everything(trained: DynaQ, tmp_path) -> None:
    path = tmp_path / "dq.npz"
    trained.save(path)
    loaded = DynaQ.load(path, arena=arenas.make("paper-obstacle", phase="test"))  # train -> test is the use case
    assert loaded.q.tobytes() == trained.q.tobytes()
    assert loaded.config == trained.config
    assert loaded.arena_name == "paper-obstacle" and loaded.trained_phase == "train"
    for mine, theirs in zip(loaded.model.to_arrays().values(), trained.model.to_arrays().values()):
        assert np.array_equal(mine, theirs)
    assert (loaded.env_steps, loaded.updates) == (trained.env_steps, trained.updates)
    # the loaded learner plans from the restored model
    assert loaded._n_pairs[0] == len(trained.model)


def test_a_bare_file_name_is_kept(trained: DynaQ, tmp_path) -> None:
    path = tmp_path / "checkpoint"
    trained.save(path)
    assert path.is_file() and not (tmp_path / "checkpoint.npz").exists()
    assert DynaQ.load(path).q.tobytes() == trained.q.tobytes()


def test_wrong_arena_is_refused(trained: DynaQ, tmp_path) -> None:
    path = tmp_path / "dq.npz"
    trained.save(path)
    with pytest.raises(CheckpointError, match="paper-obstacle.*paper-gate"):
        DynaQ.load(path, arena=arenas.make("paper-gate"))
    with pytest.raises(CheckpointError, match="arena"):
        DynaQ.load(path, arena_name="elsewhere")


def test_wrong_shape_is_refused(tmp_path) -> None:
    path = tmp_path / "small.npz"
    DynaQ(36, 5).save(path)  # unnamed: only the shape can tell
    with pytest.raises(CheckpointError, match=r"shape \(36, 5\), expected \(49, 5\)"):
        DynaQ.load(path, arena=arenas.make("paper-obstacle"))


def test_wrong_learner_kind_is_refused(trained: DynaQ, tmp_path) -> None:
    path = tmp_path / "dq.npz"
    trained.save(path)
    with pytest.raises(CheckpointError, match="'dyna-q', expected 'q-learning'"):
        QLearning.load(path)


def test_other_format_version_is_refused(trained: DynaQ, tmp_path, monkeypatch) -> None:
    path = tmp_path / "future.npz"
    monkeypatch.setattr(checkpoint, "FORMAT_VERSION", 99)
    trained.save(path)
    monkeypatch.undo()
    with pytest.raises(CheckpointError, match="version 99"):
        DynaQ.load(path)


@pytest.mark.parametrize("keep", [0, 10, 200, -50])
def test_truncated_files_raise_a_clear_error(trained: DynaQ, tmp_path, keep: int) -> None:
    path = tmp_path / "dq.npz"
    trained.save(path)
    data = path.read_bytes()
    path.write_bytes(data[:keep] if keep >= 0 else data[:keep])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        DynaQ.load(path)


def test_garbage_and_foreign_npz_raise_clear_errors(tmp_path) -> None:
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(os.urandom(2000))
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        DynaQ.load(garbage)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, q=np.zeros((3, 5)))
    with pytest.raises(CheckpointError, match="not a shieldgame checkpoint"):
        DynaQ.load(foreign)
    with pytest.raises(FileNotFoundError):
        DynaQ.load(tmp_path / "missing.npz")


def test_tampered_shapes_are_caught(tmp_path) -> None:
    path = tmp_path / "bad.npz"
    meta = {
        "format_version": checkpoint.FORMAT_VERSION,
        "kind": "dyna-q",
        "arena_name": None,
        "config": DynaQConfig().to_dict(),
        "shapes": {"q": [4, 5]},
        "extra": {},
    }
    np.savez(
        path,
        q=np.zeros((4, 5)),
        model_next_state=np.full((3, 5), -1),
        model_reward=np.zeros((4, 5)),
        model_terminal=np.zeros((4, 5), bool),
        __meta__=np.array(json.dumps(meta)),
    )
    with pytest.raises(CheckpointError, match="model_next_state"):
        DynaQ.load(path)


def test_atomic_write_leaves_the_old_file_when_writing_fails(trained: DynaQ, tmp_path) -> None:
    path = tmp_path / "dq.npz"
    trained.save(path)
    before = path.read_bytes()

    def failing(handle) -> None:
        handle.write(b"half a checkpoint")
        raise RuntimeError("power cut")

    with pytest.raises(RuntimeError, match="power cut"):
        checkpoint.atomic_write(path, failing)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dq.npz"]  # no temporary file left behind


def test_torch_checkpoint_checks(tmp_path) -> None:
    pytest.importorskip("torch")
    from shieldgame.agents.qnetwork import QNetwork

    arena = arenas.make("paper-gate")
    learner = QNetwork.for_arena(arena, seed=0)
    path = tmp_path / "q.pt"
    learner.save(path)
    loaded = QNetwork.load(path, arena=arena)
    assert np.array_equal(loaded.q_values(np.arange(36)), learner.q_values(np.arange(36)))
    with pytest.raises(CheckpointError, match="paper-gate"):
        QNetwork.load(path, arena=arenas.make("paper-obstacle"))
    with pytest.raises(CheckpointError, match="'qnetwork', expected 'dyna-q'"):
        checkpoint.load_torch(path, kind="dyna-q")
    path.write_bytes(path.read_bytes()[:300])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        QNetwork.load(path)
