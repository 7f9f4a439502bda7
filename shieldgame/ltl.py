"""Safety formulas ``G φ`` with φ in past-time LTL, compiled to a :class:`~shieldgame.safety_automaton.SafetyAutomaton`.

The language (docs/properties.md has examples), by increasing precedence::

    φ ::= φ <-> φ                 equivalence            (lowest, left-associative)
        | φ -> φ                  implication            (right-associative)
        | φ | φ                   or                     (left-associative)
        | φ & φ                   and                    (left-associative)
        | φ S φ                   since                  (right-associative)
        | ! φ | Y φ | Z φ | O φ | H φ | O[<=k] φ | H[<=k] φ      (prefix, bind tightest)
        | true | false | atom | "quoted atom" | ( φ )

and a formula is ``G φ``: φ holds at every step. At step i of a trace
(positions 0..i seen so far):

* ``Y φ`` (yesterday): i > 0 and φ held at i-1 (false at the first step);
* ``Z φ`` (weak yesterday): i = 0 or φ held at i-1 (true at the first step);
* ``O φ`` (once): φ held at some j <= i; ``H φ`` (historically): at every j <= i;
* ``φ S ψ`` (since): ψ held at some j <= i and φ at every step after j up to i;
* ``O[<=k] φ``: φ held at some j with i-k <= j <= i (and j >= 0); ``H[<=k] φ``:
  φ held at every j with max(0, i-k) <= j <= i. k is an integer 0..:data:`MAX_BOUND`.

Atoms are identifiers (letters, digits, ``_``, not starting with a digit)
other than the keywords ``true``, ``false`` and the operator letters
``G Y Z O H S X F U W R``; any other name goes in double quotes (``"S"``,
``"door-1"``). Operator letters stand apart: ``Y Y bomb``, not ``YYbomb`` (an atom).

The future operators ``X F U W R`` and a ``G`` inside φ parse, so the error
can say what is wrong: only past-time operators are supported inside ``G``.

Compilation is the monitor construction of Havelund and Rosu: the automaton
state is the vector of values, at the previous step, of φ's temporal
subformulas (``Y ψ`` stores ψ, ``ψ S χ`` its own value, ``O[<=k] ψ`` the number
of steps since ψ last held, capped at k+1); a step on which φ is false goes
to the rejecting sink. Only states reachable from the initial vector are
built, and the result is minimised.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable

import numpy as np
from lark import Lark, Token, Transformer, v_args
from lark.exceptions import UnexpectedCharacters, UnexpectedEOF, UnexpectedInput, UnexpectedToken, VisitError

from shieldgame.safety_automaton import MAX_ATOMS, SafetyAutomaton, atom_names

#: The largest k in ``O[<=k]`` / ``H[<=k]`` (each such operator multiplies the states by up to k+2).
MAX_BOUND = 64
#: The most states the monitor construction builds before minimising (a formula beyond it is refused).
MAX_MONITOR_STATES = 4096
#: The most table entries (states x label masks) it builds: many atoms leave room for fewer states.
MAX_MONITOR_CELLS = 2**22

_GRAMMAR = r"""
start: formula
?formula: iff
?iff: imp | iff IFF imp                -> binary
?imp: disj | disj IMP imp              -> binary
?disj: conj | disj OR conj             -> binary
?conj: temporal | conj AND temporal    -> binary
?temporal: unary | unary binop temporal -> binary_temporal
?unary: primary
      | NOT unary                      -> negation
      | unop unary                     -> prefix
      | unop LBRACKET LE INT RBRACKET unary -> bounded
?primary: NAME                         -> atom
        | QUOTED                       -> quoted
        | TRUE                         -> true
        | FALSE                        -> false
        | LPAR formula RPAR            -> group
