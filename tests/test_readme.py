"""The README's Python examples, and those of the docs pages it points to, run as written (and say what they claim).

The README itself is a first screen: the two commands at the top, under 250
lines, a Testing entry, no figure tables (those live on the docs pages).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
#: the pages whose examples the README's sections point to (moved there from the README)
PAGES = [README, ROOT / "docs" / "training.md", ROOT / "docs" / "worlds.md", ROOT / "docs" / "properties.md"]


def _blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(encoding="utf-8"), flags=re.S)


CASES = [(page, i, code) for page in PAGES for i, code in enumerate(_blocks(page))]
BLOCKS = [code for page, _, code in CASES]


def test_the_readme_has_examples() -> None:
    assert len(_blocks(README)) >= 3
    assert len(_blocks(ROOT / "docs" / "training.md")) >= 4  # MaskablePPO, PPO, the DQN adapter, Tianshou
    assert len(_blocks(ROOT / "docs" / "worlds.md")) >= 2  # toy_text, the probabilistic controller


def test_the_readme_is_a_first_screen() -> None:
    text = README.read_text(encoding="utf-8")
    lines = text.splitlines()
    assert len(lines) < 250
    top = "\n".join(lines[:6])
    assert "bash scripts/setup.sh && .venv/bin/shieldgame reproduce" in top and "bash scripts/test.sh" in top
    assert "- [Testing](#testing)" in text and "\n## Testing\n" in text
    for words in ("this session", "these machines", "this machine", "../shared", "DESIGN.md", "beside this repository"):
        assert words not in text, words
    for page in re.findall(r"\]\((docs/[^)#]+)", text):  # every docs page it points to exists
        assert (ROOT / page).is_file(), page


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


@pytest.mark.parametrize("index", range(len(CASES)), ids=[f"{p.name}-{i + 1}" for p, i, _ in CASES])
def test_readme_example_runs(index: int, capsys) -> None:
    page, number, code = CASES[index]
    namespace: dict = {"__name__": "readme_example"}
    exec(compile(code, f"{page.name} example {number + 1}", "exec"), namespace)
    trace = namespace.get("trace")
    if trace is not None:  # the quick start: the shield takes the learner round the obstacle
        summary = trace.summary()
        assert summary["collisions"] == 0 and summary["goal_rate"] == 1.0 and summary["steps"] == 11
    runs = namespace.get("runs")
    if (
        runs is not None
    ):  # a third-party learner deployed under the predictive shield: safe, and at the goal from every start
        assert runs.summary()["collisions"] == 0 and runs.summary()["goal_rate"] == 1.0
    info = namespace.get("info")
    if isinstance(info, dict) and "applied" in info:  # the AEC loop: a random proposer, never a collision
        assert info["collision"] is False
    collisions = namespace.get("collisions")
    if collisions is not None:  # the Tianshou and PPO examples: a masked or correcting shield, never a collision
        assert collisions == 0
    if "shield_moves" in namespace:  # the Tianshou example collects 500 real steps
        assert len(namespace["shield_moves"]) == 500
