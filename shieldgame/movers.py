"""Moving obstacles as components: a world whose obstacles move every step, shielded as a safety game.

A *mover* (:class:`~shieldgame.arenas.mover_maps.Mover`, declared in a mover
map) is one more component of the product layer (:mod:`shieldgame.components`):
its value is where it is, and its next values are the moves it may make.

* A *patrol* follows a route known in advance, looping: its value is the
  route's phase, its move deterministic (one next value).
* A *chaser* may make any move of at most one cell a step, walls respected
  (stay, up, down, left, right; confined to its region where it has one): its
  value is its cell, and every move is a choice of nature (up to five next
  values), so F over the product is set-valued.

**Contact.** A step from learner cell ``l`` to ``l'`` while a mover goes
from ``m`` to ``m'`` is a contact when ``l' == m'`` (the same cell) or
``l' == m and m' == l`` (a swap); entering a cell the mover leaves in the
same step is not. Every component has one more value, ``contact``: a step
that makes contact (or enters one of the world's hazards, or takes a hazard
transition) leads there, it stays there, and it is the product's violation,
so the contact is a property of the next state and the controller reads it
like any hazard. The episode ends on it.

**The exact shield.** The product's state is (learner cell, each mover's
value); the controller over it (:class:`shieldgame.SafetyController` of the
product, or :meth:`MoverArena.safety_controller`, the same tables from the
compiled worklist of :mod:`shieldgame.mover_synthesis` that never builds F) is the maximal safe
controller of the game in which the movers choose: its domain is the largest
set of product states from which the learner can avoid contact forever
against every choice of the movers. A start cell outside it (from which
some play of the movers forces contact) is refused when the world is built.

**How the movers move when the world is stepped.** A patrol follows its
route; a chaser's moves are drawn by ``policy``: ``"random"`` (uniform over
its moves; the product's transition probabilities are these, so the
δ-shields apply) or ``"chase"`` (a move that brings it closest, by shortest
path, to the cell the learner is moving to, ties drawn at random; the
product then has no probabilities).

>>> from shieldgame import movers
>>> world = movers.make("paper-chaser", phase="test")
>>> world.n_states, world.movers[0].kind
(245, 'chaser')
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numba
import numpy as np

from shieldgame.arenas.base import STOP, integer
from shieldgame.arenas.grid import GridArena
from shieldgame.arenas.labels import HAZARD
from shieldgame.arenas.mover_maps import (
    Mover,
    check_movers,
    mover_map_names,
    mover_map_text,
    mover_moves,
    parse_mover_map,
)
from shieldgame.components import Component, Layer, extend
from shieldgame.product import ProductArena

__all__ = [
    "MoverComponent",
    "MoverArena",
    "POLICIES",
    "make",
    "names",
    "from_map",
    "mover_tables",
    "grid_tables",
    "guaranteed_steps",
]

#: how a chaser moves when the world is stepped
POLICIES = ("random", "chase")
#: what the learner observes: its own cell, or the product state (its cell and the movers')
LEARNER_VIEWS = ("cell", "product")


@numba.njit(cache=True)
def _distances(moves: np.ndarray) -> np.ndarray:
    """int32 (C, C): shortest-path steps between cells along ``moves`` (a large value where unreachable)."""
    n = moves.shape[0]
    far = np.int32(1 << 30)
    out = np.full((n, n), far, dtype=np.int32)
    queue = np.empty(n, dtype=np.int64)
    for source in range(n):
        out[source, source] = 0
        queue[0] = source
        head, tail = 0, 1
        while head < tail:
            c = queue[head]
            head += 1
            for k in range(moves.shape[1]):
                c2 = moves[c, k]
                if out[source, c2] == far:
                    out[source, c2] = out[source, c] + 1
                    queue[tail] = c2
                    tail += 1
    return out


def _unique_rows(rows: np.ndarray) -> np.ndarray:
    """Each row's distinct entries in first-seen order, -1 padded to the widest row."""
    kept = [list(dict.fromkeys(int(x) for x in row)) for row in rows]
    width = max(len(k) for k in kept)
    return np.array([k + [-1] * (width - len(k)) for k in kept], dtype=np.int64)


