"""DFA over 2^AP with final and secret states (paper, Definition 2 and Problem 1).

A = (Q, 2^AP, delta, iota, F, F_sec). Transitions are given per state as a list of ``(guard, target)`` pairs; a guard
is either a propositional formula (a string such as ``"p & !tau"``) or an explicit collection of labels (each label a
collection of proposition names; ``[[]]`` is the empty label). Guard syntax, loosest binding first:

    ``<->``  (equivalence)   ``->`` (implication, right-associative)   ``|``   ``&``   ``!`` or ``~`` (negation)
    atoms: proposition names (letters, digits, ``_``), ``true``, ``false``, parentheses.

At construction the DFA is checked to be *complete* (from every state, every label in 2^AP satisfies some guard) and
*deterministic* (no label satisfies two guards of one state); each violation raises
:class:`~exact.errors.InvalidAutomaton` naming the state, the guards involved and a witness label. The checks
evaluate a state's guards at once on every letter over the k propositions they read (k <=
:data:`TRUTH_TABLE_PROPOSITIONS`: 2^k letters, vectorised), and fall back to sympy's SAT solver, one call per pair
of guards, for a state reading more. Guards are parsed without recursion and may nest at most
:data:`~exact.validation.MAX_NESTING` levels deep.

On explicit tables of delta (:class:`TransitionTable`, over the letters of the propositions the guards read):
:func:`minimize` (Moore's partition refinement, optionally with the empty word's verdict free),
:func:`product_dfa` (a task DFA and a secret DFA as one DFA with F and F_sec), :func:`shortest_difference`
(language equivalence with a shortest counterexample), :func:`dfa_from_table` with the shortest guards of
:func:`guard_text`, and :func:`to_dot` (Graphviz). LTLf formulas are translated to DFAs in :mod:`exact.ltlf`.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import sympy
from sympy.logic import SOPform
from sympy.logic.boolalg import And, Or, Not, Implies, Equivalent
from sympy.logic.inference import satisfiable

from .errors import InvalidAutomaton
from .validation import MAX_NESTING, check_names, shown

#: A state whose guards read at most this many propositions is checked on their truth tables (2^k letters, in
#: vectorised blocks of 2^16: about a second at 22); a state reading more is checked with sympy's SAT solver, one
#: call per pair of guards, which can take long on guards such as 23-term equivalence chains.
TRUTH_TABLE_PROPOSITIONS = 22
_BLOCK_PROPOSITIONS = 16
#: :func:`guard_text` writes shortest sums of products over at most this many propositions.
SHORTEST_GUARD_PROPOSITIONS = 6

_TOKEN = re.compile(r"<->|->|[!~&|()]|[A-Za-z_][A-Za-z0-9_]*")
_SPACE = re.compile(r"\s*")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


#: Binary guard operators: binding level (loosest 1) and whether they associate to the right.
_BINARY = {"<->": (1, False), "->": (2, True), "|": (3, False), "&": (4, False)}
_OPERAND = "a proposition, 'true', 'false', '!' or '('"


@dataclass(frozen=True)
class Guard:
    """A compiled guard: ``program`` is the formula in postfix order (``("ap", name)``, ``("true",)``,
    ``("false",)``, ``("!",)``, ``("&",)``, ``("|",)``, ``("->",)``, ``("<->",)``), or, for a label-set guard,
    ``labels`` is the set of labels over ``over`` (AP) it holds on. Evaluated without recursion, so a guard's depth
    costs nothing but its length; ``propositions`` are those it reads."""

    text: str
    propositions: frozenset
    program: tuple = ()
    labels: frozenset | None = None
    over: tuple[str, ...] = ()

    def table(self, propositions: Sequence[str], fixed: Mapping[str, bool] | None = None) -> np.ndarray:
        """The guard's value on every letter of 2^``propositions``, letter k holding ``propositions[j]`` iff bit j of
        k is set, with the propositions of ``fixed`` set to their values (together they contain
        :attr:`propositions`)."""
        fixed = fixed or {}
        codes = np.arange(2 ** len(propositions))
        bit = {p: (codes >> j & 1).astype(bool) for j, p in enumerate(propositions)}
        if self.labels is not None:
            index = {p: j for j, p in enumerate(propositions)}
            out = np.zeros(codes.size, dtype=bool)
            for label in self.labels:
                if all((p in label) == value for p, value in fixed.items()):
                    out[sum(1 << index[p] for p in label if p in index)] = True
            absent = [p for p in propositions if p not in self.over]  # the guard holds only where they are false
            for p in absent:
                out &= ~bit[p]
            return out
        return self._run(lambda name: bit[name] if name in bit else np.full(codes.size, fixed[name]),
                         lambda value: np.full(codes.size, value))

    def holds(self, label: frozenset) -> bool:
        """The guard's value on one label (a set of propositions)."""
        if self.labels is not None:
            return frozenset(label) & frozenset(self.over) in self.labels
        return bool(self._run(lambda name: name in label, lambda value: value))

    def _run(self, atom: Callable, constant: Callable):
        stack: list = []
        for op, *name in self.program:
            if op == "ap":
                stack.append(atom(name[0]))
            elif op in ("true", "false"):
                stack.append(constant(op == "true"))
            elif op == "!":
                stack.append(~stack.pop() if isinstance(stack[-1], np.ndarray) else not stack.pop())
            else:
                right, left = stack.pop(), stack.pop()
                if op == "&":
                    stack.append(left & right)
                elif op == "|":
                    stack.append(left | right)
                elif op == "->":
                    stack.append(~left | right if isinstance(left, np.ndarray) else (not left) or right)
                else:
                    stack.append(left == right)
        return stack.pop()

    def expression(self) -> sympy.Basic:
        """The guard as a sympy boolean expression (built without recursion)."""
        if self.labels is not None:
            return label_set_guard(self.labels, self.over)
        constants = {"true": sympy.true, "false": sympy.false}
        stack: list = []
        for op, *name in self.program:
            if op == "ap":
                stack.append(sympy.Symbol(name[0]))
            elif op in constants:
                stack.append(constants[op])
            elif op == "!":
                stack.append(Not(stack.pop()))
            else:
                right, left = stack.pop(), stack.pop()
                stack.append({"&": And, "|": Or, "->": Implies, "<->": Equivalent}[op](left, right))
        return stack.pop()


