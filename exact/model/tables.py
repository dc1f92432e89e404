"""The one table of a POMDP's probabilities, in floats or in exact Fractions: sparse rows per action and state, and
the initial distribution,

    transition[a][s] = ((s2, P(s2 | s, a)), ...)    positive entries, s2 increasing
    emission[a][s]   = ((o, E(o | s, a)), ...)      positive entries, o increasing
    initial          = ((s, mu_0(s)), ...)          positive entries, s increasing

over a labeled POMDP's states (paper, Definition 1) or a product's (Definition 4: v for s, Delta for P).

Where exact numbers come from: they are carried *forward* from where they are written, never recovered from floats.
A model file's fractions (:mod:`exact.io.model_file`), the built-in example's own numbers
(:mod:`exact.examples.uav_ground_robot`) and an imported model's (:mod:`exact.io`) become a :class:`Tables`
of Fractions (:func:`exact_tables`, which checks every row sums to exactly 1), which the
:class:`~exact.model.pomdp.LabeledPOMDP` keeps as ``exact``; :func:`~exact.model.product.build_product` maps its rows
along with the floats, so the product's ``exact`` is the exact image of the model's. Wherever a model or product
holds both, :func:`check_floats` has checked that each float is the nearest float to its Fraction, on the same
support (with no tolerance: the floats are the Fractions rounded once).

Floats: :func:`float_tables` reads a model's or product's arrays into rows, as the engines use them. Decimals:
:func:`decimal_tables` reads floats by the package's one float-to-Fraction rule
(:func:`decimal_fraction`, 0.1 is 1/10), for a product that has only floats; every row must
then sum to exactly 1, or it is refused naming the row.

Readers of the rows: the closed-loop step (:mod:`exact.engines.closed_loop`) and all that is built on it (the rational
engine, the exact optimum, the exports of :mod:`model_export`, the brute-force oracle); the symbolic mode. The
vectorised engines read the float arrays of :mod:`exact.model.pomdp` and :mod:`exact.model.product`, which
:func:`float_arrays` gives for a table.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from .._validation import check_names
from ..errors import ExactError, InvalidArgument, InvalidModel

if TYPE_CHECKING:
    from .pomdp import LabeledPOMDP, TabularPOMDP
    from .product import ProductPOMDP

#: A probability: an exact Fraction, or a float.
Number = Fraction | float
#: A sparse row: ``((index, number), ...)``, indices increasing, zeros left out.
Row = tuple[tuple[int, Number], ...]


class NotRational(InvalidModel):
    """Exact arithmetic was given a number that is not exact (a float, a sympy Float, a softmax probability)."""


@dataclass(frozen=True, eq=False)
class Tables:
    """The one table of a POMDP's probabilities: sparse rows of P (or Delta), E and mu_0, in floats or Fractions.

    ::

        transition[a][s] = ((s2, P(s2 | s, a)), ...),   emission[a][s] = ((o, E(o | s, a)), ...),
        initial = ((s, mu_0(s)), ...)                   (positive entries, indices increasing)

    Build exact tables with :func:`exact_tables`, float ones with :func:`float_tables`.

    Parameters
    ----------
    transition, emission : tuple
        Per action, one sparse row per state.
    initial : tuple
        The sparse row of mu_0.
    exact : bool
        Whether the numbers are Fractions.

    Examples
    --------
    >>> import exact
    >>> tables = exact.load_example("uav-ground-robot").product.exact
    >>> tables.exact, tables.one
    (True, Fraction(1, 1))
    >>> sum(p for _, p in tables.initial)
    Fraction(1, 1)
    """

    transition: tuple[tuple[Row, ...], ...]
    emission: tuple[tuple[Row, ...], ...]
    initial: Row
    exact: bool

    @property
    def one(self) -> Number:
        """The number 1 of these tables (``Fraction(1)`` or ``1.0``)."""
        return Fraction(1) if self.exact else 1.0


def exact_number(value: object, what: str, *, error: type[ExactError] | None = None) -> Fraction:
    """``value`` as a Fraction when it is a rational (Fraction, int, sympy Rational); a float or any other number
    raises ``error`` (default :class:`NotRational`, for a model's numbers; :class:`~exact.errors.InvalidArgument` for
    an argument) naming ``what``, so no rounding enters silently."""
    if type(value) is Fraction:  # the common case, already exact and immutable
        return value
    if isinstance(value, numbers.Rational) and not isinstance(value, bool):
        return Fraction(int(value.numerator), int(value.denominator))
    number = isinstance(value, numbers.Real) and not isinstance(value, bool)
    shown = f"the float {value}" if number else f"not a number: {value!r}"
    raise (error or NotRational)(
        f"{what} is {shown}; exact arithmetic takes exact numbers only (Fraction, int or sympy Rational; "
        f'"1/3" in a model file), so that no rounding enters silently'
    )


def decimal_fraction(x: float) -> Fraction:
    """The shortest decimal that reads back to the float ``x``, as a Fraction: the one float-to-Fraction rule.

    ::

        decimal_fraction(x) = Fraction(repr(x))

    A float the package is given stands for a decimal someone wrote (a model file's ``0.1``, ``--alpha 0.1``, a
    Python literal), and ``repr`` gives back the shortest decimal that reads to the same float. Every decimal of at
    most 15 significant digits survives the trip through a double (DBL_DIG = 15), and no shorter decimal reads to
    the same float, so a written ``0.1`` becomes 1/10 and ``0.123456789012345`` itself; a decimal of 16 or 17 digits
    is kept as far as the float can tell it apart. Rounding to a fixed number of digits instead
    (``format(x, ".15g")``) would turn a written ``0.1234567890123456`` into another number, silently.

    The rule does not guess the decimal behind a float *computed* in floating point: 0.9 * 0.1 is
    0.09000000000000001 and stays 9000000000000001/10^17, so a row built that way does not sum to exactly 1 and
    exact arithmetic refuses it, naming the row, rather than repairing it.

    Parameters
    ----------
    x : float
        A finite float (anything ``float`` accepts).

    Returns
    -------
    fractions.Fraction
        The shortest decimal that reads back to ``x``.

    Raises
    ------
    InvalidArgument
        If ``x`` is infinite or NaN.

    Examples
    --------
    >>> from exact.model.tables import decimal_fraction
    >>> decimal_fraction(0.1)
    Fraction(1, 10)
    >>> decimal_fraction(0.9 * 0.1)
    Fraction(9000000000000001, 100000000000000000)
    """
    x = float(x)
    if not math.isfinite(x):
        raise InvalidArgument(f"a non-finite float ({x!r}) has no exact value")
    return Fraction(repr(x))


def _exact_row(row: object, names: Sequence[str], what: str, index: Mapping[str, int] | None = None) -> Row:
    """A probability row given as a sequence over ``names`` or a mapping {name or index: p}, as a sparse row of
    Fractions; every entry must be exact and >= 0 and the row must sum to exactly 1. ``index``: ``{name: i}`` of
    ``names`` (built here when not given; large tables pass theirs, so a row costs its entries, not |names|)."""
    if isinstance(row, Mapping):
        index = {n: i for i, n in enumerate(names)} if index is None else index
        items: list[tuple[int, object]] = []
        for key, p in row.items():
            j = index.get(key, key) if isinstance(key, str) else key
            if isinstance(j, bool) or not isinstance(j, numbers.Integral) or not 0 <= int(j) < len(names):
                raise InvalidModel(f"{what}: unknown entry {key!r} (known: {', '.join(names)})")
            items.append((int(j), p))
    else:
        if isinstance(row, str) or not isinstance(row, Collection):
            raise InvalidModel(
                f"{what} must be a mapping {{name: probability}} or a sequence of {len(names)} "
                f"probabilities; got {type(row).__name__}"
            )
        if len(row) != len(names):
            raise InvalidModel(f"{what} has {len(row)} entries; expected {len(names)} (or a mapping)")
        items = list(enumerate(row))
    out: dict[int, Fraction] = {}
    for j, p in items:
        q = exact_number(p, f"{what}: entry for {names[j]!r}")
        if q < 0:
            raise InvalidModel(f"{what}: entry for {names[j]!r} is {q} (probabilities must be non-negative)")
        if q:
            out[j] = out[j] + q if j in out else q
    total = sum(out.values(), Fraction(0))
    if total != 1:
        raise InvalidModel(
            f"{what} sums to {total}, not exactly 1 (exact arithmetic needs exact rows; a rounded "
            f'entry such as 0.09000000000000001 should be written "9/100")'
        )
    return tuple(sorted(out.items()))


def _by_name(table: object, names: tuple[str, ...], what: str, kind: str) -> list[object]:
    """The entries of ``table`` (a mapping by name, or a sequence in the order of ``names``) in that order."""
    if isinstance(table, Mapping):
        missing = [n for n in names if n not in table]
        if missing:
            raise InvalidModel(f"{what} has no entry for {kind} {missing[0]!r}")
        return [table[n] for n in names]
    if isinstance(table, str) or not isinstance(table, Collection):
        raise InvalidModel(
            f"{what} must be a mapping by {kind} name or a sequence in {kind} order; got {type(table).__name__}"
        )
    if len(table) != len(names):
        raise InvalidModel(f"{what} has {len(table)} entries; there are {len(names)} {kind}s")
    return list(table)


def exact_tables(
    states: Sequence[str],
    actions: Sequence[str],
    observations: Sequence[str],
    transition: object,
    emission: object,
    initial: object,
    *,
    state_symbol: str = "s",
    transition_symbol: str = "P",
) -> Tables:
    """Exact :class:`Tables` from rows by name or index, every row checked to sum to exactly 1.

    ::

        transition[a][s] = P(. | s, a),   emission[a][s] = E(. | s, a),   initial = mu_0,   sum of each row = 1

    Parameters
    ----------
    states, actions, observations : sequence of str
        The names.
    transition, emission : mapping or sequence
        Per action (a mapping by name or a sequence in order), per state (likewise), one row: a mapping
        ``{name or index: p}`` or a sequence in state (observation) order.
    initial : mapping or sequence
        The row of mu_0.
    state_symbol, transition_symbol : str, optional
        How messages name a state and the transition (``v`` and ``Delta`` for a product).

    Returns
    -------
    Tables
        Exact tables of Fractions.

    Raises
    ------
    NotRational
        If an entry is not exact (a float), naming it.
    InvalidModel
        If a row does not sum to exactly 1 (naming it, as ``P(.|s='x', a='y')``), or a name is unknown.

    Examples
    --------
    >>> from fractions import Fraction
    >>> import exact
    >>> from exact import exact_tables
    >>> tables = exact_tables(
    ...     ["s0", "s1"],
    ...     ["a"],
    ...     ["o"],
    ...     transition=[[{"s0": Fraction(1, 2), "s1": Fraction(1, 2)}, {"s1": 1}]],
    ...     emission=[[{"o": 1}, {"o": 1}]],
    ...     initial={"s0": 1},
    ... )
    >>> tables.transition[0][0]
    ((0, Fraction(1, 2)), (1, Fraction(1, 2)))
    >>> try:
    ...     exact_tables(["s"], ["a"], ["o"], [[[0.5]]], [[[1]]], [1])
    ... except exact.model.tables.NotRational as err:
    ...     print(str(err).split(";")[0])
    transition row P(.|s='s', a='a'): entry for 's' is the float 0.5
    """
    states = check_names("state", states)
    actions = check_names("action", actions)
    observations = check_names("observation", observations)
    rows = {}
    for field, given, domain, fn in [
        ("transition", transition, states, transition_symbol),
        ("emission", emission, observations, "E"),
    ]:
        per_action = _by_name(given, actions, field, "action")
        index = {n: i for i, n in enumerate(domain)}
        rows[field] = tuple(
            tuple(
                _exact_row(row, domain, f"{field} row {fn}(.|{state_symbol}={states[s]!r}, a={name!r})", index)
                for s, row in enumerate(_by_name(per_action[a], states, f"{field} of action {name!r}", "state"))
            )
            for a, name in enumerate(actions)
        )
    return Tables(
        transition=rows["transition"],
        emission=rows["emission"],
        initial=_exact_row(initial, states, "initial distribution mu_0"),
        exact=True,
    )


def exact_tables_or_reason(*args: Any, **kwargs: Any) -> tuple[Tables | None, str]:
    """``(exact_tables(*args, **kwargs), "")``, or ``(None, why)`` when the numbers are not exact or a row does not
    sum to exactly 1 (a model then has floats only; ``why`` is the message naming the number or the row)."""
    try:
        return exact_tables(*args, **kwargs), ""
    except InvalidModel as err:
        return None, str(err)


def _rows_of_csr(matrix: sp.csr_array, convert: Callable[[float], Number]) -> tuple[Row, ...]:
    return tuple(
        tuple((int(j), convert(p)) for j, p in zip(matrix.indices[lo:hi], matrix.data[lo:hi], strict=True) if p > 0)
        for lo, hi in zip(matrix.indptr[:-1], matrix.indptr[1:], strict=True)
    )


def _rows_of_dense(array: NDArray[np.float64], convert: Callable[[float], Number]) -> tuple[Row, ...]:
    return tuple(tuple((int(j), convert(array[i, j])) for j in np.flatnonzero(array[i] > 0)) for i in range(len(array)))


def _rows(
    pomdp: TabularPOMDP, convert: Callable[[float], Number]
) -> tuple[tuple[tuple[Row, ...], ...], tuple[tuple[Row, ...], ...], Row]:
    """The rows of a model's or product's arrays (``transition`` CSR per action, ``emission`` (A, S, O),
    ``initial``), each number passed through ``convert``."""
    return (
        tuple(_rows_of_csr(m, convert) for m in pomdp.transition),
        tuple(_rows_of_dense(pomdp.emission[a], convert) for a in range(len(pomdp.transition))),
        tuple((int(v), convert(pomdp.initial[v])) for v in np.flatnonzero(pomdp.initial > 0)),
    )


def float_tables(pomdp: TabularPOMDP) -> Tables:
    """The floats of a :class:`~exact.model.pomdp.LabeledPOMDP` or :class:`~exact.model.product.ProductPOMDP` as
    rows, exactly as the engines use them."""
    transition, emission, initial = _rows(pomdp, float)
    return Tables(transition=transition, emission=emission, initial=initial, exact=False)


def decimal_tables(pomdp: TabularPOMDP) -> Tables:
    """The floats of a model or product read as decimals (module docstring), checked as :func:`exact_tables`
    checks rows: a row that does not sum to exactly 1 raises :class:`~exact.errors.InvalidModel` naming it."""
    transition, emission, initial = _rows(pomdp, decimal_fraction)
    symbols = ("v", "Delta") if hasattr(pomdp, "final") else ("s", "P")
    return exact_tables(
        pomdp.states,
        pomdp.actions,
        pomdp.observations,
        [[dict(row) for row in rows] for rows in transition],
        [[dict(row) for row in rows] for rows in emission],
        dict(initial),
        state_symbol=symbols[0],
        transition_symbol=symbols[1],
    )


def tables_of(pomdp: LabeledPOMDP | ProductPOMDP, exact: bool) -> Tables:
    """The rows the number-generic algorithms read (the closed-loop step and all built on it): the model's or
    product's exact numbers (``pomdp.exact``) when ``exact``, else its floats (:func:`float_tables`). Raises
    :class:`~exact.errors.InvalidArgument` saying how to get exact numbers when ``exact`` and there are none."""
    if not exact:
        return float_tables(pomdp)
    if pomdp.exact is None:
        raise InvalidArgument(
            "this product has no exact numbers (product.exact is None): build it from exact ones (a model file's "
            "fractions, exact.model.tables.exact_tables, exact.model.product.product_from_exact), or read its floats "
            "as decimals with exact.model.product.decimal_product(product)"
        )
    return pomdp.exact


def float_arrays(
    tables: Tables, n_states: int, n_observations: int
) -> tuple[tuple[sp.csr_array, ...], NDArray[np.float64], NDArray[np.float64]]:
    """``(transition, emission, initial)`` as the float arrays of :mod:`exact.model.pomdp` (one CSR matrix per action,
    ``(A, S, O)``, ``(S,)``), each entry the nearest float to the table's number."""
    transition = []
    for rows in tables.transition:
        indptr = np.zeros(n_states + 1, dtype=np.int64)
        indptr[1:] = np.cumsum([len(row) for row in rows])
        indices = np.array([j for row in rows for j, _ in row], dtype=np.int32)
        data = np.array([float(p) for row in rows for _, p in row], dtype=float)
        transition.append(sp.csr_array((data, indices, indptr), shape=(n_states, n_states)))
    emission = np.zeros((len(tables.emission), n_states, n_observations))
    for a, rows in enumerate(tables.emission):
        for s, row in enumerate(rows):
            for o, p in row:
                emission[a, s, o] = float(p)
    initial = np.zeros(n_states)
    for s, p in tables.initial:
        initial[s] = float(p)
    return tuple(transition), emission, initial


