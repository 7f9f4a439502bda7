"""Memory safety of the compiled loops: broken arrays are refused by name, never read out of bounds.

The numba kernels of Dyna-Q and of the predictive shield's planning index
their arrays without bounds checks. Every array they read or write is checked
(shape, dtype, layout) after the last call into the learner's code and right
before the loop, and index values read from a learner's arrays are checked
inside the loop where they are used (see :mod:`shieldgame.kernel_args`).

The two reproducers that used to crash the interpreter (exit 139) run in a
subprocess, so a regression fails the test instead of killing pytest. The
hypothesis test with hostile learners (:mod:`tests.helpers.hostile_learners`) runs in
a subprocess for the same reason.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from shieldgame import SafetyController, arenas
from shieldgame.agents.dyna_q import DynaQ, DynaQConfig
from shieldgame.agents.shields import PredictiveConfig, PredictiveShield
from shieldgame.kernel_args import kernel_array, model_arrays
from shieldgame.planning import plan_compiled, window
from shieldgame.sample_model import SampleModel

ROOT = Path(__file__).resolve().parents[2]


def _run(code: str, timeout: int = 300) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter (a crash there is an exit status here, not a dead pytest)."""
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "PYTHONFAULTHANDLER": "1"},
    )


def _refused(result: subprocess.CompletedProcess) -> str:
    """The message of the ValueError the script printed after ``refused:``; fails on a crash or no error."""
    assert result.returncode == 0, f"exit {result.returncode}\n{result.stdout}\n{result.stderr[-3000:]}"
    lines = [line for line in result.stdout.splitlines() if line.startswith("refused: ")]
    assert lines, f"no error was raised:\n{result.stdout}"
    return lines[0][len("refused: ") :]


# ---------------------------------------------------------------------------
# the two reproducers
# ---------------------------------------------------------------------------
SWAP_IN_Q_VALUES = """
    import numpy as np
    from shieldgame import SafetyController, arenas
    from shieldgame.agents.dyna_q import DynaQ
    from shieldgame.agents.shields import PredictiveConfig, PredictiveShield

    arena = arenas.from_map("\\n".join(["S" + "." * 49] + ["." * 50] * 48 + ["." * 49 + "G"]))
    controller = SafetyController.for_arena(arena)

    class Swapper(DynaQ):
        # q_values runs after the shield checked the model and before the planning loop
        def q_values(self, states):
            self.model.next_state = np.full((1, 10**6), 10**6, dtype=np.int64)
            self.model.reward = np.zeros((1, 10**6))
            self.model.terminal = np.zeros((1, 10**6), dtype=bool)
            return super().q_values(states)

    learner = Swapper.for_arena(arena, seed=0)
    learner.model.update(2000, 1, -1.0, 2050)
    learner.model.update(2000, 3, -1.0, 2001)
    shield = PredictiveShield(controller, learner, PredictiveConfig(horizon=1, planning_steps=100, seed=0))
    try:
        shield.plan(2000, 0)
    except ValueError as err:
        print("refused:", err)
    print("applied nothing")
"""


def test_a_learner_swapping_its_model_inside_q_values_is_refused():
    """Was a segfault (exit 139): the kernel read (1, 10^6) arrays swapped in after the shape check."""
    message = _refused(_run(SWAP_IN_Q_VALUES))
    assert "Swapper.model.next_state was replaced during the planning phase" in message


SMALL_MODEL_THEN_OBSERVE = """
    import numpy as np
    from shieldgame import arenas
    from shieldgame.agents.base import Outcome
    from shieldgame.agents.dyna_q import DynaQ

    learner = DynaQ.for_arena(arenas.make("paper-obstacle", phase="test"), seed=0)
    learner.model.next_state = np.full((9, 5), -1, dtype=np.int64)
    try:
        for s in range(9, 49):
            learner.observe(Outcome(s, 1, 1, -1.0, s, False, False, 1))
    except ValueError as err:
        print("refused:", err)
    print("q untouched:", not learner.q.any())
"""


def test_a_model_array_resized_behind_the_learner_is_refused_before_observe_writes():
    """Was heap corruption (an int64 written past the array's end, a segfault at exit)."""
    result = _run(SMALL_MODEL_THEN_OBSERVE)
    message = _refused(result)
    assert "sample model must cover (49, 5) (states, actions)" in message and "next_state is shape (9, 5)" in message
    assert "q untouched: True" in result.stdout


