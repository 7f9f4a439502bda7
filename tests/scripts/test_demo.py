"""scripts/demo.py: one shielded episode in the terminal (proposed vs applied, and why) and as a GIF."""

from __future__ import annotations

from pathlib import Path

import pytest

from shieldgame.scripts import demo


def _run(argv: list[str]) -> dict:
    return demo.run(demo.parse_args([*argv, "--delay", "0"]))


def test_predictive_episode_reaches_the_goal_and_the_gif_has_a_frame_per_step(tmp_path: Path, capsys) -> None:
    from PIL import Image

    gif = tmp_path / "ep.gif"
    result = _run(["--arena", "paper-obstacle", "--shield", "predictive", "--start", "1", "--gif", str(gif)])
    assert result["goal"] and result["collisions"] == 0
    out = capsys.readouterr().out
    assert "why: " in out and "planned over" in out  # the obstacle forces at least one planning step
    assert "proposed" in out and "applied" in out
    with Image.open(gif) as image:
        assert image.n_frames == result["steps"] + 1


def test_pass_through_shows_the_collision_and_fallback_prevents_it(capsys) -> None:
    unshielded = _run(["--arena", "paper-obstacle", "--shield", "pass-through", "--start", "1"])
    assert unshielded["collisions"] == 1 and not unshielded["goal"]
    assert "COLLISION" in capsys.readouterr().out
    shielded = _run(["--arena", "paper-obstacle", "--shield", "fallback", "--start", "1", "--max-steps", "20"])
    assert shielded["collisions"] == 0 and shielded["interventions"] > 0


@pytest.mark.parametrize(
    "argv",
    [
        ["--arena", "nowhere"],
        ["--learner", "random", "--shield", "predictive"],
        ["--max-steps", "0"],
        ["--horizon", "-1"],
    ],
)
def test_bad_options_exit_with_a_message(argv: list[str], capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        demo.parse_args(argv)
    assert exc.value.code == 2
    assert "error:" in capsys.readouterr().err