def compile_guard(text: str, propositions: Sequence[str] | None = None) -> Guard:
    """Parse a propositional guard such as ``"p & !tau"`` (grammar in the module docstring) into a :class:`Guard`.

    The parser is iterative (operator precedence), so no guard can exhaust Python's stack; a guard nesting deeper
    than :data:`~exact.validation.MAX_NESTING` levels is refused. Raises :class:`InvalidAutomaton` with the position
    of a syntax error, or naming a proposition that is not in ``propositions`` (when given).
    """
    if not isinstance(text, str):
        raise InvalidAutomaton(f"a guard must be a string; got {type(text).__name__} {shown(text)}")
    head = f"guard {shown(text)}"
    tokens: list[tuple[str, int]] = []
    pos = _SPACE.match(text, 0).end()
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m:
            raise InvalidAutomaton(f"{head}: unexpected character {text[pos]!r} at position {pos}")
        tokens.append(("!" if m.group() == "~" else m.group(), m.start()))
        pos = _SPACE.match(text, m.end()).end()
    tokens.append(("<end>", len(text)))
    program: list[tuple] = []
    depths: list[tuple[int, str]] = []  # (depth, operator) of each operand on the (virtual) operand stack
    pending: list[tuple[str, int]] = []  # operators and '(' not yet emitted
    used: set[str] = set()

    def emit(op: str) -> None:
        # a chain of & (or of |) is one n-ary level, as sympy flattens it
        arity = 1 if op == "!" else 2
        depth = max(d + (child != op or op not in ("&", "|")) for d, child in depths[-arity:])
        del depths[-arity:]
        if depth > MAX_NESTING:
            raise InvalidAutomaton(f"{head}: nests deeper than {MAX_NESTING} levels (the most a guard may have)")
        depths.append((depth, op))
        program.append((op,))

    def fail(expected: str, tok: str, at: int):
        raise InvalidAutomaton(f"{head}: expected {expected} at position {at}, found {tok!r}")

    expect_operand = True
    for tok, at in tokens:
        if expect_operand:
            if tok in ("!", "("):
                pending.append((tok, at))
            elif tok in ("true", "false"):
                program.append((tok,))
                depths.append((1, ""))
                expect_operand = False
            elif _NAME.fullmatch(tok):
                if propositions is not None and tok not in propositions:
                    raise InvalidAutomaton(f"{head}: unknown proposition {tok!r} (declared: "
                                           f"{', '.join(propositions) or 'none'})")
                program.append(("ap", tok))
                used.add(tok)
                depths.append((1, ""))
                expect_operand = False
            else:
                fail(_OPERAND, tok, at)
            continue
        if tok in _BINARY:
            level, right = _BINARY[tok]
            while pending and pending[-1][0] != "(":
                top = pending[-1][0]
                top_level = 5 if top == "!" else _BINARY[top][0]
                if top_level > level or (top_level == level and not right):
                    emit(pending.pop()[0])
                else:
                    break
            pending.append((tok, at))
            expect_operand = True
        elif tok == ")" or tok == "<end>":
            while pending and pending[-1][0] != "(":
                emit(pending.pop()[0])
            if tok == ")":
                if not pending:
                    fail("an operator or the end of the guard", tok, at)
                pending.pop()
            elif pending:
                fail("')'", tok, at)
        else:
            fail("')'" if any(p == "(" for p, _ in pending) else "an operator or the end of the guard", tok, at)
    return Guard(text=text, propositions=frozenset(used), program=tuple(program))


