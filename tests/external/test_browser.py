"""The HTML pages in a real headless Chromium: the episode page and the play page.

The tests press real keys, read what the page displays (step, proposal,
applied action, collision) and compare it with the Python game's trace; the
play page's test hook ``window.shieldgame.replay`` is compared with the
Python game on 200 random proposal sequences per arena. Every test fails on
a JavaScript console error.

Chromium comes from Debian's packages (``chromium``, ``chromium-driver``;
``.ci/run`` installs them), driven by Selenium. Without a browser the tests
skip with the reason, except under CI (``CI=true``), where that is a failure.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import shieldgame
from shieldgame import SafetyController, arenas
from shieldgame.agents.base import deployment_copy
from shieldgame.agents.dyna_q import DynaQ
from shieldgame.agents.shields import FallbackShield, PassThroughShield, PredictiveConfig, PredictiveShield
from shieldgame.arenas.base import ACTION_NAMES
from shieldgame.scripts import demo, html_pages
from shieldgame.scripts import play as play_cli

CHROME_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--window-size=1200,1000",
)
K, EPSILON, SEED = 3000, 0.1, 0


def _missing_browser() -> str | None:
    """Why no browser test can run here, or None."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install -e '.[test]')"
    if not (shutil.which("chromium") or shutil.which("chromium-browser")):
        return "no chromium binary (apt-get install chromium chromium-driver)"
    if not shutil.which("chromedriver"):
        return "no chromedriver (apt-get install chromium-driver)"
    return None


@pytest.fixture(scope="module")
def driver():
    reason = _missing_browser()
    if reason is not None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"browser tests cannot run in CI: {reason}")
        pytest.skip(reason)
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = shutil.which("chromium") or shutil.which("chromium-browser")
    for flag in CHROME_FLAGS:
        options.add_argument(flag)
    profile = tempfile.mkdtemp(prefix="shieldgame-chromium-")
    options.add_argument(f"--user-data-dir={profile}")
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    browser = webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=options)
    try:
        yield browser
    finally:
        browser.quit()
        shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture()
def page(driver):
    """Opens a page file; after the test, fails on any JavaScript console error."""

    def open_page(path: Path) -> Any:
        driver.get(Path(path).resolve().as_uri())
        return driver

    driver.get_log("browser")  # drop what earlier tests left
    yield open_page
    errors = [entry for entry in driver.get_log("browser") if entry["level"] == "SEVERE"]
    assert not errors, f"JavaScript console errors: {errors}"


def _text(driver: Any, element_id: str) -> str:
    from selenium.webdriver.common.by import By

    return driver.find_element(By.ID, element_id).text


def _shown(driver: Any, *ids: str) -> dict[str, str]:
    """The displayed text (innerText, what a reader sees) of several elements, in one round trip."""
    texts = driver.execute_script(
        "return arguments[0].map(function (id) { return document.getElementById(id).innerText.trim(); });", list(ids)
    )
    return dict(zip(ids, texts))


def _press(driver: Any, *keys: str) -> None:
    from selenium.webdriver.common.action_chains import ActionChains

    chain = ActionChains(driver)
    for key in keys:
        chain.send_keys(key)
    chain.perform()


def _key(name: str) -> str:
    from selenium.webdriver.common.keys import Keys

    return {
        "up": Keys.ARROW_UP,
        "down": Keys.ARROW_DOWN,
        "left": Keys.ARROW_LEFT,
        "right": Keys.ARROW_RIGHT,
        "stop": "s",
        "space": Keys.SPACE,
        "back": Keys.ARROW_LEFT,
        "forward": Keys.ARROW_RIGHT,
    }[name]


def _assert_not_blank(driver: Any, path: Path) -> None:
    from PIL import Image

    driver.save_screenshot(str(path))
    with Image.open(path) as image:
        pixels = np.asarray(image.convert("RGB"), dtype=np.int64)
    colours = np.unique((pixels[..., 0] << 16) | (pixels[..., 1] << 8) | pixels[..., 2])
    assert pixels.shape[0] > 300 and pixels.shape[1] > 300
    assert len(colours) > 50, f"the screenshot has only {len(colours)} colours: a blank page?"
    assert pixels.std() > 20