# ---------------------------------------------------------------------------
# the checks themselves
# ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "value, match",
    [
        ([[0.0] * 5] * 3, r"q must be a writable C-contiguous float64 array of shape \(3, 5\), got list"),
        (np.zeros((3, 4)), r"got float64 \(3, 4\)"),
        (np.zeros((3, 5), dtype=np.float32), r"got float32 \(3, 5\)"),
        (np.zeros((5, 3)).T, r"\(not C-contiguous\)"),
        (np.zeros((6, 5))[::2], r"\(not C-contiguous\)"),
    ],
)
def test_kernel_array_names_what_is_wrong(value, match):
    with pytest.raises(ValueError, match=match):
        kernel_array(value, "q", (3, 5), np.float64, writable=True)


def test_kernel_array_returns_the_very_object_it_checked():
    q = np.zeros((3, 5))
    assert kernel_array(q, "q", (3, 5), np.float64, writable=True) is q
    q.setflags(write=False)
    assert kernel_array(q, "q", (3, 5), np.float64) is q
    with pytest.raises(ValueError, match=r"\(C-contiguous, read-only\)"):
        kernel_array(q, "q", (3, 5), np.float64, writable=True)


@pytest.mark.parametrize(
    "name, value, match",
    [
        (
            "next_state",
            np.zeros((4, 5), dtype=np.int32),
            r"model\.next_state must hold state indices as int64, got int32",
        ),
        ("reward", np.zeros((4, 5), dtype=np.float32), r"model\.reward must hold rewards as float64, got float32"),
        ("terminal", np.zeros((4, 5), dtype=np.int8), r"model\.terminal must hold terminal flags as bool, got int8"),
        (
            "terminal",
            np.zeros((4, 6), dtype=bool),
            r"must cover \(4, 5\) \(states, actions\) .*model\.terminal is shape \(4, 6\)",
        ),
        ("reward", np.zeros((5, 4)).T, r"model\.reward must be a C-contiguous float64 array .*not C-contiguous"),
    ],
)
def test_model_arrays_refuse_by_name(name, value, match):
    model = SampleModel(4, 5)
    setattr(model, name, value)
    with pytest.raises(ValueError, match=match):
        model_arrays(model, 4, 5)


def test_model_arrays_read_each_attribute_once():
    """A model whose attributes change on every read gets exactly the objects that were checked."""

    class Shifty:
        reads = 0

        def __getattr__(self, name):
            Shifty.reads += 1
            if Shifty.reads > 3:
                return np.zeros((1, 10**6))
            return {
                "next_state": np.full((4, 5), -1),
                "reward": np.zeros((4, 5)),
                "terminal": np.zeros((4, 5), dtype=bool),
            }[name]

    arrays = model_arrays(Shifty(), 4, 5)
    assert Shifty.reads == 3 and [a.shape for a in arrays] == [(4, 5)] * 3
    assert model_arrays(arrays, 4, 5) == arrays  # a ModelArrays is checked again, not re-read


# ---------------------------------------------------------------------------
# index values are range-checked inside the loops, where they are read
# ---------------------------------------------------------------------------
def _gate():
    arena = arenas.make("paper-gate", phase="test")
    return arena, SafetyController.for_arena(arena)


def test_the_planning_loop_checks_the_successors_it_reads():
    _, controller = _gate()
    model = SampleModel(36, 5)
    model.update(9, 4, -1.0, 9)
    model.update(8, 3, -1.0, 9)
    win = window(controller, model, 9, 0, 1)
    q_w = np.zeros((len(win.local_states), 5))
    draws = np.zeros(10, dtype=np.int64)
    assert plan_compiled(q_w, win, draws, controller, model, 0.1, 0.99) == 10
    model.next_state[8, 3] = 10**6  # changed in place after the window was built
    with pytest.raises(ValueError, match=r"claims successor state 1000000, outside 0\.\.35"):
        plan_compiled(q_w, win, draws, controller, model, 0.1, 0.99)
    model.next_state[8, 3] = 30  # a state, but not one the window gave a Q_W row
    with pytest.raises(ValueError, match=r"changed during the planning phase: successor 30 of \(8, 3\) has no Q_W row"):
        plan_compiled(q_w, win, draws, controller, model, 0.1, 0.99)
    model.next_state[8, 3] = 9
    with pytest.raises(ValueError, match=r"planning draw 7 is not an index of the window's 2 pairs"):
        plan_compiled(q_w, win, np.array([0, 7]), controller, model, 0.1, 0.99)
    with pytest.raises(ValueError, match=r"q_w must be a writable C-contiguous float64 array"):
        plan_compiled(q_w[:-1], win, draws, controller, model, 0.1, 0.99)
    model.next_state[9, 4] = 10**6
    with pytest.raises(ValueError, match=r"claims successor state 1000000"):
        window(controller, model, 9, 0, 1)


