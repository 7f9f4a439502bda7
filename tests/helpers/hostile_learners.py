"""Hostile learners: arrays swapped, resized, retyped or corrupted at every callback.

Not collected by default (a regression here would crash the interpreter):
``tests/shieldgame/test_kernel_safety.py`` runs this module in a subprocess, and CI runs
it once more with ``NUMBA_BOUNDSCHECK=1``, where an out-of-bounds access
raises IndexError instead of reading memory.

A hostile Dyna-Q learner attacks its own arrays at every point where its
code runs while a compiled loop is being prepared: inside ``q_values`` (the
predictive shield calls it between building the window and the backups),
before its own ``act`` and ``observe`` (user code between two calls), and in
the training callback (between two compiled chunks). The attacks are drawn
by hypothesis. The property: every call either completes or raises a
ValueError naming what is wrong, never anything else (no crash, no
IndexError), and every action the shield returns is in C_t(s). After a
refusal the learner is repaired and the game goes on, so one example sees
many attacks.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shieldgame import SafetyController, arenas
from shieldgame.agents.dyna_q import DynaQ, DynaQConfig
from shieldgame.agents.shields import PredictiveConfig, PredictiveShield
from shieldgame.episode_loop import play
from shieldgame.game import raw_env
from shieldgame.sample_model import SampleModel
from tests.helpers.strategies import grid_maps

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

MODEL_FIELDS = ("next_state", "reward", "terminal")
DTYPES = {"next_state": np.int64, "reward": np.float64, "terminal": np.bool_}
#: every way an attack can break an array a kernel reads
ATTACKS = (
    "none",
    "model-huge",
    "model-resize",
    "model-retype",
    "model-fortran",
    "model-strided",
    "model-readonly",
    "model-same-shape-garbage",
    "model-corrupt-in-place",
    "model-object",
    "q-resize",
    "q-retype",
    "q-fortran",
    "q-readonly",
    "pairs-short",
    "pairs-corrupt",
    "n-pairs-huge",
    "rng-empty",
    "rng-retype",
)


def attack(learner: DynaQ, name: str, rng: np.random.Generator) -> None:
    """Break ``learner`` the way ``name`` says (see :data:`ATTACKS`)."""
    n, a = learner.n_states, learner.n_actions
    model = learner._model
    field = MODEL_FIELDS[int(rng.integers(3))]
    dtype = DTYPES[field]
    if name.startswith("model-") and not isinstance(model, SampleModel):
        name = "none"  # an earlier attack replaced the model object itself
    if name == "model-huge":
        for f in MODEL_FIELDS:
            setattr(model, f, np.full((1, 10**6), 10**6).astype(DTYPES[f]))
    elif name == "model-resize":
        shape = [(n + 3, a), (n, a + 1), (max(1, n - 2), a), (a, n), (n * a,)][int(rng.integers(5))]
        setattr(model, field, np.zeros(shape, dtype=dtype))
    elif name == "model-retype":
        other = {
            "next_state": [np.int32, np.float64, np.uint64],
            "reward": [np.float32, np.int64],
            "terminal": [np.int8, np.float64],
        }[field]
        setattr(model, field, np.zeros((n, a), dtype=other[int(rng.integers(len(other)))]))
    elif name == "model-fortran":
        setattr(
            model,
            field,
            np.asfortranarray(np.zeros((n, a), dtype=dtype))
            if n > 1 and a > 1
            else np.zeros((a, n), dtype=dtype).T[:, ::-1],
        )
    elif name == "model-strided":
        setattr(model, field, np.zeros((2 * n, a), dtype=dtype)[::2])
    elif name == "model-readonly":
        value = getattr(model, field).copy()
        value.setflags(write=False)
        setattr(model, field, value)
    elif name == "model-same-shape-garbage":
        model.next_state = rng.choice([-(10**6), -2, n, 10**6, 2**62], size=(n, a)).astype(np.int64)
    elif name == "model-corrupt-in-place":  # the same array object, its values out of range
        flat = model.next_state.reshape(-1)  # a view when the array is contiguous (else a copy: no effect)
        if flat.size and flat.flags.writeable and flat.dtype.kind in "iu":
            cells = rng.integers(flat.size, size=max(1, flat.size // 3))
            flat[cells] = rng.choice([n, n + 7, 10**6, 3], size=len(cells))
    elif name == "model-object":
        learner._model = SampleModel(2, 2) if rng.random() < 0.5 else object()
    elif name == "q-resize":
        learner.q = np.zeros((int(rng.integers(1, 3 * n + 1)), a + int(rng.integers(-1, 2))))
    elif name == "q-retype":
        learner.q = np.zeros((n, a), dtype=[np.float32, np.int64, np.complex128][int(rng.integers(3))])
    elif name == "q-fortran":
        learner.q = np.zeros((2 * n, a))[::2]
    elif name == "q-readonly":
        learner.q = learner.q.copy()
        learner.q.setflags(write=False)
    elif name == "pairs-short":
        learner._pairs = np.zeros(int(rng.integers(0, n * a)), dtype=np.int64)
    elif name == "pairs-corrupt":
        learner._pairs[:] = rng.choice([-1, n * a, 10**9], size=learner._pairs.shape)
    elif name == "n-pairs-huge":
        learner._n_pairs[:] = rng.choice([n * a + 1, 10**9, -5])
    elif name == "rng-empty":
        learner._rng = np.zeros(0, dtype=np.uint64)
    elif name == "rng-retype":
        learner._rng = np.zeros(1, dtype=np.int64)
    elif name != "none":
        raise ValueError(f"unknown attack {name!r}")


class Saboteur(DynaQ):
    """A Dyna-Q learner that attacks its own arrays at every callback, then carries on."""

    def setup(self, attacks: list[str], seed: int) -> None:
        self.attacks = attacks
        self.rng_attacks = np.random.default_rng(seed)
        self.calls = 0
        self.refusals: list[str] = []
        self.snapshot()

    def snapshot(self) -> None:
        self.sane = (self.q.copy(), self._model.copy(), self._pairs.copy(), self._n_pairs.copy(), self._rng.copy())

    def repair(self) -> None:
        q, model, pairs, n_pairs, rng = self.sane
        self.q, self._model = q.copy(), model.copy()
        self._pairs, self._n_pairs, self._rng = pairs.copy(), n_pairs.copy(), rng.copy()

    def strike(self) -> None:
        self.calls += 1
        attack(self, self.attacks[self.calls % len(self.attacks)], self.rng_attacks)

    def q_values(self, states):
        self.strike()  # the shield calls this between its window and its backups
        return super().q_values(states)

    def guarded(self, call, *args):
        """``call(*args)``, the learner struck first; a refusal is recorded and the learner repaired."""
        self.strike()
        try:
            return call(*args)
        except ValueError as err:
            self.refusals.append(str(err))
            self.repair()
            return None


class GuardedLearner:
    """The saboteur as the game's learner: a refused act proposes 'stop'; observe snapshots the sane state."""

    def __init__(self, learner: Saboteur) -> None:
        self.learner = learner

    def reset(self, *, seed=None) -> None:
        self.learner.reset(seed=seed)

    def act(self, observation) -> int:
        action = self.learner.guarded(super(Saboteur, self.learner).act, observation)
        return 4 if action is None else action

    def observe(self, outcome) -> None:
        self.learner.guarded(super(Saboteur, self.learner).observe, outcome)
        if not _broken(self.learner):
            self.learner.snapshot()