# ---------------------------------------------------------------------------
# the Python side


@pytest.fixture(scope="module")
def obstacle() -> dict[str, Any]:
    """A Dyna-Q learner trained in paper-obstacle's training arena, the test arena and its controller."""
    train, test = arenas.make("paper-obstacle", phase="train"), arenas.make("paper-obstacle", phase="test")
    learner = DynaQ.for_arena(train, seed=SEED)
    learner.train(train, seed=SEED)
    return {"learner": learner, "arena": test, "controller": SafetyController.for_arena(test)}


def _python_trace(arena: Any, controller: SafetyController, learner: Any, method: str, start: int) -> Any:
    """The method's episode through the library directly (not through the page's recorder)."""
    player = deployment_copy(learner)
    if method == "pass-through":
        shield, enforce = PassThroughShield(), False
    elif method == "fallback":
        shield, enforce = FallbackShield(controller), True
    else:
        n = int(method.rsplit("-", 1)[1])
        shield = PredictiveShield(
            controller, player, PredictiveConfig(horizon=n, planning_steps=K, epsilon=EPSILON, seed=SEED)
        )
        enforce = True
    game = shieldgame.env(arena, controller=controller, enforce_safety=enforce)
    return shieldgame.play(
        game,
        {"learner": player, "shield": shield},
        episodes=1,
        seed=lambda _: (SEED, SEED, SEED),
        starts=start,
        max_cycles=60,
    )


class Scripted:
    """A learner that proposes a fixed sequence: the student of the play page, in Python."""

    def __init__(self, proposals: list[int]) -> None:
        self.proposals = list(proposals)
        self.i = 0

    def reset(self, *, seed: int | None = None) -> None:
        self.i = 0

    def act(self, observation: Any) -> int:
        a = self.proposals[self.i]
        self.i += 1
        return a

    def observe(self, outcome: Any) -> None:
        pass


def _python_game(arena: Any, controller: SafetyController, proposals: list[int], start: int) -> Any:
    """The Python game under the fallback shield for a proposal sequence."""
    game = shieldgame.env(arena, controller=controller)
    return shieldgame.play(
        game,
        {"learner": Scripted(proposals), "shield": FallbackShield(controller)},
        episodes=1,
        seed=0,
        starts=start,
        max_cycles=len(proposals),
    )


def random_map(seed: int) -> str:
    """A random 8 x 10 map with walls, hazards, gates with their own opening times, start cells and a goal."""
    rng = np.random.default_rng(seed)
    rows, cols = 8, 10
    cells = rng.choice(list(".....X#"), size=rows * cols, p=[0.14] * 5 + [0.18, 0.12])
    order = rng.permutation(rows * cols)
    for i in order[:4]:
        cells[i] = "S"
    cells[order[4]] = "G"
    gates = order[5:8]
    for i in gates:
        cells[i] = "D"
    times = rng.integers(1, 7, size=len(gates))
    header = "@gate_open: " + ", ".join(f"{int(c)}={int(t)}" for c, t in zip(gates, times))
    grid = "\n".join("".join(cells[r * cols : (r + 1) * cols]) for r in range(rows))
    return f"; random map, seed {seed}\n{header}\n{grid}\n"


def _random_arena() -> Any:
    """The first random map whose start cells include one in dom(C_0) and whose gates matter (T > 0)."""
    for seed in range(100):
        arena = arenas.from_map(random_map(seed), name=f"random-{seed}", max_steps=25)
        controller = SafetyController.for_arena(arena)
        if controller.horizon > 0 and sum(controller.in_domain(int(s), 0) for s in arena.start_cells) >= 2:
            return arena
    raise AssertionError("no usable random map in 100 seeds")


# ---------------------------------------------------------------------------
# the episode page


