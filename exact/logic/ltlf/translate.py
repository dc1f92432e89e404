"""LTLf to a complete, minimal DFA over 2^AP by formula progression, without any external tool.

The formula is put in negation normal form (NNF; ``->``, ``<->`` expanded, ``!`` pushed to the propositions) and
its states are *obligations on the rest of the trace*: positive Boolean combinations, kept as an irredundant DNF
(a set of terms, none a subset of another: the canonical form of a monotone function), of atoms

    S(f)  "a next position exists and satisfies f"      (strong)
    W(f)  "no next position exists, or it satisfies f"   (weak)

Progression of an NNF formula through the letter sigma read at the current position (De Giacomo and Vardi's
semantics; see :mod:`exact.logic.ltlf.semantics`):

    prog(p) = [p in sigma],  prog(!p) = [p not in sigma],  prog(f & g) = prog(f) & prog(g),  likewise |
    prog(X f) = S(f),  prog(WX f) = W(f)
    prog(f U g) = prog(g) | prog(f) & S(f U g),   prog(f R g) = prog(g) & (prog(f) | W(f R g))
    prog(F f) = prog(f) | S(F f),                 prog(G f) = prog(f) & W(G f)

Reading sigma in a state replaces each atom S(f) or W(f) by prog(f, sigma) (a next position exists: it is this
one). A state accepts (the trace may end here) iff a term has only W atoms. The initial state is S(phi): the trace
is non-empty and satisfies phi, and the DFA reads L(s_0) first, as the product of :mod:`exact.model.product` does.

The states reached breadth-first over the letters of 2^P (P = the formula's propositions) form a complete DFA;
:func:`exact.logic.dfa_tables.minimal_table` then merges equivalent states. The empty word is not a trace, so the
initial state's acceptance is chosen to give the fewest states (rejecting on a tie). Guards are shortest sums of
products (:func:`exact.logic.dfa_tables.guard_text`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import replace

from ..._validation import shown
from ..dfa import DFA
from ..dfa_tables import (
    TransitionTable,
    dfa_from_table,
    explored_table,
    letters,
    minimal_table,
    product_dfa,
    table_over,
)
from .syntax import Formula, InvalidFormula, as_formula

#: The translation enumerates the 2^|P| letters over the formula's propositions P; more than this many is refused.
MAX_PROPOSITIONS = 12
#: Budget of the translation in work units (:data:`PROGRESSION_COST` a progression computed, one a term of a state
#: stepped, a pair of DNF terms combined, a subsumption test; 1-2 s on one core: F p0 & ... & F p6 needs 155,648):
#: a formula whose translation needs more is refused with what was explored, rather than left to run for minutes.
MAX_WORK = 200_000
#: Work units of one progression of a subformula through a letter (measured: about four subsumption tests).
PROGRESSION_COST = 4


class _OverBudget(Exception):
    """The translation passed :data:`MAX_WORK`."""


_Term = frozenset  # of atoms: 2 * node + 1 for S(node), 2 * node for W(node)
_Dnf = frozenset  # of terms; frozenset() is false, frozenset({frozenset()}) is true
_TRUE: _Dnf = frozenset({frozenset()})
_FALSE: _Dnf = frozenset()


_DUAL = {"&": "|", "|": "&", "X": "WX", "WX": "X", "U": "R", "R": "U", "F": "G", "G": "F"}


class _Progression:
    """The NNF of one formula, hash-consed into numbered nodes ``(op, children, name)``, and its progression."""

    def __init__(self, formula: Formula):
        self.nodes: list[tuple[str, tuple[int, ...], str]] = []
        self._ids: dict[tuple, int] = {}
        self._memo: dict[tuple[int, frozenset], _Dnf] = {}
        self._polarities: dict[tuple[int, bool], int] = {}
        self.root = self._nnf(formula, False)
        self.work = 0  # pairs of terms combined so far: the cost of the translation
        self.states_seen: set = set()

    def _spend(self, units: int) -> None:
        self.work += units
        if self.work > MAX_WORK:
            raise _OverBudget

    def _irredundant(self, terms: Iterable[_Term]) -> _Dnf:
        """The DNF with terms that contain another term removed, and W(f) dropped from a term holding S(f)
        (S(f) implies W(f)); each candidate term costs one unit per term kept before it."""
        cleaned = {frozenset(a for a in t if not (a % 2 == 0 and a + 1 in t)) for t in terms}
        kept: list[_Term] = []
        for t in sorted(cleaned, key=len):
            self._spend(1 + len(kept))
            if not any(k <= t for k in kept):
                kept.append(t)
        return frozenset(kept)

    def _or(self, x: _Dnf, y: _Dnf) -> _Dnf:
        return self._irredundant(x | y)

    def _and(self, x: _Dnf, y: _Dnf) -> _Dnf:
        self._spend(len(x) * len(y))
        return self._irredundant(a | b for a in x for b in y)

    def _node(self, op: str, children: tuple[int, ...] = (), name: str = "") -> int:
        key = (op, children, name)
        if key not in self._ids:
            self._ids[key] = len(self.nodes)
            self.nodes.append(key)
        return self._ids[key]

    def _nnf(self, f: Formula, negated: bool) -> int:
        """The node of f (of !f when ``negated``) in negation normal form; memoised on (subformula, polarity), so
        that ``<->``, which reads both polarities of both sides, costs linear time, not doubling per level."""
        key = (id(f), negated)
        if key in self._polarities:
            return self._polarities[key]
        op, args = f.op, f.args
        if op in ("true", "false"):
            node = self._node("true" if (op == "true") != negated else "false")
        elif op == "ap":
            node = self._node("!ap" if negated else "ap", (), f.name)
        elif op == "!":
            node = self._nnf(args[0], not negated)
        elif op == "->":  # f -> g = !f | g; its negation f & !g
            node = self._node("&" if negated else "|", (self._nnf(args[0], not negated), self._nnf(args[1], negated)))
        elif op == "<->":  # (f & g) | (!f & !g); its negation (f & !g) | (!f & g)
            (_, g1), pos, neg = args, self._nnf(args[0], False), self._nnf(args[0], True)
            g_pos, g_neg = (
                (self._nnf(g1, True), self._nnf(g1, False)) if negated else (self._nnf(g1, False), self._nnf(g1, True))
            )
            node = self._node("|", (self._node("&", (pos, g_pos)), self._node("&", (neg, g_neg))))
        elif op in _DUAL:
            node = self._node(_DUAL[op] if negated else op, tuple(self._nnf(a, negated) for a in args))
        else:
            raise InvalidFormula(f"unknown LTLf operator {op!r}")
        self._polarities[key] = node
        return node

    def prog(self, node: int, letter: frozenset) -> _Dnf:
        """prog(node, letter) as an irredundant DNF of S/W atoms (module docstring)."""
        key = (node, letter)
        if key in self._memo:
            return self._memo[key]
        self._spend(PROGRESSION_COST)
        op, children, name = self.nodes[node]
        if op == "true":
            out = _TRUE
        elif op == "false":
            out = _FALSE
        elif op in ("ap", "!ap"):
            out = _TRUE if (name in letter) == (op == "ap") else _FALSE
        elif op == "&":
            out = self._and(self.prog(children[0], letter), self.prog(children[1], letter))
        elif op == "|":
            out = self._or(self.prog(children[0], letter), self.prog(children[1], letter))
        elif op in ("X", "WX"):
            out = frozenset({frozenset({2 * children[0] + (op == "X")})})
        elif op in ("U", "F"):
            now = self.prog(children[-1], letter)
            keep = _TRUE if op == "F" else self.prog(children[0], letter)
            out = self._or(now, self._and(keep, frozenset({frozenset({2 * node + 1})})))
        else:  # R, G
            now = self.prog(children[-1], letter)
            keep = _FALSE if op == "G" else self.prog(children[0], letter)
            out = self._and(now, self._or(keep, frozenset({frozenset({2 * node})})))
        self._memo[key] = out
        return out

    def step(self, state: _Dnf, letter: frozenset) -> _Dnf:
        """The state after reading ``letter``: every atom replaced by the progression of its formula."""
        self.states_seen.add(state)
        self._spend(len(state))
        out = _FALSE
        for term in state:
            conjunction = _TRUE
            for atom in term:
                conjunction = self._and(conjunction, self.prog(atom // 2, letter))
                if not conjunction:
                    break
            out = self._or(out, conjunction)
        return out


def _accepts(state: _Dnf) -> bool:
    """The trace may end here: some term has only weak atoms."""
    return any(all(a % 2 == 0 for a in term) for term in state)


def ltlf_table(formula: Formula | str, propositions: Sequence[str] | None = None) -> TransitionTable:
    """The minimal transition table of ``formula`` over the letters of its own propositions (sorted), with
    ``outputs[q] = (accepting, False)`` (see the module docstring)."""
    formula = as_formula(formula, propositions)
    props = tuple(sorted(formula.propositions))
    if len(props) > MAX_PROPOSITIONS:
        raise InvalidFormula(
            f"formula {str(formula)!r} uses {len(props)} propositions; the translation enumerates the 2^|P| "
            f"letters and accepts at most {MAX_PROPOSITIONS}"
        )
    alphabet = letters(props)
    progression = _Progression(formula)
    # each subformula is progressed through each letter at least once
    estimate = PROGRESSION_COST * len(progression.nodes) * len(alphabet)
    if estimate > MAX_WORK:
        raise InvalidFormula(
            f"formula {shown(str(formula))}: its translation would take too long: its {len(progression.nodes)} "
            f"subformulas progressed through the 2^{len(props)} = {len(alphabet):,} letters of its propositions "
            f"need at least {estimate:,} work units, over the budget of {MAX_WORK:,} "
            f"(exact.logic.ltlf.translate.MAX_WORK); "
            f"use fewer propositions or a smaller formula, or give the DFA itself (a model file's 'automaton')"
        )
    initial: _Dnf = frozenset({frozenset({2 * progression.root + 1})})  # S(phi)
    try:
        table = explored_table(
            initial,
            lambda state, k: progression.step(state, alphabet[k]),
            props,
            lambda state: (_accepts(state), False),
        )
    except _OverBudget:
        states = len(progression.states_seen)
        raise InvalidFormula(
            f"formula {shown(str(formula))}: its translation would take too long: it needs more than "
            f"{MAX_WORK:,} work units (exact.logic.ltlf.translate.MAX_WORK) after exploring {states:,} states over the "
            f"2^{len(props)} = {len(alphabet):,} letters of its propositions (at least {states * len(alphabet):,} "
            f"steps); use fewer propositions or a smaller formula, or give the DFA itself (a model file's 'automaton')"
        ) from None
    return minimal_table(table, ignore_empty_word=True)


def ltlf_dfa(formula: Formula | str, propositions: Sequence[str] | None = None) -> DFA:
    """The complete, minimal DFA over 2^AP of an LTLf formula (paper, Section II), by formula progression.

    ::

        delta(iota, sigma_0 ... sigma_n) in F   iff   sigma_0 ... sigma_n |= phi   (every non-empty trace)

    F_sec is empty. States are ``q0`` (iota), ``q1``, ... in breadth-first order (the construction:
    :mod:`exact.logic.ltlf.translate`).

    Parameters
    ----------
    formula : Formula or str
        The LTLf formula (grammar: :func:`exact.logic.ltlf.parse_formula`).
    propositions : sequence of str, optional
        AP, the model's; a formula proposition outside it is an error. By default the formula's, sorted.

    Returns
    -------
    DFA
        Complete and minimal, with F the states after the traces that satisfy ``formula``.

    Raises
    ------
    InvalidFormula
        For a syntax error or an unknown proposition (with its position), more than :data:`MAX_PROPOSITIONS`
        propositions, or a translation over the :data:`MAX_WORK` budget.

    Examples
    --------
    >>> from exact.logic.ltlf import ltlf_dfa
    >>> dfa = ltlf_dfa("F goal")
    >>> dfa.states, sorted(dfa.final), dfa.propositions
    (('q0', 'q1'), ['q1'], ('goal',))
    >>> dfa.states[dfa.run([set(), {"goal"}, set()])]
    'q1'
    """
    return dfa_from_table(ltlf_table(formula, propositions), propositions)


def task_secret_dfa(
    task: Formula | str, secret: Formula | str | None = None, propositions: Sequence[str] | None = None
) -> DFA:
    """One minimal DFA for a task formula and a secret formula (paper, Problem 1).

    ::

        delta(iota, w) in F  iff  w |= task,    delta(iota, w) in F_sec  iff  w |= secret   (w non-empty)

    The minimal product (:func:`exact.logic.dfa_tables.product_dfa`) of the two :func:`ltlf_dfa`.

    Parameters
    ----------
    task : Formula or str
        The task formula (W_T = 1 iff the trace satisfies it).
    secret : Formula or str, optional
        The secret formula (Z_T = 1 iff the trace satisfies it); without one, F_sec is empty.
    propositions : sequence of str, optional
        AP, as for :func:`ltlf_dfa`.

    Returns
    -------
    DFA
        Complete and minimal, with the task's F and the secret's F_sec.

    Raises
    ------
    InvalidFormula
        As :func:`ltlf_dfa`, and when the two formulas together read more than :data:`MAX_PROPOSITIONS`
        propositions.

    Examples
    --------
    >>> from exact.logic.ltlf import task_secret_dfa
    >>> dfa = task_secret_dfa("F goal", "G !tau")
    >>> dfa.n_states, dfa.propositions
    (4, ('goal', 'tau'))
    >>> q = dfa.run([set(), {"goal"}])  # reached the goal, never saw tau
    >>> dfa.states[q] in dfa.final, dfa.states[q] in dfa.secret
    (True, True)
    >>> q = dfa.run([{"tau"}, {"goal"}])
    >>> dfa.states[q] in dfa.final, dfa.states[q] in dfa.secret
    (True, False)
    """
    if secret is None:
        return ltlf_dfa(task, propositions)
    task, secret = as_formula(task, propositions), as_formula(secret, propositions)  # both read before any work
    read = task.propositions | secret.propositions
    if len(read) > MAX_PROPOSITIONS:  # the product enumerates the letters over both formulas' propositions
        raise InvalidFormula(
            f"the task and the secret use {len(read)} propositions together; their product enumerates the 2^|P| "
            f"letters and accepts at most {MAX_PROPOSITIONS}"
        )
    task_dfa = ltlf_dfa(task, propositions)
    secret_dfa = ltlf_dfa(secret, propositions)
    return product_dfa(task_dfa, secret_dfa)


def task_classes_dfa(
    task: Formula | str, classes: Sequence[Formula | str], propositions: Sequence[str] | None = None
) -> tuple[DFA, dict[str, tuple[str, ...]]]:
    """One minimal DFA for a task formula and a categorical secret given by k >= 2 LTLf formulas, one a class
    (docs/secrets.md): after every non-empty trace exactly one of them must hold (mutually exclusive and covering;
    otherwise :class:`InvalidFormula` gives a shortest trace where none or several hold). Returns the DFA (F = the
    task's states, F_sec = the first class's) and ``{class: DFA states}``, a partition of the DFA's states, each
    class named by its formula as written (iota, when no non-empty trace returns to it, is put in the first class:
    the product never reads it)."""
    if isinstance(classes, (str, Formula)) or len(classes) < 2:
        raise InvalidFormula("a categorical secret needs a list of at least two formulas, one a class")
    names = [text if isinstance(text, str) else str(text) for text in classes]
    if len(set(names)) < len(names):
        raise InvalidFormula(f"the secret formula {next(n for n in names if names.count(n) > 1)!r} is given twice")
    formulas = [as_formula(f, propositions) for f in (task, *classes)]  # all read before any work
    read = set().union(*(f.propositions for f in formulas))
    if len(read) > MAX_PROPOSITIONS:
        raise InvalidFormula(
            f"the task and the secret classes use {len(read)} propositions together; their product "
            f"enumerates the 2^|P| letters and accepts at most {MAX_PROPOSITIONS}"
        )
    props = tuple(sorted(read))
    tables = [table_over(ltlf_table(f, propositions), props) for f in formulas]
    table = explored_table(
        tuple(t.initial for t in tables),
        lambda state, k: tuple(t.successors[q][k] for t, q in zip(tables, state, strict=True)),
        props,
        lambda state: tuple(t.outputs[q][0] for t, q in zip(tables, state, strict=True)),
    )
    alphabet = letters(props)
    word: dict[int, tuple[int, ...]] = {}  # a shortest non-empty word to each state reached by one (breadth-first)
    queue: list[tuple[int, tuple[int, ...]]] = [(r, (k,)) for k, r in enumerate(table.successors[table.initial])]
    for q, w in queue:
        if q not in word:
            word[q] = w
            queue.extend((r, w + (k,)) for k, r in enumerate(table.successors[q]))
    outputs = []
    for q, (final, *holds) in enumerate(table.outputs):
        held = [names[c] for c, h in enumerate(holds) if h]
        if q in word and len(held) != 1:
            trace = " ".join("{" + ", ".join(sorted(alphabet[k])) + "}" for k in word[q])
            problem = (
                "none of the secret formulas holds"
                if not held
                else (f"the secret formulas {', '.join(map(repr, held))} all hold")
            )
            raise InvalidFormula(
                f"the secret classes are not mutually exclusive and covering: after the trace {trace}, {problem}"
            )
        outputs.append((final, names.index(held[0]) if len(held) == 1 else -1))
    minimal = minimal_table(replace(table, outputs=tuple(outputs)), ignore_empty_word=True)
    dfa = dfa_from_table(replace(minimal, outputs=tuple((f, c <= 0) for f, c in minimal.outputs)), propositions)
    partition = {
        name: tuple(q for q, (_, c) in zip(dfa.states, minimal.outputs, strict=True) if max(c, 0) == i)
        for i, name in enumerate(names)
    }
    return dfa, partition
