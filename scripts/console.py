"""How the ``shieldgame`` subcommands present themselves: parsers, plain help text, missing extras.

* :func:`parser`: an ``argparse`` parser whose usage line names the
  subcommand (``usage: shieldgame train ...``) and whose description is the
  first paragraph of the command's docstring as plain text.
* :func:`plain`: docstring text without reST markup (````code````,
  ``:mod:`x```, ``::``), for help screens.
* :func:`require_extra`: the optional package a command needs, or one line
  on stderr with the install command and exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
from typing import Any

__all__ = ["parser", "plain", "require_extra", "MissingExtra"]

_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`~?([^`<]+?)(?:\s*<[^>]+>)?`")
_LITERAL = re.compile(r"``(.+?)``")


def plain(text: str) -> str:
    """``text`` with reST markup removed: ``:func:`x``` and ````x```` become ``x``, a closing ``::`` a ``:``."""
    text = _ROLE.sub(lambda m: m.group(1).rsplit(".", 1)[-1] if m.group(0).count("~") else m.group(1), text)
    text = _LITERAL.sub(r"\1", text)
    text = re.sub(r"(\S)::$", r"\1:", text, flags=re.M)
    return re.sub(r"^\s*::$\n?", "", text, flags=re.M)


def parser(command: str, doc: str | None, **kwargs: Any) -> argparse.ArgumentParser:
    """The parser of ``shieldgame <command>``: that usage line, the docstring's first paragraph as plain text."""
    description = plain((doc or "").strip().split("\n\n")[0]) if doc else None
    return argparse.ArgumentParser(prog=f"shieldgame {command}", description=description, **kwargs)


class MissingExtra(SystemExit):
    """Exit status 2 after the one-line message (a SystemExit, so a command stops there)."""


def require_extra(module: str, extra: str, *, command: str, what: str) -> Any:
    """Import ``module``; if it is not installed, print one line naming ``what`` needs it and the install command.

    ``what`` says what needs it (``"--learner qnetwork"``); the line is
    ``shieldgame <command>: <what> needs <module>: pip install 'shieldgame[<extra>]'``.
    """
    try:
        return importlib.import_module(module)
    except ImportError:
        top = module.split(".")[0]
        print(
            f"shieldgame {command}: {what} needs {top}, which is not installed: pip install 'shieldgame[{extra}]'",
            file=sys.stderr,
        )
        raise MissingExtra(2) from None
