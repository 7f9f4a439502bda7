"""scripts/html_pages.py without a browser: what the pages carry, and reproduce's page of the figure's runs.

(The pages in a real browser: tests/external/test_browser.py.)
"""

from __future__ import annotations

import json
import re
from typing import Any

import numpy as np
import pytest

from shieldgame import SafetyController, arenas
from shieldgame.agents.dyna_q import DynaQ
from shieldgame.scripts import html_pages
from shieldgame.scripts import reproduce_runs as runs
from shieldgame.scripts.reproduce_figures import PAGE_METHODS, episode_page, figure_start


def _data(html: str) -> dict[str, Any]:
    payload = html.split('id="shieldgame-data">', 1)[1].split("</script>", 1)[0]
    return json.loads(payload)


@pytest.fixture(scope="module")
def gate() -> dict[str, Any]:
    train, test = arenas.make("paper-gate", phase="train"), arenas.make("paper-gate", phase="test")
    learner = DynaQ.for_arena(train, seed=3)
    learner.train(train, seed=3)
    return {"learner": learner, "arena": test, "controller": SafetyController.for_arena(test)}


def test_pages_load_nothing_from_outside(gate) -> None:
    episodes = html_pages.record_methods(gate["arena"], gate["learner"], ["fallback"], start=9, planning_steps=100)
    for html in (html_pages.episode_page(gate["arena"], episodes), html_pages.play_page(gate["arena"])):
        assert not re.search(r"<script[^>]+src|<link|<img|<iframe|@import|url\(", html)
        assert not re.search(r"https?://(?!www\.w3\.org/2000/svg)", html)
        assert html.count("<script") == 2  # the data and the code, both inline


def test_recorded_steps_follow_the_controller(gate) -> None:
    controller = gate["controller"]
    episodes = html_pages.record_methods(
        gate["arena"], gate["learner"], start=10, controller=controller, planning_steps=300
    )
    assert [e["method"] for e in episodes] == list(html_pages.DEFAULT_METHODS)
    for episode in episodes:
        cells = [episode["start"]] + [s["s2"] for s in episode["steps"]]
        assert [s["s"] for s in episode["steps"]] == cells[:-1]
        for s in episode["steps"]:
            assert s["safe"] == controller.allowed(s["s"], s["t"]).astype(int).tolist()
            if episode["method"] != "pass-through":
                assert s["safe"][s["a"]] == 1 and not s["col"]  # the guarantee, on the page too
            if s["planned"]:
                horizon = int(episode["method"].rsplit("-", 1)[1])
                assert s["win"] == np.flatnonzero(controller.model.reach_bar(s["s"], horizon)).tolist()
                assert len(s["q"]) == 5 and s["chosen"] is not None and "planned over" in s["why"]
            elif episode["method"] == "fallback" and s["a"] != s["p"]:
                assert "not in C_t(s)" in s["why"]


def test_reproduce_page_shows_the_figures_runs() -> None:
    settings = runs.Settings(seeds=(0,), qnetwork_seeds=(), k=300, max_steps=40, arenas=("paper-obstacle",))
    collected = runs.collect(settings, jobs=1, progress=False)["runs"]["paper-obstacle"]
    data = _data(episode_page("paper-obstacle", collected, settings))
    start = figure_start("paper-obstacle", collected)
    index = runs.start_cells("paper-obstacle").index(start)
    assert [e["method"] for e in data["episodes"]] == list(PAGE_METHODS.values())
    for method, episode in zip(PAGE_METHODS, data["episodes"]):
        figure_run = collected[method][index]
        assert figure_run.start == episode["start"] == start
        assert [start] + [s["s2"] for s in episode["steps"]] == list(figure_run.path)
        assert episode["summary"]["collisions"] == figure_run.collisions


def test_bad_input_is_named(gate) -> None:
    from shieldgame.arenas.toy_text import ToyTextArena

    with pytest.raises(ValueError, match="unknown method 'predictive'"):
        html_pages.record_episode(gate["arena"], gate["learner"], "predictive", start=9)
    with pytest.raises(TypeError, match="grid arenas"):
        html_pages.play_page(ToyTextArena("CliffWalking-v1"))
    with pytest.raises(ValueError, match="episodes is empty"):
        html_pages.episode_page(gate["arena"], [])
    with pytest.raises(ValueError, match="methods is empty"):
        html_pages.record_methods(gate["arena"], gate["learner"], [], start=9)
