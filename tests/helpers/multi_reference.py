"""Reference oracles and strategies for worlds with several learners.

Written from the rules of the multi-learner worlds in plain Python (tuples,
sets, a dictionary per time layer), deliberately unlike the compiled code
under test:

* :func:`reference_step`: one simultaneous step (collisions: same arrival
  cell, a swap, a hazard at the arrival time; a goal reached leaves);
* :func:`brute_force_joint`: the joint states from which some joint strategy
  never collides, and the safe joint actions, by fixed point over every joint
  state;
* :func:`multi_maps`: a Hypothesis strategy of small random maps with k
  start/goal pairs (through ``random_multi_map``'s seed, plus gates).
"""

from __future__ import annotations

import itertools

from hypothesis import strategies as st

from tests.helpers.strategies import MOVES

STOP = 4


class Reference:
    """A multi-learner map read from its text: geometry, hazards, goals."""

    def __init__(self, text: str) -> None:
        gate_open: dict[int, int] = {}
        rows = []
        for line in text.splitlines():
            line = line.strip()
            if not line or line.startswith(";"):
                continue
            if line.startswith("@gate_open:"):
                value = line.split(":", 1)[1].strip()
                if value.isdigit():
                    gate_open = {-1: int(value)}  # every gate, filled in below
                else:
                    gate_open = {int(c): int(t) for c, t in (p.split("=") for p in value.split(","))}
                continue
            rows.append(line)
        self.rows, self.n_rows, self.n_cols = rows, len(rows), len(rows[0])
        flat = "".join(rows)
        self.n_cells = len(flat)
        if -1 in gate_open:
            gate_open = {i: gate_open[-1] for i, ch in enumerate(flat) if ch == "D"}
        self.gate_open = gate_open
        self.horizon = max(gate_open.values(), default=0)
        k = sum(ch.isdigit() for ch in flat)
        self.k = k
        self.starts = tuple(flat.index(str(i + 1)) for i in range(k))
        self.goals = tuple(flat.index("abcdefghi"[i]) for i in range(k))
        self.flat = flat

    def move(self, cell: int, action: int) -> int:
        r, c = divmod(cell, self.n_cols)
        dr, dc = MOVES[action]
        nr, nc = r + dr, c + dc
        if 0 <= nr < self.n_rows and 0 <= nc < self.n_cols and self.rows[nr][nc] != "#":
            return nr * self.n_cols + nc
        return cell

    def hazard(self, cell: int, t: int) -> bool:
        if self.flat[cell] == "X":
            return True
        return cell in self.gate_open and t < self.gate_open[cell]

    def joint_states(self):
        """Every assignment of a cell or -1 to each learner with no two learners in one cell."""
        for joint in itertools.product(range(-1, self.n_cells), repeat=self.k):
            active = [c for c in joint if c >= 0]
            if len(set(active)) == len(active):
                yield joint

    def joint_actions(self):
        return itertools.product(range(5), repeat=self.k)


def reference_step(ref: Reference, joint: tuple, actions: tuple, t: int) -> tuple[tuple, tuple]:
    """(next joint, collided per learner) by the rules, read literally."""
    arrive = [ref.move(c, a) if c >= 0 else None for c, a in zip(joint, actions)]
    collided = [False] * ref.k
    for i in range(ref.k):
        if joint[i] < 0:
            continue
        if ref.hazard(arrive[i], t + 1):
            collided[i] = True
        for j in range(ref.k):
            if j == i or joint[j] < 0:
                continue
            same_cell = arrive[i] == arrive[j]
            swapped = arrive[i] == joint[j] and arrive[j] == joint[i]
            if same_cell or swapped:
                collided[i] = True
    nxt = tuple(-1 if joint[i] < 0 or collided[i] or arrive[i] == ref.goals[i] else arrive[i] for i in range(ref.k))
    return nxt, tuple(collided)


def brute_force_joint(ref: Reference) -> tuple[list[set], list[dict]]:
    """(domain per time 0..T as sets of joint states, safe joint actions per time as {joint: set})."""
    states = list(ref.joint_states())
    actions = list(ref.joint_actions())

    def ok_now(joint, t):
        return not any(c >= 0 and ref.hazard(c, t) for c in joint)

    T = ref.horizon
    outcomes: dict[tuple, list] = {}  # (joint, arrival layer) -> the next joint of each action, None on a collision

    def safe_actions(joint, t, target):
        key = (joint, min(t + 1, T))
        if key not in outcomes:
            outcomes[key] = []
            for acts in actions:
                nxt, col = reference_step(ref, joint, acts, t)
                outcomes[key].append(None if any(col) else nxt)
        return {acts for acts, nxt in zip(actions, outcomes[key]) if nxt is not None and nxt in target}

    domain = {j for j in states if ok_now(j, T)}
    while True:
        keep = {j for j in domain if safe_actions(j, T, domain)}
        if keep == domain:
            break
        domain = keep
    domains: list[set] = [set() for _ in range(T + 1)]
    allowed: list[dict] = [{} for _ in range(T + 1)]
    domains[T] = domain
    allowed[T] = {j: safe_actions(j, T, domain) for j in domain}
    for t in range(T - 1, -1, -1):
        layer = {}
        for j in states:
            if ok_now(j, t):
                acts = safe_actions(j, t, domains[t + 1])
                if acts:
                    layer[j] = acts
        domains[t] = set(layer)
        allowed[t] = layer
    return domains, allowed


@st.composite
def multi_maps(draw, min_size: int = 2, max_size: int = 4, min_k: int = 2, max_k: int = 3, gates: bool = True):
    """A small random multi-learner map (a :class:`shieldgame.arenas.MultiGridArena`)."""
    from shieldgame.arenas.multi import random_multi_map

    rows = draw(st.integers(min_size, max_size))
    cols = draw(st.integers(min_size, max_size))
    k = draw(st.integers(min_k, min(max_k, (rows * cols) // 2)))
    n_gates = draw(st.integers(0, 1)) if gates and rows * cols >= 2 * k + 1 else 0
    return random_multi_map(
        rows,
        cols,
        k,
        draw(st.integers(0, 2**16)),
        hazard_density=0.15,
        wall_density=0.1,
        gates=n_gates,
        gate_open=draw(st.integers(1, 3)),
    )