def parse_guard(text: str, propositions: Sequence[str] | None = None) -> sympy.Basic:
    """Parse a propositional guard such as ``"p & !tau"`` into a sympy boolean expression (:func:`compile_guard`,
    then :meth:`Guard.expression`); raises :class:`InvalidAutomaton` as :func:`compile_guard` does."""
    return compile_guard(text, propositions).expression()


def _as_labels(guard, where: str = "label-set guard") -> tuple[frozenset, ...]:
    """A label-set guard as a tuple of labels (frozensets of proposition names); rejects what is not one."""
    if isinstance(guard, (str, bytes)) or not isinstance(guard, Iterable):
        raise InvalidAutomaton(
            f"{where}: guard {guard!r} is neither a formula string nor a collection of labels"
        )
    labels = []
    for lab in guard:
        if isinstance(lab, (str, bytes)):
            raise InvalidAutomaton(
                f"{where}: label {lab!r} is a string; write each label as a collection of proposition names, "
                f"e.g. [[{lab!r}]] for the label {{{lab}}} or [[]] for the empty label"
            )
        labels.append(_as_label(lab, where))
    return tuple(labels)


def _label_text(labels: Sequence[frozenset]) -> str:
    return "labels " + str(sorted(sorted(lab) for lab in labels))


def label_set_guard(labels: Iterable[Iterable[str]], propositions: Sequence[str]) -> sympy.Basic:
    """The guard true exactly on the given labels (each a set of propositions) over 2^AP."""
    terms = []
    for lab in _as_labels(labels):
        unknown = sorted(lab - set(propositions))
        if unknown:
            raise InvalidAutomaton(
                f"label set {sorted(lab)} uses unknown proposition {unknown[0]!r} "
                f"(declared: {', '.join(propositions) or 'none'})"
            )
        terms.append(And(*[sympy.Symbol(p) if p in lab else Not(sympy.Symbol(p)) for p in propositions]))
    return Or(*terms)


def _name_set(value, what: str, kind: str) -> frozenset:
    """A collection of names (F, F_sec, or a label) as a frozenset of strings; a plain string is one name."""
    if isinstance(value, str):
        return frozenset({value})
    if not isinstance(value, Iterable):
        raise InvalidAutomaton(f"{what} must be a {kind} name or a collection of {kind} names; got {value!r}")
    return frozenset(str(n) for n in value)


def _as_label(label, where: str) -> frozenset:
    """One letter of 2^AP as a frozenset; a plain string is one proposition name."""
    return _name_set(label, f"{where}: label", "proposition")


def _label_guard(labels, propositions: Sequence[str]) -> Guard:
    """The :class:`Guard` true exactly on the given labels over 2^``propositions``."""
    labels = _as_labels(labels)
    for lab in labels:
        unknown = sorted(lab - set(propositions))
        if unknown:
            raise InvalidAutomaton(
                f"label set {sorted(lab)} uses unknown proposition {unknown[0]!r} "
                f"(declared: {', '.join(propositions) or 'none'})"
            )
    return Guard(text=_label_text(labels), propositions=frozenset(propositions), labels=frozenset(labels),
                 over=tuple(propositions))


def _letter_text(k: int, propositions: Sequence[str]) -> str:
    return "{" + ", ".join(sorted(p for j, p in enumerate(propositions) if k >> j & 1)) + "}"


def _check_row_by_sat(q: str, row, propositions) -> None:
    """The determinism and completeness checks of one state with sympy's SAT solver, for rows that read too many
    propositions for truth tables."""
    expressions = [g.expression() for g, _, _ in row]
    for i in range(len(row)):
        for j in range(i + 1, len(row)):
            both = satisfiable(And(expressions[i], expressions[j]))
            if both:
                raise InvalidAutomaton(
                    f"DFA state {q!r} is not deterministic: guards {row[i][2]!r} and {row[j][2]!r} overlap, "
                    f"e.g. on label {_witness(both, propositions)}"
                )
    missing = satisfiable(Not(Or(*expressions)))
    if missing is not False:
        witness = _witness(missing, propositions) if isinstance(missing, dict) else "{}"
        raise InvalidAutomaton(f"DFA state {q!r} is not complete: no guard covers label {witness}")


def _witness(model: Mapping, propositions: Sequence[str]) -> str:
    true_props = sorted(str(k) for k, v in model.items() if v and str(k) in propositions)
    return "{" + ", ".join(true_props) + "}"


