"""No Hypothesis profile has a deadline, so no test depends on the machine's speed."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import settings

ROOT = Path(__file__).resolve().parents[1]


def test_the_loaded_profile_has_no_deadline() -> None:
    assert settings.default.deadline is None


@pytest.mark.parametrize("name", ["dev", "ci", "soak"])
def test_every_project_profile_has_no_deadline(name: str) -> None:
    assert settings.get_profile(name).deadline is None


def test_with_hypothesis_profile_unset_the_dev_profile_is_loaded() -> None:
    """What ``bash scripts/test.sh`` gets without ``HYPOTHESIS_PROFILE``: no deadline."""
    env = {k: v for k, v in os.environ.items() if k != "HYPOTHESIS_PROFILE"}
    probe = (
        "import sys; sys.path.insert(0, 'tests'); import conftest; from hypothesis import settings; "
        "print(settings.get_current_profile_name(), settings.default.deadline)"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], cwd=ROOT, env=env, capture_output=True, text=True, check=True
    ).stdout.split()
    assert out == ["dev", "None"]
