"""Tables as the exports use them: the product's one table of probabilities (:mod:`exact.tables`), exact or in
floats (:func:`product_tables`), and numbers as PRISM and DRN write them (:func:`probability_literal`).
"""

from __future__ import annotations

from fractions import Fraction

from typing import Union

from exact.product import ProductPOMDP
from exact.tables import Tables, float_tables

from .errors import ExportError

#: A probability as the exports write it: a float, or an exact Fraction.
Number = Union[float, Fraction]


def product_tables(product: ProductPOMDP, exact: bool) -> Tables:
    """The product's exact numbers (``product.exact``) when ``exact``, else its floats as rows."""
    if not exact:
        return float_tables(product)
    if product.exact is None:
        raise ExportError("an exact export needs the product's exact numbers, and this product has none "
                          "(product.exact is None): build it from exact ones, or read its floats as decimals with "
                          "exact.product.decimal_product(product)")
    return product.exact


def probability_literal(p: Number) -> str:
    """``p`` as PRISM and DRN write it: a Fraction as ``n/d`` (``n`` when d = 1), a float by its shortest repr,
    which reads back as the same double."""
    if isinstance(p, Fraction):
        return str(p.numerator) if p.denominator == 1 else f"{p.numerator}/{p.denominator}"
    return repr(float(p))


__all__ = ["Number", "probability_literal", "product_tables"]