@dataclass(frozen=True, eq=False)
class DFA:
    """Deterministic finite automaton over 2^AP with final states F and secret states F_sec.

    Parameters
    ----------
    states: state names; ``initial`` is one of them (iota).
    transitions: ``{state: [(guard, target), ...]}``; a guard is a formula string or a collection of labels (each
        label a collection of proposition names, never a bare string: ``[["p"]]`` is the label {p}).
    final: F. secret: F_sec (collections of state names; a plain string is one state name).
    propositions: AP; by default the propositions that appear in the guards, in sorted order.
    """

    states: tuple[str, ...]
    initial: str
    transitions: Mapping
    final: frozenset
    secret: frozenset
    propositions: tuple[str, ...] | None = None
    guards: tuple = field(init=False, repr=False)

    def __post_init__(self) -> None:
        states = check_names("DFA state", self.states, error=InvalidAutomaton)
        index = {q: i for i, q in enumerate(states)}

        def state_index(q, where: str) -> int:
            if str(q) not in index:
                raise InvalidAutomaton(f"{where}: unknown DFA state {q!r} (states: {', '.join(states)})")
            return index[str(q)]

        state_index(self.initial, "initial state")
        final = _name_set(self.final, "final set F", "state")
        secret = _name_set(self.secret, "secret set F_sec", "state")
        for q in sorted(final):
            state_index(q, "final set F")
        for q in sorted(secret):
            state_index(q, "secret set F_sec")

        # (guard, target) pairs per state, each guard normalised to a formula string or a tuple of labels
        if not isinstance(self.transitions, Mapping):
            raise InvalidAutomaton(
                f"transitions must be a mapping {{state: [(guard, target), ...]}}; got {type(self.transitions).__name__}"
            )
        table: dict[str, list] = {}
        for q, edges in self.transitions.items():
            state_index(q, "transitions")
            if str(q) in table:
                raise InvalidAutomaton(f"transitions of DFA state {str(q)!r} are given twice (two keys with that name)")
            if isinstance(edges, (str, bytes)) or not isinstance(edges, Iterable):
                raise InvalidAutomaton(
                    f"transitions of DFA state {str(q)!r} must be a list of (guard, target) pairs; got {edges!r}"
                )
            row = []
            for edge in edges:
                pair = () if isinstance(edge, (str, bytes)) or not isinstance(edge, Iterable) else tuple(edge)
                if len(pair) != 2:
                    raise InvalidAutomaton(f"transitions of DFA state {str(q)!r}: {edge!r} is not a (guard, target) pair")
                guard, target = pair
                if not isinstance(guard, str):
                    guard = _as_labels(guard, f"transition from {str(q)!r} to {target!r}")
                row.append((guard, target))
            table[str(q)] = row

        if self.propositions is None:
            found: set[str] = set()
            for row in table.values():
                for guard, _ in row:
                    if isinstance(guard, str):
                        found |= compile_guard(guard).propositions
                    else:
                        found |= set().union(*guard)
            propositions = tuple(sorted(found))
        else:
            propositions = check_names("DFA proposition", self.propositions, allow_empty=True, error=InvalidAutomaton)

        compiled, tables = [], []
        for q in states:
            edges = table.get(q)
            if not edges:
                raise InvalidAutomaton(f"DFA state {q!r} has no outgoing transitions (the DFA must be complete)")
            row = []
            for guard, target in edges:
                if isinstance(guard, str):
                    text, compiled_guard = guard, compile_guard(guard, propositions)
                else:
                    text, compiled_guard = _label_text(guard), _label_guard(guard, propositions)
                row.append((compiled_guard, state_index(target, f"transition from {q!r} on {text!r}"), text))
            tables.append(self._check_row(q, row, propositions))
            compiled.append(tuple(row))

        object.__setattr__(self, "states", states)
        object.__setattr__(self, "initial", str(self.initial))
        object.__setattr__(self, "final", final)
        object.__setattr__(self, "secret", secret)
        object.__setattr__(self, "propositions", propositions)
        object.__setattr__(self, "guards", tuple(compiled))
        object.__setattr__(self, "_tables", tuple(tables))
        object.__setattr__(self, "_alphabet", frozenset(propositions))
        object.__setattr__(self, "_cache", {})

    @staticmethod
    def _check_row(q: str, row, propositions) -> tuple | None:
        """Check that the guards of state ``q`` are deterministic and complete, on the truth tables of the guards
        over the propositions ``read`` the row reads (by blocks of 2^16 letters beyond 16 of them; by SAT beyond
        :data:`TRUTH_TABLE_PROPOSITIONS`). Returns ``(read, targets)`` with ``targets[k]`` = the target on letter k,
        or None when the row reads more than 16 propositions (:meth:`step` then evaluates the guards)."""
        read = tuple(p for p in propositions if any(p in g.propositions or g.labels is not None for g, _, _ in row))
        if len(read) > TRUTH_TABLE_PROPOSITIONS:
            _check_row_by_sat(q, row, propositions)
            return None
        low, high = read[:_BLOCK_PROPOSITIONS], read[_BLOCK_PROPOSITIONS:]
        for block in range(2 ** len(high)):
            fixed = {p: bool(block >> j & 1) for j, p in enumerate(high)}
            values = np.array([g.table(low, fixed) for g, _, _ in row])  # (guards, letters of the block)
            cover = values.sum(axis=0)
            shift = block << len(low)
            if (cover > 1).any():
                # the first overlapping pair (i, j), as a pairwise check would find it
                i = next(i for i in range(len(row)) if (values[i] & values[i + 1:]).any())
                j = i + 1 + int(np.flatnonzero((values[i] & values[i + 1:]).any(axis=1))[0])
                k = shift + int(np.flatnonzero(values[i] & values[j])[0])
                raise InvalidAutomaton(
                    f"DFA state {q!r} is not deterministic: guards {row[i][2]!r} and {row[j][2]!r} overlap, "
                    f"e.g. on label {_letter_text(k, read)}"
                )
            if (cover == 0).any():
                k = shift + int(np.flatnonzero(cover == 0)[0])
                raise InvalidAutomaton(f"DFA state {q!r} is not complete: no guard covers label "
                                       f"{_letter_text(k, read)}")
        if high:
            return None
        targets = np.array([t for _, t, _ in row])[values.argmax(axis=0)]
        return read, tuple(int(t) for t in targets)

    @property
    def n_states(self) -> int:
        return len(self.states)

    def index(self, q: str) -> int:
        """Index of the DFA state named ``q``."""
        try:
            return self.states.index(str(q))
        except ValueError:
            raise InvalidAutomaton(f"unknown DFA state {q!r} (states: {', '.join(self.states)})") from None

    def step(self, q: int, label: Iterable[str]) -> int:
        """delta(q, label) for a state index ``q`` and a label (set of proposition names; a plain string is one
        proposition); propositions outside AP are ignored, since the guards do not mention them (the product feeds
        the model's labels, whose AP may be larger)."""
        if not isinstance(label, frozenset):
            label = _as_label(label, "step")
        label = label & self._alphabet  # type: ignore[attr-defined]
        key = (q, label)
        cache = self._cache  # type: ignore[attr-defined]
        if key not in cache:
            if isinstance(q, bool) or not isinstance(q, (int, np.integer)) or not 0 <= q < len(self.states):
                raise InvalidAutomaton(f"step: {q!r} is not a DFA state index (0..{len(self.states) - 1})")
            table = self._tables[q]  # type: ignore[attr-defined]
            if table is not None:
                read, targets = table
                cache[key] = targets[sum(1 << j for j, p in enumerate(read) if p in label)]
            else:
                cache[key] = next(target for guard, target, _ in self.guards[q] if guard.holds(label))
        return cache[key]

    def run(self, word: Iterable[Iterable[str]]) -> int:
        """delta(iota, w) for a word of labels over 2^AP (extended transition function, Definition 2); returns the
        index of the state reached. Unlike :meth:`step`, a proposition outside AP is an error here."""
        if isinstance(word, (str, bytes)) or not isinstance(word, Iterable):
            raise InvalidAutomaton(f"a word must be a sequence of labels (sets of propositions); got {word!r}")
        q = self.index(self.initial)
        for t, label in enumerate(word):
            label = _as_label(label, f"letter {t} of the word")
            unknown = sorted(label - self._alphabet)  # type: ignore[attr-defined]
            if unknown:
                raise InvalidAutomaton(
                    f"letter {t} of the word, {sorted(label)}, uses proposition {unknown[0]!r}, which the DFA does "
                    f"not declare (AP: {', '.join(self.propositions) or 'none'})"
                )
            q = self.step(q, label)
        return q


