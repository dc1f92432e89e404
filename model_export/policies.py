"""Action probabilities psi(a | x) of a finite-state controller, checked, in floating point or exact arithmetic.

An export closes the loop with a fixed table ``rows[x][i]`` = psi(a_i | x), row x = memory state, column i = the
controller's i-th action (``controller.actions[i]``). A table whose entries are all rational (``Fraction`` or
``int``) is exact and must have rows summing to exactly 1; any other table is read as floats and must have rows
summing to 1 within :data:`exact.model.ROW_SUM_TOLERANCE`. A softmax with parameters theta is rational only where a
row of theta is constant (the row is then uniform, 1/|A|), which covers theta = 0, the optimizer's start.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from exact.model import ROW_SUM_TOLERANCE
from exact.policy import FiniteStateController, SoftmaxController

from .errors import InvalidPolicy, NotRational


@dataclass(frozen=True, eq=False)
class ActionProbabilities:
    """psi(a_i | x) = ``rows[x][i]``, checked by :func:`check_policy`; ``exact`` when every entry is a Fraction."""

    rows: tuple
    exact: bool


def _is_rational(p) -> bool:
    return isinstance(p, numbers.Rational) and not isinstance(p, bool)


def check_policy(controller: FiniteStateController, table) -> ActionProbabilities:
    """The table ``table[x][i]`` = psi(a_i | x) checked against ``controller``: one row per memory state, one entry
    per controller action, entries non-negative and finite, rows summing to 1 (exactly, for a rational table).

    Raises :class:`InvalidPolicy` naming the memory state (and action) at fault.
    """
    names = getattr(controller, "memory_names", None) or tuple(range(controller.n_memory))
    try:
        rows = [list(row) for row in table]
    except TypeError:
        raise InvalidPolicy(f"action probabilities must be a table of rows (memory states x actions); got "
                            f"{type(table).__name__}") from None
    width = len(controller.actions)
    if len(rows) != controller.n_memory or any(len(row) != width for row in rows):
        shape = (len(rows), sorted({len(row) for row in rows}))
        raise InvalidPolicy(f"action probabilities have {shape[0]} rows of lengths {shape[1]}; this controller needs "
                            f"{controller.n_memory} rows (memory states) of {width} entries (actions)")
    exact = all(_is_rational(p) for row in rows for p in row)
    checked = []
    for x, row in enumerate(rows):
        try:
            row = [Fraction(p) for p in row] if exact else [float(p) for p in row]
        except (TypeError, ValueError):
            raise InvalidPolicy(f"action probabilities of memory {names[x]!r} must be numbers; got {row!r}") from None
        for i, p in enumerate(row):
            if not math.isfinite(p) or p < 0:
                raise InvalidPolicy(f"psi({controller.actions[i]!r} | memory {names[x]!r}) is {p} (must be a finite "
                                    f"number >= 0)")
        total = sum(row)
        if (total != 1) if exact else not abs(total - 1.0) <= ROW_SUM_TOLERANCE:
            target = "exactly 1" if exact else f"1 within {ROW_SUM_TOLERANCE}"
            raise InvalidPolicy(f"the action probabilities of memory {names[x]!r} sum to {total} (must be {target})")
        checked.append(tuple(row))
    return ActionProbabilities(rows=tuple(checked), exact=exact)


def uniform_policy(controller: FiniteStateController) -> ActionProbabilities:
    """psi(a | x) = 1/|A| exactly, for every memory state: the softmax at theta = 0."""
    share = Fraction(1, len(controller.actions))
    return check_policy(controller, [[share] * len(controller.actions)] * controller.n_memory)


def softmax_policy(controller: SoftmaxController, theta: np.ndarray | None, *, exact: bool = False) -> ActionProbabilities:
    """psi_theta(a | x) of a softmax controller (theta None = 0). ``exact=True`` asks for Fractions, which exist only
    when every row of theta is constant (psi uniform); otherwise :class:`NotRational` names the first row that is not."""
    if theta is None:
        theta = controller.zero_parameters()
    theta = controller.check_parameters(theta)
    if not exact:
        return check_policy(controller, controller.action_probabilities(theta))
    varying = np.flatnonzero(theta.max(axis=1) != theta.min(axis=1))
    if varying.size:
        x = int(varying[0])
        raise NotRational(f"theta row {x} (memory {controller.memory_names[x]!r}) is not constant, so its softmax "
                          f"probabilities are not rational in general; use float arithmetic, or give the action "
                          f"probabilities as Fractions")
    return uniform_policy(controller)
