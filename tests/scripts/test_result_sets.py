"""Result sets are all-or-nothing: a manifest written last, readers that check it, kills at every rename and fsync.

The fault-injection tests run ``tests/helpers/fault_driver.py`` in a subprocess: it
prepares a folder holding the set a new run replaces and another set, then
kills (``os._exit``) or fails (``OSError``) the new run at its N-th
``os.replace`` / ``os.fsync``, for every N. After each: a manifest that exists
describes exactly the files present (all hashes match), the set replaced is
either untouched or recognisably incomplete (no manifest), the other set is
byte for byte untouched, a failure that raised left no temporary file, and the
next run cleans up what a killed one left and ends complete.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from shieldgame.scripts import resultset
from shieldgame.scripts.resultset import ResultSet, ResultSetError

ROOT = Path(__file__).resolve().parents[2]
TEMP_SUFFIX = ".tmp"


def _files_of(report: dict, name: str) -> set[str]:
    """The files of set ``name`` in the template folder (its manifest included), from their names."""
    return {f for f in report["template"] if f.startswith(name)}


def _judge(report: dict) -> None:
    name, other = report["name"], report["other_name"]
    template = report["template"]
    old_manifest = template[f"{name}{resultset.MANIFEST_SUFFIX}"]
    other_files = {f: h for f, h in template.items() if f.startswith(other)}
    assert report["total"] >= 6, "the hooks must see the command's renames and fsyncs"
    for case in report["cases"]:
        where = f"{case['mode']} at call {case['n']} of {report['total']}"
        files = case["files"]
        if case["mode"] == "exit":
            assert case["rc"] == 86, f"{where}: exit status {case['rc']}"
        elif case["failed"]:  # an optional figure's write failed: recorded, the rest kept, exit status 1
            assert case["rc"] == 1 and case["status"] == "ok", f"{where}: {case}"
        else:
            assert case["rc"] == 87, f"{where}: exit status {case['rc']}"
        # the other set is untouched, byte for byte
        assert {f: files.get(f) for f in other_files} == other_files, where
        assert case["other_status"] == "ok", where
        manifest = files.get(f"{name}{resultset.MANIFEST_SUFFIX}")
        if manifest is None:  # recognisably incomplete
            assert case["status"].startswith("error:") and "no manifest" in case["status"], where
        else:  # a manifest describes exactly the files present
            assert case["status"] == "ok", f"{where}: {case['status']}"
            if manifest == old_manifest:  # the previous complete set, untouched
                for f in _files_of(report, name):
                    assert files.get(f) == template[f], f"{where}: {f} changed under the old manifest"
        temps = [f for f in files if f.endswith(TEMP_SUFFIX)]
        if case["mode"] == "raise":
            assert temps == [], f"{where}: a failure that raised left {temps}"
        assert set(files) - set(temps) <= set(template) | {f for f in files if f.startswith(name)}, where
        if "rerun" in case:
            rerun = case["rerun"]
            assert rerun["rc"] == 0 and rerun["status"] == "ok", f"{where}: the next run: {rerun}"
            assert not [f for f in rerun["files"] if f.endswith(TEMP_SUFFIX)], f"{where}: temporary files not cleaned"
            assert {f: rerun["files"].get(f) for f in other_files} == other_files, where
    # some kills land after the old manifest went and before the new one: those must be seen as incomplete
    assert any(c["status"].startswith("error:") for c in report["cases"])
    assert sum("rerun" in c for c in report["cases"]) >= 3


def _drive(command: str, tmp_path: Path) -> dict:
    import tempfile

    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    # a memory file system where there is one: the hundreds of real fsyncs would cost minutes on a disk,
    # and what is checked (which names hold which bytes) does not depend on the file system
    shm = Path("/dev/shm")
    base = shm if shm.is_dir() and os.access(shm, os.W_OK) else tmp_path
    with tempfile.TemporaryDirectory(dir=base) as work:
        proc = subprocess.run(
            [sys.executable, str(ROOT / "tests" / "helpers" / "fault_driver.py"), command, work],
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
            timeout=900,
        )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout)


@pytest.mark.slow
def test_train_is_all_or_nothing_under_a_kill_at_every_rename_and_fsync(tmp_path: Path) -> None:
    _judge(_drive("train", tmp_path))


@pytest.mark.slow
def test_reproduce_is_all_or_nothing_under_a_kill_at_every_rename_and_fsync(tmp_path: Path) -> None:
    _judge(_drive("reproduce", tmp_path))


# -- the result-set module ---------------------------------------------------------------
def _set(folder: Path, name: str = "alpha", command: str = "shieldgame train", files=("alpha.txt",)) -> ResultSet:
    return ResultSet(folder, name, command=command, options={"x": 1}, files=files)


def test_a_committed_set_verifies_and_names_missing_and_stale_files(tmp_path: Path) -> None:
    rs = _set(tmp_path, files=("alpha.txt", "alpha.bin"))
    rs.prepare()
    with rs:
        rs.add("alpha.txt", b"hello")
        rs.add("alpha.bin", lambda handle: handle.write(b"\x00\x01"))
        assert not (tmp_path / "alpha.txt").exists()  # staged, not yet in place
        rs.commit()
    manifest = resultset.verify(tmp_path, "alpha")
    assert manifest["command"] == "shieldgame train" and manifest["options"] == {"x": 1}
    assert sorted(manifest["files"]) == ["alpha.bin", "alpha.txt"]
    (tmp_path / "alpha.txt").write_bytes(b"edited")
    with pytest.raises(ResultSetError, match=r"stale .*alpha\.txt"):
        resultset.verify(tmp_path, "alpha")
    (tmp_path / "alpha.bin").unlink()
    with pytest.raises(ResultSetError, match=r"missing alpha\.bin"):
        resultset.check_output(tmp_path / "alpha.txt")
    (tmp_path / "alpha.manifest.json").unlink()
    with pytest.raises(ResultSetError, match="no manifest alpha.manifest.json.*incomplete"):
        resultset.verify(tmp_path, "alpha")
    assert resultset.check_output(tmp_path / "alpha.txt") is None  # no set lists it any more
    with pytest.raises(ResultSetError, match="not listed"):
        resultset.check_output(tmp_path / "alpha.txt", require=True)


def test_a_failed_block_leaves_the_folder_as_it_was(tmp_path: Path) -> None:
    (tmp_path / "alpha.txt").write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with _set(tmp_path) as rs:
            rs.prepare()
            rs.add("alpha.txt", b"new")
            raise RuntimeError("the run failed")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["alpha.txt"]
    assert (tmp_path / "alpha.txt").read_bytes() == b"old"


def test_an_optional_file_that_fails_is_recorded_and_the_rest_is_kept(tmp_path: Path, capsys) -> None:
    def broken_figure(handle):
        raise ValueError("Data has no positive values, and therefore cannot be log-scaled.")

    with _set(tmp_path, files=("alpha.json", "alpha.png")) as rs:
        rs.prepare()
        rs.add("alpha.json", b"{}")
        assert rs.add("alpha.png", broken_figure, optional=True) is False
        rs.commit()
    manifest = resultset.verify(tmp_path, "alpha")
    assert list(manifest["files"]) == ["alpha.json"] and "log-scaled" in manifest["failed"]["alpha.png"]
    assert "could not write" in capsys.readouterr().err
    with pytest.raises(ResultSetError, match="alpha.png is missing from result set 'alpha': its writing failed"):
        resultset.check_output(tmp_path / "alpha.png")


def test_another_sets_files_and_manifest_are_never_replaced(tmp_path: Path) -> None:
    with _set(tmp_path, "table2", "shieldgame reproduce", ("table2.json", "decision_time.png")) as rs:
        rs.prepare()
        rs.add("table2.json", b"{}")
        rs.add("decision_time.png", b"png")
        rs.commit()
    with pytest.raises(ResultSetError, match=r"decision_time.png in .* belongs to result set 'table2'"):
        _set(tmp_path, "demo", "shieldgame demo", ("decision_time.png",)).prepare()
    with pytest.raises(ResultSetError, match="manifest of another command's result set"):
        _set(tmp_path, "table2", "shieldgame demo", ("table2.gif",)).prepare()
    rs = _set(tmp_path, "mine", "shieldgame soak", ("mine.json",))
    rs.prepare()
    with pytest.raises(ResultSetError, match="belongs to result set 'table2'"):
        rs.add("table2.json", b"[]")  # a name not planned up front is checked too
    assert resultset.verify(tmp_path, "table2")


def test_a_killed_writers_temporary_files_are_removed_by_the_next_run(tmp_path: Path) -> None:
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(dead.stdout)
    stale = tmp_path / f".alpha.txt.{dead_pid}-abc123.tmp"
    live = tmp_path / f".alpha.txt.{os.getpid()}-def456.tmp"
    unrelated = tmp_path / ".notes.tmp"
    for path in (stale, live, unrelated):
        path.write_bytes(b"x")
    removed = _set(tmp_path).prepare()
    assert removed == [stale]
    assert not stale.exists() and live.exists() and unrelated.exists()


@pytest.mark.parametrize("problem", ["file", "dir-target", "unwritable"])
def test_prepare_refuses_an_unusable_folder(tmp_path: Path, problem: str) -> None:
    if problem == "file":
        (tmp_path / "out").write_text("a file")
        folder = tmp_path / "out"
        match = "is not a folder"
    elif problem == "dir-target":
        folder = tmp_path
        (tmp_path / "alpha.txt").mkdir()
        match = "is a folder"
    else:
        if os.geteuid() == 0:
            folder = Path("/dev/null/x")  # root may write anywhere else
            match = "cannot create the folder"
        else:
            folder = tmp_path / "ro"
            folder.mkdir(mode=0o500)
            match = "not writable"
    with pytest.raises(ResultSetError, match=match):
        _set(folder).prepare()