def check_floats(
    tables: object,
    transition: Sequence[sp.csr_array],
    emission: NDArray[np.float64],
    initial: NDArray[np.float64],
    states: Sequence[str],
    actions: Sequence[str],
    observations: Sequence[str],
    *,
    state_symbol: str = "s",
    transition_symbol: str = "P",
) -> Tables:
    """``tables`` (exact :class:`Tables`) checked to be the exact numbers of the float arrays: the same sizes and
    support, each float the nearest float to its Fraction (no tolerance). Raises
    :class:`~exact.errors.InvalidModel` naming the first entry that differs."""
    if not isinstance(tables, Tables) or not tables.exact:
        raise InvalidModel(
            f"exact must be exact Tables (exact.model.tables.exact_tables); got "
            f"{type(tables).__name__}{'' if not isinstance(tables, Tables) else ' of floats'}"
        )
    S = len(states)
    _check_sizes(tables, S, len(actions), len(observations))
    exact_transition, exact_emission, exact_initial = float_arrays(tables, S, len(observations))
    v = state_symbol
    for a, (got, want) in enumerate(zip(transition, exact_transition, strict=True)):
        mismatch = abs(got - want)
        mismatch.eliminate_zeros()
        if mismatch.nnz:
            rows, cols = mismatch.nonzero()
            s, s2 = int(rows[0]), int(cols[0])
            raise _differs(
                f"{transition_symbol}({states[s2]!r} | {v}={states[s]!r}, a={actions[a]!r})",
                float(got[s, s2]),
                dict(tables.transition[a][s]).get(s2, Fraction(0)),
            )
    bad = np.argwhere(emission != exact_emission)
    if bad.size:
        a, s, o = (int(i) for i in bad[0])
        raise _differs(
            f"E({observations[o]!r} | {v}={states[s]!r}, a={actions[a]!r})",
            float(emission[a, s, o]),
            dict(tables.emission[a][s]).get(o, Fraction(0)),
        )
    wrong = np.flatnonzero(initial != exact_initial)
    if wrong.size:
        s = int(wrong[0])
        raise _differs(f"mu_0({states[s]!r})", float(initial[s]), dict(tables.initial).get(s, Fraction(0)))
    return tables