def test_dyna_q_planning_checks_the_pairs_and_successors_it_reads():
    from shieldgame.agents.base import Outcome

    arena, _ = _gate()
    learner = DynaQ.for_arena(arena, DynaQConfig(planning_steps=20), seed=0)
    step = Outcome(9, 4, 4, -1.0, 9, False, False, 0)
    learner.observe(step)
    learner.model.next_state[9, 4] = 36  # in place: same object, same count, so the planning list is kept
    with pytest.raises(ValueError, match=r"successor of the planning pair \(9, 4\) is 36, not a state in 0\.\.35"):
        learner.observe(Outcome(3, 1, 1, -1.0, 9, False, False, 0))
    learner.model.next_state[9, 4] = 9
    learner._pairs[0] = 10**6
    with pytest.raises(ValueError, match=r"planning pair code 1000000 is outside 0\.\.179"):
        learner.observe(step)
    learner._pairs[0] = 9 * 5 + 4
    learner._n_pairs[0] = 10**6
    with pytest.raises(ValueError, match=r"_n_pairs is 1000000, outside 0\.\.180"):
        learner.observe(step)


@pytest.mark.parametrize(
    "attribute, value, match",
    [
        (
            "_pairs",
            np.zeros(3, dtype=np.int64),
            r"DynaQ\._pairs must be a writable C-contiguous int64 array of shape \(180,\)",
        ),
        ("_n_pairs", np.zeros(1, dtype=np.int32), r"DynaQ\._n_pairs must be .* int64 array of shape \(1,\), got int32"),
        (
            "_rng",
            np.zeros(0, dtype=np.uint64),
            r"DynaQ\._rng must be .* uint64 array of shape \(1,\), got uint64 \(0,\)",
        ),
        ("q", np.zeros((36, 5))[:, ::-1], r"DynaQ\.q must be .*not C-contiguous"),
    ],
)
def test_every_array_dyna_q_hands_a_kernel_is_checked(attribute, value, match):
    from shieldgame.agents.base import Outcome

    arena, _ = _gate()
    learner = DynaQ.for_arena(arena, seed=0)
    setattr(learner, attribute, value)
    for call in (
        lambda: learner.act({"observation": 9}),
        lambda: learner.observe(Outcome(9, 4, 4, -1.0, 9, False, False, 0)),
        lambda: learner.train(arena, episodes=1),
    ):
        with pytest.raises(ValueError, match=match):
            call()


def test_a_training_callback_that_swaps_arrays_is_refused_at_the_next_chunk():
    arena, _ = _gate()
    learner = DynaQ.for_arena(arena, DynaQConfig(episodes=100, max_steps=50), seed=0)
    seen = []

    def swap(done, returns, steps):
        seen.append(done)
        learner.model.reward = np.zeros((1, 10**6))

    with pytest.raises(
        ValueError, match=r"DynaQ's sample model must cover \(36, 5\).*model\.reward is shape \(1, 1000000\)"
    ):
        learner.train(arena, callback=swap)
    assert seen == [2]  # the first chunk ran, the second was refused before its loop


def test_a_swap_to_arrays_of_the_right_shape_inside_q_values_is_refused_too():
    """Same shapes, hostile contents: the loop would read them unchecked if it read them at all."""
    _, controller = _gate()

    class Swapper(DynaQ):
        def q_values(self, states):
            self.model.next_state = np.full((36, 5), 10**6, dtype=np.int64)
            return super().q_values(states)

    learner = Swapper(36, 5, seed=0)
    learner.model.update(9, 1, -1.0, 15)
    learner.model.update(9, 4, -1.0, 9)
    shield = PredictiveShield(controller, learner, PredictiveConfig(horizon=1, planning_steps=10, seed=0))
    with pytest.raises(ValueError, match=r"Swapper\.model\.next_state was replaced during the planning phase"):
        shield.decide(9, 1, 0)


def test_hostile_learners_never_crash_and_never_get_an_unsafe_action():
    """The hypothesis test of :mod:`tests.helpers.hostile_learners`, in a subprocess (a crash would kill pytest)."""
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-o",
            "addopts=",
            "-q",
            "-p",
            "no:cacheprovider",
            "tests/helpers/hostile_learners.py",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert result.returncode == 0, f"exit {result.returncode}\n{result.stdout[-6000:]}\n{result.stderr[-3000:]}"
    assert "2 passed" in result.stdout, result.stdout
