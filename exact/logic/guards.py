"""The guard language of DFA transitions: propositional formulas over AP, or explicit sets of labels.

A guard is either a formula string such as ``"p & !tau"`` or an explicit collection of labels (each label a
collection of proposition names; ``[[]]`` is the empty label). Formula syntax, loosest binding first:

    ``<->``  (equivalence)   ``->`` (implication, right-associative)   ``|``   ``&``   ``!`` or ``~`` (negation)
    atoms: proposition names (letters, digits, ``_``), ``true``, ``false``, parentheses.

This is the propositional grammar of :mod:`exact.logic._grammar`, parsed by the one parser LTLf's grammar
extends: a guard is an LTLf formula without temporal operators, and LTLf's operator words (``X``, ``F``, ...) are
proposition names in a guard. Guards are parsed without recursion (operator precedence) and may nest at most
:data:`~exact._validation.MAX_NESTING` levels deep (a chain of ``&``, or of ``|``, is one level); a compiled
:class:`Guard` is evaluated without recursion too, on one label or on every letter of 2^P at once.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import sympy
from numpy.typing import NDArray
from sympy.logic.boolalg import And, Equivalent, Implies, Not, Or

from .._validation import MAX_NESTING, shown
from ..errors import InvalidAutomaton
from ._grammar import PROPOSITIONAL, fold_postfix, parse_postfix, unknown_propositions

#: A guard's value: a bool on one label, a boolean array on many letters at once.
_Truth = TypeVar("_Truth", bool, NDArray[np.bool_])

#: What a syntax error of each kind (:data:`exact.logic._grammar.SYNTAX_ERRORS`) says was expected.
_EXPECTED = {
    "operand": "a proposition, 'true', 'false', '!' or '('",
    "closing": "')'",
    "operator": "an operator or the end of the guard",
}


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
        return self._run(
            lambda name: bit[name] if name in bit else np.full(codes.size, fixed[name]),
            lambda value: np.full(codes.size, value),
        )

    def holds(self, label: frozenset[str]) -> bool:
        """The guard's value on one label (a set of propositions)."""
        if self.labels is not None:
            return frozenset(label) & frozenset(self.over) in self.labels
        return bool(self._run(lambda name: name in label, lambda value: value))

    def _run(self, atom: Callable[[str], _Truth], constant: Callable[[bool], _Truth]) -> _Truth:
        """The guard's value with ``atom(name)`` for a proposition and ``constant(value)`` for true and false:
        bools on one label, boolean arrays on many letters at once."""

        def leaf(item: tuple[str, ...]) -> _Truth:
            return atom(item[1]) if item[0] == "ap" else constant(item[0] == "true")

        def node(op: str, args: tuple[_Truth, ...]) -> _Truth:
            if op == "!":
                return ~args[0] if isinstance(args[0], np.ndarray) else not args[0]
            left, right = args
            if op == "&":
                return left & right
            if op == "|":
                return left | right
            if op == "->":
                return ~left | right if isinstance(left, np.ndarray) else (not left) or right
            return left == right

        return fold_postfix(self.program, PROPOSITIONAL, leaf, node)

    def expression(self) -> sympy.Basic:
        """The guard as a sympy boolean expression (built without recursion)."""
        if self.labels is not None:
            return label_set_guard(self.labels, self.over)
        return fold_postfix(self.program, PROPOSITIONAL, _sympy_atom, lambda op, args: _SYMPY[op](*args))


_SYMPY = {"!": Not, "&": And, "|": Or, "->": Implies, "<->": Equivalent}


def _sympy_atom(item: tuple[str, ...]) -> sympy.Basic:
    return sympy.Symbol(item[1]) if item[0] == "ap" else {"true": sympy.true, "false": sympy.false}[item[0]]


def compile_guard(text: str, propositions: Sequence[str] | None = None) -> Guard:
    """Parse a propositional guard such as ``"p & !tau"`` (grammar in the module docstring) into a :class:`Guard`.

    The parser is iterative (operator precedence, :func:`exact.logic._grammar.parse_postfix` with the
    propositional grammar), so no guard can exhaust Python's stack; a guard nesting deeper than
    :data:`~exact._validation.MAX_NESTING` levels is refused (a chain of ``&``, or of ``|``, is one level). Raises
    :class:`InvalidAutomaton` with the position of a syntax error, or, for a guard without one, naming its first
    proposition that is not in ``propositions`` (when given).
    """
    if not isinstance(text, str):
        raise InvalidAutomaton(f"a guard must be a string; got {type(text).__name__} {shown(text)}")
    head = f"guard {shown(text)}"

    def error(kind: str, tok: str, at: int) -> InvalidAutomaton:
        if kind == "character":
            return InvalidAutomaton(f"{head}: unexpected character {tok!r} at position {at}")
        if kind == "nesting":
            return InvalidAutomaton(f"{head}: nests deeper than {MAX_NESTING} levels (the most a guard may have)")
        return InvalidAutomaton(f"{head}: expected {_EXPECTED[kind]} at position {at}, found {tok!r}")

    postfix = parse_postfix(text, PROPOSITIONAL, error)
    unknown = unknown_propositions(postfix, propositions) if propositions is not None else []
    if unknown:
        raise InvalidAutomaton(
            f"{head}: unknown proposition {unknown[0][0]!r} (declared: {', '.join(propositions or ()) or 'none'})"
        )
    program = tuple(item for item, _ in postfix)
    return Guard(text=text, propositions=frozenset(item[1] for item in program if item[0] == "ap"), program=program)


