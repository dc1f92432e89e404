"""Numbers as the exports write them (:func:`probability_literal`), and the types of the exported rows.

The exports read the product's one table of probabilities, exact or in floats, by
:func:`exact.model.tables.tables_of`.
"""

from __future__ import annotations

from fractions import Fraction

#: A probability as the exports write it: a float, or an exact Fraction.
Number = float | Fraction
#: A sparse row of an exported object: ``((target id, probability), ...)``, targets increasing.
Row = tuple[tuple[int, Number], ...]
#: The labels of an exported object: label name -> the ids of the states that carry it.
Labels = dict[str, frozenset[int]]


def probability_literal(p: Number) -> str:
    """``p`` as PRISM and DRN write it: a Fraction as ``n/d`` (``n`` when d = 1), a float by its shortest repr,
    which reads back as the same double."""
    if isinstance(p, Fraction):
        return str(p.numerator) if p.denominator == 1 else f"{p.numerator}/{p.denominator}"
    return repr(float(p))


__all__ = ["Labels", "Number", "Row", "probability_literal"]
