"""LTLf semantics on a finite, non-empty trace (De Giacomo and Vardi, 2013), evaluated directly.

For a trace pi = pi_0 ... pi_{n-1} (n >= 1, each pi_i a set of propositions) and a position 0 <= i < n:

    pi, i |= p          iff  p in pi_i
    pi, i |= X f        iff  i < n - 1 and pi, i + 1 |= f          (strong next)
    pi, i |= WX f       iff  i = n - 1 or pi, i + 1 |= f           (weak next)
    pi, i |= f U g      iff  pi, j |= g for some i <= j < n, and pi, k |= f for every i <= k < j
    pi, i |= f R g      iff  not (pi, i |= !f U !g)
    F f = true U f,  G f = !F !f,  and the Boolean operators as usual; pi |= f iff pi, 0 |= f.

This is the reference the translator (:mod:`exact.logic.ltlf.translate`) is tested against: it shares no code with it.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from functools import cache

from .syntax import Formula, InvalidFormula, as_formula


def satisfies(formula: Formula | str, trace: Sequence[Iterable[str]]) -> bool:
    """pi |= formula for a non-empty trace pi (a sequence of labels, each a collection of propositions)."""
    formula = as_formula(formula)
    if isinstance(trace, (str, bytes)):
        raise InvalidFormula(f"a trace must be a sequence of labels (sets of propositions); got {trace!r}")
    letters = tuple(frozenset({lab}) if isinstance(lab, str) else frozenset(lab) for lab in trace)
    if not letters:
        raise InvalidFormula("LTLf is interpreted on non-empty traces; the trace is empty")
    n = len(letters)

    @cache
    def at(f: Formula, i: int) -> bool:
        op, args = f.op, f.args
        if op == "true":
            return True
        if op == "false":
            return False
        if op == "ap":
            return f.name in letters[i]
        if op == "!":
            return not at(args[0], i)
        if op == "&":
            return at(args[0], i) and at(args[1], i)
        if op == "|":
            return at(args[0], i) or at(args[1], i)
        if op == "->":
            return (not at(args[0], i)) or at(args[1], i)
        if op == "<->":
            return at(args[0], i) == at(args[1], i)
        if op == "X":
            return i < n - 1 and at(args[0], i + 1)
        if op == "WX":
            return i == n - 1 or at(args[0], i + 1)
        if op == "U":
            for j in range(i, n):
                if at(args[1], j):
                    return True
                if not at(args[0], j):
                    return False
            return False
        if op == "R":  # not (!f U !g): g holds up to and including the first position where f holds, or to the end
            for j in range(i, n):
                if not at(args[1], j):
                    return False
                if at(args[0], j):
                    return True
            return True
        if op == "F":
            return any(at(args[0], j) for j in range(i, n))
        if op == "G":
            return all(at(args[0], j) for j in range(i, n))
        raise InvalidFormula(f"unknown LTLf operator {op!r}")

    return at(formula, 0)
