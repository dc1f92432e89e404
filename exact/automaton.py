"""DFA over 2^AP with final and secret states (paper, Definition 2 and Problem 1).

A = (Q, 2^AP, delta, iota, F, F_sec). Transitions are given per state as a list of ``(guard, target)`` pairs; a guard
is either a propositional formula (a string such as ``"p & !tau"``) or an explicit collection of labels (each label a
collection of proposition names; ``[[]]`` is the empty label). Guard syntax, loosest binding first:

    ``<->``  (equivalence)   ``->`` (implication, right-associative)   ``|``   ``&``   ``!`` or ``~`` (negation)
    atoms: proposition names (letters, digits, ``_``), ``true``, ``false``, parentheses.

At construction the DFA is checked to be *complete* (from every state, every label in 2^AP satisfies some guard) and
*deterministic* (no label satisfies two guards of one state); each violation raises
:class:`~exact.errors.InvalidAutomaton` naming the state, the guards involved and a witness label. The checks are
decided with sympy's SAT solver, so they do not enumerate 2^AP.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

import sympy
from sympy.logic.boolalg import BooleanTrue, BooleanFalse, And, Or, Not, Implies, Equivalent
from sympy.logic.inference import satisfiable

from .errors import InvalidAutomaton

_TOKEN = re.compile(r"\s*(?:(<->)|(->)|([!~&|()])|([A-Za-z_][A-Za-z0-9_]*))")


def parse_guard(text: str, propositions: Sequence[str] | None = None) -> sympy.Basic:
    """Parse a propositional guard such as ``"p & !tau"`` into a sympy boolean expression.

    Raises :class:`InvalidAutomaton` with the position of a syntax error, or naming a proposition that is not in
    ``propositions`` (when given).
    """
    tokens: list[tuple[str, int]] = []
    pos = 0
    text = str(text)
    while pos < len(text):
        if text[pos:].strip() == "":
            break
        m = _TOKEN.match(text, pos)
        if not m:
            raise InvalidAutomaton(f"guard {text!r}: unexpected character {text[pos:].lstrip()[0]!r} at position {pos}")
        tok = m.group(m.lastindex)
        tokens.append((tok, m.start(m.lastindex)))
        pos = m.end()
    tokens.append(("<end>", len(text)))
    i = 0

    def peek() -> str:
        return tokens[i][0]

    def expect(what: str):
        nonlocal i
        tok, at = tokens[i]
        raise InvalidAutomaton(f"guard {text!r}: expected {what} at position {at}, found {tok!r}")

    def take() -> str:
        nonlocal i
        tok = tokens[i][0]
        i += 1
        return tok

    def iff():
        left = impl()
        while peek() == "<->":
            take()
            left = Equivalent(left, impl())
        return left

    def impl():
        left = disj()
        if peek() == "->":
            take()
            return Implies(left, impl())
        return left

    def disj():
        left = conj()
        while peek() == "|":
            take()
            left = Or(left, conj())
        return left

    def conj():
        left = unary()
        while peek() == "&":
            take()
            left = And(left, unary())
        return left

    def unary():
        if peek() in ("!", "~"):
            take()
            return Not(unary())
        return atom()

    def atom():
        tok = peek()
        if tok == "(":
            take()
            inner = iff()
            if peek() != ")":
                expect("')'")
            take()
            return inner
        if tok == "true":
            take()
            return sympy.true
        if tok == "false":
            take()
            return sympy.false
        if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", tok):
            if propositions is not None and tok not in propositions:
                raise InvalidAutomaton(
                    f"guard {text!r}: unknown proposition {tok!r} (declared: {', '.join(propositions) or 'none'})"
                )
            take()
            return sympy.Symbol(tok)
        expect("a proposition, 'true', 'false', '!' or '('")

    result = iff()
    if peek() != "<end>":
        expect("an operator or the end of the guard")
    return result


def label_set_guard(labels: Iterable[Iterable[str]], propositions: Sequence[str]) -> sympy.Basic:
    """The guard true exactly on the given labels (each a set of propositions) over 2^AP."""
    terms = []
    for lab in labels:
        lab = set(lab)
        unknown = sorted(lab - set(propositions))
        if unknown:
            raise InvalidAutomaton(
                f"label set {sorted(lab)} uses unknown proposition {unknown[0]!r} "
                f"(declared: {', '.join(propositions) or 'none'})"
            )
        terms.append(And(*[sympy.Symbol(p) if p in lab else Not(sympy.Symbol(p)) for p in propositions]))
    return Or(*terms)


def _witness(model: Mapping, propositions: Sequence[str]) -> str:
    true_props = sorted(str(k) for k, v in model.items() if v and str(k) in propositions)
    return "{" + ", ".join(true_props) + "}"


def _evaluate(guard: sympy.Basic, label: frozenset, propositions: Sequence[str]) -> bool:
    value = guard.xreplace({sympy.Symbol(p): (sympy.true if p in label else sympy.false) for p in propositions})
    if not isinstance(value, (BooleanTrue, BooleanFalse)):
        raise InvalidAutomaton(f"guard {guard} did not reduce to true/false on label {sorted(label)}")
    return bool(value)


@dataclass(frozen=True, eq=False)
class DFA:
    """Deterministic finite automaton over 2^AP with final states F and secret states F_sec.

    Parameters
    ----------
    states: state names; ``initial`` is one of them (iota).
    transitions: ``{state: [(guard, target), ...]}``; a guard is a formula string or a collection of labels.
    final: F. secret: F_sec.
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
        states = tuple(str(q) for q in self.states)
        if not states:
            raise InvalidAutomaton("the DFA needs at least one state")
        if len(set(states)) != len(states):
            raise InvalidAutomaton(f"DFA state names contain a duplicate: {states}")
        index = {q: i for i, q in enumerate(states)}

        def state_index(q, where: str) -> int:
            if str(q) not in index:
                raise InvalidAutomaton(f"{where}: unknown DFA state {q!r} (states: {', '.join(states)})")
            return index[str(q)]

        state_index(self.initial, "initial state")
        final = frozenset(str(q) for q in self.final)
        secret = frozenset(str(q) for q in self.secret)
        for q in sorted(final):
            state_index(q, "final set F")
        for q in sorted(secret):
            state_index(q, "secret set F_sec")
        for q in self.transitions:
            state_index(q, "transitions")

        if self.propositions is None:
            found: set[str] = set()
            for edges in self.transitions.values():
                for guard, _ in edges:
                    if isinstance(guard, str):
                        found |= {str(s) for s in parse_guard(guard).free_symbols}
                    else:
                        for lab in guard:
                            found |= {str(p) for p in lab}
            propositions = tuple(sorted(found))
        else:
            propositions = tuple(str(p) for p in self.propositions)

        compiled = []
        for q in states:
            edges = self.transitions.get(q)
            if not edges:
                raise InvalidAutomaton(f"DFA state {q!r} has no outgoing transitions (the DFA must be complete)")
            row = []
            for guard, target in edges:
                text = guard if isinstance(guard, str) else f"labels {[sorted(l) for l in guard]}"
                expr = parse_guard(guard, propositions) if isinstance(guard, str) else label_set_guard(guard, propositions)
                row.append((expr, state_index(target, f"transition from {q!r} on {text!r}"), text))
            self._check_row(q, row, propositions)
            compiled.append(tuple(row))

        object.__setattr__(self, "states", states)
        object.__setattr__(self, "initial", str(self.initial))
        object.__setattr__(self, "final", final)
        object.__setattr__(self, "secret", secret)
        object.__setattr__(self, "propositions", propositions)
        object.__setattr__(self, "guards", tuple(compiled))
        object.__setattr__(self, "_cache", {})

    @staticmethod
    def _check_row(q: str, row, propositions) -> None:
        for i in range(len(row)):
            for j in range(i + 1, len(row)):
                both = satisfiable(And(row[i][0], row[j][0]))
                if both:
                    raise InvalidAutomaton(
                        f"DFA state {q!r} is not deterministic: guards {row[i][2]!r} and {row[j][2]!r} overlap, "
                        f"e.g. on label {_witness(both, propositions)}"
                    )
        missing = satisfiable(Not(Or(*[g for g, _, _ in row])))
        if missing is not False:
            witness = _witness(missing, propositions) if isinstance(missing, dict) else "{}"
            raise InvalidAutomaton(
                f"DFA state {q!r} is not complete: no guard covers label {witness}"
            )

    @property
    def n_states(self) -> int:
        return len(self.states)

    def index(self, q: str) -> int:
        return self.states.index(q)

    def step(self, q: int, label: Iterable[str]) -> int:
        """delta(q, label) for a state index ``q`` and a label (set of proposition names); propositions outside AP
        are ignored, since the guards do not mention them."""
        label = frozenset(label) & frozenset(self.propositions)
        key = (q, label)
        cache = self._cache  # type: ignore[attr-defined]
        if key not in cache:
            for expr, target, _ in self.guards[q]:
                if _evaluate(expr, label, self.propositions):
                    cache[key] = target
                    break
        return cache[key]

    def run(self, word: Iterable[Iterable[str]]) -> int:
        """delta(iota, w) for a word of labels (extended transition function, Definition 2)."""
        q = self.index(self.initial)
        for label in word:
            q = self.step(q, label)
        return q