# ------------------------------------------------------------------------------------------ explicit tables
# Minimisation, products of automata, language comparison and Graphviz output work on delta as an explicit table
# over the letters of 2^P, for P the propositions the guards mention (the other propositions of AP change nothing).


@dataclass(frozen=True)
class TransitionTable:
    """delta as a table: ``successors[q][k] = delta(q, letters[k])`` over the letters of 2^``propositions``, letter k
    holding ``propositions[j]`` iff bit j of k is set; ``outputs[q] = (q in F, q in F_sec)``; ``initial`` = iota."""

    propositions: tuple[str, ...]
    successors: tuple[tuple[int, ...], ...]
    outputs: tuple[tuple[bool, bool], ...]
    initial: int

    @property
    def letters(self) -> tuple[frozenset, ...]:
        return letters(self.propositions)


def letters(propositions: Sequence[str]) -> tuple[frozenset, ...]:
    """The 2^|P| letters over ``propositions``, letter k holding ``propositions[j]`` iff bit j of k is set."""
    return tuple(frozenset(p for j, p in enumerate(propositions) if k >> j & 1) for k in range(2 ** len(propositions)))


def guard_propositions(dfa: DFA) -> tuple[str, ...]:
    """The propositions of AP that some guard of ``dfa`` mentions, in AP order."""
    used = {p for row in dfa.guards for guard, _, _ in row
            for p in (guard.over if guard.labels is not None else guard.propositions)}
    return tuple(p for p in dfa.propositions if p in used)


