"""``shieldgame demo --learner keyboard``: the key legend first, and a clean end on q, end of input and Ctrl-C."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys

import pytest

from shieldgame.agents.simple import KEY_LEGEND
from shieldgame.scripts import demo

ARGV = ["--learner", "keyboard", "--shield", "fallback", "--delay", "0", "--seed", "0"]


def _demo(keys: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    monkeypatch.setattr(sys, "stdin", io.StringIO(keys))
    code = demo.main(ARGV)
    out, err = capsys.readouterr()
    return code, out, err


def test_the_legend_comes_before_the_first_prompt_and_end_of_input_ends_cleanly(monkeypatch, capsys) -> None:
    code, out, err = _demo("dd", monkeypatch, capsys)
    assert code == 0 and err == ""
    lines = out.splitlines()
    legend = lines.index(KEY_LEGEND)
    first_prompt = next(i for i, line in enumerate(lines) if line.startswith("t=0 state="))
    assert legend == first_prompt - 1
    assert "w up" in KEY_LEGEND and "q quit" in KEY_LEGEND and "space stop" in KEY_LEGEND
    assert lines[-1] == "shieldgame demo: keyboard input ended"
    assert out.count("applied, reward") == 2  # both keys were played


def test_q_quits_cleanly(monkeypatch, capsys) -> None:
    code, out, err = _demo("dq", monkeypatch, capsys)
    assert code == 0 and err == ""
    assert out.splitlines()[-1] == "shieldgame demo: quit"
    assert out.count("applied, reward") == 1


def test_ctrl_c_exits_130_with_one_line() -> None:
    child = subprocess.Popen(
        [sys.executable, "-m", "shieldgame.scripts.cli", "demo", *ARGV],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    seen = b""
    while b"q quits]: " not in seen:  # the first prompt: the demo now waits for a key
        chunk = os.read(child.stdout.fileno(), 4096)
        assert chunk, f"the demo ended before its first prompt: {seen.decode()!r} {child.stderr.read().decode()!r}"
        seen += chunk
    child.send_signal(signal.SIGINT)
    _, err = child.communicate(timeout=120)
    assert child.returncode == 130
    assert err.decode().strip() == "shieldgame demo: interrupted"
