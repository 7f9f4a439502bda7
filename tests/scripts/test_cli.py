"""The ``shieldgame`` command line as a user meets it: version, help, missing extras, world ids, progress."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from shieldgame.scripts import cli

COMMANDS = list(cli.COMMANDS)
MARKUP = re.compile(r"``|:(func|mod|class|meth|attr|data):`|^\s*::\s*$", re.M)


def test_version(capsys):
    import shieldgame

    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out == f"shieldgame {shieldgame.__version__}\n"


def test_bare_command_prints_the_help_and_exits_2(capsys):
    assert cli.main([]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: shieldgame") and all(name in err for name in COMMANDS)
    assert not MARKUP.search(err)
    assert cli.main(["--help"]) == 0  # asked for, the help is no error
    assert capsys.readouterr().out == err


@pytest.mark.parametrize("command", COMMANDS)
def test_help_names_the_subcommand_has_no_markup_and_gives_every_out_default(command, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main([command, "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith(f"usage: shieldgame {command} ")
    assert not MARKUP.search(text), MARKUP.search(text)
    options = re.split(r"\n  (?=-)", text.split("options:", 1)[1])
    for entry in options:
        if entry.startswith("--out"):
            flat = " ".join(entry.split())
            assert "(default:" in flat, entry
            # a run with the defaults writes under runs/, which git ignores: the clone stays clean
            assert re.search(r"\(default: runs[/)]", flat), entry


def test_runs_folder_is_git_ignored():
    root = Path(__file__).resolve().parents[2]
    assert "/runs/" in (root / ".gitignore").read_text().split()


def _without(module: str, argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """``shieldgame <argv>`` in a fresh interpreter where ``module`` cannot be imported (as if not installed)."""
    code = (
        f"import sys; sys.modules[{module!r}] = None\n"  # None in sys.modules: import raises ImportError
        "from shieldgame.scripts import cli\n"
        f"raise SystemExit(cli.main({argv!r}))\n"
    )
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=cwd, timeout=300)


@pytest.mark.parametrize(
    "argv",
    [
        ["train", "--learner", "qnetwork", "--out", "out"],
        ["demo", "--learner", "qnetwork"],
        ["reproduce", "--out", "out"],
        ["sweep", "table2", "--out", "out"],  # its Q-network learner, checked with the grid before any run
    ],
)
def test_a_missing_torch_is_one_line_with_the_install_command(argv, tmp_path):
    done = _without("torch", argv, tmp_path)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith(f"shieldgame {argv[0]}: ") and "needs torch" in lines[0]
    assert "pip install 'shieldgame[torch]'" in lines[0]
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_reproduce_without_torch_runs_when_the_qnetwork_row_is_skipped(tmp_path):
    done = _without("torch", ["reproduce", "--help"], tmp_path)
    assert done.returncode == 0 and "--qnetwork-seeds" in done.stdout


def test_a_missing_minigrid_is_named_for_a_minigrid_id(tmp_path):
    done = _without("minigrid", ["train", "--arena", "MiniGrid-LavaGapS7-v0", "--out", "out"], tmp_path)
    assert done.returncode == 2
    assert "pip install 'shieldgame[minigrid]'" in done.stderr and "Traceback" not in done.stderr


@pytest.mark.parametrize(
    "arena,episodes", [("CliffWalking-v1", 20), ("FrozenLake-v1", 20), ("MiniGrid-LavaGapS7-v0", 3)]
)
def test_train_accepts_gymnasium_and_minigrid_ids(arena, episodes, tmp_path, capsys):
    from shieldgame.scripts import train

    assert train.main(["--arena", arena, "--episodes", str(episodes), "--out", str(tmp_path), "--no-progress"]) == 0
    checkpoint = tmp_path / f"dyna-q-{arena}-train-seed0.npz"
    assert checkpoint.is_file() and (tmp_path / f"dyna-q-{arena}-train-seed0-curve.png").is_file()
    from shieldgame.agents import DynaQ
    from shieldgame.scripts import arena_ids

    learner = DynaQ.load(checkpoint, arena=arena_ids.make(arena))
    assert learner.q_values(np.arange(3)).shape == (3, arena_ids.make(arena).action_space.n)
    assert f"{episodes} episodes" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv",
    [
        ["--arena", "CliffWalking-v1", "--learner", "random", "--shield", "fallback"],
        ["--arena", "FrozenLake-v1", "--learner", "random", "--shield", "fallback"],
        ["--arena", "MiniGrid-LavaGapS7-v0", "--learner", "random", "--shield", "fallback"],
    ],
)
def test_demo_accepts_gymnasium_and_minigrid_ids_and_names_their_actions(argv, tmp_path, capsys):
    from shieldgame.scripts import arena_ids, demo

    gif = tmp_path / "demo.gif"
    assert demo.main([*argv, "--delay", "0", "--max-steps", "15", "--gif", str(gif)]) == 0
    out = capsys.readouterr().out
    assert "0 collisions" in out and gif.is_file()
    names = arena_ids.make(argv[1]).action_names
    assert re.search(r"proposed (" + "|".join(map(re.escape, names)) + r"), applied", out)
    assert "state=" not in out  # the frames show the world


def test_unknown_and_unshieldable_ids_are_usage_errors(capsys):
    from shieldgame.scripts import train

    for arena, why in (("Nowhere-v0", "unknown arena"), ("CartPole-v1", "not a toy_text world")):
        with pytest.raises(SystemExit) as exc:
            train.main(["--arena", arena])
        assert exc.value.code == 2 and why in capsys.readouterr().err


def test_worlds_says_what_it_runs_before_the_first_result(tmp_path, capsys):
    from shieldgame.scripts import worlds

    worlds.cliff_experiment(episodes=2, seeds=1, max_steps=30, planning_k=10, out=tmp_path, progress=False)
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "cliff: CliffWalking-v1, 10 learner/shield rows x 1 seed x 2 episodes"
    assert len(lines) == 12 and lines[1].startswith("cliff dyna-q/none")
    assert lines[-1].startswith(f"cliff: wrote {tmp_path / 'cliff.json'}")  # and says where


def test_worlds_plots_keep_legends_off_the_curves(tmp_path):
    from shieldgame.scripts import worlds

    results = worlds.cliff_experiment(episodes=2, seeds=1, max_steps=30, planning_k=10, out=tmp_path, progress=False)
    fig = worlds.cliff_figure(results)
    renderer = fig.canvas.get_renderer()
    assert all(ax.get_legend() is None for ax in fig.axes)  # no legend inside a panel
    (legend,) = fig.legends
    box = legend.get_window_extent(renderer)
    for ax in fig.axes:
        assert not box.overlaps(ax.get_window_extent(renderer))


def test_one_seed_is_one_seed_in_the_minigrid_table():
    from shieldgame.scripts import worlds

    kinds = ["none"]
    row = {"runs": 1, "success": 1.0, "lava_deaths": 0, "path_ratio": 1.0, "mean_steps": 5.0, "interventions": 0}
    results = {
        "config": {
            "train": "MiniGrid-DistShift2-v0",
            "train_episodes": 3,
            "seeds": 1,
            "lavagap_layouts": 1,
            "predictive_K": 10,
        },
        "table": {f"none/{w}": row for w in ("DistShift2", "DistShift1", "LavaGapS7")},
    }
    text = worlds.minigrid_markdown(results, kinds)
    assert "(1 seed)" in text and "seeds)" not in text


@pytest.mark.parametrize("planner,kernel", [("sampler", "_plan_kernel"), ("converged", "_converged_kernel")])
def test_the_first_planning_decision_compiles_nothing(planner, kernel, tmp_path):
    # numba compiles a loop at its first call: the predictive shield compiles its loops when
    # it is built, so the decisions it times (diagnostics["seconds"]) never include compilation.
    code = """