def _broken(learner: DynaQ) -> bool:
    """Whether an attack is still in place (test-side, whole-array checks are fine here)."""
    try:
        _, model, pairs, n_pairs, _ = learner._kernel_arrays()
    except ValueError:
        return True
    n = learner.n_states
    listed = pairs[: max(0, min(int(n_pairs[0]), len(pairs)))]
    return bool(
        (model.next_state < -1).any()
        or (model.next_state >= n).any()
        or not 0 <= n_pairs[0] <= len(pairs)
        or (listed < 0).any()
        or (listed >= len(pairs)).any()
    )


class GuardedShield:
    """The predictive shield; a refused decision (a broken learner) is recorded, the learner repaired, and
    the fallback a_safe answers instead. Every answer the shield itself gives is checked to be in C_t(s)."""

    def __init__(self, shield: PredictiveShield, learner: Saboteur) -> None:
        self.shield, self.learner = shield, learner
        self.answers = 0
        self.last_diagnostics: dict = {}

    def reset(self, *, seed=None) -> None:
        self.shield.reset(seed=seed)

    def act(self, observation) -> int:
        state, proposed, t = (int(v) for v in np.asarray(observation["observation"]).reshape(-1))
        controller = self.shield.controller
        try:
            applied = self.shield.act(observation)
        except ValueError as err:
            self.learner.refusals.append(str(err))
            self.learner.repair()
            return controller.a_safe(state, proposed, t)
        assert controller.allowed(state, t)[applied], f"unsafe action {applied} at state {state}, t={t}"
        self.answers += 1
        self.last_diagnostics = self.shield.last_diagnostics
        return applied

    def observe(self, outcome) -> None:
        self.shield.observe(outcome)


