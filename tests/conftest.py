"""Hypothesis profiles, chosen by ``HYPOTHESIS_PROFILE`` (or pytest's ``--hypothesis-profile``).

* ``ci`` (what ``.ci/run`` selects): derandomized, no example database, no
  deadline. The same examples every run, so CI cannot flake on a lucky or
  unlucky draw; a failure prints the blob that reproduces it.
* ``soak`` (by hand, for a long random search): fresh random examples every
  run, each test's own example count multiplied by ``HYPOTHESIS_SOAK_FACTOR``
  (default 20), failures kept in the local example database
  (``.hypothesis/``) so the next run tries them first.
* ``dev`` (loaded when ``HYPOTHESIS_PROFILE`` is unset, what ``bash
  scripts/test.sh`` gets): random examples with the example database, like
  Hypothesis's own default, but no deadline and no too-slow health check, so
  a loaded machine cannot fail a test that a quiet one passes.

No profile has a deadline: no test may depend on the machine's speed.

A test's own ``@settings(max_examples=...)`` is its CI budget; the soak
profile scales it rather than replacing it, so a test that is cheap at 60
examples is soaked at 1,200.
"""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", derandomize=True, database=None, deadline=None, print_blob=True, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile(
    "soak", derandomize=False, deadline=None, print_blob=True, suppress_health_check=[HealthCheck.too_slow]
)

settings.register_profile("dev", deadline=None, print_blob=True, suppress_health_check=[HealthCheck.too_slow])

settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or "dev")


def _soak_factor() -> int:
    raw = os.environ.get("HYPOTHESIS_SOAK_FACTOR", "20")
    try:
        factor = int(raw)
    except ValueError:
        raise pytest.UsageError(f"HYPOTHESIS_SOAK_FACTOR must be a positive integer, got {raw!r}") from None
    if factor < 1:
        raise pytest.UsageError(f"HYPOTHESIS_SOAK_FACTOR must be a positive integer, got {raw!r}")
    return factor


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under the soak profile, give every hypothesis test ``factor`` times its own example budget."""
    if settings.get_current_profile_name() != "soak":
        return
    factor = _soak_factor()
    for item in items:
        test = getattr(item, "obj", None)
        own = getattr(test, "_hypothesis_internal_use_settings", None)  # where @settings stores a test's settings
        if own is not None and getattr(test, "is_hypothesis_test", False):
            test._hypothesis_internal_use_settings = settings(own, max_examples=own.max_examples * factor)