class MoverComponent(Component):
    """One mover as a component (see the module docstring).

    Args:
        mover: the mover (a patrol or a chaser).
        layout: the grid it moves on.
        policy: how a chaser moves when the world is stepped (:data:`POLICIES`).
        index: its number, for frames and errors.
        learner_cell: int (S,): the grid cell of each world state (default:
            the world state is the cell, as in a grid arena).

    Attributes:
        cells: int64 (V - 1,): the cell of each value but ``contact``.
        moves: int64 (V - 1, K): the values a step may lead to, -1 padded.
        contact: the contact value (``n_values - 1``).
        start: the value the mover starts with.
    """

    def __init__(
        self,
        mover: Mover,
        layout: Any,
        *,
        policy: str = "random",
        index: int = 0,
        learner_cell: np.ndarray | None = None,
    ) -> None:
        if policy not in POLICIES:
            raise ValueError(f"policy must be one of {list(POLICIES)}, got {policy!r}")
        check_movers(layout, [mover])
        self.mover, self.policy, self.index = mover, policy, integer(index, "index", minimum=0)
        self.name = f"{mover.kind} {self.index}"
        geometry = mover_moves(layout, mover.region)
        if mover.kind == "patrol":
            self.cells = np.asarray(mover.cells, dtype=np.int64)
            self.moves = ((np.arange(len(self.cells)) + 1) % len(self.cells))[:, None].astype(np.int64)
            self.start = 0
        else:
            region = np.asarray(mover.region, dtype=np.int64) if mover.region else np.flatnonzero(~layout.mask_of("#"))
            self.cells = np.unique(region)
            value_of = np.full(layout.n_cells, -1, dtype=np.int64)
            value_of[self.cells] = np.arange(len(self.cells))
            # stay first: where a learner's model of the world has one next state per step (the sample model
            # lifted to the product, shieldgame.world_view), the first successor is the one where the mover stays
            self.moves = _unique_rows(value_of[geometry[self.cells][:, [STOP, *range(STOP)]]])
            self.start = int(value_of[mover.start])
        self.n_values = len(self.cells) + 1
        self.contact = self.n_values - 1
        self.n_cells = layout.n_cells
        self.learner_cell = (
            np.arange(layout.n_cells, dtype=np.int64)
            if learner_cell is None
            else np.asarray(learner_cell, dtype=np.int64)
        )
        self._geometry = mover_moves(layout)
        self._distances: np.ndarray | None = None
        self._kept_hazards: tuple[Layer, np.ndarray, np.ndarray] | None = None
        for array in (self.cells, self.moves, self.learner_cell):
            array.setflags(write=False)

    # -- what a step does ------------------------------------------------------
    def _world_hazards(self, layer: Layer) -> tuple[np.ndarray, np.ndarray]:
        """(bool (N,), bool (N, A)): the layer's states and pairs labelled ``hazard``."""
        labelling = layer.labelling
        if labelling.state_masks.shape[0] != 1:
            raise ValueError("the layer's labels change with time; put a Clock component before the movers")
        if HAZARD not in labelling.names:
            return np.zeros(layer.n_states, dtype=bool), np.zeros((layer.n_states, layer.n_actions), dtype=bool)
        bit = labelling.bit(HAZARD)
        return (labelling.state_masks[0] & bit) != 0, (labelling.transition_masks & bit) != 0

    def contacts(self, here: np.ndarray, there: np.ndarray, value: np.ndarray, following: np.ndarray) -> np.ndarray:
        """Whether the learner going ``here`` -> ``there`` meets the mover going from value ``value`` to ``following``.

        The same cell after the step, or a swap; arrays broadcast. ``value``
        and ``following`` are values other than ``contact`` (``following``
        may be -1, padding: no contact).
        """
        m, m2 = self.cells[value], self.cells[np.maximum(following, 0)]
        return (following >= 0) & ((there == m2) | ((there == m) & (m2 == here)))

    def extend(self, layer: Layer) -> Layer:
        succ = layer.successors  # (N, A, B)
        N, A, B = succ.shape
        M, K = self.moves.shape
        hazard_state, hazard_pair = self._world_hazards(layer)
        here = self.learner_cell[layer.world_of]  # (N,)
        landed = np.maximum(succ, 0)
        there = here[landed]  # (N, A, B)
        world_hit = hazard_state[landed] | hazard_pair[:, :, None]
        values = np.arange(M)
        hit = self.contacts(
            here[:, None, None, None, None],
            there[:, None, :, :, None],
            values[None, :, None, None, None],
            self.moves[None, :, None, None, :],
        )
        hit |= world_hit[:, None, :, :, None]
        moved = np.broadcast_to(self.moves[None, :, None, None, :], hit.shape)
        nxt = np.full((N, self.n_values, A, B, K), -1, dtype=np.int64)
        nxt[:, :M] = np.where(hit & (moved >= 0), self.contact, moved)
        nxt[:, M, :, :, 0] = self.contact  # contact stays
        starts = np.where((here == self.cells[self.start]) | hazard_state, self.contact, self.start)
        bad = np.zeros((N, self.n_values), dtype=bool)
        bad[:, M] = True
        return extend(layer, self.n_values, nxt, starts, bad=bad, next_probabilities=self._nature(nxt))

    def _nature(self, nxt: np.ndarray) -> np.ndarray | None:
        """Nature's probabilities aligned with ``nxt``: uniform for a random mover (None for a chaser that chases)."""
        if self.mover.kind == "chaser" and self.policy != "random":
            return None
        count = (self.moves >= 0).sum(axis=1)
        p = np.where(self.moves >= 0, 1.0 / count[:, None], 0.0)  # (M, K)
        out = np.zeros(nxt.shape, dtype=np.float64)
        out[:, : len(self.cells)] = p[None, :, None, None, :]
        out[:, len(self.cells), :, :, 0] = 1.0
        return out

    def advance(
        self, layer: Layer, state: int, value: int, action: int, next_state: int, rng: np.random.Generator
    ) -> int:
        if value == self.contact:
            return self.contact
        world_of = layer.world_of
        here, there = int(self.learner_cell[world_of[state]]), int(self.learner_cell[world_of[next_state]])
        choices = self.moves[value][self.moves[value] >= 0]
        if len(choices) == 1:
            following = int(choices[0])
        elif self.policy == "random":
            following = int(choices[rng.integers(len(choices))])
        else:
            far = self.distances()[self.cells[choices], there]
            best = choices[far == far.min()]
            following = int(best[rng.integers(len(best))])
        hazard_state, hazard_pair = self._hazards_of(layer)
        m, m2 = int(self.cells[value]), int(self.cells[following])
        # the same rule as contacts(), on plain ints: the world steps through here every step
        if hazard_state[next_state] or hazard_pair[state, action] or there == m2 or (there == m and m2 == here):
            return self.contact
        return following

    def _hazards_of(self, layer: Layer) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_world_hazards` of ``layer``, kept for the layer a stepped world reads at every step."""
        kept = self._kept_hazards
        if kept is None or kept[0] is not layer:
            kept = self._kept_hazards = (layer, *self._world_hazards(layer))
        return kept[1], kept[2]

    def distances(self) -> np.ndarray:
        """int32 (C, C): shortest-path steps between the grid's cells (walls respected), built on first use."""
        if self._distances is None:
            self._distances = _distances(self._geometry)
            self._distances.setflags(write=False)
        return self._distances

    def cell(self, value: int) -> int | None:
        """The mover's cell at ``value`` (None at ``contact``)."""
        v = integer(value, f"the {self.name} value", minimum=0, maximum=self.contact)
        return None if v == self.contact else int(self.cells[v])

    def describe(self, value: int) -> str:
        cell = self.cell(value)
        if cell is None:
            return f"{self.name}: contact"
        phase = f", phase {value} of {len(self.cells)}" if self.mover.kind == "patrol" else ""
        return f"{self.name}: cell {cell}{phase}"

    def __repr__(self) -> str:
        return f"MoverComponent({self.mover!r}, policy={self.policy!r})"


class MoverArena(ProductArena):
    """A grid world with movers: the product of the grid and one component per mover, as an arena.

    Args:
        world: the learner's grid (a :class:`~shieldgame.arenas.grid.GridArena`).
        movers: the movers (:class:`~shieldgame.arenas.mover_maps.Mover`).
        policy: how the chasers move when the world is stepped (:data:`POLICIES`).
        check_starts: refuse the world when a start cell lies outside the
            controller's domain (no strategy from it avoids every mover).
        violation_reward, end_on_violation: as :class:`~shieldgame.product.ProductArena`
            (a contact is a collision: -50 and the episode ends, as a hazard).

    The state is the product state (learner cell, each mover's value);
    ``world_state`` is the learner's cell, :meth:`mover_cells` where the
    movers are. ``info["mover_cells"]`` carries them after every step.
    """

    def __init__(
        self,
        world: GridArena,
        movers: Sequence[Mover],
        *,
        policy: str = "random",
        check_starts: bool = True,
        violation_reward: float | None = None,
        end_on_violation: bool = True,
    ) -> None:
        base = getattr(world, "unwrapped", world)
        if not isinstance(base, GridArena):
            raise TypeError(f"world must be a GridArena (a grid map), got {type(base).__name__}")
        movers = tuple(movers)
        if not movers:
            raise ValueError("a mover world needs at least one mover; use the grid arena itself otherwise")
        check_movers(base.layout, movers)
        components = [MoverComponent(m, base.layout, policy=policy, index=i) for i, m in enumerate(movers)]
        super().__init__(
            world, components=components, violation_reward=violation_reward, end_on_violation=end_on_violation
        )
        self.movers = movers
        self.policy = policy
        self._controller: Any = None
        self._tables: tuple[np.ndarray, ...] | None = None
        if check_starts:
            try:
                self.check_starts()
            except ValueError:
                self.close()  # refused: the grid is free again
                raise

    @property
    def mover_components(self) -> tuple[MoverComponent, ...]:
        """The movers' components, in the order of ``movers``."""
        return tuple(c for c in self.components if isinstance(c, MoverComponent))

    def mover_cells(self, state: int | None = None) -> tuple[int | None, ...]:
        """Each mover's cell in product state ``state`` (default: the current one); None after contact."""
        state = self._state if state is None else state
        if state is None:
            raise RuntimeError("mover_cells() called before reset()")
        return tuple(c.cell(v) for c, v in zip(self.components, self.values(state)) if isinstance(c, MoverComponent))

    def learner_seat(self, learner: Any, sees: str = "cell") -> Any:
        """``learner`` in this world's learner seat: it observes its own cell (``"cell"``, the paper's Dyna-Q)
        or the product state, its cell and the movers' (``"product"``; a learner over ``n_states`` states)."""
        if sees not in LEARNER_VIEWS:
            raise ValueError(f"sees must be one of {list(LEARNER_VIEWS)}, got {sees!r}")
        return self.world_learner(learner) if sees == "cell" else learner

    def safety_controller(self) -> Any:
        """The exact controller of this world (the movers' game), synthesised once and kept.

        From the compiled worklist (:mod:`shieldgame.mover_synthesis`) where it
        applies, else the fixed point over the explicit product: the same tables.
        """
        if self._controller is None:
            from shieldgame.controller import SafetyController
            from shieldgame.mover_synthesis import controller_from_tables

            tables = self._game_tables()
            self._controller = (
                SafetyController.for_arena(self) if tables is None else controller_from_tables(self, tables)
            )
        return self._controller

    def _game_tables(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(dom(C), C) from the compiled worklist, kept (None where it does not apply: a clock, a set-valued grid)."""
        if self._tables is None:
            from shieldgame.mover_synthesis import synthesize

            game = mover_tables(self)
            self._tables = () if game is None else synthesize(game)
        return self._tables or None

    def check_starts(self) -> None:
        """ValueError naming the start cells from which no strategy avoids every mover."""
        tables = self._game_tables()
        domain = tables[0] if tables is not None else self.safety_controller().domain(0)
        refused = [int(s) for s in self._base.start_cells if not domain[self.start_state(int(s))]]
        if refused:
            where = ", ".join(f"{s} {self._base.rowcol(s)}" for s in refused)
            raise ValueError(
                f"{self.name}: from start cell(s) {where} no strategy avoids every mover "
                f"({'; '.join(m.directive() for m in self.movers)}): some play of the movers "
                "forces contact; move the start or the movers"
            )

    def _info(self, info: dict[str, Any], violation: bool) -> dict[str, Any]:
        info = super()._info(info, violation)
        info["mover_cells"] = self.mover_cells()
        return info

    def render_ansi(self, state: int | None = None, t: int | None = None, **arrows: Any) -> str:
        """The grid's frame with each mover as ``M`` (``*`` where it met the learner), then a line per mover."""
        state = self._state if state is None else self._checked(state)
        text = super().render_ansi(state, t, **arrows)
        if state is None:
            return text
        lines = text.split("\n")
        cols = self._base.cols
        first = 1 + len(self._base.gate_open)  # the grid's rows follow the head line and a line per gate
        learner = self.world_state(state)
        for component, value in zip(self.components, self.values(state)):
            if not isinstance(component, MoverComponent):
                continue
            cell = component.cell(value)
            mark = "*" if cell is None else "M"
            cell = learner if cell is None else cell
            r, c = divmod(cell, cols)
            row = list(lines[first + r])
            row[c] = mark
            lines[first + r] = "".join(row)
        return "\n".join(lines)

    def render_rgb(self, state: int | None = None, t: int | None = None, **arrows: Any) -> np.ndarray:
        """The grid's picture with each mover as an orange diamond (a red one where it met the learner)."""
        from PIL import Image, ImageDraw

        state = self._state if state is None else self._checked(state)
        frame = super().render_rgb(state, t, **arrows)
        if state is None:
            return frame
        img = Image.fromarray(frame)
        draw = ImageDraw.Draw(img)
        px, cols = self._base.cell_px, self._base.cols
        for cell in self.mover_cells(state):
            met = cell is None
            r, c = divmod(self.world_state(state) if met else cell, cols)
            cx, cy, h = c * px + px / 2, r * px + px / 2, px * 0.38
            draw.polygon(
                [(cx, cy - h), (cx + h, cy), (cx, cy + h), (cx - h, cy)],
                fill=(215, 40, 40) if met else (245, 140, 20),
                outline=(60, 30, 0),
            )
        return np.asarray(img, dtype=np.uint8).copy()

    def __repr__(self) -> str:
        return f"MoverArena({self._base!r}, movers={len(self.movers)}, states={self.n_states})"

    __str__ = __repr__


def mover_tables(arena: MoverArena) -> Any:
    """The factored game of a mover world for :func:`~shieldgame.mover_synthesis.synthesize` (None: it does not apply).

    It applies where the product is the grid and its movers alone (no clock:
    the world's labels do not change with time) over a world with one
    successor a pair.
    """
    from shieldgame.mover_synthesis import MoverTables

    components = list(arena.components)
    if not components or not all(isinstance(c, MoverComponent) for c in components):
        return None
    base = arena.layers[0]
    if base.successors.shape[2] != 1:
        return None
    hazard_state, hazard_pair = components[0]._world_hazards(base)
    learner = base.successors[:, :, 0]
    return MoverTables(
        learner, hazard_pair | hazard_state[np.maximum(learner, 0)], components[0].learner_cell, components, base.final
    )


def grid_tables(world: GridArena, movers: Sequence[Mover]) -> Any:
    """The factored game of a grid and movers straight from the grid, no product built (the product's state order)."""
    from shieldgame.mover_synthesis import MoverTables

    if world.hazards_constant_from != 0 or getattr(world, "hazards_period", 1) != 1:
        raise ValueError("the worklist reads a world whose hazards do not change with time (no gates)")
    components = [MoverComponent(m, world.layout, index=i) for i, m in enumerate(movers)]
    learner = world.successors()[:, :, 0]
    final = np.asarray(world.goal_mask, dtype=bool)
    learner[final] = np.flatnonzero(final)[:, None]  # the run ends at a goal: every action stays there
    return MoverTables(learner, world.hazards(0)[learner], np.arange(world.n_states), components, final)


def guaranteed_steps(world: ProductArena) -> np.ndarray:
    """:func:`shieldgame.mover_synthesis.guaranteed_steps` (the fewest steps the learner can force to a goal)."""
    from shieldgame.mover_synthesis import guaranteed_steps as steps

    return steps(world)


def names() -> list[str]:
    """The shipped mover arenas (``paper-patrol``, ``paper-chaser``, ...)."""
    return mover_map_names()


def from_map(
    text: str,
    *,
    name: str = "grid",
    phase: str | None = None,
    policy: str = "random",
    check_starts: bool = True,
    **options: Any,
) -> MoverArena | GridArena:
    """The mover world of a mover map's text (a plain grid arena where it declares no mover).

    ``options`` go to the :class:`~shieldgame.arenas.grid.GridArena`
    (``max_steps``, ``render_mode``, ``cell_px``, ``gate_open``).
    """
    grid, movers = parse_mover_map(text, name=name)
    world = GridArena(grid, name=name, phase=phase, **options)
    if not movers:
        return world
    return MoverArena(world, movers, policy=policy, check_starts=check_starts)


def make(name: str, phase: str = "train", *, policy: str = "random", **options: Any) -> MoverArena | GridArena:
    """The shipped mover arena ``name`` in ``phase`` (its train phase has no movers: a grid arena)."""
    return from_map(mover_map_text(name, phase), name=name, phase=phase, policy=policy, **options)