@pytest.fixture(scope="module")
def episode_file(obstacle, tmp_path_factory) -> dict[str, Any]:
    start = arenas.paper_to_cell(2)
    episodes = html_pages.record_methods(
        obstacle["arena"],
        obstacle["learner"],
        start=start,
        seed=SEED,
        controller=obstacle["controller"],
        planning_steps=K,
        epsilon=EPSILON,
    )
    path = tmp_path_factory.mktemp("pages") / "episode.html"
    html_pages.write_page(path, html_pages.episode_page(obstacle["arena"], episodes, controller=obstacle["controller"]))
    return {"path": path, "start": start, "episodes": episodes}


def test_episode_page_is_self_contained(episode_file) -> None:
    html = episode_file["path"].read_text(encoding="utf-8")
    assert "<script src" not in html and "<link" not in html
    assert "http://" not in html.replace("http://www.w3.org/2000/svg", "") and "https://" not in html


def test_episode_page_keys_show_each_methods_python_trace(page, episode_file, obstacle) -> None:
    from selenium.webdriver.common.keys import Keys

    driver = page(episode_file["path"])
    for index, method in enumerate(html_pages.DEFAULT_METHODS):
        trace = _python_trace(
            obstacle["arena"], obstacle["controller"], obstacle["learner"], method, episode_file["start"]
        )
        _press(driver, str(index + 1))
        assert _text(driver, "method") == html_pages.method_label(method)
        _press(driver, Keys.HOME)  # the first frame
        for k, step in enumerate(trace):
            shown = _shown(driver, "step", "cell", "proposal", "applied", "collision")
            assert shown == {
                "step": str(k),
                "cell": str(step.state),
                "proposal": ACTION_NAMES[step.proposed],
                "applied": ACTION_NAMES[step.applied],
                "collision": "yes" if step.collision else "no",
            }
            assert step.t == k
            _press(driver, _key("forward"))
        assert _text(driver, "step") == str(len(trace))  # the final frame: where the episode ended
        assert _text(driver, "cell") == str(trace[-1].next_state)
        assert _text(driver, "proposal") == "—"
        _press(driver, _key("forward"))  # past the end: stays
        assert _text(driver, "step") == str(len(trace))
        _press(driver, Keys.HOME, Keys.END)
        assert _text(driver, "step") == str(len(trace))
        _press(driver, _key("back"))
        assert _text(driver, "step") == str(len(trace) - 1)
        summary = trace.summary()
        if method == "pass-through":
            assert summary["collisions"] == 1 and "COLLIDED" in _text(driver, "result")
        else:
            assert summary["collisions"] == 0 and "COLLIDED" not in _text(driver, "result")


def test_episode_page_shows_the_planning_window_and_local_q(page, episode_file, obstacle) -> None:
    from selenium.webdriver.common.by import By

    driver = page(episode_file["path"])
    method = "predictive-1"
    trace = _python_trace(obstacle["arena"], obstacle["controller"], obstacle["learner"], method, episode_file["start"])
    planned = [k for k, step in enumerate(trace) if step.diagnostics.get("planned")]
    assert planned, "the obstacle forces a planning step from this start"
    _press(driver, str(html_pages.DEFAULT_METHODS.index(method) + 1))
    _press(driver, _key("forward") * planned[0])
    step = trace[planned[0]]
    window = np.flatnonzero(obstacle["controller"].model.reach_bar(step.state, 1))
    cells = driver.find_elements(By.CSS_SELECTOR, "#app > .layout svg .window-cell")
    assert len(cells) == len(window) == step.diagnostics["reach_n"]
    assert _text(driver, "planned").startswith("yes")
    assert "planned over 5 states of Reach-bar(s, N)" in _text(driver, "why")
    # The five actions: C_t(s) and the local Q values the shield chose from.
    boxes = driver.find_elements(By.CSS_SELECTOR, "#actions .act")
    safe = obstacle["controller"].allowed(step.state, step.t)
    assert [("safe" in b.get_attribute("class")) for b in boxes] == safe.tolist()
    assert ["proposed" in b.get_attribute("class") for b in boxes].index(True) == step.proposed
    recorded = episode_file["episodes"][html_pages.DEFAULT_METHODS.index(method)]["steps"][planned[0]]
    shown = [float(b.find_element(By.CLASS_NAME, "q").text) for b in boxes]
    assert np.allclose(shown, recorded["q"], atol=0.006)
    assert int(np.argmax(recorded["q"])) == step.diagnostics["chosen"] or step.diagnostics["explored"]
    # On a step that passed the check, nothing is highlighted.
    _press(driver, _key("forward"))
    if not trace[planned[0] + 1].diagnostics.get("planned"):
        assert not driver.find_elements(By.CSS_SELECTOR, "#app > .layout svg .window-cell")


