"""Every command's outputs are a result set, refused up front where they cannot be: devices, FIFOs, links, claims.

No test touches the real /dev/null: a symbolic link to it in tmp_path stands
for it, and the test checks that the link and /dev/null are unchanged.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from shieldgame.scripts import cli, resultset


def _target(tmp_path: Path, kind: str) -> Path:
    path = tmp_path / f"out-{kind}.data"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "dir":
        path.mkdir()
    elif kind == "devnull-link":
        path.symlink_to("/dev/null")
    else:
        raise AssertionError(kind)
    return path


def _unchanged(path: Path, kind: str) -> None:
    mode = os.lstat(path).st_mode
    if kind == "fifo":
        assert stat.S_ISFIFO(mode)
    elif kind == "dir":
        assert stat.S_ISDIR(mode) and not any(path.iterdir())
    else:
        assert stat.S_ISLNK(mode) and os.readlink(path) == "/dev/null"
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def _refused(argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as stop:
        cli.main(argv)
    assert stop.value.code == 2
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    return captured.err


# the options whose file the atomic rename would replace; each refused before any work
WRITERS = {
    "soak --json": ["soak", "--steps", "10", "--no-progress", "--json"],
    "bench --out": ["bench", "--quick", "--section", "planners", "--out"],
    "play --html": ["play", "--no-record", "--html"],
    "demo --html": ["demo", "--delay", "0", "--html"],
    "demo --gif": ["demo", "--delay", "0", "--gif"],
}


@pytest.mark.parametrize("kind", ["fifo", "dir", "devnull-link"])
@pytest.mark.parametrize("writer", list(WRITERS))
def test_an_output_that_is_not_a_regular_file_is_refused_before_any_work(writer, kind, tmp_path, capsys):
    target = _target(tmp_path, kind)
    err = _refused([*WRITERS[writer], str(target)], capsys)
    assert str(target) in err and (
        "a FIFO" in err or "a folder" in err or "is a directory" in err or "a symbolic link" in err
    ), err
    _unchanged(target, kind)
    assert sorted(p.name for p in tmp_path.iterdir()) == [target.name]  # nothing else written


def test_check_target_names_what_is_there(tmp_path):
    resultset.check_target(tmp_path / "new.json")  # a new path
    (tmp_path / "old.json").write_text("{}")
    resultset.check_target(tmp_path / "old.json")  # a regular file
    for kind, words in (("fifo", "a FIFO"), ("dir", "a folder"), ("devnull-link", "a symbolic link")):
        with pytest.raises(resultset.ResultSetError, match=words):
            resultset.check_target(_target(tmp_path, kind))
    with pytest.raises(resultset.ResultSetError, match="not a folder"):
        resultset.check_target(tmp_path / "old.json" / "below.json")


def test_a_path_that_changed_into_a_fifo_is_refused_at_the_commit(tmp_path):
    results = resultset.ResultSet(tmp_path, "late", command="shieldgame soak", files=["late.json"])
    results.prepare()
    results.add("late.json", b"{}")
    os.mkfifo(tmp_path / "late.json")
    with pytest.raises(resultset.ResultSetError, match="a FIFO"):
        results.commit()
    assert stat.S_ISFIFO(os.lstat(tmp_path / "late.json").st_mode)


@pytest.mark.parametrize(
    "argv",
    [
        ["demo", "--gif", ""],
        ["demo", "--html", ""],
        ["soak", "--json", ""],
        ["play", "--html", ""],
        ["sweep", "table2", "--out", ""],
        ["multi", "--out", ""],
        ["train", "--out", ""],
        ["worlds", "--out", ""],
        ["reproduce", "--out", ""],
        ["soak", "--json", "a\0b.json"],
    ],
)
def test_an_empty_output_path_is_not_the_current_folder(argv, capsys):
    err = _refused(argv, capsys)
    assert "expected an output path" in err


@pytest.mark.parametrize("argv", [["play", "--no-record", "--html"], ["demo", "--delay", "0", "--html"]])
def test_a_page_claimed_by_another_result_set_is_refused_before_any_work(argv, tmp_path, capsys):
    page = tmp_path / "page.html"
    other = resultset.ResultSet(tmp_path, "table2", command="shieldgame reproduce", files=[page.name])
    other.prepare()
    other.add(page.name, b"<html>the reproduction's page</html>")
    other.commit()
    err = _refused([*argv, str(page)], capsys)
    assert "belongs to result set 'table2'" in err
    resultset.verify(tmp_path, "table2")  # still intact


def test_the_play_page_below_a_regular_file_is_refused_before_any_work(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("a file")
    err = _refused(["play", "--html", str(tmp_path / "notes.txt" / "page.html")], capsys)
    assert "not a folder" in err


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_the_play_page_in_a_read_only_folder_is_refused_before_any_work(tmp_path, capsys):
    folder = tmp_path / "ro"
    folder.mkdir(mode=0o500)
    err = _refused(["play", "--html", str(folder / "page.html")], capsys)
    assert "not writable" in err


def test_the_play_page_is_a_result_set(tmp_path, capsys):
    page = tmp_path / "play.html"
    assert cli.main(["play", "--no-record", "--html", str(page)]) == 0
    manifest = resultset.verify(tmp_path, "play")
    assert list(manifest["files"]) == ["play.html"] and "manifest" in capsys.readouterr().out


def test_worlds_writes_each_experiment_as_a_result_set_and_says_where(tmp_path, capsys):
    from shieldgame.scripts import worlds

    worlds.cliff_experiment(episodes=2, seeds=1, max_steps=40, planning_k=10, out=tmp_path, progress=False)
    manifest = resultset.verify(tmp_path, "cliff")
    assert set(manifest["files"]) | set(manifest.get("failed", {})) == {"cliff.json", "cliff.png"}
    assert f"{tmp_path / 'cliff.manifest.json'}" in capsys.readouterr().out


def test_worlds_refuses_an_output_claimed_by_another_set_before_any_work(tmp_path, capsys):
    other = resultset.ResultSet(tmp_path, "mine", command="shieldgame reproduce", files=["cliff.json"])
    other.prepare()
    other.add("cliff.json", b"{}")
    other.commit()
    err = _refused(["worlds", "--only", "cliff", "--out", str(tmp_path)], capsys)
    assert "belongs to result set 'mine'" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cliff.json", "mine.manifest.json"]


@pytest.mark.parametrize(
    "argv, words",
    [
        (["multi", "--k", "1000000000"], "--k 1,000,000,000"),
        (["play", "--no-record", "--planning-steps", "1000000000"], "--planning-steps 1,000,000,000"),
        (["worlds", "--memory-budget", "lots"], "memory-budget"),
    ],
)
def test_every_command_checks_the_memory_budget_up_front(argv, words, tmp_path, capsys):
    extra = ["--html", str(tmp_path / "p.html")] if argv[0] == "play" else ["--out", str(tmp_path / "o")]
    err = _refused([*argv, *extra], capsys)
    assert words in err
    assert not any(tmp_path.iterdir())


def test_every_command_that_sizes_tables_takes_the_memory_budget(capsys):
    for command in ("reproduce", "multi", "sweep", "demo", "train", "worlds", "soak", "play"):
        with pytest.raises(SystemExit):
            cli.main([command, "--help"])
        assert "--memory-budget" in capsys.readouterr().out, command


def test_a_list_option_with_an_empty_entry_is_refused(tmp_path, capsys):
    err = _refused(["reproduce", "--sweep-k", "1,,2", "--out", str(tmp_path / "o")], capsys)
    assert "no empty entries" in err


def test_the_demo_gif_and_page_of_one_folder_are_one_result_set(tmp_path, capsys):
    argv = ["demo", "--delay", "0", "--gif", str(tmp_path / "demo.gif"), "--html", str(tmp_path / "demo.html")]
    assert cli.main(argv) == 0
    manifest = resultset.verify(tmp_path, "demo")
    assert set(manifest["files"]) == {"demo.gif", "demo.html"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo.gif", "demo.html", "demo.manifest.json"]