!unop: "G" | "Y" | "Z" | "O" | "H" | "X" | "F"
!binop: "S" | "U" | "W" | "R"
IFF: "<->"
IMP: "->"
OR: "|"
AND: "&"
NOT: "!"
LE: "<="
LBRACKET: "["
RBRACKET: "]"
LPAR: "("
RPAR: ")"
TRUE: "true"
FALSE: "false"
INT: /[0-9]+/
NAME: /[A-Za-z_][A-Za-z0-9_]*/
QUOTED: /"[^"\\\n]+"/
%ignore /[ \t\r\n]+/
"""


@functools.cache
def _parser() -> Lark:
    """The LALR parser, built on first use (importing the module stays cheap)."""
    return Lark(_GRAMMAR, parser="lalr", maybe_placeholders=False)


#: readable names of the grammar's terminals, for syntax errors
_TERMINALS = {
    "IFF": "'<->'",
    "IMP": "'->'",
    "OR": "'|'",
    "AND": "'&'",
    "NOT": "'!'",
    "LE": "'<='",
    "LBRACKET": "'['",
    "RBRACKET": "']'",
    "LPAR": "'('",
    "RPAR": "')'",
    "TRUE": "'true'",
    "FALSE": "'false'",
    "INT": "an integer",
    "NAME": "an atom",
    "QUOTED": "a quoted atom",
    "$END": "the end",
}
_FUTURE = {"X": "next", "F": "eventually", "U": "until", "W": "weak until", "R": "release"}
_PAST_HINT = "only past-time operators (Y, Z, O, H, S, O[<=k], H[<=k]) are supported inside G"

# The AST: nested tuples, hashable (equal subformulas share one monitor slot).
#   ("true",) ("false",) ("atom", name) ("not", a) ("and", a, b) ("or", a, b) ("imp", a, b) ("iff", a, b)
#   ("Y", a) ("Z", a) ("O", a) ("H", a) ("S", a, b) ("O<=", k, a) ("H<=", k, a)
Formula = tuple


class _Error(Exception):
    """A semantic error found while building the AST, at a column."""

    def __init__(self, column: int, message: str) -> None:
        super().__init__(message)
        self.column = column
        self.message = message


_BINARY = {"<->": "iff", "->": "imp", "|": "or", "&": "and"}


@v_args(inline=True)
class _ToAst(Transformer):
    """Parse tree -> AST; each node carries the column where it starts (``(node, column)``)."""

    def __init__(self, atoms: frozenset[str] | None) -> None:
        super().__init__()
        self.atoms = atoms
        self.used: dict[str, None] = {}  # atom names in order of first appearance

    def _atom(self, name: str, column: int) -> tuple:
        if self.atoms is not None and name not in self.atoms:
            known = ", ".join(sorted(self.atoms)) or "none"
            raise _Error(column, f"unknown atom {name!r} (known atoms: {known})")
        self.used.setdefault(name, None)
        return ("atom", name), column

    def atom(self, token: Token) -> tuple:
        return self._atom(str(token), token.column)

    def quoted(self, token: Token) -> tuple:
        return self._atom(str(token)[1:-1], token.column)

    def true(self, token: Token) -> tuple:
        return ("true",), token.column

    def false(self, token: Token) -> tuple:
        return ("false",), token.column

    def group(self, lpar: Token, inner: tuple, rpar: Token) -> tuple:
        return inner[0], lpar.column

    def negation(self, token: Token, inner: tuple) -> tuple:
        return ("not", inner[0]), token.column

    def binary(self, left: tuple, op: Token, right: tuple) -> tuple:
        return (_BINARY[str(op)], left[0], right[0]), left[1]

    def unop(self, token: Token) -> Token:
        return token

    binop = unop

    def prefix(self, op: Token, inner: tuple) -> tuple:
        name = str(op)
        if name in _FUTURE:
            raise _Error(op.column, f"{name} ({_FUTURE[name]}) is a future operator; {_PAST_HINT}")
        if name == "G":
            return ("G", inner[0]), op.column
        return (name, inner[0]), op.column

    def bounded(self, op: Token, lbracket: Token, le: Token, bound: Token, rbracket: Token, inner: tuple) -> tuple:
        name = str(op)
        if name not in ("O", "H"):
            raise _Error(op.column, f"{name}[<=k] is not supported: the bounded operators are O[<=k] and H[<=k]")
        k = int(bound)
        if k > MAX_BOUND:
            raise _Error(bound.column, f"the bound {k} is too large: O[<=k] and H[<=k] take k <= {MAX_BOUND}")
        return (name + "<=", k, inner[0]), op.column

    def binary_temporal(self, left: tuple, op: Token, right: tuple) -> tuple:
        name = str(op)
        if name in _FUTURE:
            raise _Error(op.column, f"{name} ({_FUTURE[name]}) is a future operator; {_PAST_HINT}")
        return ("S", left[0], right[0]), left[1]

    def start(self, top: tuple) -> tuple:
        return top


def _syntax_error(text: str, error: UnexpectedInput) -> ValueError:
    column = getattr(error, "column", -1)
    if isinstance(error, UnexpectedEOF) or column is None or column < 1:
        return ValueError(f"incomplete safety formula {text!r}: it ends at column {len(text) + 1}")
    if isinstance(error, UnexpectedCharacters):
        return ValueError(
            f"cannot read the safety formula {text!r}: unexpected character "
            f"{text[error.pos_in_stream]!r} at column {column}"
        )
    assert isinstance(error, UnexpectedToken)
    token = error.token
    # the future operators parse only to be refused; they are not suggested
    expected = sorted({_TERMINALS.get(name, repr(name)) for name in error.expected if name not in _FUTURE})
    what = f"expected {', '.join(expected)}" if expected else "expected something else"
    if token.type == "$END":
        return ValueError(f"incomplete safety formula {text!r}: it ends at column {len(text) + 1} ({what})")
    return ValueError(
        f"cannot parse the safety formula {text!r}: unexpected {str(token)!r} at column {column} ({what})"
    )


def _contains(node: Formula, name: str) -> bool:
    return node[0] == name or any(isinstance(c, tuple) and _contains(c, name) for c in node[1:])


def parse_safety(formula: str, atoms: Iterable[str] | None = None) -> tuple[Formula, tuple[str, ...]]:
    """The past-time body φ of ``G φ`` as an AST, and the atoms it uses (order of first appearance).

    Raises ValueError (one line, naming the column) for a syntax error, an
    unknown atom when ``atoms`` is given, a formula not of the form ``G φ``,
    and future operators or a second ``G`` inside φ.
    """
    if not isinstance(formula, str):
        raise TypeError(f"a safety formula must be a string, got {formula!r} ({type(formula).__name__})")
    known = None if atoms is None else frozenset(_known_atoms(atoms))
    try:
        tree = _parser().parse(formula)
    except UnexpectedInput as error:
        raise _syntax_error(formula, error) from None
    builder = _ToAst(known)
    try:
        (top, _) = builder.transform(tree)
    except VisitError as error:
        if isinstance(error.orig_exc, _Error):
            e = error.orig_exc
            raise ValueError(f"safety formula {formula!r}, column {e.column}: {e.message}") from None
        raise
    if top[0] != "G":
        hint = " (add parentheses: G (a & b), not G a & b)" if _contains(top, "G") else ""
        raise ValueError(f"a safety formula must have the form G φ (φ holds at every step), got {formula!r}{hint}")
    body = top[1]
    if _contains(body, "G"):
        column = _column_of_inner_g(formula)
        raise ValueError(
            f"safety formula {formula!r}, column {column}: G appears only once, at the top "
            f"(G φ); inside φ write H φ for 'at every step so far'"
        )
    return body, tuple(builder.used)


def _column_of_inner_g(text: str) -> int:
    """The column of the second ``G`` token of ``text``."""
    seen = 0
    for token in _parser().lex(text):
        if token.type == "G":
            seen += 1
            if seen == 2:
                return token.column
    return 1


def _known_atoms(atoms: Iterable[str]) -> tuple[str, ...]:
    if isinstance(atoms, (str, bytes)) or not isinstance(atoms, Iterable):
        raise TypeError(f"atoms must be a collection of proposition names, got {atoms!r}")
    names = tuple(atoms)
    for name in names:
        if not isinstance(name, str) or not name:
            raise ValueError(f"atoms must be non-empty strings, got {name!r}")
    return names


# ---------------------------------------------------------------------- the monitor construction


def _core(node: Formula) -> Formula:
    """Rewrite to the core operators: true, false, atom, not, and, or, imp, iff, Y, S, O<=."""
    kind = node[0]
    if kind in ("true", "false", "atom"):
        return node
    if kind == "O<=":
        return ("O<=", node[1], _core(node[2]))
    if kind == "H<=":
        return ("not", ("O<=", node[1], ("not", _core(node[2]))))
    args = tuple(_core(c) for c in node[1:])
    if kind == "Z":
        return ("not", ("Y", ("not", args[0])))
    if kind == "O":
        return ("S", ("true",), args[0])
    if kind == "H":
        return ("not", ("S", ("true",), ("not", args[0])))
    return (kind, *args)


def _atoms_of(node: Formula) -> set[str]:
    if node[0] == "atom":
        return {node[1]}
    return set().union(*(_atoms_of(c) for c in node[1:] if isinstance(c, tuple)))


def _slots(node: Formula, out: dict[Formula, int]) -> None:
    """The temporal subformulas of ``node`` (children first), each given a slot in the state vector."""
    for child in node[1:]:
        if isinstance(child, tuple):
            _slots(child, out)
    if node[0] in ("Y", "S", "O<=") and node not in out:
        out[node] = len(out)


def _evaluate(
    node: Formula,
    prev: tuple[int, ...],
    slots: dict[Formula, int],
    bits: dict[str, np.ndarray],
    memo: dict[Formula, np.ndarray],
    counters: dict[Formula, np.ndarray],
) -> np.ndarray:
    """φ's value on every label mask at once (a bool array), given the previous values ``prev``."""
    if node in memo:
        return memo[node]
    kind = node[0]
    shape = next(iter(bits.values())).shape if bits else (1,)
    if kind == "true":
        value = np.ones(shape, dtype=bool)
    elif kind == "false":
        value = np.zeros(shape, dtype=bool)
    elif kind == "atom":
        value = bits[node[1]]
    elif kind == "Y":
        _evaluate(node[1], prev, slots, bits, memo, counters)  # its value is the next state's slot
        value = np.full(shape, bool(prev[slots[node]]))
    elif kind == "S":
        left = _evaluate(node[1], prev, slots, bits, memo, counters)
        right = _evaluate(node[2], prev, slots, bits, memo, counters)
        value = right | (left & bool(prev[slots[node]]))
    elif kind == "O<=":
        k = node[1]
        inner = _evaluate(node[2], prev, slots, bits, memo, counters)
        count = np.where(inner, 0, min(prev[slots[node]] + 1, k + 1))
        counters[node] = count
        value = count <= k
    else:
        args = [_evaluate(c, prev, slots, bits, memo, counters) for c in node[1:]]
        if kind == "not":
            value = ~args[0]
        elif kind == "and":
            value = args[0] & args[1]
        elif kind == "or":
            value = args[0] | args[1]
        elif kind == "imp":
            value = ~args[0] | args[1]
        else:  # iff
            value = args[0] == args[1]
    memo[node] = value
    return value


