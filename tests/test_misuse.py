"""Misuse, as a hostile user tries it: each bad option or file is refused up front with a one-line reason.

Every reproducer of the misuse list in docs/guarantees.md is here: huge counts,
non-finite delays, output paths that cannot hold the results, map files that
are not text or not files, worlds whose tables would not fit the memory
budget, and checkpoints that are malformed, oversized or from an interrupted run.
"""

from __future__ import annotations

import importlib
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from shieldgame import arenas
from shieldgame.agents import checkpoint
from shieldgame.agents.checkpoint import CheckpointError
from shieldgame.agents.dyna_q import DynaQ
from shieldgame.arenas.budget import BUDGET_ENV, MemoryBudgetError, check_time_tables, parse_size
from shieldgame.arenas.catalog import map_path
from shieldgame.arenas.map_format import parse_map

GATE_TEST = map_path("paper-gate", "test").read_text()


def _refused(command: str, argv: list[str], capsys) -> str:
    """Run ``shieldgame <command> argv``: it must exit 2 with one error line naming the command; returns the line."""
    module = importlib.import_module(f"shieldgame.scripts.{command}")
    with pytest.raises(SystemExit) as exc:
        module.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if "error:" in line]
    assert len(lines) == 1 and lines[0].startswith(f"shieldgame {command}: error: "), err
    return lines[0]


# -- counts that would allocate terabytes, overflow int64, or never end ------------------
HUGE = [
    ("train", ["--episodes", str(10**12)], "--episodes"),
    ("train", ["--episodes", "2000000000"], "learning curves"),
    ("train", ["--planning-steps", str(10**12)], "--planning-steps"),
    ("train", ["--planning-steps", str(2**63)], "--planning-steps"),
    ("demo", ["--planning-steps", str(10**12)], "--planning-steps"),
    ("demo", ["--planning-steps", "1000000000"], "sampled pairs"),
    ("demo", ["--horizon", str(2**63)], "--horizon"),
    ("demo", ["--max-steps", str(10**12)], "--max-steps"),
    ("soak", ["--planning-steps", str(10**12)], "--planning-steps"),
    ("soak", ["--planning-steps", "1000000000"], "sampled pairs"),
    ("soak", ["--steps", str(2**63)], "--steps"),
    ("demo", ["--delay", "inf"], "--delay"),
    ("demo", ["--delay", "nan"], "--delay"),
    ("demo", ["--delay", "-1"], "--delay"),
    ("demo", ["--epsilon", "nan"], "--epsilon"),
]


@pytest.mark.parametrize("command, argv, named", HUGE, ids=[f"{c} {' '.join(a)}" for c, a, _ in HUGE])
def test_huge_or_non_finite_numbers_are_refused_before_any_work(command, argv, named, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    if command == "train":
        argv = [*argv, "--out", str(tmp_path / "out")]
    line = _refused(command, argv, capsys)
    assert named in line
    assert list(tmp_path.iterdir()) == []  # nothing written, not even the output folder


def test_the_memory_budget_option_raises_the_limit(tmp_path, monkeypatch, capsys):
    from shieldgame.scripts import demo

    monkeypatch.setenv(BUDGET_ENV, "4GiB")  # restored after the test (the option sets it for the run)
    line = _refused("demo", ["--planning-steps", "1000000000"], capsys)
    assert "over the memory budget of 4.0 GiB" in line and "--memory-budget" in line
    args = demo.parse_args(["--planning-steps", "1000000000", "--memory-budget", "16GiB", "--learner", "dyna-q"])
    assert args.planning_steps == 10**9
    _refused("demo", ["--memory-budget", "lots"], capsys)


def test_sizes_parse_with_units():
    assert parse_size("4GiB") == 4 * 2**30 and parse_size("512M") == 512 * 2**20 and parse_size("1000") == 1000
    for bad in ("", "-1", "4 parsecs", "0", "1e3"):
        with pytest.raises(ValueError, match="expected"):
            parse_size(bad)


# -- output paths ------------------------------------------------------------------------
def test_soak_json_at_a_directory_is_refused_before_the_run(tmp_path, capsys):
    line = _refused("soak", ["--steps", "10", "--json", str(tmp_path), "--no-progress"], capsys)
    assert "is a folder" in line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "content, reason",
    [(b"\xff\xfe\x00garbage", "not UTF-8"), (b"[1, 2, 3]\n", "holds a JSON list"), (b"{not json", "not valid JSON")],
)
def test_bench_out_that_is_not_a_results_file_is_refused_and_kept(tmp_path, capsys, content, reason):
    out = tmp_path / "bench.json"
    out.write_bytes(content)
    line = _refused("bench", ["--section", "dyna-q-training", "--quick", "--out", str(out)], capsys)
    assert reason in line and str(out) in line
    assert out.read_bytes() == content and sorted(p.name for p in tmp_path.iterdir()) == ["bench.json"]


