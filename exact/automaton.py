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
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import sympy
from sympy.logic.boolalg import BooleanTrue, BooleanFalse, And, Or, Not, Implies, Equivalent
from sympy.logic.inference import satisfiable

from .errors import InvalidAutomaton
from .model import _names

_TOKEN = re.compile(r"<->|->|[!~&|()]|[A-Za-z_][A-Za-z0-9_]*")
_SPACE = re.compile(r"\s*")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def parse_guard(text: str, propositions: Sequence[str] | None = None) -> sympy.Basic:
    """Parse a propositional guard such as ``"p & !tau"`` into a sympy boolean expression.

    Raises :class:`InvalidAutomaton` with the position of a syntax error, or naming a proposition that is not in
    ``propositions`` (when given).
    """
    tokens: list[tuple[str, int]] = []
    text = str(text)
    pos = _SPACE.match(text, 0).end()
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m:
            raise InvalidAutomaton(f"guard {text!r}: unexpected character {text[pos]!r} at position {pos}")
        tokens.append((m.group(), pos))
        pos = _SPACE.match(text, m.end()).end()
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
        if _NAME.fullmatch(tok):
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
        states = _names("DFA state", self.states, error=InvalidAutomaton)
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
                        found |= {str(sym) for sym in parse_guard(guard).free_symbols}
                    else:
                        found |= set().union(*guard)
            propositions = tuple(sorted(found))
        else:
            propositions = _names("DFA proposition", self.propositions, allow_empty=True, error=InvalidAutomaton)

        compiled = []
        for q in states:
            edges = table.get(q)
            if not edges:
                raise InvalidAutomaton(f"DFA state {q!r} has no outgoing transitions (the DFA must be complete)")
            row = []
            for guard, target in edges:
                if isinstance(guard, str):
                    text, expr = guard, parse_guard(guard, propositions)
                else:
                    text, expr = _label_text(guard), label_set_guard(guard, propositions)
                row.append((expr, state_index(target, f"transition from {q!r} on {text!r}"), text))
            self._check_row(q, row, propositions)
            compiled.append(tuple(row))

        object.__setattr__(self, "states", states)
        object.__setattr__(self, "initial", str(self.initial))
        object.__setattr__(self, "final", final)
        object.__setattr__(self, "secret", secret)
        object.__setattr__(self, "propositions", propositions)
        object.__setattr__(self, "guards", tuple(compiled))
        object.__setattr__(self, "_alphabet", frozenset(propositions))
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
            for expr, target, _ in self.guards[q]:
                if _evaluate(expr, label, self.propositions):
                    cache[key] = target
                    break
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