def _next_vectors(
    slots: dict[Formula, int], memo: dict[Formula, np.ndarray], counters: dict[Formula, np.ndarray], n_labels: int
) -> np.ndarray:
    """int64 (n_labels, len(slots)): the next monitor vector on every label set (``Y ψ`` keeps ψ, ``S`` itself,
    ``O[<=k]`` its counter)."""
    columns = []
    for node in slots:
        value = memo[node[1]] if node[0] == "Y" else memo[node] if node[0] == "S" else counters[node]
        columns.append(np.broadcast_to(value.astype(np.int64), (n_labels,)))
    return np.column_stack(columns) if columns else np.zeros((n_labels, 0), dtype=np.int64)


def _numbered(
    nxt: np.ndarray,
    holds: np.ndarray,
    index: dict[tuple[int, ...], int],
    order: list[tuple[int, ...]],
    limit: int,
    too_many: str,
) -> np.ndarray:
    """One table row: the number of the next vector where φ holds (new vectors numbered in order), -1 elsewhere."""
    row = np.full(nxt.shape[0], -1, dtype=np.int64)  # -1: the rejecting sink, numbered at the end
    good = np.flatnonzero(holds)
    if not good.size:
        return row
    unique, inverse = np.unique(nxt[good], axis=0, return_inverse=True)
    ids = []
    for vector in map(tuple, unique.tolist()):
        if vector not in index:
            index[vector] = len(order)
            order.append(vector)
            if len(order) > limit:
                raise ValueError(too_many)
        ids.append(index[vector])
    row[good] = np.asarray(ids, dtype=np.int64)[inverse.reshape(-1)]
    return row