def test_error_lines_name_the_command(capsys):
    for command in ("demo", "bench", "train", "soak"):
        _refused(command, ["--bogus"], capsys)


# -- map files ------------------------------------------------------------------------------
def test_a_map_file_that_is_not_utf8_is_named(tmp_path):
    path = tmp_path / "latin1.txt"
    path.write_bytes(GATE_TEST.replace(";", "; caf\xe9", 1).encode("latin-1"))
    with pytest.raises(ValueError, match=r"map file '.*latin1.txt' is not UTF-8 text"):
        arenas.load_map(path)


def test_a_directory_given_as_a_map_is_called_a_directory(tmp_path):
    with pytest.raises(ValueError, match="is a directory"):
        arenas.load_map(tmp_path)
    with pytest.raises(ValueError, match="does not exist"):
        arenas.load_map(tmp_path / "missing.txt")


# -- the memory budget of a world's time tables -----------------------------------------
def test_a_far_gate_time_is_refused_at_once_by_name(tmp_path):
    text = GATE_TEST.replace("@gate_open: 3", "@gate_open: 10000000")
    path = tmp_path / "far-gate.txt"
    path.write_text(text)
    with pytest.raises(MemoryBudgetError, match=r"map 'far-gate': gate_open time 10,000,000 of cell 15.*memory budget"):
        arenas.load_map(path)
    with pytest.raises(MemoryBudgetError, match="gate_open time 10,000,000"):
        arenas.make("paper-gate", phase="test", gate_open=10_000_000)


def test_the_budget_can_be_raised_and_the_big_gated_world_fits(monkeypatch):
    check_time_tables("a 1000x1000 map with T = 100", 100, 1000 * 1000, 5)  # the gated world of the benchmark
    big = "S" + "." * 998 + "D\n" + ("." * 1000 + "\n") * 998 + "." * 999 + "G\n"
    layout = parse_map(big, gate_open=100)
    assert layout.gate_open == {999: 100}
    monkeypatch.setenv(BUDGET_ENV, "64GiB")
    parse_map(GATE_TEST, gate_open=10_000_000)  # the table check passes; nothing is built here


def test_the_controller_checks_its_own_tables(monkeypatch):
    from shieldgame import SafetyController

    arena = arenas.make("paper-gate", phase="test")
    monkeypatch.setenv(BUDGET_ENV, "1000")
    with pytest.raises(MemoryBudgetError, match="the safety controller's tables"):
        SafetyController.for_arena(arena)


# -- checkpoints ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> tuple[dict, dict]:
    arena = arenas.make("paper-gate", phase="train")
    learner = DynaQ.for_arena(arena, seed=0)
    learner.train(arena, episodes=20)
    path = tmp_path_factory.mktemp("ckpt") / "dq.npz"
    learner.save(path)
    return checkpoint.load_npz(path)


def _write_npz(path: Path, arrays: dict, meta_text: str) -> None:
    np.savez(path, **arrays, __meta__=np.array(meta_text))


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda m: m.update(shapes=[[36, 5]]), "'shapes' must map array names"),
        (lambda m: m.update(shapes=7), "'shapes' must map array names"),
        (lambda m: m["shapes"].update(q=[36, "5"]), "'shapes' must map array names"),
        (lambda m: m["extra"].update(env_steps=None), "extra.env_steps must be an integer >= 0, got None"),
        (lambda m: m["extra"].update(env_steps="many"), "extra.env_steps must be an integer >= 0, got 'many'"),
        (lambda m: m["extra"].update(updates=-4), "extra.updates must be an integer >= 0"),
        (lambda m: m.update(extra=[1]), "'extra' must be a JSON object"),
        (lambda m: m["extra"].update(progress="half"), "extra.progress must be a JSON object"),
    ],
)
def test_malformed_checkpoint_metadata_is_refused_by_name(saved, tmp_path, edit, match):
    meta, arrays = saved
    meta = json.loads(json.dumps({**meta, "shapes": {k: list(v) for k, v in meta["shapes"].items()}}))
    edit(meta)
    path = tmp_path / "bad.npz"
    _write_npz(path, arrays, json.dumps(meta))
    with pytest.raises(CheckpointError, match=match):
        DynaQ.load(path)


