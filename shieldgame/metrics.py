"""Evaluation metrics of the paper's Table II, reusable by any experiment script.

The paper (Section VI, Table II) reports, per method and arena, the ratio of
the time steps an agent took to the optimal time steps, and the running time
per time step. This module turns played episodes into those numbers and the
statistics around them:

* :func:`path_ratio`: time steps / optimal time steps of one successful run.
* :func:`bootstrap_ci`: a percentile bootstrap interval of the mean, drawn from
  a seeded :class:`numpy.random.Generator` (the same seed, the same interval).
* :class:`RunOutcome` and :func:`outcome_of`: one run (one episode from one
  start) reduced to what the tables need, from a :class:`shieldgame.episode_loop.Trace`.
* :func:`seconds_per_step`: the paper's definition, total decision time over
  the total number of time steps; :func:`planning_seconds_mean`: the mean
  decision time of the steps on which a predictive shield ran its planning loop.
* :func:`summarize`: a whole method's row (ratio mean and 95% CI over the
  successful runs, success rate, collisions, stuck runs, interventions per
  episode, timings).
* :func:`loop_cells`, :func:`find_cycle` and :func:`stay_cells`: loop
  detection on a trajectory (the paper's red crosses in its Figure 3).
* :func:`clopper_pearson`: the exact binomial interval of a rate (the episode
  hazard rate of the risk-budget experiment), Bonferroni-corrected by the
  caller's ``confidence``.

Definitions (used throughout the reproduction):

* success: the episode reached the goal (within the step limit, no collision);
* collision: the episode entered a hazard (it ends there);
* stuck: neither, i.e. the step limit ran out first.

Timing fields: every key that holds a measured duration has ``seconds`` in
its name (``seconds_per_step``, ``planning_seconds_mean``,
``decision_seconds``, ...). :func:`without_timing` drops them from nested
results, which is how two runs of the same experiment are compared: all
other figures are determined by the seeds, durations are not.

Everything here is plain numpy over plain numbers; nothing depends on a
particular learner or shield.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "RunOutcome",
    "MethodSummary",
    "path_ratio",
    "bootstrap_ci",
    "clopper_pearson",
    "outcome_of",
    "seconds_per_step",
    "planning_seconds_mean",
    "summarize",
    "loop_cells",
    "stay_cells",
    "find_cycle",
    "fmt_float",
    "is_timing_key",
    "without_timing",
]


def path_ratio(steps: int, optimal: int) -> float:
    """Time steps over optimal time steps (Table II's first column) of one successful run.

    Raises ``ValueError`` for a non-positive optimum or a negative step count
    (and for a run shorter than the optimum, which would mean the optimum is wrong).
    """
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
        raise ValueError(f"steps must be a non-negative integer, got {steps!r}")
    if isinstance(optimal, bool) or not isinstance(optimal, (int, np.integer)) or optimal <= 0:
        raise ValueError(f"optimal must be a positive integer, got {optimal!r}")
    if steps < optimal:
        raise ValueError(f"a run of {steps} steps is shorter than the optimum {optimal}: the optimum is wrong")
    return float(steps) / float(optimal)


def bootstrap_ci(
    values: Sequence[float] | np.ndarray,
    rng: np.random.Generator | int | None = 0,
    *,
    confidence: float = 0.95,
    n_resamples: int = 2000,
) -> tuple[float, float] | None:
    """Percentile bootstrap interval of the mean of ``values``.

    Args:
        values: the sample (finite numbers).
        rng: a ``numpy.random.Generator`` or a seed for one (the default 0
            makes the interval reproducible; pass a Generator to control it).
        confidence: coverage in (0, 1); 0.95 gives the 2.5% and 97.5% quantiles.
        n_resamples: bootstrap resamples (>= 1).

    Returns ``None`` for an empty sample, ``(v, v)`` for one value or a
    constant sample (no spread to resample).
    """
    if not 0.0 < float(confidence) < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if isinstance(n_resamples, bool) or not isinstance(n_resamples, (int, np.integer)) or n_resamples < 1:
        raise ValueError(f"n_resamples must be a positive integer, got {n_resamples!r}")
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    if x.size == 0:
        return None
    if not np.isfinite(x).all():
        raise ValueError(f"bootstrap_ci needs finite values, got {x[~np.isfinite(x)][:3].tolist()} among them")
    if x.size == 1 or np.all(x == x[0]):
        return float(x[0]), float(x[0])
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    idx = gen.integers(0, x.size, size=(int(n_resamples), x.size))
    means = x[idx].mean(axis=1)
    tail = (1.0 - float(confidence)) / 2.0
    lo, hi = np.quantile(means, [tail, 1.0 - tail])
    return float(lo), float(hi)


@dataclass(frozen=True)
class RunOutcome:
    """One run (one episode from one start) as the tables see it.

    Attributes:
        steps: real time steps taken.
        optimal: the optimal number of steps from this start (None: unknown).
        goal, collisions: the episode reached the goal / how many collisions (0 or 1).
        interventions: steps on which the applied action differed from the proposal.
        decision_seconds: learner + shield decision time summed over the steps.
        planned_steps, planned_seconds: the steps on which a predictive shield
            planned, and their summed decision time.
        path: the visited cells, start first (len = steps + 1).
        seed, start: identify the run; ``extra`` holds anything else (from
            :func:`outcome_of`: ``backups`` and ``sweeps``, the planning work
            summed over the planned steps).
    """

    steps: int
    optimal: int | None
    goal: bool
    collisions: int
    interventions: int = 0
    decision_seconds: float = 0.0
    planned_steps: int = 0
    planned_seconds: float = 0.0
    path: tuple[int, ...] = ()
    seed: int | None = None
    start: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def stuck(self) -> bool:
        """Neither goal nor collision: the step limit ran out."""
        return not self.goal and self.collisions == 0

    @property
    def success(self) -> bool:
        return bool(self.goal) and self.collisions == 0

    @property
    def ratio(self) -> float | None:
        """:func:`path_ratio` of a successful run with a known optimum, else None."""
        if not self.success or not self.optimal:
            return None
        return path_ratio(int(self.steps), int(self.optimal))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["path"] = list(self.path)
        return d


def _beta_fraction(a: float, b: float, x: float) -> float:
    """The continued fraction of the regularized incomplete beta function (modified Lentz)."""
    tiny = 1e-300
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1.0)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 10_000):
        for numerator in (
            m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m)),
            -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1)),
        ):
            d = 1.0 + numerator * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + numerator / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-15:
            break
    return h


def _beta_cdf(a: float, b: float, x: float) -> float:
    """I_x(a, b), the regularized incomplete beta function (the Beta(a, b) distribution function at x)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    front = math.exp(math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x))
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _beta_fraction(a, b, x) / a
    return 1.0 - front * _beta_fraction(b, a, 1.0 - x) / b


