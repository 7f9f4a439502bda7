"""Fault injection for result sets, run as a subprocess by tests/scripts/test_result_sets.py.

    python tests/helpers/fault_driver.py {train,reproduce} WORKDIR

Makes a folder holding two complete result sets of the command (the one the
new run replaces, and another one), then, for every N, runs the new command
in a forked child whose N-th call of ``os.replace`` or ``os.fsync`` either
kills the process on the spot (``os._exit``) or raises ``OSError``; then
records what the folder holds, and runs the command once more, unhindered.
Prints one JSON report on stdout; the test judges it.

The children are forked from this warmed-up process (compiled kernels and
imports loaded once), so each run takes a fraction of a second.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import sys
import traceback
from pathlib import Path

KILLED = 86
RAISED = 87
CRASHED = 88
TEMP = re.compile(r"^\..+\.[0-9]+-[A-Za-z0-9_]+\.tmp$")


def _train_spec(out: Path) -> dict:
    from shieldgame.scripts import train

    def argv(folder: Path, episodes: int, seed: int, *extra: str) -> list[str]:
        return [
            "--learner",
            "dyna-q",
            "--arena",
            "paper-gate",
            "--episodes",
            str(episodes),
            "--seed",
            str(seed),
            "--out",
            str(folder),
            "--no-progress",
            *extra,
        ]

    return {
        "main": train.main,
        "previous": argv(out, 30, 3),
        "other": argv(out, 30, 4),
        "new": argv(out, 60, 3, "--checkpoint-every", "30"),
        "name": "dyna-q-paper-gate-train-seed3",
        "other_name": "dyna-q-paper-gate-train-seed4",
    }


def _reproduce_spec(out: Path) -> dict:
    from shieldgame.scripts import reproduce

    def argv(folder: Path, *extra: str) -> list[str]:
        return [
            "--seeds",
            "1",
            "--arenas",
            "paper-gate",
            "--jobs",
            "1",
            "--max-steps",
            "30",
            "--out",
            str(folder),
            "--no-progress",
            *extra,
        ]

    return {
        "main": reproduce.main,
        "previous": argv(out, "--qnetwork-seeds", "0", "--k", "5"),
        "other": argv(out, "--sweep-k", "5", "--sweep-epsilons", "0.1"),
        "new": argv(out, "--qnetwork-seeds", "0", "--k", "7"),
        "name": "table2",
        "other_name": "sweep_k",
    }


def _snapshot(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


def _status(folder: Path, name: str) -> str:
    from shieldgame.scripts import resultset

    try:
        resultset.verify(folder, name)
    except resultset.ResultSetError as err:
        return f"error: {err}"
    return "ok"


def _failed(folder: Path, name: str) -> list[str]:
    path = folder / f"{name}.manifest.json"
    return sorted(json.loads(path.read_text()).get("failed", {})) if path.is_file() else []


def _child(main, argv: list[str], fail_at: int | None, mode: str, counter_file: Path | None) -> None:
    """In the forked child: hook os.replace/os.fsync, run the command, exit with a code the parent reads."""
    calls = [0]
    real = {"replace": os.replace, "fsync": os.fsync}

    def hooked(name):
        def call(*args, **kwargs):
            calls[0] += 1
            if counter_file is not None:
                counter_file.write_text(str(calls[0]))
            if fail_at is not None and calls[0] == fail_at:
                if mode == "exit":
                    os._exit(KILLED)
                raise OSError(f"injected failure of os.{name} (call {calls[0]})")
            return real[name](*args, **kwargs)

        return call

    os.replace = hooked("replace")
    os.fsync = hooked("fsync")
    code = CRASHED
    try:
        sys.stdout = sys.stderr = open(os.devnull, "w")
        code = int(main(argv) or 0)
    except SystemExit as err:
        code = err.code if isinstance(err.code, int) else CRASHED
    except OSError as err:
        code = RAISED if "injected failure" in str(err) else CRASHED
    except BaseException:
        code = CRASHED
    finally:
        os._exit(code)


def _run(
    main, argv: list[str], fail_at: int | None = None, mode: str = "exit", counter_file: Path | None = None
) -> int:
    pid = os.fork()
    if pid == 0:
        try:
            _child(main, argv, fail_at, mode, counter_file)
        finally:
            os._exit(CRASHED)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status)


def _serve_from_first_call(
    main, argv: list[str], out: Path, work: Path, plan: list[tuple[str, int]], name: str, other: str
) -> list[dict]:
    """Run the command once; at its first os.replace/os.fsync, fork one case of ``plan`` after another.

    Everything before the first call (the command's whole computation) is
    done once; every case then starts from that moment with the folder as it
    was then (restored from a copy before each case).
    """
    report = work / "cases.json"
    pid = os.fork()
    if pid:
        _, status = os.waitpid(pid, 0)
        if os.waitstatus_to_exitcode(status) != 0 or not report.is_file():
            raise RuntimeError(f"the fork-point process failed ({os.waitstatus_to_exitcode(status)})")
        return json.loads(report.read_text())
    real = {"replace": os.replace, "fsync": os.fsync}
    state = {"calls": 0, "fail_at": None, "mode": None}

    def serve() -> None:
        frozen = work / "at-first-call"
        shutil.copytree(out, frozen)
        cases = []
        for mode, n in plan:
            shutil.rmtree(out)
            shutil.copytree(frozen, out)
            child = os.fork()
            if child == 0:
                state["fail_at"], state["mode"] = n, mode
                return  # this grandchild goes on with the command from its first call
            _, status = os.waitpid(child, 0)
            rc = os.waitstatus_to_exitcode(status)
            cases.append(
                {
                    "mode": mode,
                    "n": n,
                    "rc": rc,
                    "files": _snapshot(out),
                    "failed": _failed(out, name),
                    "status": _status(out, name),
                    "other_status": _status(out, other),
                }
            )
            if mode == "exit":  # kept for the next run, which must clean up after the kill
                shutil.copytree(out, work / f"left-by-kill-{n}")
        report.write_text(json.dumps(cases))
        os._exit(0)

    def hooked(op):
        def call(*args, **kwargs):
            if state["fail_at"] is None:
                serve()
            state["calls"] += 1
            if state["calls"] == state["fail_at"]:
                if state["mode"] == "exit":
                    os._exit(KILLED)
                raise OSError(f"injected failure of os.{op} (call {state['calls']})")
            return real[op](*args, **kwargs)

        return call

    os.replace = hooked("replace")
    os.fsync = hooked("fsync")
    code = CRASHED
    try:
        sys.stdout = sys.stderr = open(os.devnull, "w")
        code = int(main(argv) or 0)
    except SystemExit as err:
        code = err.code if isinstance(err.code, int) else CRASHED
    except OSError as err:
        code = RAISED if "injected failure" in str(err) else CRASHED
    except BaseException:
        code = CRASHED
    finally:
        os._exit(code)


def drive(command: str, work: Path) -> dict:
    work.mkdir(parents=True, exist_ok=True)
    template, out = work / "template", work / "out"
    spec = (_train_spec if command == "train" else _reproduce_spec)(template)
    main = spec["main"]
    import contextlib

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401  (loaded once here, not in every child)

    with contextlib.redirect_stdout(sys.stderr):  # stdout carries the report alone
        for key in ("previous", "other"):  # in this process: compiles the kernels before the children fork
            assert main(spec[key]) == 0, f"the {key} run failed"
    before = _snapshot(template)
    new = (_train_spec if command == "train" else _reproduce_spec)(out)["new"]
    counter = work / "calls"
    shutil.copytree(template, out)
    assert _run(main, new, counter_file=counter) == 0, "the unhindered run failed"
    total = int(counter.read_text())
    shutil.rmtree(out)
    shutil.copytree(template, out)
    plan = [(mode, n) for mode in ("exit", "raise") for n in range(1, total + 1)]
    cases = _serve_from_first_call(main, new, out, work, plan, spec["name"], spec["other_name"])
    # the next run cleans up after a killed one (every kill for train; for reproduce, whose run is
    # longer, the kills that left most behind and the last one)
    killed = sorted(
        (c for c in cases if c["mode"] == "exit"), key=lambda c: -sum(f.endswith(".tmp") for f in c["files"])
    )
    if command != "train":
        killed = killed[:2] + [c for c in killed[2:] if c["n"] == total]
    for case in killed:
        shutil.rmtree(out)
        shutil.copytree(work / f"left-by-kill-{case['n']}", out)
        rerun = _run(main, new)
        case["rerun"] = {"rc": rerun, "files": _snapshot(out), "status": _status(out, spec["name"])}
    return {"template": before, "name": spec["name"], "other_name": spec["other_name"], "total": total, "cases": cases}


if __name__ == "__main__":
    try:
        print(json.dumps(drive(sys.argv[1], Path(sys.argv[2]))))
    except BaseException:
        traceback.print_exc()
        sys.exit(1)
