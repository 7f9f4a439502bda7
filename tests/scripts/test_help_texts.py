"""The help texts: every option of ``demo`` and ``train`` with a default says what it does and its default,
and the long commands bound their memory or say why they need no bound."""

from __future__ import annotations

import argparse

import pytest

from shieldgame.scripts import demo, train


def _parser(module, monkeypatch: pytest.MonkeyPatch) -> argparse.ArgumentParser:
    """The command's parser, caught when ``parse_args`` is first asked to parse."""
    captured: list[argparse.ArgumentParser] = []

    def grab(self, *args, **kwargs):
        captured.append(self)
        raise SystemExit(0)

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", grab)
    with pytest.raises(SystemExit):
        module.parse_args([])
    monkeypatch.undo()
    return captured[0]


@pytest.mark.parametrize("module", [demo, train], ids=["demo", "train"])
def test_every_option_with_a_default_has_a_help_text_naming_it(module, monkeypatch) -> None:
    parser = _parser(module, monkeypatch)
    for action in parser._actions:
        if not action.option_strings or action.help == argparse.SUPPRESS or isinstance(action, argparse._HelpAction):
            continue
        assert action.help, f"{action.option_strings[0]} has no help text"
        if action.default not in (None, False):
            text = action.help % {"default": action.default}
            assert "default" in text and str(action.default) in text, (action.option_strings[0], text)


@pytest.mark.parametrize(
    "command",
    [
        "bench",
        "demo",
        "multi",
        "reproduce",
        "soak",
        "train",
        "learn",
        "properties",
        "movers table",
        "movers soak",
        "movers minigrid",
    ],
)
def test_a_long_command_takes_a_memory_budget_or_says_why_not(command: str, capsys) -> None:
    from shieldgame.scripts.cli import main

    with pytest.raises(SystemExit) as exc:
        main([*command.split(), "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert exc.value.code == 0
    takes_it = "--memory-budget SIZE the most memory the run's tables may take" in text
    says_why = "No --memory-budget: every section measures the same built-in worlds and learners" in text
    assert takes_it != says_why, text  # exactly one of the two
    assert says_why == (command == "bench")