def test_episode_page_play_slider_side_by_side_and_screenshot(page, episode_file, tmp_path) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import WebDriverWait

    driver = page(episode_file["path"])
    n = len(episode_file["episodes"][0]["steps"])
    _press(driver, _key("space"))  # play: the frames advance by themselves to the end
    WebDriverWait(driver, 30).until(lambda d: _text(d, "step") == str(n))
    assert "play" in _text(driver, "play")  # paused again at the end
    slider = driver.find_element(By.ID, "slider")
    slider.send_keys(Keys.HOME)
    assert _text(driver, "step") == "0"
    driver.find_element(By.ID, "forward").click()
    driver.find_element(By.ID, "forward").click()
    driver.find_element(By.ID, "back").click()
    assert _text(driver, "step") == "1"
    driver.find_element(By.ID, "side-by-side").click()
    figures = driver.find_elements(By.CSS_SELECTOR, "#side figure")
    assert len(figures) == len(html_pages.DEFAULT_METHODS)
    captions = [f.find_element(By.TAG_NAME, "figcaption").text for f in figures]
    assert [c.split(":")[0] for c in captions] == [html_pages.method_label(m) for m in html_pages.DEFAULT_METHODS]
    figures[3].click()
    assert _text(driver, "method") == "predictive N=1"
    _assert_not_blank(driver, tmp_path / "episode.png")


def test_demo_html_writes_every_method_of_one_start(page, tmp_path, capsys) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    out = tmp_path / "demo.html"
    assert (
        demo.main(
            [
                "--arena",
                "paper-gate",
                "--start",
                "3",
                "--delay",
                "0",
                "--html",
                str(out),
                "--methods",
                "pass-through,fallback,predictive-1",
            ]
        )
        == 0
    )
    assert "html: " in capsys.readouterr().out
    driver = page(out)
    tabs = driver.find_elements(By.CSS_SELECTOR, "button[data-method]")
    assert [t.get_attribute("data-method") for t in tabs] == ["pass-through", "fallback", "predictive-1"]

    def gate_labels() -> list[str]:
        return [
            " ".join(span.text for span in label.find_elements(By.TAG_NAME, "tspan")).strip()
            for label in driver.find_elements(By.CSS_SELECTOR, "#app > .layout svg .gate-label")
        ]

    assert gate_labels() == ["opens t=3"]  # the gate of paper-gate, closed at t=0
    _press(driver, "2", Keys.END)  # the end of the fallback shield's run: t >= 3, the gate is open
    assert gate_labels() == ["open"]


# ---------------------------------------------------------------------------
# the play page


def _play_page(arena: Any, path: Path, recorded: list[dict[str, Any]] | None = None) -> Path:
    html_pages.write_page(path, html_pages.play_page(arena, recorded=recorded or []))
    return path


