"""Tables as the exports use them: the product's sparse rows (:mod:`exact.product_tables`, re-exported here), the
check that rational tables belong to the product (:func:`product_tables`), and numbers as PRISM and DRN write them
(:func:`probability_literal`).
"""

from __future__ import annotations

from fractions import Fraction

from exact.product import ProductPOMDP
from exact.product_tables import FloatTables, Number, Tables, decimal_product, float_tables, is_exact

from .errors import ExportError

def product_tables(product: ProductPOMDP, tables: Tables | None) -> Tables:
    """``tables``, or the product's floats when None; rational tables of another product (other states) are
    refused."""
    if tables is None:
        return float_tables(product)
    if is_exact(tables) and tables.states != product.states:
        raise ExportError("the rational tables are not those of this product (their states differ)")
    return tables


def probability_literal(p: Number) -> str:
    """``p`` as PRISM and DRN write it: a Fraction as ``n/d`` (``n`` when d = 1), a float by its shortest repr,
    which reads back as the same double."""
    if isinstance(p, Fraction):
        return str(p.numerator) if p.denominator == 1 else f"{p.numerator}/{p.denominator}"
    return repr(float(p))


__all__ = ["FloatTables", "Number", "Tables", "decimal_product", "float_tables", "is_exact", "probability_literal",
           "product_tables"]
