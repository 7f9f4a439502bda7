"""Every option of ``shieldgame demo`` and ``shieldgame train`` that has a default says what it does and its default."""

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
