"""The guard language of DFA transitions: propositional formulas over AP, or explicit sets of labels.

A guard is either a formula string such as ``"p & !tau"`` or an explicit collection of labels (each label a
collection of proposition names; ``[[]]`` is the empty label). Formula syntax, loosest binding first:

    ``<->``  (equivalence)   ``->`` (implication, right-associative)   ``|``   ``&``   ``!`` or ``~`` (negation)
    atoms: proposition names (letters, digits, ``_``), ``true``, ``false``, parentheses.

The tokens, the proposition pattern and the Boolean operators' binding levels are the LTLf parser's
(:mod:`exact.formula_tokens`): a guard is an LTLf formula without temporal operators. Guards are parsed without
recursion (operator precedence) and may nest at most :data:`~exact.validation.MAX_NESTING` levels deep; a compiled
:class:`Guard` is evaluated without recursion too, on one label or on every letter of 2^P at once.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import sympy
from sympy.logic.boolalg import And, Equivalent, Implies, Not, Or

from .errors import InvalidAutomaton
from .formula_tokens import BOOLEAN_OPERATORS, PROPOSITION, tokenize
from .validation import MAX_NESTING, shown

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
    tokens = tokenize(text, lambda pos: InvalidAutomaton(f"{head}: unexpected character {text[pos]!r} at position "
                                                         f"{pos}"))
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
            elif PROPOSITION.fullmatch(tok):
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
        if tok in BOOLEAN_OPERATORS:
            level, right = BOOLEAN_OPERATORS[tok]
            while pending and pending[-1][0] != "(":
                top = pending[-1][0]
                top_level = 5 if top == "!" else BOOLEAN_OPERATORS[top][0]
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


def as_labels(guard, where: str = "label-set guard") -> tuple[frozenset, ...]:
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
        labels.append(as_label(lab, where))
    return tuple(labels)


def labels_text(labels: Sequence[frozenset]) -> str:
    return "labels " + str(sorted(sorted(lab) for lab in labels))


def label_set_guard(labels: Iterable[Iterable[str]], propositions: Sequence[str]) -> sympy.Basic:
    """The guard true exactly on the given labels (each a set of propositions) over 2^AP."""
    terms = []
    for lab in as_labels(labels):
        unknown = sorted(lab - set(propositions))
        if unknown:
            raise InvalidAutomaton(
                f"label set {sorted(lab)} uses unknown proposition {unknown[0]!r} "
                f"(declared: {', '.join(propositions) or 'none'})"
            )
        terms.append(And(*[sympy.Symbol(p) if p in lab else Not(sympy.Symbol(p)) for p in propositions]))
    return Or(*terms)


def name_set(value, what: str, kind: str) -> frozenset:
    """A collection of names (F, F_sec, or a label) as a frozenset of strings; a plain string is one name."""
    if isinstance(value, str):
        return frozenset({value})
    if not isinstance(value, Iterable):
        raise InvalidAutomaton(f"{what} must be a {kind} name or a collection of {kind} names; got {value!r}")
    return frozenset(str(n) for n in value)


def as_label(label, where: str) -> frozenset:
    """One letter of 2^AP as a frozenset; a plain string is one proposition name."""
    return name_set(label, f"{where}: label", "proposition")


def label_guard(labels, propositions: Sequence[str]) -> Guard:
    """The :class:`Guard` true exactly on the given labels over 2^``propositions``."""
    labels = as_labels(labels)
    for lab in labels:
        unknown = sorted(lab - set(propositions))
        if unknown:
            raise InvalidAutomaton(
                f"label set {sorted(lab)} uses unknown proposition {unknown[0]!r} "
                f"(declared: {', '.join(propositions) or 'none'})"
            )
    return Guard(text=labels_text(labels), propositions=frozenset(propositions), labels=frozenset(labels),
                 over=tuple(propositions))


__all__ = ["Guard", "as_label", "as_labels", "compile_guard", "label_guard", "label_set_guard", "labels_text",
           "name_set", "parse_guard"]