def test_deeply_nested_metadata_is_refused(saved, tmp_path):
    _, arrays = saved
    path = tmp_path / "deep.npz"
    _write_npz(path, arrays, "[" * 100_000 + "]" * 100_000)
    with pytest.raises(CheckpointError, match="nested too deeply|not a JSON object"):
        DynaQ.load(path)


def test_an_array_the_metadata_does_not_list_is_refused_before_it_is_decompressed(saved, tmp_path):
    """A 3 MB archive whose deflated extra array is 400 MB: refused from its header, memory stays small."""
    import tracemalloc

    meta, arrays = saved
    path = tmp_path / "bomb.npz"
    np.savez(
        path,
        **arrays,
        __meta__=np.array(json.dumps({**meta, "shapes": {k: list(v) for k, v in meta["shapes"].items()}})),
    )
    n = 50 * 2**20  # float64 zeros: 400 MiB inflated
    header = {"descr": "<f8", "fortran_order": False, "shape": (n,)}
    with zipfile.ZipFile(path, "a", compression=zipfile.ZIP_DEFLATED) as archive:
        with archive.open("extra.npy", "w", force_zip64=True) as handle:
            np.lib.format.write_array_header_1_0(handle, header)
            block = bytes(1 << 20)
            for _ in range(n * 8 // len(block)):
                handle.write(block)
    assert path.stat().st_size < 5_000_000
    tracemalloc.start()
    try:
        with pytest.raises(CheckpointError, match="array 'extra' is not listed in the checkpoint's metadata"):
            DynaQ.load(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20_000_000


def test_a_header_that_disagrees_with_the_archive_entry_is_refused(saved, tmp_path):
    meta, arrays = saved
    path = tmp_path / "liar.npz"
    _write_npz(path, arrays, json.dumps({**meta, "shapes": {k: list(v) for k, v in meta["shapes"].items()}}))
    with zipfile.ZipFile(path, "a") as archive:
        with archive.open("curve_x.npy", "w") as handle:
            np.lib.format.write_array_header_1_0(handle, {"descr": "<f8", "fortran_order": False, "shape": (2,)})
            handle.write(bytes(8 * 1000))
    with pytest.raises(CheckpointError, match="declares shape \\(2,\\).*holds"):
        DynaQ.load(path)


def test_arrays_over_the_memory_budget_are_refused_before_reading(saved, tmp_path, monkeypatch):
    meta, arrays = saved
    path = tmp_path / "dq.npz"
    _write_npz(path, arrays, json.dumps({**meta, "shapes": {k: list(v) for k, v in meta["shapes"].items()}}))
    monkeypatch.setenv(BUDGET_ENV, "1000")
    with pytest.raises(CheckpointError, match="over the memory budget"):
        DynaQ.load(path)


@pytest.fixture(scope="module")
def torch_saved(tmp_path_factory):
    torch = pytest.importorskip("torch")
    from shieldgame.agents.qnetwork import QNetwork

    arena = arenas.make("paper-gate")
    path = tmp_path_factory.mktemp("torch") / "q.pt"
    QNetwork.for_arena(arena, seed=0, hidden=(4,)).save(path)
    return torch, torch.load(path, weights_only=True)


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda p, t: p.update(meta="[1]"), "expected a JSON object, got list"),
        (
            lambda p, t: p.update(
                meta=json.dumps(
                    {**json.loads(p["meta"]), "extra": {**json.loads(p["meta"])["extra"], "global_step": None}}
                )
            ),
            "extra.global_step must be an integer >= 0, got None",
        ),
        (
            lambda p, t: p.update(
                meta=json.dumps(
                    {**json.loads(p["meta"]), "extra": {**json.loads(p["meta"])["extra"], "global_step": "x"}}
                )
            ),
            "extra.global_step must be an integer >= 0, got 'x'",
        ),
        (lambda p, t: p["state_dict"].update({"sample_model.model_reward": [0.0] * 5}), "is a list, expected a tensor"),
        (lambda p, t: p["state_dict"].update({"optimizer": t.zeros(3)}), "'optimizer' must be a mapping"),
        (lambda p, t: p.update(state_dict=[1, 2]), "the state dict is a list"),
    ],
)
def test_malformed_torch_checkpoints_are_refused_by_name(torch_saved, tmp_path, edit, match):
    import copy

    from shieldgame.agents.qnetwork import QNetwork

    torch, payload = torch_saved
    payload = copy.deepcopy(payload)
    edit(payload, torch)
    path = tmp_path / "bad.pt"
    torch.save(payload, path)
    with pytest.raises(CheckpointError, match=match):
        QNetwork.load(path)


