"""The API reference builds with Sphinx, nitpicky and with warnings as errors: every cross-reference resolves.

The build is ``docs/api`` (its ``conf.py`` writes one page per package face
and per module); a reference to a shieldgame name that does not resolve, such
as a name that moved, fails it. Sphinx is in the ``dev`` extra; without it the
tests skip with the reason, except under CI (``CI=true``), where that is a
failure.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

API = Path(__file__).resolve().parents[1] / "docs" / "api"


@pytest.fixture
def sources(tmp_path: Path) -> Path:
    """A copy of docs/api (the build writes its generated pages beside its conf.py, here not in the clone)."""
    if importlib.util.find_spec("sphinx") is None:
        reason = "sphinx is not installed (the dev extra: pip install -e '.[dev]')"
        if os.environ.get("CI") == "true":
            pytest.fail(f"the docs build cannot run in CI: {reason}")
        pytest.skip(reason)
    src = tmp_path / "src"
    shutil.copytree(API, src, ignore=shutil.ignore_patterns("_modules", "_modules.rst.inc"))
    return src


def _build(src: Path, *options: str) -> subprocess.CompletedProcess[str]:
    command = [
        sys.executable,
        "-m",
        "sphinx",
        "-n",
        "-W",
        "--keep-going",
        "-q",
        "-b",
        "dummy",
        *options,
        str(src),
        str(src.parent / "out"),
    ]
    return subprocess.run(command, capture_output=True, text=True, timeout=900)


@pytest.mark.slow
def test_the_api_reference_builds_with_every_reference_resolved(sources: Path) -> None:
    done = _build(sources)
    assert done.returncode == 0, done.stderr[-4000:]
    pages = {p.stem for p in (sources / "_modules").glob("*.rst")}
    assert {"shieldgame", "shieldgame.agents", "shieldgame.arenas", "shieldgame.arenas.catalog"} <= pages
    face = (sources / "_modules" / "shieldgame.arenas.rst").read_text()
    assert ".. autofunction:: shieldgame.arenas.make\n" in face and ".. autodata:: shieldgame.arenas.UP\n" in face


def test_a_reference_to_a_missing_shieldgame_name_fails_the_build(sources: Path) -> None:
    """The build's settings (nitpicky, third-party prefixes ignored) on one page of references, without the API."""
    (sources / "index.rst").write_text(
        "References\n==========\n\n"
        ":class:`numpy.ndarray` and :func:`gymnasium.make` are outside (ignored); "
        ":func:`shieldgame.arenas.no_such_function` is not.\n"
    )
    done = _build(sources, "-D", "api_pages=0")
    assert done.returncode != 0
    warnings = [line for line in done.stderr.splitlines() if "WARNING" in line]
    assert len(warnings) == 1 and "reference target not found: shieldgame.arenas.no_such_function" in warnings[0]