def compile_past(body: Formula, atoms: tuple[str, ...], formula: str | None = None) -> SafetyAutomaton:
    """The minimal safety automaton of ``G body`` (``body`` an AST of :func:`parse_safety`) over ``atoms``."""
    names = atom_names(atoms)
    missing = sorted(_atoms_of(body) - set(names))
    if missing:
        raise ValueError(f"compile_past needs every atom of the formula, {missing!r} missing from {names!r}")
    core = _core(body)
    slots: dict[Formula, int] = {}
    _slots(core, slots)
    n_labels = 2 ** len(names)
    masks = np.arange(n_labels)
    bits = {name: (masks >> i & 1).astype(bool) for i, name in enumerate(names)}
    initial = tuple(node[1] + 1 if node[0] == "O<=" else 0 for node in slots)
    index = {initial: 0}
    order = [initial]
    limit = min(MAX_MONITOR_STATES, MAX_MONITOR_CELLS // n_labels)
    too_many = (
        f"the safety formula {formula or body!r} needs more than {limit} monitor states over {len(names)} "
        "atoms; simplify it or give the automaton directly (SafetyAutomaton.from_table)"
    )
    rows = []
    for prev in order:  # grows while it is read: breadth-first over the reachable vectors
        memo: dict[Formula, np.ndarray] = {}
        counters: dict[Formula, np.ndarray] = {}
        holds = _evaluate(core, prev, slots, bits, memo, counters)
        rows.append(_numbered(_next_vectors(slots, memo, counters, n_labels), holds, index, order, limit, too_many))
    sink = len(order)
    table = np.vstack(rows + [np.full(n_labels, sink, dtype=np.int64)])
    table[table < 0] = sink
    rejecting = np.zeros(sink + 1, dtype=bool)
    rejecting[sink] = True
    return SafetyAutomaton(names, table, rejecting, 0, formula).minimised()


def compile_safety(formula: str, atoms: Iterable[str] | None = None) -> SafetyAutomaton:
    """The minimal deterministic safety automaton of ``formula`` (``G φ``, φ past-time LTL).

    Args:
        formula: the property, e.g. ``"G !(bomb & Y bomb & Y Y bomb)"``; the language is in this
            module's docstring and docs/properties.md.
        atoms: the proposition names the formula may use (a world's labels); a name outside them is
            an error. None: any name.

    The automaton reads the atoms the formula uses (at most
    :data:`~shieldgame.safety_automaton.MAX_ATOMS`), ordered as in ``atoms``
    when given, else by first appearance; labels outside them are ignored
    when stepping. It is in a rejecting state after a trace iff φ was false at
    some step of it.
    """
    body, used = parse_safety(formula, atoms)
    if atoms is not None:
        rank = {name: i for i, name in enumerate(_known_atoms(atoms))}
        used = tuple(sorted(used, key=rank.__getitem__))
    if len(used) > MAX_ATOMS:
        raise ValueError(f"the safety formula {formula!r} uses {len(used)} atoms; at most {MAX_ATOMS} are supported")
    return compile_past(body, used, formula)