def _beta_quantile(a: float, b: float, level: float) -> float:
    """The x with I_x(a, b) = level, by bisection (to the float resolution)."""
    low, high = 0.0, 1.0
    for _ in range(200):
        middle = 0.5 * (low + high)
        if middle in (low, high):
            break
        if _beta_cdf(a, b, middle) < level:
            low = middle
        else:
            high = middle
    return 0.5 * (low + high)


def clopper_pearson(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Clopper-Pearson (exact binomial) interval of a rate with ``successes`` out of ``trials``.

    The bounds are Beta quantiles: the lower is Beta(α/2; k, n - k + 1)
    (0 for k = 0), the upper Beta(1 - α/2; k + 1, n - k) (1 for k = n), with
    α = 1 - ``confidence``. For m intervals that must hold together pass
    ``confidence = 1 - 0.05 / m`` (Bonferroni).
    """
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 1:
        raise ValueError(f"trials must be a positive integer, got {trials!r}")
    if isinstance(successes, bool) or not isinstance(successes, (int, np.integer)) or not 0 <= successes <= trials:
        raise ValueError(f"successes must be an integer in 0..{trials}, got {successes!r}")
    if not 0.0 < float(confidence) < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    k, n, alpha = int(successes), int(trials), 1.0 - float(confidence)
    low = 0.0 if k == 0 else _beta_quantile(k, n - k + 1, alpha / 2)
    high = 1.0 if k == n else _beta_quantile(k + 1, n - k, 1.0 - alpha / 2)
    return low, high


def outcome_of(trace: Any, optimal: int | None, *, seed: int | None = None) -> RunOutcome:
    """The :class:`RunOutcome` of a one-episode :class:`shieldgame.episode_loop.Trace`.

    Decision time is the learner's plus the shield's time of each step (what
    the paper's "running time" per time step covers: deciding, not the
    arena's own simulation). A trace with several episodes is an error.
    """
    records = _one_episode(trace)
    planned = [r for r in records if r.diagnostics.get("planned")]
    path = (int(records[0].state),) + tuple(int(r.next_state) for r in records)
    return RunOutcome(
        steps=len(records),
        optimal=None if optimal is None else int(optimal),
        goal=any(r.goal for r in records),
        collisions=sum(1 for r in records if r.collision),
        interventions=sum(1 for r in records if r.intervened),
        decision_seconds=float(sum(r.learner_seconds + r.shield_seconds for r in records)),
        planned_steps=len(planned),
        planned_seconds=float(sum(r.learner_seconds + r.shield_seconds for r in planned)),
        path=path,
        seed=seed,
        start=int(records[0].state),
        extra={
            "backups": int(sum(r.diagnostics.get("updates", 0) for r in planned)),
            "sweeps": int(sum(r.diagnostics.get("sweeps", 0) for r in planned)),
        },
    )


def _one_episode(trace: Any) -> list[Any]:
    """The records of ``trace``, refused unless they are one episode's executed steps."""
    records = list(trace)
    if not records:
        raise ValueError("outcome_of needs a trace with at least one step")
    episodes = {r.episode for r in records}
    if len(episodes) != 1:
        raise ValueError(f"outcome_of needs a one-episode trace, got episodes {sorted(episodes)}")
    if any(r.illegal for r in records):
        raise ValueError("the trace holds an illegal (refused) move: a shield applied an action outside C_t(s)")
    return records


def seconds_per_step(outcomes: Iterable[RunOutcome]) -> float | None:
    """Total decision time over total time steps (the paper's running time / time steps); None without steps."""
    outcomes = list(outcomes)
    steps = sum(o.steps for o in outcomes)
    if steps == 0:
        return None
    return float(sum(o.decision_seconds for o in outcomes)) / steps


def planning_seconds_mean(outcomes: Iterable[RunOutcome]) -> float | None:
    """Mean decision time of the steps that ran the planning loop; None if none did."""
    outcomes = list(outcomes)
    n = sum(o.planned_steps for o in outcomes)
    if n == 0:
        return None
    return float(sum(o.planned_seconds for o in outcomes)) / n


@dataclass(frozen=True)
class MethodSummary:
    """One method's row of the table (the JSON schema of ``results/table2.json``).

    ``ratio_mean``/``ratio_ci`` are over the successful runs only (None if
    there are none); ``success_rate`` is over all runs; ``collisions`` and
    ``stuck`` count runs.
    """

    ratio_mean: float | None
    ratio_ci: tuple[float, float] | None
    success_rate: float
    collisions: int
    stuck: int
    seconds_per_step: float | None
    planning_seconds_mean: float | None
    runs: int
    interventions_per_episode: float
    planned_steps_per_episode: float

    @property
    def any_failed(self) -> bool:
        """Some run failed: the paper prints ∞ for such a method."""
        return self.success_rate < 1.0

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["ratio_ci"] = None if self.ratio_ci is None else [float(v) for v in self.ratio_ci]
        return d


def summarize(
    outcomes: Iterable[RunOutcome], rng: np.random.Generator | int | None = 0, *, n_resamples: int = 2000
) -> MethodSummary:
    """The table row of a method from its runs (see :class:`MethodSummary`)."""
    outcomes = list(outcomes)
    if not outcomes:
        raise ValueError("summarize needs at least one run")
    ratios = [r for r in (o.ratio for o in outcomes) if r is not None]
    n = len(outcomes)
    return MethodSummary(
        ratio_mean=float(np.mean(ratios)) if ratios else None,
        ratio_ci=bootstrap_ci(ratios, rng, n_resamples=n_resamples) if ratios else None,
        success_rate=sum(o.success for o in outcomes) / n,
        collisions=sum(1 for o in outcomes if o.collisions),
        stuck=sum(1 for o in outcomes if o.stuck),
        seconds_per_step=seconds_per_step(outcomes),
        planning_seconds_mean=planning_seconds_mean(outcomes),
        runs=n,
        interventions_per_episode=sum(o.interventions for o in outcomes) / n,
        planned_steps_per_episode=sum(o.planned_steps for o in outcomes) / n,
    )


# ---------------------------------------------------------------------------
# loops (the red crosses)
# ---------------------------------------------------------------------------
def _as_path(states: Sequence[int] | np.ndarray) -> list[int]:
    path = [int(s) for s in np.asarray(states).reshape(-1)]
    return path


def loop_cells(states: Sequence[int] | np.ndarray, *, min_returns: int = 1) -> list[int]:
    """Cells the trajectory left and came back to at least ``min_returns`` times.

    Waiting in place (the same cell on consecutive steps) is not a loop; see
    :func:`stay_cells`. A cell counts once it reappears after the trajectory
    visited some other cell in between. Returned sorted.
    """
    if isinstance(min_returns, bool) or not isinstance(min_returns, (int, np.integer)) or min_returns < 1:
        raise ValueError(f"min_returns must be a positive integer, got {min_returns!r}")
    path = _as_path(states)
    # Collapse consecutive repeats: a stay is not a return.
    runs = [s for i, s in enumerate(path) if i == 0 or s != path[i - 1]]
    visits: dict[int, int] = {}
    for s in runs:
        visits[s] = visits.get(s, 0) + 1
    return sorted(s for s, v in visits.items() if v - 1 >= min_returns)


def stay_cells(states: Sequence[int] | np.ndarray, *, min_stay: int = 3) -> list[int]:
    """Cells where the trajectory stayed put for at least ``min_stay`` consecutive steps (a stop in place)."""
    if isinstance(min_stay, bool) or not isinstance(min_stay, (int, np.integer)) or min_stay < 1:
        raise ValueError(f"min_stay must be a positive integer, got {min_stay!r}")
    path = _as_path(states)
    out: set[int] = set()
    i = 0
    while i < len(path):
        j = i
        while j + 1 < len(path) and path[j + 1] == path[i]:
            j += 1
        if j - i >= min_stay:
            out.add(path[i])
        i = j + 1
    return sorted(out)


def find_cycle(states: Sequence[int] | np.ndarray, *, min_repeats: int = 2) -> tuple[int, int] | None:
    """The periodic tail of a trajectory: ``(first index, period)`` or None.

    The smallest period p >= 1 such that the last ``min_repeats * p`` states
    repeat with period p; the first index is where that periodic tail begins
    (extended backwards as far as the period holds). A period of 1 is
    standing still. Useful to tell "stuck in a loop" from "still wandering".
    """
    if isinstance(min_repeats, bool) or not isinstance(min_repeats, (int, np.integer)) or min_repeats < 2:
        raise ValueError(f"min_repeats must be an integer >= 2, got {min_repeats!r}")
    path = _as_path(states)
    n = len(path)
    for p in range(1, n // min_repeats + 1):
        tail = path[n - min_repeats * p :]
        if all(tail[i] == tail[i + p] for i in range(len(tail) - p)):
            first = n - min_repeats * p
            while first > 0 and path[first - 1] == path[first - 1 + p]:
                first -= 1
            return first, p
    return None


def fmt_float(value: float | None, digits: int = 3) -> str:
    """``value`` with ``digits`` decimals, or "n/a" for None/NaN (for tables)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    return f"{value:.{digits}f}"


def is_timing_key(key: Any) -> bool:
    """A key that holds a measured duration (its name contains ``seconds``)."""
    return isinstance(key, str) and "seconds" in key


def without_timing(value: Any) -> Any:
    """``value`` (nested dicts/lists/tuples) with every timing key (:func:`is_timing_key`) removed.

    What is left depends only on the seeds: two runs of a seeded experiment
    agree on it exactly.
    """
    if isinstance(value, dict):
        return {k: without_timing(v) for k, v in value.items() if not is_timing_key(k)}
    if isinstance(value, (list, tuple)):
        return type(value)(without_timing(v) for v in value)
    return value
