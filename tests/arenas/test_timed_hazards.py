"""Timed hazards in the map format (``@timed``): parsing, the controller against a brute-force oracle, the game.

The oracle reads the drawn schedules directly (intervals of time steps, a
period and the time it repeats from) and the grid's moves in plain Python,
folds time into (prefix, period) itself and takes the greatest fixed point of
"some action keeps the next (cell, time) safe" over (cell, folded time). It
shares nothing with :class:`~shieldgame.arenas.layout.TimedHazard`, the
labels, the clock or the controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import shieldgame
from shieldgame import SafetyController, arenas
from shieldgame.agents.shields import FallbackShield, PassThroughShield
from shieldgame.arenas.map_format import parse_map
from shieldgame.components import Clock
from shieldgame.product import Product, ProductArena

MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1), (0, 0))
SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ---------------------------------------------------------------------- parsing


def test_schedules_read_as_written_and_round_trip() -> None:
    text = "@timed: a=3-5, 9-\n@timed: b=0-1 every 4\n@timed: c=1, 7-8 every 4 from 6\nSabc\n...G\n"
    layout = parse_map(text)
    on = {sym: [t for t in range(20) if layout.timed[sym].active(t)] for sym in "abc"}
    assert on["a"] == [3, 4, 5, *range(9, 20)]
    assert on["b"] == [0, 1, 4, 5, 8, 9, 12, 13, 16, 17]
    assert on["c"] == [1, 7, 8, 11, 12, 15, 16, 19]
    assert layout.hazard_clock() == (9, 4)  # a is constant from 9, b repeats with 4, c from 6
    assert parse_map(layout.to_text()).timed == layout.timed
    world = arenas.from_map(text)
    assert [bool(world.hazards(t)[1]) for t in range(12)] == [t in on["a"] for t in range(12)]
    assert (world.hazards_constant_from, world.hazards_period) == (9, 4)


def test_a_finite_schedule_is_a_constant_tail_for_the_safety_core() -> None:
    world = arenas.from_map("@timed: a=2-3\nSaG\n")
    assert (world.hazards_constant_from, world.hazards_period) == (4, 1)
    controller = SafetyController.for_arena(world)  # no product needed: as a gate
    assert not controller.allowed(0, 1)[arenas.RIGHT]  # it would arrive at t = 2, while the cell is a hazard
    assert controller.allowed(0, 0)[arenas.RIGHT] and controller.allowed(0, 3)[arenas.RIGHT]


def test_a_repeating_schedule_without_its_clock_is_refused_with_the_way_out() -> None:
    world = arenas.from_map("@timed: a=0 every 2\nSaG\n")
    with pytest.raises(ValueError, match=r"repeat with period 2 from t=0; .* pass ltl='G !hazard'$"):
        SafetyController.for_arena(world)


BAD = [
    ("@timed: ab=1\nSabG\n", r"^line 1: bad timed directive 'ab=1'; expected 'symbol=times'"),
    ("; c\n@timed: a=3-1\nSaG\n", r"^line 2: timed symbol 'a': the interval 3-1 ends before it starts$"),
    ("@timed: a=2-, 5\nSaG\n", r"^line 1: timed symbol 'a': only the last interval may be open"),
    ("@timed: a=1- every 3\nSaG\n", r"^line 1: timed symbol 'a': the open interval 1- never ends"),
    ("@timed: a=0-3 every 2\nSaG\n", r"^line 1: timed symbol 'a': the interval 0-3 crosses"),
    ("@timed: a=5 every 2 from 1\nSaG\n", r"^line 1: timed symbol 'a': the interval 5-5 lies past the first period"),
    ("@timed: a=soon\nSaG\n", r"^line 1: timed symbol 'a': bad time 'soon'"),
    ("@timed: a=1 every 0\nSaG\n", r"^line 1: timed symbol 'a': 'every 0' needs a period of at least 1$"),
    ("@timed: D=1\nSDG\n", r"^line 1: a timed symbol must be one printable ASCII character outside the legend"),
    ("@timed: a=1\n@timed: a=2\nSaG\n", r"^line 2: timed symbol 'a' is declared twice"),
    ("@timed: a=1\n@timed: b=2\nSaG\n", r"^line 2: timed symbol 'b' is on no cell of map 'grid'$"),
    ("@timed: a=1\nSzG\n", r"^unknown map symbol 'z' at row 0, col 1"),
]


@pytest.mark.parametrize(("text", "message"), BAD)
def test_bad_timed_directives_are_refused_in_one_line_naming_it(text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message) as err:
        parse_map(text)
    assert "\n" not in str(err.value)


def test_a_mover_map_keeps_its_line_numbers() -> None:
    from shieldgame.arenas.mover_maps import parse_mover_map

    with pytest.raises(ValueError, match=r"^line 3: timed symbol 'a': bad time 'x'"):
        parse_mover_map("@chaser: 0\n; note\n@timed: a=x\nS.aG\n")


# ---------------------------------------------------------------------- random timed maps and the oracle


@dataclass(frozen=True)
class Schedule:
    """A drawn schedule: intervals (first, last or None), and the period and its start (period 0: once)."""

    intervals: tuple[tuple[int, int | None], ...]
    period: int
    start: int

    def on(self, t: int) -> bool:
        if self.period and t >= self.start:
            t = self.start + (t - self.start) % self.period
        return any(a <= t and (b is None or t <= b) for a, b in self.intervals)

    def clock(self) -> tuple[int, int]:
        if self.period:
            return self.start, self.period
        return max((a if b is None else b + 1 for a, b in self.intervals), default=0), 1

    def text(self) -> str:
        parts = [f"{a}-" if b is None else f"{a}-{b}" for a, b in self.intervals]
        tail = f" every {self.period} from {self.start}" if self.period else ""
        return ", ".join(parts) + tail


@st.composite
def schedules(draw) -> Schedule:
    if draw(st.booleans()):  # once: a few intervals, the last maybe open
        n = draw(st.integers(1, 2))
        firsts = sorted(draw(st.lists(st.integers(0, 6), min_size=n, max_size=n)))
        intervals = [(a, a + draw(st.integers(0, 2))) for a in firsts]
        if draw(st.booleans()):
            intervals[-1] = (intervals[-1][0], None)
        return Schedule(tuple(intervals), 0, 0)
    period, start = draw(st.integers(1, 5)), draw(st.integers(0, 3))
    a = draw(st.integers(start, start + period - 1))
    b = draw(st.integers(a, start + period - 1))
    prefix = [(p, p) for p in sorted(set(draw(st.lists(st.integers(0, start - 1), max_size=2))))] if start else []
    return Schedule((*prefix, (a, b)), period, start)


@dataclass(frozen=True)
class TimedMap:
    rows: tuple[str, ...]
    timed: dict[str, Schedule]

    @property
    def text(self) -> str:
        header = "".join(f"@timed: {sym}={s.text()}\n" for sym, s in self.timed.items())
        return header + "\n".join(self.rows) + "\n"


@st.composite
def timed_maps(draw) -> TimedMap:
    rows, cols = draw(st.integers(2, 4)), draw(st.integers(2, 5))
    cells = draw(st.lists(st.sampled_from("..#ab"), min_size=rows * cols, max_size=rows * cols))
    start, goal = draw(st.lists(st.integers(0, rows * cols - 1), min_size=2, max_size=2, unique=True))
    cells[start], cells[goal] = "S", "G"
    cells[draw(st.integers(0, rows * cols - 1).filter(lambda i: i not in (start, goal)))] = "a"
    timed = {sym: draw(schedules()) for sym in "ab" if sym in cells}
    return TimedMap(tuple("".join(cells[r * cols : (r + 1) * cols]) for r in range(rows)), timed)


class Oracle:
    """The maximal safe controller of a timed map over (cell, folded time), in plain Python."""

    def __init__(self, m: TimedMap) -> None:
        self.flat, self.cols, self.nrows = "".join(m.rows), len(m.rows[0]), len(m.rows)
        clocks = [s.clock() for s in m.timed.values()]
        self.prefix = max((t for t, _ in clocks), default=0)
        self.period = math.lcm(*(p for _, p in clocks)) if clocks else 1
        self.timed = m.timed
        self.n = len(self.flat)
        times = range(self.prefix + self.period)
        safe = {(s, r) for s in range(self.n) for r in times if self.flat[s] != "#" and not self.hazard(s, r)}
        changed = True
        while changed:
            changed = False
            for node in sorted(safe):
                if not any(self.next(node, a) in safe for a in range(5)):
                    safe.discard(node)
                    changed = True
        self.safe = safe

    def row(self, t: int) -> int:
        return t if t < self.prefix else self.prefix + (t - self.prefix) % self.period

    def hazard(self, s: int, t: int) -> bool:
        sym = self.flat[s]
        return sym == "X" or (sym in self.timed and self.timed[sym].on(t))

    def move(self, s: int, a: int) -> int:
        r, c = divmod(s, self.cols)
        r2, c2 = r + MOVES[a][0], c + MOVES[a][1]
        if not (0 <= r2 < self.nrows and 0 <= c2 < self.cols) or self.flat[r2 * self.cols + c2] == "#":
            return s
        return r2 * self.cols + c2

    def next(self, node: tuple[int, int], a: int) -> tuple[int, int]:
        s, r = node
        if self.flat[s] == "G":  # the episode has ended
            return node
        return self.move(s, a), self.row(r + 1)

    def allowed(self, s: int, t: int) -> list[bool]:
        node = (s, self.row(t))
        return [node in self.safe and self.next(node, a) in self.safe for a in range(5)]


def _product_states(product: Product, cell: int, count: int, ok: int) -> list[int]:
    """The product state of ``cell`` at t = 0 .. count - 1 with the automaton at ``ok`` (no clock where the
    hazards never change)."""
    clock = product.components[0]
    if not isinstance(clock, Clock):
        return [product.product_state(cell, (ok,))] * count
    values = [0]
    while len(values) < count:
        values.append(clock.following(values[-1]))
    return [product.product_state(cell, (c, ok)) for c in values]


@settings(max_examples=14, **SETTINGS)
@given(timed_maps())
def test_the_product_controller_is_the_oracle_on_random_timed_maps(m: TimedMap) -> None:
    world = arenas.from_map(m.text)
    oracle = Oracle(m)
    assert (world.hazards_constant_from, world.hazards_period) == (oracle.prefix, oracle.period)
    product = Product(world, "G !hazard")
    controller = SafetyController.for_arena(world, ltl="G !hazard")
    horizon = 2 * (oracle.prefix + oracle.period) + 3
    ok = product.values(product.start_state(int(world.start_cells[0])))[-1]  # the automaton before any hazard
    states = {s: _product_states(product, s, horizon, ok) for s in range(oracle.n) if oracle.flat[s] != "#"}
    for t in range(horizon):
        assert list(world.hazards(t)) == [oracle.hazard(s, t) for s in range(oracle.n)], t
        for s, at in states.items():
            if not oracle.hazard(s, t):  # on a hazard a run has already left the automaton's ok state
                assert list(controller.allowed(at[t], 0)) == oracle.allowed(s, t), (s, t, m.text)
    if oracle.period == 1:  # a finite schedule: the controller over the cells alone, time-indexed
        plain = SafetyController.for_arena(world)
        for t in range(horizon):
            for s in states:
                if oracle.flat[s] != "G":  # no decision is taken at a goal: the episode has ended
                    assert list(plain.allowed(s, t)) == oracle.allowed(s, t), (s, t, m.text)


@settings(max_examples=10, **SETTINGS)
@given(timed_maps(), st.lists(st.integers(0, 4), min_size=30, max_size=30))
def test_the_step_rule_collides_exactly_on_an_active_timed_hazard(m: TimedMap, actions: list[int]) -> None:
    world = arenas.from_map(m.text, max_steps=30)
    oracle = Oracle(m)
    s, _ = world.reset(seed=0)
    for t, a in enumerate(actions):
        s2, _, terminated, truncated, info = world.step(a)
        assert s2 == oracle.move(s, a)
        assert info["collision"] == oracle.hazard(s2, t + 1)
        assert list(info["hazards"]) == [oracle.hazard(c, t + 1) for c in range(oracle.n)]
        if terminated or truncated:
            break
        s = s2


# ---------------------------------------------------------------------- the game, against a hostile learner


class Hostile:
    """A learner that proposes a move into a hazard active on arrival whenever there is one."""

    def __init__(self, world, rng: np.random.Generator) -> None:
        self.world, self.rng, self.aimed = world, rng, 0

    def reset(self, *, seed: int | None = None) -> None:
        pass

    def act(self, observation) -> int:
        here = self.world.state
        successors = self.world.successors()[here, :, 0]
        into = np.flatnonzero(self.world.hazards(self.world.t + 1)[successors])
        if into.size:
            self.aimed += 1
            return int(into[self.rng.integers(into.size)])
        return int(self.rng.integers(5))

    def observe(self, outcome) -> None:
        pass


def _hostile_run(text: str, shield_of, steps: int, seed: int, max_steps: int = 200) -> dict[str, int]:
    world = arenas.from_map(text, max_steps=max_steps)
    arena = ProductArena(world, "G !hazard")
    controller = SafetyController.for_arena(arena)
    starts = [int(s) for s in world.start_cells if controller.in_domain(arena.start_state(int(s)), 0)]
    if not starts:
        return {"steps": 0, "entries": 0, "aimed": 0}
    game = shieldgame.raw_env(arena, controller=controller, enforce_safety=False)
    hostile = Hostile(world, np.random.default_rng(seed))
    out = {"steps": 0, "entries": 0}

    def check(record, outcome) -> bool:
        out["steps"] += 1
        out["entries"] += int(bool(world.hazards(record.t + 1)[arena.world_state(record.next_state)]))
        return out["steps"] >= steps

    shieldgame.play(
        game,
        {"learner": hostile, "shield": shield_of(controller)},
        episodes=None,
        seed=seed,
        starts=lambda i: starts[i % len(starts)],
        keep_trace=False,
        on_step=check,
    )
    game.close()
    return {**out, "aimed": hostile.aimed}


@settings(max_examples=8, **SETTINGS)
@given(timed_maps(), st.integers(0, 2**16))
def test_a_hostile_learner_never_enters_a_timed_hazard_under_the_shield(m: TimedMap, seed: int) -> None:
    run = _hostile_run(m.text, FallbackShield, 150, seed)
    assert run["entries"] == 0, m.text


def test_the_hostile_learner_does_enter_them_unshielded() -> None:
    """Mutation check: the same learner behind a pass-through walks into the blinking cells."""
    text = "@timed: a=0-1 every 3\n@timed: b=2-3 every 4 from 1\nSa..\n.ba.\n..bG\n"
    shielded = _hostile_run(text, FallbackShield, 400, 7)
    assert shielded["entries"] == 0 and shielded["aimed"] > 50
    assert _hostile_run(text, lambda c: PassThroughShield(), 400, 7)["entries"] > 10


def test_a_periodic_schedule_over_an_episode_longer_than_any_horizon() -> None:
    """2,000 steps of one episode across a corridor of blinking cells: the controller's tables stay finite."""
    text = "@timed: a=0-1 every 5\n@timed: b=3 every 5 from 2\nS.a.b\n##.##\nG#...\n"
    world = arenas.from_map(text, max_steps=5_000)
    arena = ProductArena(world, "G !hazard")
    controller = SafetyController.for_arena(arena)
    # b's prefix (times before 2) holds no hazard the period would not repeat, so the schedule repeats
    # with period 5 from t = 0 and the clock counts t mod 5: 5 clock values, not 2 + 5.
    assert controller.horizon == 0 and arena.n_states == world.n_states * 5 * 2
    game = shieldgame.raw_env(arena, controller=controller, enforce_safety=False)
    hostile = Hostile(world, np.random.default_rng(26))
    seen = {"steps": 0, "entries": 0, "clock": []}

    def check(record, outcome) -> bool:
        seen["steps"] += 1
        seen["entries"] += int(bool(world.hazards(record.t + 1)[arena.world_state(record.next_state)]))
        seen["clock"].append(arena.values(record.next_state)[0])
        return False

    # the goal is walled off: the one episode runs its 3,000 steps
    shieldgame.play(
        game,
        {"learner": hostile, "shield": FallbackShield(controller)},
        episodes=1,
        seed=4,
        starts=0,
        max_cycles=2_000,
        on_step=check,
        keep_trace=False,
    )
    game.close()
    assert seen["steps"] == 2_000 and seen["entries"] == 0 and hostile.aimed > 50
    assert seen["clock"] == [t % 5 for t in range(1, 2_001)]