def transition_table(dfa: DFA, propositions: Sequence[str] | None = None) -> TransitionTable:
    """delta of ``dfa`` as a :class:`TransitionTable` over ``propositions`` (default: :func:`guard_propositions`);
    propositions outside the DFA's AP are read as absent from every guard."""
    propositions = guard_propositions(dfa) if propositions is None else tuple(propositions)
    alphabet = letters(propositions)
    return TransitionTable(
        propositions=propositions,
        successors=tuple(tuple(dfa.step(q, label) for label in alphabet) for q in range(dfa.n_states)),
        outputs=tuple((q in dfa.final, q in dfa.secret) for q in dfa.states),
        initial=dfa.index(dfa.initial),
    )


def minimal_table(table: TransitionTable, *, ignore_empty_word: bool = False) -> TransitionTable:
    """The minimal table with the same outputs on every word: the reachable part, states with equal outputs on
    every continuation merged (Moore's partition refinement), numbered breadth-first from iota = 0.

    With ``ignore_empty_word``, only non-empty words count: iota's own outputs are free (they are read on the empty
    word alone once iota is split from the states reached back into it), and the choice giving the fewest states
    wins, iota's given outputs on a tie. The product POMDP never reads them: it starts in delta(iota, L(s_0)).
    """
    if not ignore_empty_word:
        return _refined(table)
    n = len(table.successors)
    fresh = TransitionTable(  # iota split off as state n, which nothing enters
        propositions=table.propositions,
        successors=table.successors + (table.successors[table.initial],),
        outputs=table.outputs + (table.outputs[table.initial],),
        initial=n,
    )
    best = _refined(fresh)
    for choice in sorted(set(table.outputs) - {table.outputs[table.initial]}):
        candidate = _refined(replace(fresh, outputs=table.outputs + (choice,)))
        if len(candidate.successors) < len(best.successors):
            best = candidate
    return best


def _refined(table: TransitionTable) -> TransitionTable:
    """Reachable part, then the coarsest partition stable under every letter and finer than the outputs."""
    order = [table.initial]
    seen = {table.initial}
    for q in order:
        for r in table.successors[q]:
            if r not in seen:
                seen.add(r)
                order.append(r)
    block = {q: table.outputs[q] for q in order}
    while True:
        signature = {q: (block[q], tuple(block[r] for r in table.successors[q])) for q in order}
        numbering: dict = {}
        refined = {q: numbering.setdefault(signature[q], len(numbering)) for q in order}
        if len(numbering) == len(set(block.values())):
            break
        block = refined
    # renumber the blocks breadth-first from the initial block
    new_index: dict[int, int] = {}
    representatives: list[int] = []
    for q in order:  # order is breadth-first, so first occurrences are too
        if refined[q] not in new_index:
            new_index[refined[q]] = len(representatives)
            representatives.append(q)
    return TransitionTable(
        propositions=table.propositions,
        successors=tuple(tuple(new_index[refined[r]] for r in table.successors[q]) for q in representatives),
        outputs=tuple(table.outputs[q] for q in representatives),
        initial=0,
    )


def explored_table(start: Hashable, step: Callable[[Hashable, int], Hashable], propositions: Sequence[str],
                   output: Callable[[Hashable], tuple[bool, bool]]) -> TransitionTable:
    """The table of the deterministic system ``step(state, k)`` (k indexes the letters of 2^``propositions``),
    explored breadth-first from ``start`` (state 0): states are numbered in order of discovery, successors in
    letter order; ``output(state)`` gives (in F, in F_sec)."""
    states = [start]
    index = {start: 0}
    successors = []
    for state in states:  # breadth-first: states grows while it is read
        row = []
        for k in range(2 ** len(propositions)):
            nxt = step(state, k)
            if nxt not in index:
                index[nxt] = len(states)
                states.append(nxt)
            row.append(index[nxt])
        successors.append(tuple(row))
    return TransitionTable(propositions=tuple(propositions), successors=tuple(successors),
                           outputs=tuple(output(q) for q in states), initial=0)


