"""The one rule that turns a float into a Fraction: the shortest decimal that reads back to the float.

    decimal_fraction(x) = Fraction(repr(x))

Why this rule: a float the package is given stands for a decimal someone wrote (a model file's ``0.1``, ``--alpha
0.1``, a Python literal), and ``repr`` gives back the shortest decimal that reads to the same float. Every decimal
of at most 15 significant digits survives the trip through a double (DBL_DIG = 15), and no shorter decimal reads to
the same float, so a user's ``0.1`` becomes 1/10 and ``0.123456789012345`` itself; a decimal of 16 or 17 digits is
kept as far as the float can tell it apart. Rounding to a fixed number of digits instead (``format(x, ".15g")``)
would turn a written ``0.1234567890123456`` into another number, silently.

What the rule does not do: guess the decimal behind a float *computed* in floating point. 0.9 * 0.1 is
0.09000000000000001 and stays 9000000000000001/10^17, so a row built that way does not sum to exactly 1 and exact
arithmetic refuses it, naming the row, rather than repairing it. Exact numbers are carried forward from where they
are written (a model file's fractions, the built-in example's), never recovered from floats by rounding.
"""

from __future__ import annotations

import math
from fractions import Fraction

from ..errors import InvalidArgument


def decimal_fraction(x: float) -> Fraction:
    """The shortest decimal that reads back to the float ``x``, as a Fraction (module docstring); ``x`` must be
    finite."""
    x = float(x)
    if not math.isfinite(x):
        raise InvalidArgument(f"a non-finite float ({x!r}) has no exact value")
    return Fraction(repr(x))


__all__ = ["decimal_fraction"]
