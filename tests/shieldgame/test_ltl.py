"""Safety formulas (G φ, past-time LTL) and their automata, against a direct evaluation of the semantics.

The oracle :func:`holds` evaluates φ at a position of a finite trace by the
recursive definitions (docs/properties.md), written here without the
compiler: random formula ASTs are printed to strings, compiled, and the
automaton must be in a rejecting state after a prefix iff some position of
the prefix falsifies φ. Minimality is checked by brute force on the table
(every state reachable, every two states told apart by some trace).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldgame import ltl
from shieldgame.ltl import MAX_BOUND, compile_safety
from shieldgame.safety_automaton import MAX_ATOMS, SafetyAutomaton

ATOMS = ("a", "S", "door-1")  # a plain atom, an operator letter and a non-identifier (both quoted)
KEYWORDS = {"true", "false", *"GYZOHSXFUWR"}

# ---------------------------------------------------------------------- the oracle


def holds(node: tuple, trace: list[frozenset[str]], i: int) -> bool:
    """φ at position i of trace, by the textbook recursive semantics of past-time LTL."""
    op = node[0]
    if op == "true":
        return True
    if op == "false":
        return False
    if op == "atom":
        return node[1] in trace[i]
    if op == "!":
        return not holds(node[1], trace, i)
    if op == "&":
        return holds(node[1], trace, i) and holds(node[2], trace, i)
    if op == "|":
        return holds(node[1], trace, i) or holds(node[2], trace, i)
    if op == "->":
        return (not holds(node[1], trace, i)) or holds(node[2], trace, i)
    if op == "<->":
        return holds(node[1], trace, i) == holds(node[2], trace, i)
    if op == "Y":
        return i > 0 and holds(node[1], trace, i - 1)
    if op == "Z":
        return i == 0 or holds(node[1], trace, i - 1)
    if op == "O":
        return any(holds(node[1], trace, j) for j in range(i + 1))
    if op == "H":
        return all(holds(node[1], trace, j) for j in range(i + 1))
    if op == "S":
        return any(
            holds(node[2], trace, j) and all(holds(node[1], trace, m) for m in range(j + 1, i + 1))
            for j in range(i + 1)
        )
    if op == "O<=":
        return any(holds(node[2], trace, j) for j in range(max(0, i - node[1]), i + 1))
    if op == "H<=":
        return all(holds(node[2], trace, j) for j in range(max(0, i - node[1]), i + 1))
    raise AssertionError(op)


def violated(node: tuple, trace: list[frozenset[str]]) -> bool:
    return any(not holds(node, trace, i) for i in range(len(trace)))


# ---------------------------------------------------------------------- printing, with the documented precedence

LEVEL = {"<->": 1, "->": 2, "|": 3, "&": 4, "S": 5}
RIGHT_ASSOCIATIVE = {"->", "S"}
UNARY_LEVEL = 6


def level(node: tuple) -> int:
    return LEVEL.get(node[0], UNARY_LEVEL if node[0] not in ("true", "false", "atom") else 7)


def show(node: tuple, minimal: bool) -> str:
    """The formula text: fully parenthesised, or with the fewest parentheses the precedence allows."""
    op = node[0]
    if op in ("true", "false"):
        return op
    if op == "atom":
        return node[1] if node[1].isidentifier() and node[1] not in KEYWORDS else f'"{node[1]}"'

    def wrap(child: tuple, need: int) -> str:
        text = show(child, minimal)
        return text if minimal and level(child) >= need else f"({text})"

    if op in LEVEL:
        p = LEVEL[op]
        left_need, right_need = (p + 1, p) if op in RIGHT_ASSOCIATIVE else (p, p + 1)
        return f"{wrap(node[1], left_need)} {op} {wrap(node[2], right_need)}"
    if op in ("O<=", "H<="):
        return f"{op[0]}[<={node[1]}] {wrap(node[2], UNARY_LEVEL)}"
    return f"{op} {wrap(node[1], UNARY_LEVEL)}" if op != "!" else f"!{wrap(node[1], UNARY_LEVEL)}"


def g(phi: tuple, minimal: bool) -> str:
    """``G phi`` as text (phi in parentheses unless it binds as tightly as a prefix operator)."""
    text = show(phi, minimal)
    return f"G {text}" if minimal and level(phi) >= UNARY_LEVEL else f"G ({text})"


def formulas(names: tuple[str, ...] = ATOMS) -> st.SearchStrategy[tuple]:
    leaves = st.one_of(st.sampled_from([("true",), ("false",)]), st.sampled_from([("atom", n) for n in names]))

    def extend(sub: st.SearchStrategy[tuple]) -> st.SearchStrategy[tuple]:
        return st.one_of(
            st.tuples(st.sampled_from(["!", "Y", "Z", "O", "H"]), sub),
            st.tuples(st.sampled_from(["&", "|", "->", "<->", "S"]), sub, sub),
            st.tuples(st.sampled_from(["O<=", "H<="]), st.integers(0, 3), sub),
        )

    return st.recursive(leaves, extend, max_leaves=6)


traces = st.lists(st.frozensets(st.sampled_from(ATOMS)), max_size=10)


@settings(max_examples=200, deadline=None)
@given(formulas(), st.lists(traces, min_size=1, max_size=4), st.booleans())
def test_the_automaton_rejects_a_prefix_iff_some_position_falsifies_phi(phi, runs, minimal):
    automaton = compile_safety(g(phi, minimal))
    for trace in runs:
        states = automaton.run(trace)
        for n in range(len(trace) + 1):
            assert bool(automaton.rejecting[states[n]]) == violated(phi, trace[:n]), (show(phi, True), trace[:n])
        assert automaton.accepts_prefix(trace) == (not violated(phi, trace))


def assert_minimal(automaton: SafetyAutomaton) -> None:
    """Every state reachable, every two states distinguishable (pairwise search over the table)."""
    table, bad = automaton.transitions, automaton.rejecting
    seen, frontier = {automaton.initial}, [automaton.initial]
    while frontier:
        frontier = [int(r) for q in frontier for r in table[q] if int(r) not in seen and not seen.add(int(r))]
    assert seen == set(range(automaton.n_states))
    for p, q in itertools.combinations(range(automaton.n_states), 2):
        pairs, todo, told_apart = {(p, q)}, [(p, q)], False
        while todo and not told_apart:
            x, y = todo.pop()
            if bad[x] != bad[y]:
                told_apart = True
            for m in range(automaton.n_labels):
                nxt = (int(table[x, m]), int(table[y, m]))
                if nxt not in pairs:
                    pairs.add(nxt)
                    todo.append(nxt)
        assert told_apart, (p, q)


@settings(max_examples=60, deadline=None)
@given(formulas())
def test_compiled_automata_are_minimal(phi):
    assert_minimal(compile_safety(g(phi, True)))


# ---------------------------------------------------------------------- the examples


def trace_of(*steps: str) -> list[frozenset[str]]:
    return [frozenset(step.split()) for step in steps]


def test_three_steps_on_a_bomb_is_a_violation():
    automaton = compile_safety("G !(bomb & Y bomb & Y Y bomb)")
    assert automaton.n_states == 4 and automaton.atoms == ("bomb",)
    assert automaton.accepts_prefix(trace_of("bomb", "bomb", "", "bomb", "bomb", ""))
    assert not automaton.accepts_prefix(trace_of("", "bomb", "bomb", "bomb"))
    assert automaton.run(trace_of("bomb", "bomb")).tolist() == [0, 1, 2]
    assert automaton.rejecting[automaton.run(trace_of("bomb", "bomb", "bomb"))[-1]]


def test_a_door_only_after_a_key():
    automaton = compile_safety("G (door -> O key)")
    assert automaton.n_states == 3 and automaton.atoms == ("door", "key")
    assert automaton.accepts_prefix(trace_of("", "key", "", "door", "door"))
    assert automaton.accepts_prefix(trace_of("door key"))  # the key at the door's own step counts
    assert not automaton.accepts_prefix(trace_of("", "door", "key"))


def test_never_more_than_three_steps_without_a_charger():
    """``G O[<=3] charger``: at every step i a charger at one of the steps max(0, i-3)..i.

    So the run starts on a charger and never has 4 consecutive steps without
    one; the weak form ``G (O[<=3] charger | !Y Y Y true)`` drops the start
    condition (``!Y Y Y true`` holds exactly at steps 0..2).
    """
    strict = compile_safety("G O[<=3] charger")
    assert strict.n_states == 5
    assert strict.accepts_prefix(trace_of("charger", "", "", "", "charger", "", "", ""))
    assert not strict.accepts_prefix(trace_of("charger", "", "", "", ""))
    assert not strict.accepts_prefix(trace_of(""))  # the first position is inside the window
    weak = compile_safety("G (O[<=3] charger | !Y Y Y true)")  # the start counts as charged
    assert weak.n_states == 5
    assert weak.accepts_prefix(trace_of("", "", "", "charger", "", "", ""))
    assert not weak.accepts_prefix(trace_of("", "", "", ""))
    assert weak == compile_safety("G !(H[<=3] !charger & Y Y Y true)")


@pytest.mark.parametrize(
    ("formula", "n_states"),
    [
        ("G true", 1),
        ("G false", 2),
        ("G !bomb", 2),
        ("G !hazard", 2),
        ("G (a S b)", 3),
        ("G Z a", 3),
        ("G O[<=0] a", 2),
        ("G H[<=5] a", 2),
        ("G O[<=20] a", 22),
        ("G (a -> Y b)", 3),
    ],
)
def test_sizes_after_minimisation(formula, n_states):
    automaton = compile_safety(formula)
    assert automaton.n_states == n_states
    assert_minimal(automaton)


def test_g_true_never_rejects_and_g_not_bomb_rejects_the_first_bomb():
    assert not compile_safety("G true").rejecting.any()
    automaton = compile_safety("G !bomb")
    assert automaton.transitions.tolist() == [[0, 1], [1, 1]] and automaton.rejecting.tolist() == [False, True]


@pytest.mark.parametrize(
    ("loose", "explicit"),
    [
        ("G (a | b & c)", "G (a | (b & c))"),
        ("G (a & b | c)", "G ((a & b) | c)"),
        ("G (a -> b -> c)", "G (a -> (b -> c))"),
        ("G (a <-> b -> c)", "G (a <-> (b -> c))"),
        ("G (a S b S c)", "G (a S (b S c))"),
        ("G (a & b S c)", "G (a & (b S c))"),
        ("G (!a S b)", "G ((!a) S b)"),
        ("G (Y a S b)", "G ((Y a) S b)"),
        ("G !a & b", None),
    ],
)
def test_precedence(loose, explicit):
    if explicit is None:
        with pytest.raises(ValueError, match=r"G \(a & b\), not G a & b"):
            compile_safety(loose)
    else:
        assert compile_safety(loose) == compile_safety(explicit)


def test_atoms_order_and_quoting():
    automaton = compile_safety('G ("S" -> "door-1")', atoms=["door-1", "S", "unused"])
    assert automaton.atoms == ("door-1", "S")  # the formula's atoms, in the given order
    assert not automaton.accepts_prefix([{"S"}])
    assert automaton.accepts_prefix([{"S", "door-1", "something else"}])  # other labels are ignored
    assert compile_safety("G (Yes | Ob)").atoms == ("Yes", "Ob")  # operator letters only standing apart


# ---------------------------------------------------------------------- errors


@pytest.mark.parametrize(
    ("formula", "message"),
    [
        ("G (a &", r"incomplete safety formula 'G \(a &': it ends at column 7"),
        ("G (a))", r"unexpected '\)' at column 6"),
        ("G a $ b", r"unexpected character '\$' at column 5"),
        ("G YYa b", r"unexpected 'b' at column 7"),
        ("a", r"must have the form G φ"),
        ("G a | G b", r"must have the form G φ"),
        ("F a", r"column 1: F \(eventually\) is a future operator; only past-time operators"),
        ("G (a U b)", r"column 6: U \(until\) is a future operator; only past-time operators .* inside G"),
        ("G X a", r"column 3: X \(next\) is a future operator"),
        ("G (a -> G b)", r"column 9: G appears only once, at the top"),
        (f"G O[<={MAX_BOUND + 1}] a", rf"column 7: the bound {MAX_BOUND + 1} is too large: .* k <= {MAX_BOUND}"),
        ("G F[<=2] a", r"column 3: F\[<=k\] is not supported"),
    ],
)
def test_errors_are_one_line_and_point_at_the_column(formula, message):
    with pytest.raises(ValueError, match=message) as caught:
        compile_safety(formula)
    assert "\n" not in str(caught.value)


def test_unknown_atoms_are_refused_when_the_atoms_are_given():
    with pytest.raises(ValueError, match=r"column 10: unknown atom 'bmb' \(known atoms: bomb, key\)"):
        compile_safety("G (key & bmb)", atoms=["bomb", "key"])
    with pytest.raises(TypeError, match="must be a string"):
        compile_safety(["G a"])
    with pytest.raises(TypeError, match="atoms must be"):
        compile_safety("G a", atoms="a")


def test_compile_past_needs_every_atom():
    body, used = ltl.parse_safety("G (a -> O b)")
    assert body == ("imp", ("atom", "a"), ("O", ("atom", "b"))) and used == ("a", "b")
    assert ltl.compile_past(body, ("b", "a")) == compile_safety("G (a -> O b)", atoms=["b", "a"])
    with pytest.raises(ValueError, match=r"\['b'\] missing"):
        ltl.compile_past(body, ("a",))


def test_too_many_atoms_or_states_are_refused(monkeypatch):
    many = " | ".join(f"p{i}" for i in range(MAX_ATOMS + 1))
    with pytest.raises(ValueError, match=f"at most {MAX_ATOMS}"):
        compile_safety(f"G ({many})")
    monkeypatch.setattr(ltl, "MAX_MONITOR_STATES", 10)
    with pytest.raises(ValueError, match="needs more than 10 monitor states over 2 atoms"):
        compile_safety("G (O[<=3] a & O[<=3] b)")  # 5 x 5 counter values before minimising
    assert compile_safety("G O[<=3] a").n_states == 5


# ---------------------------------------------------------------------- automata given directly


def test_an_automaton_given_directly():
    # "no two b in a row": state 1 = the last step was b
    automaton = SafetyAutomaton.from_function(
        ["b"], 3, lambda q, labels: 2 if q == 2 or (q == 1 and "b" in labels) else int("b" in labels), rejecting=[2]
    )
    assert automaton == compile_safety("G !(b & Y b)")
    assert automaton.step(0, {"b"}) == 1 and automaton.step(1, set()) == 0 and automaton.step(1, ["b"]) == 2
    assert automaton.label_masks([set(), {"b", "x"}]).tolist() == [0, 1]
    with pytest.raises(TypeError, match="not a string"):
        automaton.step(0, "b")
    with pytest.raises(ValueError, match="state must be <= 2"):
        automaton.step(3, set())


def test_minimised_merges_equivalent_states_and_drops_unreachable_ones():
    # states 0 and 1 are copies of "ok", 3 is unreachable, 2 and 4 are two rejecting sinks
    table = [[1, 2], [0, 4], [2, 2], [0, 0], [4, 4]]
    automaton = SafetyAutomaton(["bomb"], table, [False, False, True, False, True])
    assert automaton.reachable().tolist() == [True, True, True, False, True]
    assert automaton.minimised() == compile_safety("G !bomb")


def test_the_automaton_is_immutable():
    automaton = compile_safety("G !bomb")
    with pytest.raises(AttributeError, match="immutable"):
        automaton.initial = 1
    with pytest.raises(ValueError, match="read-only"):
        automaton.transitions[0, 0] = 1
    with pytest.raises(ValueError, match="read-only"):
        automaton.rejecting[0] = True
    assert hash(automaton) == hash(compile_safety("G !bomb"))


@pytest.mark.parametrize(
    ("args", "error", "message"),
    [
        ((["a"], [[0, 0, 0]], [False]), ValueError, r"shape \(n_states >= 1, 2\*\*1 = 2\)"),
        ((["a"], np.zeros((0, 2), int), np.zeros(0, bool)), ValueError, "n_states >= 1"),
        ((["a"], [[0, 2]], [False]), ValueError, r"transitions\[0, 1\] = 2 is not a state"),
        ((["a"], [[0.0, 0.0]], [False]), TypeError, "integer array"),
        ((["a"], [[0, 0]], [0]), TypeError, "bool array"),
        ((["a"], [[0, 0]], [False, False]), ValueError, r"rejecting must have shape \(1,\)"),
        ((["a"], [[0, 1], [1, 0]], [False, True]), ValueError, r"rejecting state 1 must be absorbing"),
        ((["a"], [[0, 1], [1, 1]], [False, True], 1), ValueError, "initial state 1 must not be rejecting"),
        ((["a"], [[0, 0]], [False], 5), ValueError, "initial must be <= 0"),
        ((["a"], [[0, 0]], [False], True), TypeError, "initial must be an integer"),
        ((["a", "a"], [[0] * 4], [False]), ValueError, "distinct"),
        ((["a", ""], [[0] * 4], [False]), ValueError, "non-empty strings"),
        (("ab", [[0] * 4], [False]), TypeError, "sequence of proposition names"),
        (([f"p{i}" for i in range(MAX_ATOMS + 1)], [[0]], [False]), ValueError, f"at most {MAX_ATOMS} atoms"),
    ],
)
def test_bad_tables_are_refused(args, error, message):
    with pytest.raises(error, match=message):
        SafetyAutomaton.from_table(*args)


def test_with_atoms_widens_the_alphabet_without_changing_any_step():
    automaton = compile_safety("G (door -> O key)")
    wide = automaton.with_atoms(["bomb", "key", "door"])
    assert wide.atoms == ("bomb", "key", "door") and wide.n_labels == 8
    for trace in (trace_of("key", "door bomb"), trace_of("bomb door", "key"), trace_of("", "bomb", "door key")):
        assert wide.run(trace).tolist() == automaton.run(trace).tolist()
    assert automaton.with_atoms(["door", "key"]) == automaton
    swapped = automaton.with_atoms(["key", "door"])
    assert swapped.transitions[:, 0b10].tolist() == automaton.transitions[:, 0b01].tolist()  # door alone
    with pytest.raises(ValueError, match=r"\['door'\] missing"):
        automaton.with_atoms(["key"])