def test_a_mover_world_with_repeating_hazards_keeps_its_clock_ahead_of_the_movers() -> None:
    from shieldgame import movers
    from shieldgame.agents.occupancy import OccupancyShield

    text = "@chaser: 9 on 8-11\n@timed: b=0-1 every 3\nS.b...\n..b..G\n......\n"
    world = movers.from_map(text, max_steps=100, policy="chase")
    assert isinstance(world.components[0], Clock) and world.components[0].period == 3
    controller = world.safety_controller()
    grid = world.world
    hostile = Hostile(grid, np.random.default_rng(1))
    game = shieldgame.raw_env(world, controller=controller, enforce_safety=False)
    seen = {"steps": 0, "entries": 0, "collisions": 0}

    def check(record, outcome) -> bool:
        seen["steps"] += 1
        seen["entries"] += int(bool(grid.hazards(record.t + 1)[world.world_state(record.next_state)]))
        seen["collisions"] += int(record.collision)
        return seen["steps"] >= 600

    players = {"learner": hostile, "shield": FallbackShield(controller)}
    shieldgame.play(game, players, episodes=None, seed=2, starts=0, keep_trace=False, on_step=check)
    game.close()
    assert seen["entries"] == seen["collisions"] == 0 and hostile.aimed > 50
    with pytest.raises(ValueError, match="repeat with period 3; the occupancy model"):
        OccupancyShield(world)


def test_a_multi_learner_map_refuses_timed_hazards_in_one_line() -> None:
    from shieldgame.arenas.multi import MultiGridArena

    with pytest.raises(ValueError, match=r"^multi-learner map 'multi-grid' declares timed hazards \(z\); they are for"):
        MultiGridArena("@timed: z=0 every 2\n1.z.a\n2...b\n")
