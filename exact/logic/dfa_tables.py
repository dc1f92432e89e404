"""Algorithms on explicit tables of a DFA's delta (:class:`TransitionTable`, over the letters of 2^P for P the
propositions the guards mention; the other propositions of AP change nothing): :func:`minimize` (Moore's partition
refinement, optionally with the empty word's verdict free), :func:`product_dfa` (a task DFA and a secret DFA as one
DFA with F and F_sec), :func:`shortest_difference` (language equivalence with a shortest counterexample),
:func:`explored_table` (a table built by exploring a successor function, as the LTLf translator does) and
:func:`dfa_from_table` with the shortest guards of :func:`guard_text`. They serve mostly the LTLf translator
(:mod:`exact.logic.ltlf.translate`).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Iterable, Sequence
from dataclasses import dataclass, replace
from typing import TypeVar

import numpy as np
import sympy
from sympy.logic import SOPform
from sympy.logic.boolalg import And, Not, Or

from ..errors import InvalidAutomaton
from .dfa import DFA

#: :func:`guard_text` writes shortest sums of products over at most this many propositions.
SHORTEST_GUARD_PROPOSITIONS = 6


#: A state of a system explored into a table (:func:`explored_table`).
_State = TypeVar("_State", bound=Hashable)


@dataclass(frozen=True)
class TransitionTable:
    """delta as a table: ``successors[q][k] = delta(q, letters[k])`` over the letters of 2^``propositions``, letter k
    holding ``propositions[j]`` iff bit j of k is set; ``outputs[q] = (q in F, q in F_sec)``; ``initial`` = iota."""

    propositions: tuple[str, ...]
    successors: tuple[tuple[int, ...], ...]
    outputs: tuple[tuple[int, ...], ...]
    initial: int

    @property
    def letters(self) -> tuple[frozenset, ...]:
        return letters(self.propositions)


def letters(propositions: Sequence[str]) -> tuple[frozenset, ...]:
    """The 2^|P| letters over ``propositions``, letter k holding ``propositions[j]`` iff bit j of k is set."""
    return tuple(frozenset(p for j, p in enumerate(propositions) if k >> j & 1) for k in range(2 ** len(propositions)))


def guard_propositions(dfa: DFA) -> tuple[str, ...]:
    """The propositions of AP that some guard of ``dfa`` mentions, in AP order."""
    used = {
        p
        for row in dfa.guards
        for guard, _, _ in row
        for p in (guard.over if guard.labels is not None else guard.propositions)
    }
    return tuple(p for p in dfa.propositions or () if p in used)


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


def explored_table(
    start: _State,
    step: Callable[[_State, int], _State],
    propositions: Sequence[str],
    output: Callable[[_State], tuple[int, ...]],
) -> TransitionTable:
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
    return TransitionTable(
        propositions=tuple(propositions),
        successors=tuple(successors),
        outputs=tuple(output(q) for q in states),
        initial=0,
    )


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

    def literal(e: sympy.Basic) -> tuple[int, str]:
        return (order[str(e.args[0])], f"!{e.args[0]}") if isinstance(e, Not) else (order[str(e)], str(e))

    terms = expr.args if isinstance(expr, Or) else (expr,)
    texts = [
        " & ".join(text for _, text in sorted(literal(x) for x in (t.args if isinstance(t, And) else (t,))))
        for t in terms
    ]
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
    return dfa_from_table(minimal_table(transition_table(dfa), ignore_empty_word=ignore_empty_word), dfa.propositions)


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
    return dfa_from_table(
        minimal_table(table, ignore_empty_word=True), _union(task.propositions or (), secret.propositions or ())
    )


def table_over(automaton: DFA | TransitionTable, propositions: tuple[str, ...]) -> TransitionTable:
    """``automaton`` as a table over ``propositions``, which contain the propositions its guards (table) read."""
    if isinstance(automaton, DFA):
        return transition_table(automaton, propositions)
    if not isinstance(automaton, TransitionTable):
        raise InvalidAutomaton(f"expected a DFA or a TransitionTable; got {type(automaton).__name__}")
    bits = [propositions.index(p) for p in automaton.propositions]
    read = [sum(1 << j for j, b in enumerate(bits) if k >> b & 1) for k in range(2 ** len(propositions))]
    return replace(
        automaton,
        propositions=propositions,
        successors=tuple(tuple(row[k] for k in read) for row in automaton.successors),
    )


def shortest_difference(
    first: DFA | TransitionTable,
    second: DFA | TransitionTable,
    *,
    compare: Sequence[str] = ("final",),
    include_empty_word: bool = False,
) -> tuple[frozenset, ...] | None:
    """A shortest word after which the two automata disagree on membership in ``compare`` (``"final"`` for F,
    ``"secret"`` for F_sec), or None when they agree after every non-empty word (every word with
    ``include_empty_word``): language equivalence, decided breadth-first on the product of the two tables."""
    unknown = sorted(set(compare) - {"final", "secret"})
    if unknown or not compare:
        raise InvalidAutomaton(f"compare must name 'final' and/or 'secret'; got {list(compare)!r}")
    picks = [("final", "secret").index(c) for c in compare]
    read = [guard_propositions(a) if isinstance(a, DFA) else getattr(a, "propositions", ()) for a in (first, second)]
    propositions = _union(*read)
    left, right = table_over(first, propositions), table_over(second, propositions)
    alphabet = left.letters

    def differ(q: int, r: int) -> bool:
        return any(left.outputs[q][j] != right.outputs[r][j] for j in picks)

    q0, r0 = left.initial, right.initial
    if include_empty_word and differ(q0, r0):
        return ()
    # breadth-first over the pairs reached by non-empty words (the initial pair counts only if it is re-entered)
    word_to: dict[tuple[int, int], tuple] = {}
    queue = []
    for k, pair in enumerate(zip(left.successors[q0], right.successors[r0], strict=True)):
        if pair not in word_to:
            word_to[pair] = (alphabet[k],)
            queue.append(pair)
    for q, r in queue:  # queue grows while it is read
        if differ(q, r):
            return word_to[(q, r)]
        for k, pair in enumerate(zip(left.successors[q], right.successors[r], strict=True)):
            if pair not in word_to:
                word_to[pair] = word_to[(q, r)] + (alphabet[k],)
                queue.append(pair)
    return None


__all__ = [
    "SHORTEST_GUARD_PROPOSITIONS",
    "TransitionTable",
    "dfa_from_table",
    "explored_table",
    "guard_propositions",
    "guard_text",
    "letters",
    "minimal_table",
    "minimize",
    "product_dfa",
    "shortest_difference",
    "table_over",
    "transition_table",
]
