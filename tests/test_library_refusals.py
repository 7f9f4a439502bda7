"""Caller-supplied objects the library refuses by name, before any work (or before the world moves).

* a k-learner game over a controller without a fingerprint, and an enforcing
  game whose controller allows a move the world's own step rule collides on;
* a small checkpoint that declares a huge array;
* a torch module that returns no tensor, or lives on the meta device;
* ``ShieldedEnv.reset`` options that are not a dict, and bools where an
  integer (a seed, an action) or a flag belongs.
"""

from __future__ import annotations

import json
import tracemalloc

import numpy as np
import pytest
import torch

from shieldgame import PreconditionError, arenas
from shieldgame.agents.adapters import TorchQAdapter
from shieldgame.agents.checkpoint import CheckpointError
from shieldgame.agents.dyna_q import DynaQ
from shieldgame.arenas import DOWN, STOP, MultiGridArena
from shieldgame.arenas.base import boolean
from shieldgame.encoding import Encoding
from shieldgame.game import raw_env
from shieldgame.joint_controller import CentralizedController, FactoredController
from shieldgame.multi_game import raw_multi_env
from shieldgame.shielded_env import ShieldedEnv

# Two learners in a row between hazards (X): learner 0 starts at cell 5, "down" enters a hazard.
BAY = """
XX.XX
1b.a2
XXXXX
"""


# ---------------------------------------------------------------------------
# the k-learner game
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("cls", [CentralizedController, FactoredController])
@pytest.mark.parametrize("fingerprint", [None, "missing", 7])
def test_a_joint_controller_without_a_fingerprint_is_refused(cls, fingerprint):
    world = MultiGridArena(BAY, max_steps=40)
    controller = cls.for_arena(MultiGridArena(BAY.replace("X", "."), max_steps=40))  # same size, no hazards
    if fingerprint == "missing":
        del controller.fingerprint
    else:
        controller.fingerprint = fingerprint
    with pytest.raises(ValueError, match="no fingerprint"):
        raw_multi_env(world, controller=controller)


def test_an_enforcing_game_checks_the_move_before_the_world_moves():
    """A controller that claims this world's fingerprint but knows no hazards: its (down, stop) is refused unexecuted."""
    world = MultiGridArena(BAY, max_steps=40)
    liar = CentralizedController.for_arena(MultiGridArena(BAY.replace("X", "."), max_steps=40))
    liar.fingerprint = world.fingerprint
    game = raw_multi_env(world, controller=liar)
    game.reset()
    before = (world.state, world.t)
    assert before == ((5, 9), 0)
    # the world's own rule says learner 0 collides (an independent check of the move)
    assert world.joint_step((5, 9), (DOWN, STOP), 0)[1][0]
    for action in (DOWN, STOP, DOWN):
        game.step(action)  # proposals, then shield 0's answer: each in its (wrong) mask
    with pytest.raises(PreconditionError, match="would collide.*not executed"):
        game.step(STOP)
    assert (world.state, world.t) == before and game.cycles == 0


# ---------------------------------------------------------------------------
# checkpoints
# ---------------------------------------------------------------------------
def test_a_small_checkpoint_declaring_a_huge_array_is_refused_before_decompressing(tmp_path):
    """64 MiB of zeros compress to a small file; the arena's (36, 5) refuses the declared shape from its header."""
    big = np.zeros((2048, 4096), dtype=np.float64)
    small = {
        "model_next_state": np.full((1, 1), -1, dtype=np.int64),
        "model_reward": np.zeros((1, 1)),
        "model_terminal": np.zeros((1, 1), dtype=bool),
    }
    arrays = {"q": big, **small}
    meta = {
        "format_version": 1,
        "kind": "dyna-q",
        "arena_name": None,
        "config": {},
        "shapes": {k: list(v.shape) for k, v in arrays.items()},
        "extra": {},
    }
    path = tmp_path / "bomb.npz"
    np.savez_compressed(path, __meta__=np.array(json.dumps(meta)), **arrays)
    del big, arrays
    assert path.stat().st_size < 2**20  # the file is small, what it declares is not
    arena = arenas.make("paper-gate")
    tracemalloc.start()
    try:
        with pytest.raises(CheckpointError, match=r"q has shape \(2048, 4096\), expected \(36, 5\)"):
            DynaQ.load(path, arena=arena)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 8 * 2**20, f"{peak / 2**20:.1f} MiB allocated while refusing the checkpoint"