def guard_text(labels: Iterable[frozenset], propositions: Sequence[str]) -> str:
    """A guard over ``propositions`` true exactly on ``labels``, in the guard syntax: ``"true"``,
    ``"a & !tau | p & tau"``, ... Over at most :data:`SHORTEST_GUARD_PROPOSITIONS` propositions it is a shortest sum
    of products (Quine-McCluskey, sympy's ``SOPform``, whose cost grows about sevenfold a proposition); over more, the
    Shannon expansion of its truth table, simplified where a cofactor is constant."""
    if len(propositions) > SHORTEST_GUARD_PROPOSITIONS:
        index = {p: j for j, p in enumerate(propositions)}
        truth = np.zeros(2 ** len(propositions), dtype=bool)
        for lab in labels:
            truth[sum(1 << index[p] for p in lab)] = True
        return _shannon_text(truth, tuple(propositions))[0]
    symbols = [sympy.Symbol(p) for p in propositions]
    minterms = [[int(p in lab) for p in propositions] for lab in labels]
    if not minterms:
        return "false"
    expr = SOPform(symbols, minterms) if symbols else sympy.true
    if expr is sympy.true:
        return "true"
    order = {p: j for j, p in enumerate(propositions)}

    def literal(e) -> tuple[int, str]:
        return (order[str(e.args[0])], f"!{e.args[0]}") if isinstance(e, Not) else (order[str(e)], str(e))

    terms = expr.args if isinstance(expr, Or) else (expr,)
    texts = [" & ".join(text for _, text in sorted(literal(x) for x in (t.args if isinstance(t, And) else (t,))))
             for t in terms]
    return " | ".join(sorted(texts, key=lambda t: (t.count("&"), t)))


def _shannon_text(truth: np.ndarray, propositions: tuple[str, ...]) -> tuple[str, bool]:
    """The guard text of the truth table ``truth`` (letter k holds ``propositions[j]`` iff bit j of k is set) and
    whether its top operator is ``|``, by Shannon expansion on the last proposition."""
    if truth.all():
        return "true", False
    if not truth.any():
        return "false", False
    half = truth.size // 2
    low, high, p, rest = truth[:half], truth[half:], propositions[-1], propositions[:-1]
    if np.array_equal(low, high):  # the guard does not read p
        return _shannon_text(low, rest)

    def conjunction(literal: str, part: np.ndarray) -> str:
        text, is_or = _shannon_text(part, rest)
        return literal if text == "true" else f"{literal} & ({text})" if is_or else f"{literal} & {text}"

    if not low.any():
        return conjunction(p, high), False
    if not high.any():
        return conjunction(f"!{p}", low), False
    if high.all():
        return f"{p} | {_shannon_text(low, rest)[0]}", True
    if low.all():
        return f"!{p} | {_shannon_text(high, rest)[0]}", True
    return f"{conjunction(p, high)} | {conjunction('!' + p, low)}", True


def dfa_from_table(table: TransitionTable, propositions: Sequence[str] | None = None) -> DFA:
    """The DFA of a table: states ``q0, q1, ...`` in table order (iota is ``q<initial>``: ``q0`` for the tables of
    :func:`minimal_table`), one edge per successor with the guard of :func:`guard_text`; AP = ``propositions``
    (default: the table's), which must contain the table's propositions."""
    names = tuple(f"q{q}" for q in range(len(table.successors)))
    alphabet = table.letters
    transitions = {}
    for q, row in enumerate(table.successors):
        edges = []
        for target in dict.fromkeys(row):
            labels = [alphabet[k] for k, r in enumerate(row) if r == target]
            edges.append((guard_text(labels, table.propositions), names[target]))
        transitions[names[q]] = edges
    return DFA(
        states=names,
        initial=names[table.initial],
        transitions=transitions,
        final=frozenset(names[q] for q, (f, _) in enumerate(table.outputs) if f),
        secret=frozenset(names[q] for q, (_, s) in enumerate(table.outputs) if s),
        propositions=table.propositions if propositions is None else tuple(propositions),
    )


def minimize(dfa: DFA, *, ignore_empty_word: bool = False) -> DFA:
    """The minimal DFA with the same F and F_sec membership after every word (after every non-empty word with
    ``ignore_empty_word``; see :func:`minimal_table`); states renamed ``q0`` (iota), ``q1``, ... breadth-first."""
    return dfa_from_table(minimal_table(transition_table(dfa), ignore_empty_word=ignore_empty_word),
                          dfa.propositions)


def _union(*groups: Sequence[str]) -> tuple[str, ...]:
    return tuple(dict.fromkeys(p for group in groups for p in group))


