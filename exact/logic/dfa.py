"""DFA over 2^AP with final and secret states (paper, Definition 3 and Problem 1).

A = (Q, 2^AP, delta, iota, F, F_sec). Transitions are given per state as a list of ``(guard, target)`` pairs; a guard
is a propositional formula (a string such as ``"p & !tau"``) or an explicit collection of labels (the guard
language: :mod:`exact.logic.guards`).

At construction the DFA is checked to be *complete* (from every state, every label in 2^AP satisfies some guard) and
*deterministic* (no label satisfies two guards of one state); each violation raises
:class:`~exact.errors.InvalidAutomaton` naming the state, the guards involved and a witness label. The checks
evaluate a state's guards at once on every letter over the k propositions they read (k <=
:data:`TRUTH_TABLE_PROPOSITIONS`: 2^k letters, vectorised), and fall back to sympy's SAT solver, one call per pair
of guards, for a state reading more.

Algorithms on explicit tables of delta (minimisation, products, language comparison): :mod:`exact.logic.dfa_tables`;
Graphviz output: :func:`to_dot`. LTLf formulas are translated to DFAs in :mod:`exact.logic.ltlf`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from sympy.logic.boolalg import And, Not, Or
from sympy.logic.inference import satisfiable

from .._validation import check_names
from ..errors import InvalidAutomaton

# the guard language, re-exported: ``from exact.logic.dfa import parse_guard`` keeps working
from .guards import (
    Guard,
    as_label,
    as_labels,
    compile_guard,
    label_guard,
    label_set_guard,
    labels_text,
    name_set,
    parse_guard,
)

#: A state whose guards read at most this many propositions is checked on their truth tables (2^k letters, in
#: vectorised blocks of 2^16: about a second at 22); a state reading more is checked with sympy's SAT solver, one
#: call per pair of guards, which can take long on guards such as 23-term equivalence chains.
TRUTH_TABLE_PROPOSITIONS = 22
_BLOCK_PROPOSITIONS = 16


def _letter_text(k: int, propositions: Sequence[str]) -> str:
    return "{" + ", ".join(sorted(p for j, p in enumerate(propositions) if k >> j & 1)) + "}"


#: One state's compiled transitions: ``(guard, target index, guard text)`` per edge.
_Row = Sequence[tuple[Guard, int, str]]


def _check_row_by_sat(q: str, row: _Row, propositions: Sequence[str]) -> None:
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


def _state_index(index: Mapping[str, int], q: object, where: str) -> int:
    """The index of the DFA state named ``q``; an unknown name raises :class:`InvalidAutomaton` saying ``where``."""
    if str(q) not in index:
        raise InvalidAutomaton(f"{where}: unknown DFA state {q!r} (states: {', '.join(index)})")
    return index[str(q)]


def _edges(
    transitions: object, index: Mapping[str, int]
) -> dict[str, list[tuple[str | tuple[frozenset[str], ...], str]]]:
    """``{state: [(guard, target), ...]}`` from the DFA's ``transitions``, each guard a formula string or a tuple of
    labels; a malformed entry raises :class:`InvalidAutomaton` naming the state."""
    if not isinstance(transitions, Mapping):
        raise InvalidAutomaton(
            f"transitions must be a mapping {{state: [(guard, target), ...]}}; got {type(transitions).__name__}"
        )
    table: dict[str, list[tuple[str | tuple[frozenset[str], ...], str]]] = {}
    for q, edges in transitions.items():
        _state_index(index, q, "transitions")
        if str(q) in table:
            raise InvalidAutomaton(f"transitions of DFA state {str(q)!r} are given twice (two keys with that name)")
        if isinstance(edges, (str, bytes)) or not isinstance(edges, Iterable):
            raise InvalidAutomaton(
                f"transitions of DFA state {str(q)!r} must be a list of (guard, target) pairs; got {edges!r}"
            )
        row: list[tuple[str | tuple[frozenset[str], ...], str]] = []
        for edge in edges:
            pair = () if isinstance(edge, (str, bytes)) or not isinstance(edge, Iterable) else tuple(edge)
            if len(pair) != 2:
                raise InvalidAutomaton(f"transitions of DFA state {str(q)!r}: {edge!r} is not a (guard, target) pair")
            guard, target = pair
            if not isinstance(guard, str):
                guard = as_labels(guard, f"transition from {str(q)!r} to {target!r}")
            row.append((guard, target))
        table[str(q)] = row
    return table


@dataclass(frozen=True, eq=False)
class DFA:
    """A deterministic finite automaton over 2^AP with final and secret states (paper, Definition 3).

    ::

        A = (Q, 2^AP, delta, iota, F, F_sec),   delta(q, sigma) = the target of the one guard of q that sigma satisfies

    Checked at construction to be complete and deterministic (:mod:`exact.logic.dfa`).

    Parameters
    ----------
    states : sequence of str
        Q, the state names.
    initial : str
        iota, one of ``states``.
    transitions : mapping
        ``{state: [(guard, target), ...]}``; a guard is a formula string (:func:`parse_guard`'s grammar) or a
        collection of labels (each label a collection of proposition names, never a bare string: ``[["p"]]`` is
        the label {p}).
    final, secret : str or collection of str
        F and F_sec (a plain string is one state name).
    propositions : sequence of str, optional
        AP; by default the propositions that appear in the guards, in sorted order.

    Raises
    ------
    InvalidAutomaton
        If a state is unknown, a guard is malformed, or the DFA is not complete or not deterministic (the message
        names the state, the guards and a witness label).

    Examples
    --------
    "Eventually p": wait in q0 until a label holds p, then stay in q1.

    >>> from exact import DFA
    >>> dfa = DFA(
    ...     states=("q0", "q1"),
    ...     initial="q0",
    ...     transitions={"q0": [("p", "q1"), ("!p", "q0")], "q1": [("true", "q1")]},
    ...     final={"q1"},
    ...     secret=(),
    ... )
    >>> dfa.propositions
    ('p',)
    >>> dfa.states[dfa.run([set(), {"p"}, set()])]
    'q1'
    >>> DFA(states=("q0",), initial="q0", transitions={"q0": [("p", "q0")]}, final=(), secret=())
    Traceback (most recent call last):
    ...
    exact.errors.InvalidAutomaton: DFA state 'q0' is not complete: no guard covers label {}
    """

    states: tuple[str, ...]
    initial: str
    transitions: Mapping
    final: frozenset
    secret: frozenset
    propositions: tuple[str, ...] | None = None
    #: per state, its compiled edges ``(guard, target index, guard text)``
    guards: tuple[tuple[tuple[Guard, int, str], ...], ...] = field(init=False, repr=False)
    _tables: tuple[tuple[tuple[str, ...], tuple[int, ...]] | None, ...] = field(init=False, repr=False, compare=False)
    _alphabet: frozenset[str] = field(init=False, repr=False, compare=False)
    _cache: dict[tuple[int, frozenset[str]], int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        states = check_names("DFA state", self.states, error=InvalidAutomaton)
        index = {q: i for i, q in enumerate(states)}
        _state_index(index, self.initial, "initial state")
        final = name_set(self.final, "final set F", "state")
        secret = name_set(self.secret, "secret set F_sec", "state")
        for q in sorted(final):
            _state_index(index, q, "final set F")
        for q in sorted(secret):
            _state_index(index, q, "secret set F_sec")
        table = _edges(self.transitions, index)
        if self.propositions is None:
            found: set[str] = set()
            for row in table.values():
                for guard, _ in row:
                    found |= compile_guard(guard).propositions if isinstance(guard, str) else set().union(*guard)
            propositions = tuple(sorted(found))
        else:
            propositions = check_names("DFA proposition", self.propositions, allow_empty=True, error=InvalidAutomaton)
        compiled, tables = [], []
        for q in states:
            edges = table.get(q)
            if not edges:
                raise InvalidAutomaton(f"DFA state {q!r} has no outgoing transitions (the DFA must be complete)")
            compiled_row = []
            for guard, target in edges:
                if isinstance(guard, str):
                    text, compiled_guard = guard, compile_guard(guard, propositions)
                else:
                    text, compiled_guard = labels_text(guard), label_guard(guard, propositions)
                at = _state_index(index, target, f"transition from {q!r} on {text!r}")
                compiled_row.append((compiled_guard, at, text))
            tables.append(self._check_row(q, compiled_row, propositions))
            compiled.append(tuple(compiled_row))
        for name, value in [
            ("states", states),
            ("initial", str(self.initial)),
            ("final", final),
            ("secret", secret),
            ("propositions", propositions),
            ("guards", tuple(compiled)),
            ("_tables", tuple(tables)),
            ("_alphabet", frozenset(propositions)),
            ("_cache", {}),
        ]:
            object.__setattr__(self, name, value)

    @staticmethod
    def _check_row(q: str, row: _Row, propositions: Sequence[str]) -> tuple[tuple[str, ...], tuple[int, ...]] | None:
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
                i = next(i for i in range(len(row)) if (values[i] & values[i + 1 :]).any())
                j = i + 1 + int(np.flatnonzero((values[i] & values[i + 1 :]).any(axis=1))[0])
                k = shift + int(np.flatnonzero(values[i] & values[j])[0])
                raise InvalidAutomaton(
                    f"DFA state {q!r} is not deterministic: guards {row[i][2]!r} and {row[j][2]!r} overlap, "
                    f"e.g. on label {_letter_text(k, read)}"
                )
            if (cover == 0).any():
                k = shift + int(np.flatnonzero(cover == 0)[0])
                raise InvalidAutomaton(
                    f"DFA state {q!r} is not complete: no guard covers label {_letter_text(k, read)}"
                )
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
            label = as_label(label, "step")
        label = label & self._alphabet
        key = (q, label)
        cache = self._cache
        if key not in cache:
            if isinstance(q, bool) or not isinstance(q, (int, np.integer)) or not 0 <= q < len(self.states):
                raise InvalidAutomaton(f"step: {q!r} is not a DFA state index (0..{len(self.states) - 1})")
            table = self._tables[q]
            if table is not None:
                read, targets = table
                cache[key] = targets[sum(1 << j for j, p in enumerate(read) if p in label)]
            else:
                cache[key] = next(target for guard, target, _ in self.guards[q] if guard.holds(label))
        return cache[key]

    def run(self, word: Iterable[Iterable[str]]) -> int:
        """delta(iota, w) for a word of labels over 2^AP (extended transition function, Definition 3); returns the
        index of the state reached. Unlike :meth:`step`, a proposition outside AP is an error here."""
        if isinstance(word, (str, bytes)) or not isinstance(word, Iterable):
            raise InvalidAutomaton(f"a word must be a sequence of labels (sets of propositions); got {word!r}")
        q = self.index(self.initial)
        for t, label in enumerate(word):
            label = as_label(label, f"letter {t} of the word")
            unknown = sorted(label - self._alphabet)
            if unknown:
                raise InvalidAutomaton(
                    f"letter {t} of the word, {sorted(label)}, uses proposition {unknown[0]!r}, which the DFA does "
                    f"not declare (AP: {', '.join(self.propositions or ()) or 'none'})"
                )
            q = self.step(q, label)
        return q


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
    for q, row in zip(dfa.states, dfa.guards, strict=True):
        for target in dict.fromkeys(t for _, t, _ in row):
            texts = [text for _, t, text in row if t == target]
            label = texts[0] if len(texts) == 1 else " | ".join(f"({text})" for text in texts)
            lines.append(f"  {quote(q)} -> {quote(dfa.states[target])} [label={quote(label)}];")
    lines.append("}")
    return "\n".join(lines) + "\n"


__all__ = ["DFA", "Guard", "TRUTH_TABLE_PROPOSITIONS", "compile_guard", "label_set_guard", "parse_guard", "to_dot"]