def _check_sizes(tables: Tables, n_states: int, n_actions: int, n_observations: int) -> None:
    """Refuse exact tables whose numbers of actions and states, or whose indices, do not fit the floats'."""
    S, A = n_states, n_actions
    if (
        len(tables.transition) != A
        or len(tables.emission) != A
        or any(len(rows) != S for rows in tables.transition + tables.emission)
    ):
        raise InvalidModel(
            f"the exact tables have {len(tables.transition)} actions x "
            f"{[len(rows) for rows in tables.transition]} states; the floats have {A} x {S}"
        )
    if (
        any(j >= S for rows in tables.transition for row in rows for j, _ in row)
        or any(o >= n_observations for rows in tables.emission for row in rows for o, _ in row)
        or any(s >= S for s, _ in tables.initial)
    ):
        raise InvalidModel(
            f"the exact tables index more states or observations than the floats have ({S}, {n_observations})"
        )


def _differs(what: str, at: float, exact: Number) -> InvalidModel:
    """The error for a float ``at`` that is not the nearest float to its exact number."""
    return InvalidModel(
        f"{what} is {at!r} in the floats but {exact} in the exact tables (nearest float "
        f"{float(exact)!r}): the exact tables are not this model's numbers"
    )


__all__ = [
    "NotRational",
    "Row",
    "Tables",
    "check_floats",
    "decimal_fraction",
    "decimal_tables",
    "exact_number",
    "exact_tables",
    "exact_tables_or_reason",
    "float_arrays",
    "float_tables",
    "tables_of",
]