# -- checkpoints of interrupted runs, and result sets that changed ------------------------------
class Interrupted(Exception):
    pass


def _train_argv(out: Path, *extra: str) -> list[str]:
    return [
        "--learner",
        "dyna-q",
        "--arena",
        "paper-gate",
        "--episodes",
        "40",
        "--seed",
        "2",
        "--out",
        str(out),
        "--no-progress",
        *extra,
    ]


def test_demo_refuses_an_interrupted_checkpoint_and_says_how_far_it_got(tmp_path, monkeypatch, capsys):
    from shieldgame.scripts import demo, train

    real_save = train._save

    def save_then_stop(*args, **kwargs):
        real_save(*args, **kwargs)
        raise Interrupted

    monkeypatch.setattr(train, "_save", save_then_stop)
    with pytest.raises(Interrupted):
        train.main(_train_argv(tmp_path, "--checkpoint-every", "10"))
    monkeypatch.setattr(train, "_save", real_save)
    ckpt = tmp_path / "dyna-q-paper-gate-train-seed2.npz"
    argv = ["--checkpoint", str(ckpt), "--arena", "paper-gate", "--delay", "0", "--max-steps", "3"]
    assert demo.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("shieldgame demo: error: --checkpoint:") and "incomplete" in err and "after 10 of 40" in err
    assert demo.main([*argv, "--allow-incomplete"]) == 0


def test_readers_name_a_stale_file_of_a_complete_set(tmp_path, capsys):
    from shieldgame.scripts import train

    assert train.main(_train_argv(tmp_path)) == 0
    capsys.readouterr()
    ckpt = tmp_path / "dyna-q-paper-gate-train-seed2.npz"
    DynaQ(36, 5, arena_name="paper-gate").save(ckpt)  # replaced behind the manifest's back
    line = _refused("demo", ["--checkpoint", str(ckpt), "--arena", "paper-gate", "--delay", "0"], capsys)
    assert "stale" in line and ckpt.name in line
    with pytest.raises(SystemExit) as exc:
        train.main(_train_argv(tmp_path, "--resume"))
    assert exc.value.code == 2 and "stale" in capsys.readouterr().err


# -- the game's entry points -----------------------------------------------------------------
def test_true_as_an_action_through_env_is_read_as_1():
    import shieldgame

    game = shieldgame.env(arenas.make("paper-gate", phase="test"))
    game.reset(seed=0, options={"start": 3})
    game.step(True)
    assert game.unwrapped.proposed == 1 and game.agent_selection == "shield"


def test_raw_env_step_before_reset_is_named():
    from shieldgame import raw_env

    game = raw_env(arenas.make("paper-gate", phase="test"))
    with pytest.raises(ValueError, match=r"step\(\) before reset\(\)"):
        game.step(1)


@pytest.mark.parametrize("bad", [None, np.array([1])], ids=["None", "array"])
def test_play_refuses_what_is_not_a_game_or_players(bad):
    import shieldgame
    from shieldgame import SafetyController
    from shieldgame.agents import make_learner, make_shield

    arena = arenas.make("paper-gate", phase="test")
    players = {
        "learner": make_learner("dyna-q", arena, seed=0),
        "shield": make_shield("fallback", SafetyController.for_arena(arena)),
    }
    with pytest.raises(TypeError, match="env must be a shield game"):
        shieldgame.play(bad, players, episodes=1)
    with pytest.raises(TypeError, match="agents must be a dict"):
        shieldgame.play(shieldgame.env(arena), bad, episodes=1)
