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


def test_mover_steps_carry_the_movers_cells_and_cells_not_product_states() -> None:
    from shieldgame import movers

    world = movers.make("paper-chaser", "test", policy="chase")
    controller = world.safety_controller()
    learner = DynaQ.for_arena(movers.make("paper-chaser", "train"), seed=0)
    (episode,) = html_pages.record_methods(world, learner, ["fallback"], start=0, max_steps=15, seed=4)
    steps = episode["steps"]
    assert len(steps) == 15
    state = world.start_state(0)
    for step in steps:  # replay the recorded applied actions through the rules: the cells and the chaser's moves
        assert step["s"] == world.world_state(state) and step["m"] == list(world.mover_cells(state))
        cell, chaser = step["s2"], step["m2"][0]
        assert cell == world.world.successors()[step["s"], step["a"], 0]
        assert abs(chaser // 7 - step["m"][0] // 7) + abs(chaser % 7 - step["m"][0] % 7) <= 1
        assert step["safe"] == controller.allowed(state, 0).astype(int).tolist() and step["safe"][step["a"]] == 1
        state = next(s for s in controller.model.successors[state, step["a"]] if world.mover_cells(s) == (chaser,))
        assert world.world_state(state) == cell and not step["col"]
    data = _data(html_pages.episode_page(world, [episode]))
    assert data["arena"]["movers"] == 1 and data["arena"]["domain0"][0] == "1"


def test_a_repeating_timed_map_is_played_over_its_clock_on_both_pages() -> None:
    from shieldgame.product import ProductArena

    text = "@timed: b=0-1 every 3\nS.b..\n..b.G\n"
    world = arenas.from_map(text, max_steps=30)
    data = _data(html_pages.play_page(world))
    arena, dynamics = data["arena"], data["dynamics"]
    assert arena["period"] == 3 and arena["timed"] == {"b": "0-1 every 3"}
    assert [row[2] for row in arena["hazards"]] == ["1", "1", "0"]  # t = 0, 1, 2, then again
    product = ProductArena(arenas.from_map(text, max_steps=30), "G !hazard")
    controller = SafetyController.for_arena(product)
    assert dynamics["product"] and len(dynamics["safe"]) == 1
    table = [(-1 if c == "x" else int(c)) for c in dynamics["safe"][0]]
    assert table == controller.safe_action_table(0).reshape(-1).tolist()
    assert dynamics["start_of"][0] == product.start_state(0) and dynamics["cell"] == product.world_of.tolist()
    (episode,) = html_pages.record_methods(world, DynaQ.for_arena(world, seed=0), ["fallback"], start=0, max_steps=20)
    assert all(not s["col"] and s["safe"][s["a"]] for s in episode["steps"])
    assert all(not world.hazards(s["t"] + 1)[s["s2"]] for s in episode["steps"])


def test_the_play_command_takes_mover_arenas_and_mover_maps(tmp_path, capsys) -> None:
    from shieldgame import movers
    from shieldgame.scripts import play as play_cli

    out = tmp_path / "chaser.html"
    assert play_cli.main(["--html", str(out), "--arena", "paper-chaser", "--no-record"]) == 0
    data = _data(out.read_text(encoding="utf-8"))
    world = movers.make("paper-chaser", "test")
    assert data["arena"]["movers"] == 1 and data["dynamics"]["product"]
    assert data["dynamics"]["mcells"][world.start_state(0)] == [23]
    mover_map = tmp_path / "mine.txt"
    mover_map.write_text("@patrol: 3-5, 4\n@timed: b=0 every 2\nS.b...\n.....G\n", encoding="utf-8")
    assert play_cli.main(["--html", str(tmp_path / "mine.html"), "--map", str(mover_map), "--no-record"]) == 0
    data = _data((tmp_path / "mine.html").read_text(encoding="utf-8"))
    assert data["arena"]["period"] == 2 and data["arena"]["movers"] == 1 and data["dynamics"]["product"]
    with pytest.raises(SystemExit):
        play_cli.parse_args(["--html", str(tmp_path / "x.html"), "--arena", "paper-nowhere"])
    assert "paper-patrol" in capsys.readouterr().err  # the mover arenas are among the known ones