def _is_clear(message: str) -> bool:
    """A refusal names the learner's array or the model, and what was expected."""
    names = ("DynaQ", "Saboteur", "sample model", "model.", "planning", "q_w", "window")
    return any(n in message for n in names) and any(
        w in message for w in ("must", "outside", "not ", "changed", "replaced")
    )


@settings(max_examples=25, **SETTINGS)
@given(
    grid=grid_maps(min_size=2, max_size=6, max_open_time=4),
    seed=st.integers(0, 2**31 - 1),
    attacks=st.lists(st.sampled_from(ATTACKS), min_size=1, max_size=12),
    horizon=st.integers(0, 2),
    training=st.booleans(),
)
def test_hostile_learners_get_errors_never_crashes_nor_unsafe_actions(grid, seed, attacks, horizon, training):
    arena = arenas.from_map(grid.text, gate_open=grid.schedule, max_steps=60)
    controller = SafetyController.for_arena(arena)
    learner = Saboteur.for_arena(arena, DynaQConfig(episodes=6, max_steps=30, planning_steps=5), seed=seed)
    learner.setup(attacks, seed)

    def callback(done, returns, steps):
        learner.strike()

    for _ in range(3):  # compiled training, struck before it and between its chunks
        learner.snapshot()
        learner.guarded(lambda: learner.train(arena, callback=callback))
        if _broken(learner):
            learner.repair()
    learner.training = training
    shield = PredictiveShield(controller, learner, PredictiveConfig(horizon=horizon, planning_steps=20, seed=seed))
    guarded_shield = GuardedShield(shield, learner)
    trace = play(
        raw_env(arena, enforce_safety=False),
        {"learner": GuardedLearner(learner), "shield": guarded_shield},
        episodes=2,
        seed=seed,
        max_cycles=40,
    )
    assert not trace.column("collision").any() and trace.column("verified_safe").all()
    unclear = [m for m in learner.refusals if not _is_clear(m)]
    assert not unclear, unclear


def test_the_attacks_are_refused_and_the_shield_still_answers():
    """The attacks reach the checks (refusals happen) and a mostly honest learner is still served."""
    arena = arenas.make("paper-gate", phase="test")
    controller = SafetyController.for_arena(arena)
    learner = Saboteur.for_arena(arena, DynaQConfig(episodes=50, max_steps=40), seed=0)
    learner.setup(["none", "none", *ATTACKS], 0)
    learner.train(arena, seed=0)
    learner.snapshot()
    shield = PredictiveShield(controller, learner, PredictiveConfig(horizon=1, planning_steps=20, seed=0))
    guarded = GuardedShield(shield, learner)
    trace = play(
        raw_env(arena, enforce_safety=False),
        {"learner": GuardedLearner(learner), "shield": guarded},
        episodes=4,
        seed=0,
        max_cycles=60,
    )
    assert not trace.column("collision").any() and trace.column("verified_safe").all()
    assert len(learner.refusals) >= 10 and guarded.answers >= 10, (len(learner.refusals), guarded.answers)
