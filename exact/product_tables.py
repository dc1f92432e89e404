"""The probabilities of a product POMDP as sparse rows, in floating point or in exact rational arithmetic: the one
table layout that the exports (:mod:`model_export`), the closed-loop step (:mod:`exact.closed_loop`) and the
brute-force oracle (:mod:`exact.testing.oracles`) read, that of :class:`exact.rational_tables.RationalProduct`:

    transition[a][v] = ((v2, Delta(v2 | v, a)), ...)    positive entries, v2 increasing
    emission[a][v]   = ((o, E(o | v, a)), ...)          positive entries, o increasing
    initial          = ((v, mu_0(v)), ...)              positive entries, v increasing

(product indices, paper Definition 4): a :class:`FloatTables` of floats (:func:`float_tables`), or a
``RationalProduct`` of Fractions, the exact twin of the product. Exact numbers come from where they are written:
a model file's fractions or the built-in example's own (``exact.rational.rational_product`` with
``RationalModel.from_spec`` or ``exact.examples.uav_ground_robot.rational_model``), or, for a product that has only
floats, from :func:`decimal_product`.

Reading floats as rationals (:func:`decimal_product`): a float x is read by the package's one rule,
:func:`exact.decimal_fractions.decimal_fraction`, the shortest decimal that reads back to x (0.9 is 9/10). A float
computed in floating point keeps its rounding error (0.9 * 0.1 = 0.09000000000000001 is 9000000000000001/10^17);
after reading, every row must sum to exactly 1 (``RationalProduct`` checks it, naming the row): a product whose
floats are not the decimals someone wrote (1/3, or 0.9 * 0.1) needs its fractions written in a model file
(``"1/3"``), or float arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from typing import Union

import numpy as np

from .decimal_fractions import decimal_fraction
from .product import ProductPOMDP
from .rational_tables import RationalProduct


#: A probability: a float, or an exact Fraction.
Number = Union[float, Fraction]


@dataclass(frozen=True, eq=False)
class FloatTables:
    """Sparse float rows of a product's Delta, E and mu_0 (layout in the module docstring)."""

    transition: tuple
    emission: tuple
    initial: tuple


#: Either kind of table.
Tables = Union[FloatTables, RationalProduct]


def is_exact(tables: Tables) -> bool:
    """Whether ``tables`` hold Fractions (a ``RationalProduct``)."""
    return isinstance(tables, RationalProduct)


def _csr_rows(matrix, convert) -> tuple:
    return tuple(
        tuple((int(j), convert(p)) for j, p in zip(matrix.indices[lo:hi], matrix.data[lo:hi]) if p > 0)
        for lo, hi in zip(matrix.indptr[:-1], matrix.indptr[1:])
    )


def _dense_rows(array: np.ndarray, convert) -> tuple:
    return tuple(tuple((int(j), convert(array[i, j])) for j in np.flatnonzero(array[i] > 0)) for i in range(len(array)))


def _rows(product: ProductPOMDP, convert) -> dict:
    return {
        "transition": tuple(_csr_rows(m, convert) for m in product.transition),
        "emission": tuple(_dense_rows(product.emission[a], convert) for a in range(product.n_actions)),
        "initial": tuple((int(v), convert(product.initial[v])) for v in np.flatnonzero(product.initial > 0)),
    }


def float_tables(product: ProductPOMDP) -> FloatTables:
    """The product's probabilities as floats, exactly as the engines use them."""
    return FloatTables(**_rows(product, float))


def decimal_product(product: ProductPOMDP) -> RationalProduct:
    """The exact twin of ``product`` with its floats read as decimals (module docstring); raises
    :class:`~exact.errors.InvalidModel` naming the first row that does not sum to exactly 1."""
    rows = _rows(product, decimal_fraction)
    return RationalProduct(
        states=product.states, actions=product.actions, observations=product.observations,
        transition=[[dict(row) for row in per_action] for per_action in rows["transition"]],
        emission=[[dict(row) for row in per_action] for per_action in rows["emission"]],
        initial=dict(rows["initial"]), final=tuple(product.final), secret=tuple(product.secret),
        origin=product.origin,
    )


__all__ = ["FloatTables", "Number", "Tables", "decimal_product", "float_tables", "is_exact"]