def test_declared_training_state_shapes_are_checked_before_decompressing(tmp_path):
    learner = DynaQ(36, 5)
    path = tmp_path / "ok.npz"
    learner.save(path)
    assert DynaQ.load(path, arena=arenas.make("paper-gate")).q.shape == (36, 5)
    with np.load(path) as stored:
        arrays = {k: stored[k] for k in stored.files if k != "__meta__"}
        meta = json.loads(str(stored["__meta__"]))
    arrays["planning_pairs"] = np.zeros(36 * 5 + 1, dtype=np.int64)
    meta["shapes"]["planning_pairs"] = [36 * 5 + 1]
    np.savez(path, __meta__=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(CheckpointError, match="planning_pairs has shape"):
        DynaQ.load(path)


# ---------------------------------------------------------------------------
# the torch adapter
# ---------------------------------------------------------------------------
class _Returns(torch.nn.Module):
    def __init__(self, value):
        super().__init__()
        self.value = value
        self.layer = torch.nn.Linear(1, 5)

    def forward(self, obs):
        return self.value(obs) if callable(self.value) else self.value


@pytest.mark.parametrize(
    "value",
    [lambda obs: np.zeros((len(obs), 5)), lambda obs: [[0.0] * 5] * len(obs), None, 3.0],
    ids=["numpy", "list", "None", "float"],
)
def test_a_module_that_returns_no_tensor_is_named(value):
    adapter = TorchQAdapter(_Returns(value), Encoding("index", 36), n_actions=5)
    with pytest.raises(TypeError, match="must return a torch.Tensor of Q-values, got"):
        adapter.q_values(np.arange(3))


def test_a_module_on_the_meta_device_is_refused():
    with torch.device("meta"):
        module = torch.nn.Linear(1, 5)
    with pytest.raises(ValueError, match="meta device"):
        TorchQAdapter(module, Encoding("index", 36), n_actions=5)
    on_meta = TorchQAdapter(
        _Returns(lambda obs: torch.zeros((len(obs), 5), device="meta")), Encoding("index", 36), n_actions=5
    )
    with pytest.raises(ValueError, match="meta device"):
        on_meta.q_values(np.arange(2))


# ---------------------------------------------------------------------------
# the shielded view: options and bools
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("options", ["string", 5, ["start", 9], b"x"])
def test_reset_options_must_be_a_dict(options):
    env = ShieldedEnv("paper-gate")
    with pytest.raises(TypeError, match="options must be a dict"):
        env.reset(options=options)
    assert env.reset(options={"start": 9})[1]["state"] == 9


@pytest.mark.parametrize("flag", [True, np.True_])
def test_python_and_numpy_bools_are_read_alike(flag):
    """A bool is no seed (refused, whichever kind); as an action both kinds are 1, as the wrapped env reads them."""
    env = ShieldedEnv("paper-gate")
    with pytest.raises(ValueError, match="seed must be an integer"):
        env.reset(seed=flag)
    env.reset(seed=np.int64(3), options={"start": 3})
    assert env.step(flag)[4]["proposed"] == 1
    game = raw_env(arenas.make("paper-gate", phase="test"))
    with pytest.raises(ValueError, match="seed must be an integer"):
        game.reset(seed=flag)
    game.reset(seed=np.int64(0), options={"start": 3})
    game.step(flag)
    assert game.proposed == 1


@pytest.mark.parametrize("flag, expected", [(True, True), (np.True_, True), (False, False), (np.False_, False)])
def test_flags_accept_python_and_numpy_bools(flag, expected):
    assert boolean(flag, "flag") is expected
    env = ShieldedEnv("paper-gate", time=flag)
    assert (env.encoding.time_bound is not None) is expected
    game = raw_multi_env(MultiGridArena(BAY, max_steps=40), enforce_safety=flag)
    assert game.enforce_safety is expected


@pytest.mark.parametrize("bad", [1, 0, "yes", None, 1.0])
def test_flags_refuse_ints_and_strings(bad):
    with pytest.raises(TypeError, match="must be a bool"):
        ShieldedEnv("paper-gate", time=bad)
    with pytest.raises(TypeError, match="enforce_safety must be a bool"):
        raw_multi_env(MultiGridArena(BAY, max_steps=40), enforce_safety=bad)


def test_a_torch_checkpoint_with_compressed_entries_is_refused_unread(tmp_path):
    """torch.save stores its entries; a deflated one (32 MiB of zeros in a small file) is refused from the directory."""
    import zipfile

    from shieldgame.agents.checkpoint import load_torch, save_torch

    plain = tmp_path / "plain.pt"
    save_torch(plain, kind="qnetwork", arena_name=None, config={}, state_dict={"x": torch.zeros(2**23)})
    assert load_torch(plain, kind="qnetwork")[1]["x"].shape == (2**23,)  # what torch.save wrote loads
    packed = tmp_path / "packed.pt"
    with zipfile.ZipFile(plain) as source, zipfile.ZipFile(packed, "w", compression=zipfile.ZIP_DEFLATED) as out:
        for info in source.infolist():
            out.writestr(info.filename, source.read(info.filename))
    assert packed.stat().st_size < 2**20
    with pytest.raises(CheckpointError, match="compressed"):
        load_torch(packed, kind="qnetwork")