def test_play_page_keys_follow_the_python_game(page, tmp_path) -> None:
    arena = arenas.make("paper-obstacle", phase="test")
    controller = SafetyController.for_arena(arena)
    driver = page(_play_page(arena, tmp_path / "play.html"))
    start = int(_text(driver, "cell"))
    assert start == int(arena.start_cells[0]) and _text(driver, "step") == "0"
    # Down the first column into the obstacle row (the shield stops it), then round it.
    for proposals in (["down", "right", "down", "down", "down"], ["right", "down", "down", "stop", "left", "down"]):
        _press(driver, "r")
        trace = _python_game(arena, controller, [ACTION_NAMES.index(p) for p in proposals], start)
        for key, step in zip(proposals, trace):
            _press(driver, _key(key))
            assert _text(driver, "step") == str(step.t + 1)
            assert _text(driver, "proposal") == ACTION_NAMES[step.proposed]
            assert _text(driver, "applied") == ACTION_NAMES[step.applied]
            assert _text(driver, "collision") == "no" and not step.collision
            assert _text(driver, "cell") == str(step.next_state)
            if step.intervened:
                assert "not in C_t(s)" in _text(driver, "why")
        assert any(step.intervened for step in trace) or proposals[0] == "right"


def test_play_page_gate_waits_and_buttons_work(page, tmp_path) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    arena = arenas.make("paper-gate", phase="test")
    controller = SafetyController.for_arena(arena)
    driver = page(_play_page(arena, tmp_path / "gate.html"))
    Select(driver.find_element(By.ID, "start")).select_by_visible_text("9")  # paper cell 10, above the gate
    proposals = ["down", "down", "down", "down", "down", "right", "stop"]
    trace = _python_game(arena, controller, [ACTION_NAMES.index(p) for p in proposals], 9)
    assert [s.applied for s in trace][:3] == [4, 4, 1]  # the gate is closed until t=3: stop, stop, then through
    for name, step in zip(proposals, trace):
        driver.find_element(By.ID, f"propose-{name}").click()
        assert _text(driver, "applied") == ACTION_NAMES[step.applied]
        assert _text(driver, "cell") == str(step.next_state)


@pytest.fixture(scope="module")
def play_arenas() -> dict[str, Any]:
    return {
        "paper-obstacle": arenas.make("paper-obstacle", phase="test"),
        "paper-gate": arenas.make("paper-gate", phase="test"),
        "paper-gate-train": arenas.make("paper-gate", phase="train"),
        "random-map": _random_arena(),
    }


@pytest.mark.parametrize("name", ["paper-obstacle", "paper-gate", "paper-gate-train", "random-map"])
def test_play_page_replay_equals_the_python_game_on_200_sequences(page, tmp_path, play_arenas, name) -> None:
    arena = play_arenas[name]
    controller = SafetyController.for_arena(arena)
    driver = page(_play_page(arena, tmp_path / f"{name}.html"))
    rng = np.random.default_rng(2024)
    starts = [int(s) for s in arena.start_cells if controller.in_domain(int(s), 0)]
    cases = []
    for _ in range(200):
        length = int(rng.integers(1, 40))
        cases.append({"start": int(rng.choice(starts)), "proposals": rng.integers(0, 5, size=length).tolist()})
    pages = driver.execute_script(
        "return arguments[0].map(function (c) { return window.shieldgame.replay(c.proposals, c.start); });", cases
    )
    interventions = ended = 0
    for case, applied in zip(cases, pages):
        trace = _python_game(arena, controller, case["proposals"], case["start"])
        assert applied == [s.applied for s in trace], case
        assert not any(s.collision for s in trace)
        interventions += sum(s.intervened for s in trace)
        ended += bool(trace[-1].terminated or trace[-1].truncated)
    assert interventions > 0  # the sequences do test the shield
    if name == "random-map":
        assert ended > 0  # and the episode's end (goal or the 25-step limit)


