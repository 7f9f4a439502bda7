"""``import shieldgame`` and ``shieldgame --help`` load no heavy dependency; the lazy names still resolve;
the clone's source folder imported without the editable install says what to do.

Checked by the modules loaded (in a fresh interpreter), never by the time taken.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

HEAVY = ("numba", "torch", "pettingzoo", "matplotlib")


def _loaded_after(code: str) -> list[str]:
    probe = code + f"\nimport sys; print(' '.join(m for m in {HEAVY!r} if m in sys.modules))"
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout.split("\n")[-2].split()


def test_import_shieldgame_loads_no_heavy_dependency() -> None:
    assert _loaded_after("import shieldgame") == []


def test_the_top_level_help_and_version_load_no_heavy_dependency() -> None:
    code = (
        "import contextlib, io\nfrom shieldgame.scripts import cli\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    assert cli.main(['--help']) == 0 and cli.main(['--version']) == 0"
    )
    assert _loaded_after(code) == []


def test_the_lazy_names_resolve_and_play_stays_the_function() -> None:
    import shieldgame
    import shieldgame.episode_loop
    import shieldgame.game
    from shieldgame.controller import SafetyController

    assert shieldgame.SafetyController is SafetyController
    assert callable(shieldgame.play) and shieldgame.play.__module__ == "shieldgame.episode_loop"
    assert shieldgame.episode_loop.play is shieldgame.play
    assert shieldgame.controller is sys.modules["shieldgame.controller"]  # a submodule by attribute
    assert set(shieldgame.__all__) <= set(dir(shieldgame))
    for name in shieldgame.__all__:
        assert getattr(shieldgame, name) is not None
    with pytest.raises(AttributeError, match="no_such_name"):
        shieldgame.no_such_name  # noqa: B018


def test_the_old_module_name_of_the_episode_loop_warns_and_means_the_new_one() -> None:
    import shieldgame
    import shieldgame.episode_loop as loop

    with pytest.warns(
        DeprecationWarning, match=r"^shieldgame.play.Trace is deprecated .*; use shieldgame.episode_loop.Trace$"
    ) as record:
        from shieldgame.play import Trace
    assert Trace is loop.Trace and {w.filename for w in record} == {__file__}
    with pytest.warns(DeprecationWarning, match=r"use shieldgame.episode_loop.play$"):
        from shieldgame.play import play  # every access warns
    assert play is loop.play is shieldgame.play  # the package's name stays the function
    with pytest.raises(ImportError, match="no_such_name"):
        from shieldgame.play import no_such_name  # noqa: F401


def test_a_star_import_of_the_old_module_name_warns_and_brings_the_new_names() -> None:
    import shieldgame.episode_loop as loop

    names: dict[str, object] = {}
    with pytest.warns(DeprecationWarning, match="use shieldgame.episode_loop"):
        exec("from shieldgame.play import *", names)
    assert {name: names[name] for name in loop.__all__} == {name: getattr(loop, name) for name in loop.__all__}


def test_the_source_folder_without_the_editable_install_says_what_to_do(tmp_path: Path) -> None:
    """A plain ``pip install .`` run from the clone's root imports the clone's shieldgame/ folder alone."""
    shutil.copytree(ROOT / "shieldgame", tmp_path / "shieldgame", ignore=shutil.ignore_patterns("__pycache__"))
    # -S: no site-packages, so no editable install maps the subpackages in (as after a plain install)
    done = subprocess.run(
        [sys.executable, "-S", "-c", "import shieldgame"], cwd=tmp_path, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 1
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("ImportError: shieldgame was imported from the source folder")
    assert "bash scripts/setup.sh" in last and "outside the clone" in last
