"""The built wheel installs one top-level package, ``shieldgame``, that lives beside other distributions' generic names.

openai-agents installs a top-level ``agents`` and the PyPI package
``scripts`` a top-level ``scripts``. Installed after shieldgame into one
fresh environment, they must not break it: the README's quick start and
``shieldgame --help`` run there. The fresh environment reuses this
environment's dependencies (numpy, numba, ...) through a path entry instead
of installing them again; shieldgame itself comes only from the wheel.
"""

from __future__ import annotations

import re
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
OTHERS = ("openai-agents", "scripts")  # both install generic top-level names

pytestmark = pytest.mark.slow


def _run(*cmd: str | Path, cwd: Path | None = None, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run([str(c) for c in cmd], cwd=cwd, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> tuple[Path, str]:
    """The wheel and the build's log (verbose, so setuptools' warnings are in it)."""
    out = tmp_path_factory.mktemp("wheel")
    done = _run(sys.executable, "-m", "pip", "wheel", ROOT, "--no-deps", "--no-build-isolation", "-v", "-w", out)
    assert done.returncode == 0, done.stderr
    (path,) = out.glob("shieldgame-*.whl")
    return path, done.stdout + done.stderr


@pytest.fixture(scope="module")
def wheel(built: tuple[Path, str]) -> Path:
    return built[0]


def test_the_build_has_no_packaging_warnings(built: tuple[Path, str]) -> None:
    """Every folder the wheel carries is in pyproject's packages: setuptools has nothing to warn about."""
    log = built[1]
    assert "BuildBackendWarning" not in log and "absent from the `packages` configuration" not in log, log


def test_the_wheel_carries_every_data_file(wheel: Path) -> None:
    """The maps, the sweep grids and the HTML page's assets, every one of the clone's files."""
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
    folders = {
        "arenas/maps": "shieldgame/arenas/maps",
        "scripts/grids": "shieldgame/scripts/grids",
        "scripts/page_assets": "shieldgame/scripts/page_assets",
    }
    for folder, inside in folders.items():
        files = [p for p in (ROOT / folder).rglob("*") if p.is_file() and "__pycache__" not in p.parts]
        assert files, folder
        for path in files:
            assert f"{inside}/{path.relative_to(ROOT / folder).as_posix()}" in names


def test_the_wheel_has_one_top_level_name(wheel: Path) -> None:
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
    top = {n.split("/", 1)[0] for n in names}
    assert {t for t in top if not t.endswith(".dist-info")} == {"shieldgame"}
    for sub in ("agents", "arenas", "scripts"):  # the repository's folders, inside the one package
        assert f"shieldgame/{sub}/__init__.py" in names
    assert any(n.startswith("shieldgame/arenas/maps/") and n.endswith(".txt") for n in names)


def test_the_wheel_carries_the_mit_license(wheel: Path) -> None:
    with zipfile.ZipFile(wheel) as z:
        (licence,) = [n for n in z.namelist() if n.endswith(".dist-info/licenses/LICENSE")]
        text = z.read(licence).decode()
        metadata = z.read(next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))).decode()
    assert text.startswith("MIT License") and "The shieldgame developers" in text
    assert "License-Expression: MIT" in metadata and "License-File: LICENSE" in metadata


def test_shieldgame_lives_beside_openai_agents_and_scripts(wheel: Path, tmp_path: Path) -> None:
    env = tmp_path / "fresh"
    made = _run(sys.executable, "-m", "venv", "--without-pip", env)
    assert made.returncode == 0, made.stderr
    python = env / "bin" / "python"
    site = Path(_run(python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])").stdout.strip())
    # The dependencies from this environment, after the fresh one's own site-packages (which win).
    (site / "_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    pip = (sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "-q")
    done = _run(*pip, wheel)
    assert done.returncode == 0, done.stderr
    others = _run(*pip, *OTHERS)
    if others.returncode != 0 and re.search(
        r"(?i)connection|network|resolve|timed out|No matching distribution", others.stderr
    ):
        pytest.skip(f"the package index is out of reach: {others.stderr.strip().splitlines()[-1]}")
    assert others.returncode == 0, others.stderr
    # openai-agents' top-level "agents" and PyPI's "scripts" are really there (they would not import:
    # --no-deps leaves out their own dependencies), and shieldgame is the wheel's
    assert (site / "agents" / "__init__.py").is_file() and (site / "scripts" / "__init__.py").is_file()
    probe = _run(python, "-c", "import shieldgame; print(shieldgame.__file__)", cwd=tmp_path)
    assert probe.stdout.strip() == str(site / "shieldgame" / "__init__.py"), probe.stdout + probe.stderr
    quick_start = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), flags=re.S)[0]
    (tmp_path / "quick_start.py").write_text(quick_start)
    ran = _run(python, "quick_start.py", cwd=tmp_path)  # run away from the repository: only the wheel is importable
    assert ran.returncode == 0, ran.stderr
    assert "'steps': 11" in ran.stdout and "'collisions': 0" in ran.stdout
    helped = _run(env / "bin" / "shieldgame", "--help", cwd=tmp_path)
    assert helped.returncode == 0, helped.stderr
    assert "reproduce" in helped.stdout
