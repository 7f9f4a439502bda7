"""The README's Python examples run as written (and say what they claim)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parent.parent / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), flags=re.S)


def test_the_readme_has_examples() -> None:
    assert len(BLOCKS) >= 3


@pytest.fixture(autouse=True)
def _one_torch_thread():
    # The examples' networks are tiny: on the 2 shared cores more threads only contend.
    try:
        import torch
    except ModuleNotFoundError:
        yield
        return
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_example_runs(index: int, capsys) -> None:
    namespace: dict = {"__name__": "readme_example"}
    exec(compile(BLOCKS[index], f"README.md example {index + 1}", "exec"), namespace)
    trace = namespace.get("trace")
    if trace is not None:  # the quick start: the shield takes the learner round the obstacle
        summary = trace.summary()
        assert summary["collisions"] == 0 and summary["goal_rate"] == 1.0 and summary["steps"] == 11
    runs = namespace.get("runs")
    if runs is not None:  # a third-party learner deployed under the predictive shield
        assert runs.summary()["collisions"] == 0
    info = namespace.get("info")
    if isinstance(info, dict) and "applied" in info:  # the AEC loop: a random proposer, never a collision
        assert info["collision"] is False
    collisions = namespace.get("collisions")
    if collisions is not None:  # the Tianshou and PPO examples: a masked or correcting shield, never a collision
        assert collisions == 0
    if "shield_moves" in namespace:  # the Tianshou example collects 500 real steps
        assert len(namespace["shield_moves"]) == 500
