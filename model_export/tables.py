"""The probabilities of a product POMDP as sparse rows, in floating point or in exact rational arithmetic.

Every export, and the exact forward pass over an induced chain, reads the product through one
:class:`ProbabilityTables`:

    transition[a][v] = ((v2, Delta(v2 | v, a)), ...)    positive entries, v2 increasing
    emission[a][v]   = ((o, E(o | v, a)), ...)          positive entries, o increasing
    initial          = ((v, mu_0(v)), ...)              positive entries, v increasing

(product indices, paper Definition 3), every probability a float (:func:`float_tables`) or a
:class:`fractions.Fraction` (:func:`rational_tables`).

Reading floats as rationals: a float x of the model is read as the decimal it stands for, the decimal of at most
:data:`DECIMAL_DIGITS` = 15 significant digits nearest to it, ``Fraction(format(x, ".15g"))``
(:func:`decimal_fraction`). Every decimal of at most 15 significant digits survives a round trip through a double
(DBL_DIG = 15), so 0.9 is read as 9/10, and the products the paper's example computes in floating point, such as
0.9 * 0.1 = 0.09000000000000001, are read as the decimals they stand for (9/100). The shortest round-trip repr would
keep the rounding error (9000000000000001/10^17) and the row would no longer sum to 1. After reading, every row must
sum to exactly 1, otherwise :class:`~model_export.errors.NotRational` names the row: a model whose floats are not
short decimals (1/3, say) needs a model file that writes the fraction ``"1/3"``, or float arithmetic. A JSON model
file keeps its exact fractions (:class:`exact.io.ModelSpec`); ``rational_tables(product, spec)`` takes them from
there through ``product.origin``.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from typing import Union

import numpy as np

from exact.io import ModelSpec
from exact.product import ProductPOMDP

from .errors import ExportError, NotRational

#: A probability: a float, or an exact Fraction.
Number = Union[float, Fraction]
#: Significant digits of the decimal a float is read as (DBL_DIG: every such decimal round-trips through a double).
DECIMAL_DIGITS = 15
#: Largest difference allowed between a model file's fraction and the product's float built from it.
SPEC_MATCH_TOLERANCE = 1e-12


def decimal_fraction(x: float) -> Fraction:
    """The decimal of at most 15 significant digits nearest to ``x``, as a Fraction (module docstring)."""
    return Fraction(format(float(x), f".{DECIMAL_DIGITS}g"))


@dataclass(frozen=True, eq=False)
class ProbabilityTables:
    """Sparse rows of a product's Delta, E and mu_0 (index order in the module docstring); ``exact`` is True when
    every probability is a Fraction."""

    transition: tuple
    emission: tuple
    initial: tuple
    exact: bool


def _csr_rows(matrix, convert) -> tuple:
    return tuple(
        tuple((int(j), convert(p)) for j, p in zip(matrix.indices[lo:hi], matrix.data[lo:hi]) if p > 0)
        for lo, hi in zip(matrix.indptr[:-1], matrix.indptr[1:])
    )


def _dense_rows(array: np.ndarray, convert) -> tuple:
    return tuple(tuple((int(j), convert(array[i, j])) for j in np.flatnonzero(array[i] > 0)) for i in range(len(array)))


def float_tables(product: ProductPOMDP) -> ProbabilityTables:
    """The product's probabilities as floats, exactly as the engine uses them."""
    return ProbabilityTables(
        transition=tuple(_csr_rows(m, float) for m in product.transition),
        emission=tuple(_dense_rows(product.emission[a], float) for a in range(product.n_actions)),
        initial=tuple((int(v), float(product.initial[v])) for v in np.flatnonzero(product.initial > 0)),
        exact=False,
    )