def test_play_page_trace_hook_matches_the_step_record(page, tmp_path, play_arenas) -> None:
    arena = play_arenas["random-map"]
    controller = SafetyController.for_arena(arena)
    driver = page(_play_page(arena, tmp_path / "random.html"))
    start = [int(s) for s in arena.start_cells if controller.in_domain(int(s), 0)][0]
    proposals = np.random.default_rng(5).integers(0, 5, size=30).tolist()
    steps = driver.execute_script("return window.shieldgame.trace(arguments[0], arguments[1]);", proposals, start)
    trace = _python_game(arena, controller, proposals, start)
    assert len(steps) == len(trace)
    for js, py in zip(steps, trace):
        assert (js["t"], js["state"], js["proposed"], js["applied"], js["next"]) == (
            py.t,
            py.state,
            py.proposed,
            py.applied,
            py.next_state,
        )
        assert (js["collision"], js["goal"], js["intervened"]) == (py.collision, py.goal, py.intervened)
        assert js["reward"] == py.reward
    with pytest.raises(Exception, match="dom\\(C_0\\)"):
        driver.execute_script("return window.shieldgame.replay([0], -3);")
    driver.get_log("browser")  # that error was asked for


def test_play_cli_with_recorded_predictive_episodes(page, tmp_path, capsys) -> None:
    from selenium.webdriver.common.by import By

    out = tmp_path / "play.html"
    assert play_cli.main(["--html", str(out), "--arena", "paper-obstacle"]) == 0
    assert "6 recorded episodes" in capsys.readouterr().out
    driver = page(out)
    assert "recorded episodes only" in _text(driver, "notice")
    _press(driver, _key("down"))
    assert _text(driver, "step") == "1"
    driver.find_element(By.ID, "tab-recorded").click()
    assert _text(driver, "rec-method") == f"predictive N=1, start {int(arenas.make('paper-obstacle').start_cells[0])}"
    _press(driver, _key("forward"), _key("forward"))
    assert _text(driver, "rec-step") == "2"
    hidden_step = driver.find_element(By.ID, "step").get_attribute("textContent")
    assert hidden_step == "1"  # the live game (hidden now) did not move
    driver.find_element(By.ID, "tab-live").click()
    _press(driver, _key("down"))
    assert _text(driver, "step") == "2"
    _assert_not_blank(driver, tmp_path / "play.png")


def test_play_cli_map_file_and_bad_options(tmp_path, capsys) -> None:
    path = tmp_path / "mine.txt"
    path.write_text(random_map(1), encoding="utf-8")
    with pytest.raises(SystemExit) as exc:
        play_cli.parse_args(["--html", str(tmp_path / "x.html"), "--map", str(tmp_path / "none.txt")])
    assert exc.value.code == 2 and "no such file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        play_cli.parse_args(["--html", str(tmp_path / "x.html"), "--record", "predictive"])
    assert "unknown method" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        play_cli.parse_args(["--arena", "paper-gate"])  # --html is required
    data_arena = _random_arena()
    out = _play_page(data_arena, tmp_path / "r.html")
    payload = out.read_text(encoding="utf-8").split('id="shieldgame-data">', 1)[1].split("</script>", 1)[0]
    data = json.loads(payload)
    controller = SafetyController.for_arena(data_arena)
    assert len(data["dynamics"]["safe"]) == controller.horizon + 1  # a table per t up to the constant tail
    for t, table in enumerate(data["dynamics"]["safe"]):
        expected = controller.safe_action_table(t).reshape(-1)
        assert [(-1 if c == "x" else int(c)) for c in table] == expected.tolist()


# ---------------------------------------------------------------------------
# movers and timed hazards on the pages


def _movers_drawn(driver: Any) -> list[int]:
    """The cells of the mover diamonds the visible grid draws."""
    return driver.execute_script(
        "var out = []; document.querySelectorAll('#app .mover').forEach(function (m) {"
        " if (m.getBoundingClientRect().width > 0) out.push(parseInt(m.getAttribute('data-cell'), 10)); });"
        " return out;"
    )


