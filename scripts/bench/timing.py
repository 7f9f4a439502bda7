"""How the sections time things: medians of repeated runs, latency statistics, timed shield decisions."""

from __future__ import annotations

import statistics
import time
from typing import Any, Callable

import numpy as np


def median_seconds(run: Callable[[], Any], repeats: int) -> tuple[float, list[float], Any]:
    """Median wall time of ``repeats`` calls of ``run`` (plus all times and the last result)."""
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = run()
        times.append(time.perf_counter() - start)
    return statistics.median(times), times, result


def stats_ms(times: list[float]) -> dict[str, Any]:
    """Count, mean, median, 90th percentile and maximum of ``times`` (seconds) in milliseconds (None when empty)."""
    if not times:
        return {"n": 0, "mean_ms": None, "median_ms": None, "p90_ms": None, "max_ms": None}
    a = np.asarray(times) * 1e3
    return {
        "n": int(a.size),
        "mean_ms": float(a.mean()),
        "median_ms": float(np.median(a)),
        "p90_ms": float(np.percentile(a, 90)),
        "max_ms": float(a.max()),
    }


def stats_us(times: list[float]) -> dict[str, Any]:
    """:func:`stats_ms` in microseconds (the decision-glue figures are a few to a few tens of them)."""
    return {
        key.replace("_ms", "_us"): (v * 1e3 if key.endswith("_ms") and v is not None else v)
        for key, v in stats_ms(times).items()
    }


def mean_or_none(values: list[Any]) -> float | None:
    """The mean of ``values`` as a float, None when there are none."""
    return float(np.mean(values)) if values else None


def new_timings() -> dict[str, list]:
    """Empty lists for :func:`time_decisions`: planning decisions, the others, |R(N+1)| of round 1's plans."""
    return {"planned": [], "fast": [], "reach_n1": []}


def time_decisions(
    shield: Any,
    cases: list[tuple[int, int]],
    t: int,
    rounds: int,
    into: dict[str, list] | None = None,
    first_round: int = 0,
) -> dict[str, list]:
    """Time ``shield.act`` on every case, ``rounds`` times; split planning decisions from the rest.

    The shield is reseeded before each round (with the round's number), so
    every round makes the same decisions and the same planning work; its
    diagnostics say which decisions planned. Timings are appended to ``into``
    (a fresh dict by default), so rounds can be interleaved between shields.
    """
    into = new_timings() if into is None else into
    observations = [{"observation": np.array([s, a, t], dtype=np.int64)} for s, a in cases]
    for r in range(first_round, first_round + rounds):
        shield.reset(seed=r)
        for obs in observations:
            start = time.perf_counter()
            shield.act(obs)
            dt = time.perf_counter() - start
            diag = shield.last_diagnostics
            if diag.get("planned"):
                into["planned"].append(dt)
                if r == 1:
                    into["reach_n1"].append(int(diag["reach_n1"]))
            else:
                into["fast"].append(dt)
    return into


def time_in_turns(shields: list[tuple[Any, list[tuple[int, int]]]], t: int, rounds: int) -> list[dict[str, list]]:
    """:func:`time_decisions` for each (shield, cases), one round each in turn; round 0 an untimed warm-up.

    Going over all shields once per round makes a change of load on the
    (shared) machine fall on all of them alike.
    """
    timings = [new_timings() for _ in shields]
    for r in range(rounds + 1):
        for (shield, cases), into in zip(shields, timings):
            time_decisions(shield, cases, t, 1, into if r else None, first_round=r)
    return timings