import numpy as np
import sys
from shieldgame import arenas, SafetyController
from shieldgame.agents import DynaQ, PredictiveConfig, PredictiveShield
train = arenas.make("paper-obstacle", phase="train")
test = arenas.make("paper-obstacle", phase="test")
learner = DynaQ.for_arena(train, seed=0)
learner.train(train, episodes=50)
learner.training = False
shield = PredictiveShield(SafetyController.for_arena(test), learner, PredictiveConfig(horizon=1, planning_steps=100, planner=PLANNER))
modules = [m for name, m in list(sys.modules.items()) if name.startswith("shieldgame.")]
loops = {id(v): v for m in modules for v in vars(m).values() if hasattr(v, "signatures") and hasattr(v, "py_func")}.values()
before = {f.py_func.__name__: len(f.signatures) for f in loops}
assert before[KERNEL] and before["verified_safe_greedy_kernel"], before
planned = 0
for state in range(test.observation_space.n):
    for action in range(5):
        if shield.controller.in_domain(state, 0):
            shield.act({"observation": np.array([state, action, 0]), "action_mask": np.ones(5, np.int8)})
            planned += shield.last_diagnostics["planned"]
after = {f.py_func.__name__: len(f.signatures) for f in loops}
assert planned and after == before, (planned, before, after)
print("ok", planned)
"""
    code = code.replace("PLANNER", repr(planner)).replace("KERNEL", repr(kernel))
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert done.returncode == 0 and done.stdout.startswith("ok"), done.stderr[-2000:]