def rational_tables(product: ProductPOMDP, spec: ModelSpec | None = None) -> ProbabilityTables:
    """The product's probabilities as Fractions: its floats read as decimals, or, with ``spec`` (the model file the
    product was built from by :func:`exact.product.build_product`), the file's own fractions.

    Raises :class:`NotRational` naming the first row that does not sum to exactly 1, and :class:`ExportError` when
    ``spec`` does not describe ``product``.
    """
    if spec is None:
        tables = ProbabilityTables(
            transition=tuple(_csr_rows(m, decimal_fraction) for m in product.transition),
            emission=tuple(_dense_rows(product.emission[a], decimal_fraction) for a in range(product.n_actions)),
            initial=tuple((int(v), decimal_fraction(product.initial[v])) for v in np.flatnonzero(product.initial > 0)),
            exact=True,
        )
        how = "read as decimals of at most 15 significant digits"
    else:
        tables = _spec_tables(product, spec)
        how = f"as written in {spec.source}"
    _check_sums(product, tables, how)
    return tables


def _spec_tables(product: ProductPOMDP, spec: ModelSpec) -> ProbabilityTables:
    """Fractions from the model file through ``origin[v] = (s, q)``; each is checked against the product's float."""
    if tuple(spec.actions) != product.actions or tuple(spec.observations) != product.observations:
        raise ExportError(f"the model file {spec.source} does not describe this product (actions or observations differ)")
    model_state = []
    for v, pair in enumerate(product.origin):
        if pair is None:
            raise ExportError(
                f"product state {product.states[v]!r} has no model state, so its probabilities cannot be taken from "
                f"{spec.source}; build the product with exact.product.build_product"
            )
        model_state.append(spec.states[pair[0]])

    def matched(value: Fraction | None, approx: float, where: str) -> Fraction:
        if value is None or abs(float(value) - approx) > SPEC_MATCH_TOLERANCE:
            raise ExportError(f"the model file {spec.source} does not describe this product: {where} is {approx!r} in "
                              f"the product and {value} in the file")
        return value

    transition, emission = [], []
    for a, name in enumerate(product.actions):
        rows = _csr_rows(product.transition[a], float)
        transition.append(tuple(
            tuple((v2, matched(spec.transitions[name][model_state[v]].get(model_state[v2]), p,
                             f"P({product.states[v2]!r} | {product.states[v]!r}, {name!r})")) for v2, p in row)
            for v, row in enumerate(rows)
        ))
        rows = _dense_rows(product.emission[a], float)
        emission.append(tuple(
            tuple((o, matched(spec.emissions[name][model_state[v]].get(product.observations[o]), p,
                            f"E({product.observations[o]!r} | {product.states[v]!r}, {name!r})")) for o, p in row)
            for v, row in enumerate(rows)
        ))
    initial = tuple(
        (int(v), matched(spec.initial.get(model_state[v]), float(product.initial[v]), f"mu_0({product.states[v]!r})"))
        for v in np.flatnonzero(product.initial > 0)
    )
    return ProbabilityTables(transition=tuple(transition), emission=tuple(emission), initial=initial, exact=True)


def _check_sums(product: ProductPOMDP, tables: ProbabilityTables, how: str) -> None:
    """Every row of ``tables`` sums to exactly 1, or :class:`NotRational` names the first that does not."""

    def check(row, what: str) -> None:
        total = sum(p for _, p in row)
        if total != 1:
            raise NotRational(
                f"{what} {how} sums to {total} = 1 - {1 - total}, not exactly 1; exact arithmetic needs rational "
                f"probabilities (write fractions such as \"1/3\" in a model file), or use float arithmetic"
            )

    for a, name in enumerate(product.actions):
        for v, state in enumerate(product.states):
            check(tables.transition[a][v], f"transition row Delta(.|v={state!r}, a={name!r})")
            check(tables.emission[a][v], f"emission row E(.|v={state!r}, a={name!r})")
    check(tables.initial, "initial distribution mu_0")


def probability_literal(p: Number) -> str:
    """``p`` as PRISM and DRN write it: a Fraction as ``n/d`` (``n`` when d = 1), a float by its shortest repr,
    which reads back as the same double."""
    if isinstance(p, Fraction):
        return str(p.numerator) if p.denominator == 1 else f"{p.numerator}/{p.denominator}"
    return repr(float(p))
