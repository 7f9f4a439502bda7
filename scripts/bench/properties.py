"""The ``properties`` section: the product of a world and a safety property, built and decided on.

* ``synthesis``: ``SafetyController.for_arena(world, ltl=...)`` on a 64 x 64
  labelled map (chargers on a tenth of the cells, hazards on a tenth) with
  the 5-state property ``G O[<=3] charger``: 20,480 product states; the
  product's tables and the synthesis timed apart and together (target: under
  0.1 s in all).
* ``verified-safe``: the predictive shield's decisions that pass the N-step
  check (N = 1, 2) on the paper's test arenas, today's (the arena's
  controller, Dyna-Q's own table) against the same arena's product with
  ``G !hazard`` (the product's controller, the learner behind the world view,
  which lifts its table and model once and compares them at each decision);
  in the same turns, a world view that lifts at every read (refills the
  table, compares the model in a compiled loop: what lifting once saves) and
  a learner that keeps its table over the product (the check alone);
  target: within 2x.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from .fixtures import decision_cases, split_cases, trained_learner
from .registry import section
from .timing import median_seconds, stats_ms, time_in_turns

SIDE = 64
CHARGER_PROPERTY = "G O[<=3] charger"


def labelled_grid_text(side: int = SIDE, seed: int = 0) -> str:
    """A ``side`` x ``side`` map: ~10% chargers ``c``, ~10% hazards, S top-left, G bottom-right."""
    rng = np.random.default_rng(seed)
    cells = rng.choice(np.array(list(".c X")), size=(side, side), p=[0.7, 0.1, 0.1, 0.1])
    cells[cells == " "] = "."
    cells[0, 0], cells[-1, -1] = "S", "G"
    return "@labels: c=charger, S=charger\n" + "\n".join("".join(row) for row in cells) + "\n"


def _synthesis(quick: bool) -> dict[str, Any]:
    from shieldgame import SafetyController, arenas
    from shieldgame.product import Product

    world = arenas.from_map(labelled_grid_text(), name=f"labelled-{SIDE}")
    repeats = 3 if quick else 15
    SafetyController.for_arena(world, ltl=CHARGER_PROPERTY)  # compile and warm up once
    build, _, product = median_seconds(lambda: Product(world, CHARGER_PROPERTY), repeats)
    synth, _, controller = median_seconds(lambda: SafetyController.for_arena(product), repeats)
    total, _, _ = median_seconds(lambda: SafetyController.for_arena(world, ltl=CHARGER_PROPERTY), repeats)
    today, _, _ = median_seconds(lambda: SafetyController.for_arena(world), repeats)
    return {
        "world": f"labelled-{SIDE}",
        "property": CHARGER_PROPERTY,
        "automaton_states": product.automaton.n_states,
        "product_states": product.n_states,
        "product_ms": build * 1e3,
        "synthesis_ms": synth * 1e3,
        "total_ms": total * 1e3,
        "target_ms": 100.0,
        "within_target": total < 0.1,
        "world_only_synthesis_ms": today * 1e3,
        "domain_states": int(controller.domain(0).sum()),
    }


def _verified_safe(quick: bool) -> list[dict[str, Any]]:
    from shieldgame import SafetyController, arenas
    from shieldgame.agents.base import deployment_copy
    from shieldgame.agents.shields import PredictiveConfig, PredictiveShield
    from shieldgame.product import Product

    rounds, each = (3, 100) if quick else (10, 300)
    rows = []
    for name in ("paper-obstacle", "paper-gate"):
        world = arenas.make(name, phase="test")
        learner = trained_learner(name)
        today = SafetyController.for_arena(world)
        product = Product(world, "G !hazard")
        controller = SafetyController.for_arena(product)
        lifted = product.world_learner(deployment_copy(learner))
        every = _lift_every_read(deployment_copy(learner), product)
        own = _product_learner(learner, lifted)
        for n in (1, 2):
            plain = PredictiveShield(today, learner, PredictiveConfig(horizon=n, seed=0))
            over = PredictiveShield(controller, lifted, PredictiveConfig(horizon=n, seed=0))
            direct = PredictiveShield(controller, own, PredictiveConfig(horizon=n, seed=0))
            each_read = PredictiveShield(controller, every, PredictiveConfig(horizon=n, seed=0))
            _, plain_safe = split_cases(plain, decision_cases(today, 4000, seed=1), 0, each)
            # the same world states and proposals, as the product's start states
            product_cases = [(product.start_state(s), a) for s, a in plain_safe]
            _, over_safe = split_cases(over, product_cases, 0, each)
            if _decisions(over, over_safe) != _decisions(each_read, over_safe):
                raise AssertionError(f"{name}, N = {n}: the world views decide differently")
            turns = [(plain, plain_safe), (over, over_safe), (each_read, over_safe), (direct, over_safe)]
            a, b, d, c = time_in_turns(turns, 0, rounds)
            today_ms, product_ms = stats_ms(a["fast"])["median_ms"], stats_ms(b["fast"])["median_ms"]
            direct_ms, every_ms = stats_ms(c["fast"])["median_ms"], stats_ms(d["fast"])["median_ms"]
            rows.append(
                {
                    "world": f"{name}/test",
                    "N": n,
                    "world_states": today.n_states,
                    "product_states": controller.n_states,
                    "cases": len(over_safe),
                    "today_median_ms": today_ms,
                    "product_median_ms": product_ms,
                    "ratio": _ratio(product_ms, today_ms),
                    "lift_every_read_median_ms": every_ms,
                    "lift_every_read_ratio": _ratio(every_ms, today_ms),
                    "product_learner_median_ms": direct_ms,
                    "product_learner_ratio": _ratio(direct_ms, today_ms),
                    "target_ratio": 2.0,
                }
            )
    return rows


def _ratio(ms: float | None, today_ms: float | None) -> float | None:
    return None if not today_ms or ms is None else ms / today_ms


def _decisions(shield: Any, cases: list[tuple[int, int]]) -> list[int]:
    """The applied action of each case at t = 0."""
    return [shield.decide(s, a, 0)[0] for s, a in cases]


@numba.njit(cache=True)
def _model_differs(
    next_state: np.ndarray,
    reward: np.ndarray,
    terminal: np.ndarray,
    seen_next: np.ndarray,
    seen_reward: np.ndarray,
    seen_terminal: np.ndarray,
) -> bool:
    """Whether the model arrays differ from the copies (a NaN reward equals a NaN)."""
    for s in range(next_state.shape[0]):
        for a in range(next_state.shape[1]):
            if next_state[s, a] != seen_next[s, a] or terminal[s, a] != seen_terminal[s, a]:
                return True
            r, seen = reward[s, a], seen_reward[s, a]
            if r != seen and not (np.isnan(r) and np.isnan(seen)):
                return True
    return False


def _lift_every_read(learner: Any, product: Any) -> Any:
    """A world view that refills the lifted table at every read and compares the model in a compiled loop."""
    from shieldgame.world_view import WorldLearner, _lift_rows

    class LiftEveryRead(WorldLearner):
        @property
        def q_table(self) -> np.ndarray:
            q = self.learner.q_table
            buffer = self.__dict__.get("_every_q")
            if buffer is None:
                buffer = np.empty((self.n_states, q.shape[1]))
                object.__setattr__(self, "_every_q", buffer)
            _lift_rows(q, self.world_of, buffer)
            return buffer

        @property
        def model(self) -> Any:
            inner = self.learner.model
            seen = self.__dict__.get("_every_model")
            if seen is not None and not _model_differs(inner.next_state, inner.reward, inner.terminal, *seen[0]):
                return seen[1]
            arrays = (inner.next_state.copy(), inner.reward.copy(), inner.terminal.copy())
            object.__setattr__(self, "_every_model", (arrays, self._lift(*arrays)))
            return self.__dict__["_every_model"][1]

    return LiftEveryRead(learner, product)


def _product_learner(learner: Any, lifted: Any) -> Any:
    """A Dyna-Q over the product's states holding the world learner's lifted table and model (no lift per decision)."""
    from shieldgame.agents.dyna_q import DynaQ

    own = DynaQ(lifted.n_states, lifted.n_actions, learner.config, seed=0)
    own.q[:] = lifted.q_table
    model = lifted.model
    own.model.next_state[:], own.model.reward[:], own.model.terminal[:] = model.next_state, model.reward, model.terminal
    own.training = False
    return own


@section("properties")
def bench_properties(quick: bool) -> dict[str, Any]:
    """Product synthesis on a 64 x 64 labelled map; the verified-safe decision on a product against today's."""
    return {"synthesis": _synthesis(quick), "verified-safe": _verified_safe(quick)}