def parse_guard(text: str, propositions: Sequence[str] | None = None) -> sympy.Basic:
    """Parse a propositional guard such as ``"p & !tau"`` into a sympy boolean expression.

    Grammar, loosest binding first (:mod:`exact.logic.guards`)::

        <->   ->  (right-associative)   |   &   ! or ~   atoms: propositions, true, false, ( ... )

    Parsed without recursion (:func:`compile_guard`), then built by :meth:`Guard.expression`.

    Parameters
    ----------
    text : str
        The guard.
    propositions : sequence of str, optional
        AP; when given, a proposition outside it is refused.

    Returns
    -------
    sympy.Basic
        The guard as a sympy boolean expression.

    Raises
    ------
    InvalidAutomaton
        With the position of a syntax error, for nesting deeper than
        :data:`~exact._validation.MAX_NESTING` levels, or naming an unknown proposition.

    Examples
    --------
    >>> from exact import parse_guard
    >>> parse_guard("p & !tau")
    p & ~tau
    >>> parse_guard("p -> q | r")
    Implies(p, q | r)
    >>> parse_guard("p & q", ["p"])
    Traceback (most recent call last):
    ...
    exact.errors.InvalidAutomaton: guard 'p & q': unknown proposition 'q' (declared: p)
    """
    return compile_guard(text, propositions).expression()


def as_labels(guard: object, where: str = "label-set guard") -> tuple[frozenset[str], ...]:
    """A label-set guard as a tuple of labels (frozensets of proposition names); rejects what is not one."""
    if isinstance(guard, (str, bytes)) or not isinstance(guard, Iterable):
        raise InvalidAutomaton(f"{where}: guard {guard!r} is neither a formula string nor a collection of labels")
    labels = []
    for lab in guard:
        if isinstance(lab, (str, bytes)):
            raise InvalidAutomaton(
                f"{where}: label {lab!r} is a string; write each label as a collection of proposition names, "
                f"e.g. [[{lab!r}]] for the label {{{lab!s}}} or [[]] for the empty label"
            )
        labels.append(as_label(lab, where))
    return tuple(labels)


def labels_text(labels: Sequence[frozenset[str]]) -> str:
    """A label-set guard's text in messages: ``labels [['p'], []]``."""
    return "labels " + str(sorted(sorted(lab) for lab in labels))


def label_set_guard(labels: Iterable[Iterable[str]], propositions: Sequence[str]) -> sympy.Basic:
    """The guard true exactly on the given labels (each a set of propositions) over 2^AP."""
    return Or(
        *[
            And(*[sympy.Symbol(p) if p in lab else Not(sympy.Symbol(p)) for p in propositions])
            for lab in _declared_labels(labels, propositions)
        ]
    )


def _declared_labels(given: object, propositions: Sequence[str]) -> tuple[frozenset[str], ...]:
    """:func:`as_labels`, refusing a label with a proposition outside ``propositions``."""
    labels = as_labels(given)
    for lab in labels:
        unknown = sorted(lab - set(propositions))
        if unknown:
            raise InvalidAutomaton(
                f"label set {sorted(lab)} uses unknown proposition {unknown[0]!r} "
                f"(declared: {', '.join(propositions) or 'none'})"
            )
    return labels


def name_set(value: object, what: str, kind: str) -> frozenset[str]:
    """A collection of names (F, F_sec, or a label) as a frozenset of strings; a plain string is one name."""
    if isinstance(value, str):
        return frozenset({value})
    if not isinstance(value, Iterable):
        raise InvalidAutomaton(f"{what} must be a {kind} name or a collection of {kind} names; got {value!r}")
    return frozenset(str(n) for n in value)


def as_label(label: object, where: str) -> frozenset[str]:
    """One letter of 2^AP as a frozenset; a plain string is one proposition name."""
    return name_set(label, f"{where}: label", "proposition")


def label_guard(given: object, propositions: Sequence[str]) -> Guard:
    """The :class:`Guard` true exactly on the given labels over 2^``propositions``."""
    labels = _declared_labels(given, propositions)
    return Guard(
        text=labels_text(labels),
        propositions=frozenset(propositions),
        labels=frozenset(labels),
        over=tuple(propositions),
    )


__all__ = [
    "Guard",
    "as_label",
    "as_labels",
    "compile_guard",
    "label_guard",
    "label_set_guard",
    "labels_text",
    "name_set",
    "parse_guard",
]