def product_dfa(task: DFA, secret: DFA) -> DFA:
    """One DFA carrying a task and a secret: the minimal DFA of the synchronous product of ``task`` and ``secret``,

        delta((q, r), sigma) = (delta_task(q, sigma), delta_secret(r, sigma)),  iota = (iota_task, iota_secret),
        F = {(q, r) : q in F_task},  F_sec = {(q, r) : r in F_secret}

    (the *final* states of both; their own F_sec sets are not read), minimised with the outputs (F, F_sec) on
    non-empty words (:func:`minimal_table` with ``ignore_empty_word``). AP is the union of both APs, task's first.
    """
    for name, dfa in (("task", task), ("secret", secret)):
        if not isinstance(dfa, DFA):
            raise InvalidAutomaton(f"product_dfa needs a DFA as its {name}; got {type(dfa).__name__}")
    propositions = _union(guard_propositions(task), guard_propositions(secret))
    left, right = transition_table(task, propositions), transition_table(secret, propositions)
    table = explored_table(
        (left.initial, right.initial),
        lambda pair, k: (left.successors[pair[0]][k], right.successors[pair[1]][k]),
        propositions,
        lambda pair: (left.outputs[pair[0]][0], right.outputs[pair[1]][0]),
    )
    return dfa_from_table(minimal_table(table, ignore_empty_word=True),
                          _union(task.propositions, secret.propositions))


def _on(automaton: DFA | TransitionTable, propositions: tuple[str, ...]) -> TransitionTable:
    """``automaton`` as a table over ``propositions``, which contain the propositions its guards (table) read."""
    if isinstance(automaton, DFA):
        return transition_table(automaton, propositions)
    if not isinstance(automaton, TransitionTable):
        raise InvalidAutomaton(f"expected a DFA or a TransitionTable; got {type(automaton).__name__}")
    bits = [propositions.index(p) for p in automaton.propositions]
    read = [sum(1 << j for j, b in enumerate(bits) if k >> b & 1) for k in range(2 ** len(propositions))]
    return replace(automaton, propositions=propositions,
                   successors=tuple(tuple(row[k] for k in read) for row in automaton.successors))


def shortest_difference(first: DFA | TransitionTable, second: DFA | TransitionTable, *,
                        compare: Sequence[str] = ("final",),
                        include_empty_word: bool = False) -> tuple[frozenset, ...] | None:
    """A shortest word after which the two automata disagree on membership in ``compare`` (``"final"`` for F,
    ``"secret"`` for F_sec), or None when they agree after every non-empty word (every word with
    ``include_empty_word``): language equivalence, decided breadth-first on the product of the two tables."""
    unknown = sorted(set(compare) - {"final", "secret"})
    if unknown or not compare:
        raise InvalidAutomaton(f"compare must name 'final' and/or 'secret'; got {list(compare)!r}")
    picks = [("final", "secret").index(c) for c in compare]
    read = [guard_propositions(a) if isinstance(a, DFA) else getattr(a, "propositions", ()) for a in (first, second)]
    propositions = _union(*read)
    left, right = _on(first, propositions), _on(second, propositions)
    alphabet = left.letters

    def differ(q: int, r: int) -> bool:
        return any(left.outputs[q][j] != right.outputs[r][j] for j in picks)

    q0, r0 = left.initial, right.initial
    if include_empty_word and differ(q0, r0):
        return ()
    # breadth-first over the pairs reached by non-empty words (the initial pair counts only if it is re-entered)
    word_to: dict[tuple[int, int], tuple] = {}
    queue = []
    for k, pair in enumerate(zip(left.successors[q0], right.successors[r0])):
        if pair not in word_to:
            word_to[pair] = (alphabet[k],)
            queue.append(pair)
    for q, r in queue:  # queue grows while it is read
        if differ(q, r):
            return word_to[(q, r)]
        for k, pair in enumerate(zip(left.successors[q], right.successors[r])):
            if pair not in word_to:
                word_to[pair] = word_to[(q, r)] + (alphabet[k],)
                queue.append(pair)
    return None


def to_dot(dfa: DFA, *, name: str = "DFA") -> str:
    """Graphviz dot text of ``dfa``: final states (F) double circles, secret states (F_sec) filled, one edge per
    (state, target) with the guard as its label, an arrow from nowhere into iota."""

    def quote(text: str) -> str:
        return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'

    lines = [f"digraph {quote(name)} {{", "  rankdir=LR;", '  __start [shape=point, label=""];']
    for q in dfa.states:
        attributes = ["shape=doublecircle" if q in dfa.final else "shape=circle"]
        if q in dfa.secret:
            attributes.append('style=filled, fillcolor="#f4c7c3"')
        lines.append(f"  {quote(q)} [{', '.join(attributes)}];")
    lines.append(f"  __start -> {quote(dfa.initial)};")
    for q, row in zip(dfa.states, dfa.guards):
        for target in dict.fromkeys(t for _, t, _ in row):
            texts = [text for _, t, text in row if t == target]
            label = texts[0] if len(texts) == 1 else " | ".join(f"({text})" for text in texts)
            lines.append(f"  {quote(q)} -> {quote(dfa.states[target])} [label={quote(label)}];")
    lines.append("}")
    return "\n".join(lines) + "\n"
