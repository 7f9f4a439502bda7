"""scripts/worlds.py: shielded learning on CliffWalking never falls; the CLI refuses bad options."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from shieldgame.scripts import worlds


def test_shielded_learning_never_falls_and_the_unshielded_learner_does(tmp_path: Path) -> None:
    results = worlds.cliff_experiment(episodes=4, seeds=1, max_steps=120, planning_k=50, out=tmp_path)
    runs = results["runs"]
    for learner in ("dyna-q", "q-learning"):
        assert sum(runs[f"{learner}/none"]["falls_total_per_seed"]) > 0, "the unshielded learner should fall"
        for kind in ("fallback", "fallback+proposal", "predictive", "predictive+proposal"):
            assert runs[f"{learner}/{kind}"]["falls_total_per_seed"] == [0], kind
    saved = json.loads((tmp_path / "cliff.json").read_text())
    assert saved["runs"].keys() == runs.keys()
    assert (tmp_path / "cliff.png").stat().st_size > 0


def test_proposal_credit_is_validated() -> None:
    with pytest.raises(ValueError, match="credit"):
        worlds.play_episode(None, None, None, seed=0, credit="all")


def test_the_old_proposal_spelling_still_plays_with_a_deprecation_warning() -> None:
    from shieldgame import SafetyController
    from shieldgame.agents import FallbackShield
    from shieldgame.agents.dyna_q import QLearning
    from shieldgame.arenas.toy_text import ToyTextArena
    from shieldgame.game import raw_env

    arena = ToyTextArena("CliffWalking-v1", max_steps=30)
    controller = SafetyController.for_arena(arena, fallback=arena.fallback_action)
    learner = QLearning(arena.n_states, arena.n_actions, seed=0)
    game = raw_env(arena, controller=controller)
    with pytest.warns(DeprecationWarning, match="credit='proposal' is deprecated.*'proposed'"):
        episode = worlds.play_episode(game, learner, FallbackShield(controller), seed=0, credit="proposal")
    assert episode.steps > 0 and episode.collisions == 0


@pytest.mark.parametrize("argv", [["--seeds", "0"], ["--seeds", "two"], ["--only", "taxi"], ["--jobs", "0"]])
def test_bad_options_exit_with_a_message_and_write_nothing(argv: list[str], tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        worlds.main([*argv, "--out", str(out)])
    assert exc.value.code == 2
    assert "error:" in capsys.readouterr().err
    assert not out.exists()


def test_minigrid_deployment_shields_never_enter_lava_and_record_captioned_frames() -> None:
    pytest.importorskip("minigrid")
    from shieldgame.agents import PredictiveConfig

    learner, _ = worlds.train_minigrid(seed=0, episodes=30)  # barely trained: it wanders
    arena = worlds._minigrid_arena("MiniGrid-DistShift1-v0", render=True)
    frame_height = arena.render_rgb().shape[0]
    for kind in ("fallback", "predictive"):
        player = worlds.carry_over(learner, arena, arena)
        episode = worlds.deploy(
            player, arena, kind, PredictiveConfig(horizon=1, planning_steps=50, seed=0), record=True
        )
        assert episode.collisions == 0, kind
        assert len(episode.frames) == episode.steps + 1
        assert all(f.shape[0] > frame_height for f in episode.frames)  # a caption strip below the world