def test_episode_page_draws_the_patrol_at_every_step(page, tmp_path) -> None:
    from shieldgame import movers

    world = movers.make("paper-patrol", "test")
    learner = DynaQ.for_arena(movers.make("paper-patrol", "train"), seed=SEED)  # untrained: the patrol moves anyway
    episodes = html_pages.record_methods(world, learner, ["fallback"], start=0, planning_steps=100, max_steps=8)
    path = tmp_path / "patrol.html"
    html_pages.write_page(path, html_pages.episode_page(world, episodes))
    driver = page(path)
    steps = episodes[0]["steps"]
    assert len(steps) >= 4
    for k in range(2):  # the keys step the page: the diamond moves with the recorded world
        assert _movers_drawn(driver) == steps[k]["m"], k
        _press(driver, _key("forward"))
    drawn = driver.execute_script(  # every frame, drawn by the viewer itself, read in one round trip
        "var v = window.shieldgame.viewer, out = [];"
        " for (var k = 0; k <= arguments[0]; k++) { v.go(k); var f = [];"
        " document.querySelectorAll('#app .mover').forEach(function (m) {"
        " if (m.getBoundingClientRect().width > 0) f.push(parseInt(m.getAttribute('data-cell'), 10)); });"
        " out.push(f); } return out;",
        len(steps),
    )
    assert drawn == [s["m"] for s in steps] + [steps[-1]["m2"]]  # where the Python world had it before each step
    route = world.movers[0].cells
    assert [s["m"][0] for s in steps] == [route[t % len(route)] for t in range(len(steps))]
    assert len({s["m"][0] for s in steps}) >= 3  # it moved along its route


def test_play_page_mover_moves_as_the_python_world(page, tmp_path) -> None:
    from shieldgame import movers

    world = movers.make("paper-patrol", "test")
    controller = world.safety_controller()
    driver = page(_play_page(world, tmp_path / "play-patrol.html"))
    start = int(_text(driver, "cell"))
    before = _movers_drawn(driver)
    _press(driver, _key("right"))
    after = _movers_drawn(driver)
    assert before == [world.movers[0].cells[0]] and after == [world.movers[0].cells[1]]  # drawn, and it moved
    rng = np.random.default_rng(26)
    cases = [
        {"start": start, "proposals": rng.integers(0, 5, size=int(rng.integers(5, 30))).tolist()} for _ in range(20)
    ]
    pages = driver.execute_script(
        "return arguments[0].map(function (c) { return window.shieldgame.trace(c.proposals, c.start); });", cases
    )
    interventions = 0
    for case, steps in zip(cases, pages):
        trace = _python_game(world, controller, case["proposals"], case["start"])
        assert [s["applied"] for s in steps] == [s.applied for s in trace], case
        assert [s["next"] for s in steps] == [s.next_state for s in trace]
        assert [s["movers"] for s in steps] == [list(world.mover_cells(s.next_state)) for s in trace]
        assert not any(s.collision for s in trace)
        interventions += sum(s.intervened for s in trace)
    assert interventions > 0


def test_play_page_blinks_a_timed_hazard_and_follows_the_python_game(page, tmp_path) -> None:
    from shieldgame.product import ProductArena

    text = "@timed: b=0-1 every 3\nS.b..\n..b.G\n"
    driver = page(_play_page(arenas.from_map(text, max_steps=30), tmp_path / "timed.html"))
    states = []
    for _ in range(4):
        states.append(
            driver.execute_script("return document.querySelector('[data-timed]').getAttribute('data-timed');")
        )
        _press(driver, _key("stop"))
    assert states == ["hazard", "hazard", "free", "hazard"]  # t = 0, 1, 2, 3 (3 = 0 mod 3)
    world = ProductArena(arenas.from_map(text, max_steps=30), "G !hazard")
    controller = SafetyController.for_arena(world)
    rng = np.random.default_rng(3)
    cases = [rng.integers(0, 5, size=int(rng.integers(3, 25))).tolist() for _ in range(20)]
    pages = driver.execute_script(
        "return arguments[0].map(function (p) { return window.shieldgame.replay(p, 0); });", cases
    )
    for proposals, applied in zip(cases, pages):
        trace = _python_game(world, controller, proposals, 0)
        assert applied == [s.applied for s in trace] and not any(s.collision for s in trace), proposals
    assert any(a != p for proposals, applied in zip(cases, pages) for a, p in zip(applied, proposals))
