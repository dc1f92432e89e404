"""Exact tables: a labeled POMDP's (:class:`RationalModel`) and a product's (:class:`RationalProduct`), rows of
Fractions, and the one check that a number is exact (:func:`exact_number`).

:class:`RationalModel` holds a labeled POMDP's exact tables (those of a model file, :class:`exact.io.ModelSpec`, or
of the built-in example, :func:`exact.examples.uav_ground_robot.rational_model`); :class:`RationalProduct` is the
rational twin of a :class:`~exact.product.ProductPOMDP` (same states, actions, observations, masks and origin;
``transition[a][v]``, ``emission[a][v]`` and ``initial`` as sparse rows of ``(index, Fraction)`` pairs).
:func:`rational_product` lifts a float product to its twin through its origin map (s, q), so reachability and the
product's own structure (Definition 4, or the authors-code product) are reused, not rebuilt. Every entry must be a
rational (``Fraction``, ``int``, sympy ``Rational``) and every row must sum to exactly 1; a float is refused with
:class:`NotRational` naming the row and the entry, never converted.
"""

from __future__ import annotations

import copy
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import scipy.sparse as sp

from .errors import ExactError, InvalidArgument, InvalidModel
from .model import TabularPOMDP
from .product import ProductPOMDP
from .result import TimeConvention
from .validation import check_names

#: Largest difference tolerated between a lifted rational entry and the float product's entry.
LIFT_TOLERANCE = 1e-12

Row = tuple  # a sparse row: ((index, Fraction), ...), indices increasing, zeros left out


class NotRational(InvalidModel):
    """Rational mode was given a number that is not exact (a float, a sympy Float, a softmax probability)."""


def exact_number(value, what: str, *, error: type[ExactError] | None = None) -> Fraction:
    """``value`` as a Fraction when it is a rational (Fraction, int, sympy Rational); a float or any other number
    raises ``error`` (default :class:`NotRational`, for a model's numbers; :class:`~exact.errors.InvalidArgument` for
    an argument) naming ``what``, so no rounding enters silently."""
    if isinstance(value, numbers.Rational) and not isinstance(value, bool):
        return Fraction(value.numerator, value.denominator)
    number = isinstance(value, numbers.Real) and not isinstance(value, bool)
    shown = f"the float {value}" if number else f"not a number: {value!r}"
    raise (error or NotRational)(
        f"{what} is {shown}; rational mode takes exact numbers only (Fraction, int or sympy Rational; "
        f"\"1/3\" in a model file), so that no rounding enters silently"
    )


def _exact_row(row, names: Sequence[str], what: str) -> Row:
    """A probability row given as a sequence over ``names`` or a mapping {name or index: p}, as a sparse row of
    Fractions; every entry must be exact and >= 0 and the row must sum to exactly 1."""
    if isinstance(row, Mapping):
        items = []
        for key, p in row.items():
            j = names.index(key) if isinstance(key, str) and key in names else key
            if isinstance(j, bool) or not isinstance(j, numbers.Integral) or not 0 <= j < len(names):
                raise InvalidModel(f"{what}: unknown entry {key!r} (known: {', '.join(names)})")
            items.append((int(j), p))
    else:
        if isinstance(row, str) or not hasattr(row, "__len__") or len(row) != len(names):
            size = len(row) if hasattr(row, "__len__") else type(row).__name__
            raise InvalidModel(f"{what} has {size} entries; expected {len(names)} (or a mapping)")
        items = list(enumerate(row))
    out: dict[int, Fraction] = {}
    for j, p in items:
        q = exact_number(p, f"{what}: entry for {names[j]!r}")
        if q < 0:
            raise InvalidModel(f"{what}: entry for {names[j]!r} is {q} (probabilities must be non-negative)")
        if q:
            out[j] = out.get(j, Fraction(0)) + q
    total = sum(out.values(), Fraction(0))
    if total != 1:
        raise InvalidModel(f"{what} sums to {total}, not exactly 1 (rational mode needs exact rows; a rounded "
                           f"entry such as 0.09000000000000001 should be written \"9/100\")")
    return tuple(sorted(out.items()))


def _by_name(table, names: tuple[str, ...], what: str, kind: str) -> list:
    """The entries of ``table`` (a mapping by name, or a sequence in the order of ``names``) in that order."""
    if isinstance(table, Mapping):
        missing = [n for n in names if n not in table]
        if missing:
            raise InvalidModel(f"{what} has no entry for {kind} {missing[0]!r}")
        return [table[n] for n in names]
    if isinstance(table, str) or not hasattr(table, "__len__") or len(table) != len(names):
        size = len(table) if hasattr(table, "__len__") else type(table).__name__
        raise InvalidModel(f"{what} has {size} entries; there are {len(names)} {kind}s")
    return list(table)


@dataclass(frozen=True, eq=False)
class RationalModel(TabularPOMDP):
    """Exact tables of a POMDP: ``transition[a][s]`` = P(.|s, a), ``emission[a][s]`` = E(.|s, a) (the state left at
    this step emits, as in :mod:`exact.model`), ``initial`` = mu_0; each given as rows by name or index (a mapping,
    or a sequence in state / observation order; a mapping over actions by name is accepted too), stored as sparse
    rows of ``(index, Fraction)``. Floats are refused (:class:`NotRational`)."""

    states: tuple[str, ...]
    actions: tuple[str, ...]
    observations: tuple[str, ...]
    transition: tuple
    emission: tuple
    initial: Row

    #: How states and the transition are named in messages (s and P for a model, v and Delta for a product).
    state_symbol, transition_symbol = "s", "P"

    def __post_init__(self) -> None:
        states = check_names("state", self.states)
        actions = check_names("action", self.actions)
        observations = check_names("observation", self.observations)
        v = self.state_symbol
        tables = {}
        for field, domain, fn in [("transition", states, self.transition_symbol), ("emission", observations, "E")]:
            given = _by_name(getattr(self, field), actions, field, "action")
            rows = []
            for a, name in enumerate(actions):
                per_state = _by_name(given[a], states, f"{field} of action {name!r}", "state")
                rows.append(tuple(_exact_row(per_state[s], domain, f"{field} row {fn}(.|{v}={states[s]!r}, "
                                                                   f"a={name!r})") for s in range(len(states))))
            tables[field] = tuple(rows)
        initial = _exact_row(self.initial, states, "initial distribution mu_0")
        for name, value in [("states", states), ("actions", actions), ("observations", observations),
                            ("transition", tables["transition"]), ("emission", tables["emission"]),
                            ("initial", initial)]:
            object.__setattr__(self, name, value)

    @classmethod
    def from_spec(cls, spec) -> "RationalModel":
        """The exact tables of a model file as read by :func:`exact.io.read_model` (a ``ModelSpec``)."""
        return cls(states=spec.states, actions=spec.actions, observations=spec.observations,
                   transition=spec.transitions, emission=spec.emissions, initial=spec.initial)

    def dense_transition(self) -> np.ndarray:
        """The transition as one dense ``(A, S, S)`` object array of Fractions (for small models and tests)."""
        out = np.full((self.n_actions, self.n_states, self.n_states), Fraction(0), dtype=object)
        for a, rows in enumerate(self.transition):
            for s, row in enumerate(rows):
                for s2, p in row:
                    out[a, s, s2] = p
        return out


@dataclass(frozen=True, eq=False)
class RationalProduct(RationalModel):
    """The rational twin of a :class:`~exact.product.ProductPOMDP`: tables as in :class:`RationalModel`
    (Delta(.|v, a), E(.|v, a), mu_0 over product states), ``final`` (F) and ``secret`` (F_sec) as boolean masks,
    ``origin[v]`` = (s, q) or None, and the time ``convention`` (as the float product's)."""

    final: tuple = ()
    secret: tuple = ()
    origin: tuple = ()
    convention: TimeConvention = TimeConvention.OBSERVE_LAST

    state_symbol, transition_symbol = "v", "Delta"

    def __post_init__(self) -> None:
        super().__post_init__()
        N = self.n_states
        for name in ("final", "secret"):
            mask = tuple(getattr(self, name))
            if len(mask) != N or not all(isinstance(m, (bool, np.bool_)) for m in mask):
                raise InvalidModel(f"{name} must be {N} booleans (one per product state); got {mask!r}")
            object.__setattr__(self, name, tuple(bool(m) for m in mask))
        origin = tuple(self.origin) or (None,) * N
        if len(origin) != N:
            raise InvalidModel(f"origin has {len(origin)} entries; the product has {N} states")
        object.__setattr__(self, "origin", origin)
        try:
            object.__setattr__(self, "convention", TimeConvention(self.convention))
        except ValueError:
            raise InvalidModel(f"unknown time convention {self.convention!r}") from None

    def with_convention(self, convention: TimeConvention | str) -> "RationalProduct":
        """The same tables under ``convention`` (as :meth:`exact.product.ProductPOMDP.with_convention`)."""
        convention = TimeConvention(convention)
        if convention is self.convention:
            return self
        twin = copy.copy(self)  # the tables are immutable and already checked
        object.__setattr__(twin, "convention", convention)
        return twin

    def to_float(self) -> ProductPOMDP:
        """The float :class:`~exact.product.ProductPOMDP` with each entry rounded to the nearest float (for the float
        engine, and to compare with it)."""
        N, O = self.n_states, self.n_observations

        def dense(row: Row, size: int) -> np.ndarray:
            out = np.zeros(size)
            for j, p in row:
                out[j] = float(p)
            return out

        return ProductPOMDP(
            states=self.states, actions=self.actions, observations=self.observations,
            transition=tuple(sp.csr_array(np.array([dense(r, N) for r in rows])) for rows in self.transition),
            emission=np.array([[dense(r, O) for r in rows] for rows in self.emission]),
            initial=dense(self.initial, N), final=np.array(self.final), secret=np.array(self.secret),
            origin=self.origin, convention=self.convention,
        )


def rational_product(product: ProductPOMDP, model: RationalModel) -> RationalProduct:
    """The rational twin of ``product`` (built from a model by :func:`~exact.product.build_product`, or the
    authors-code product) with the exact numbers of ``model``, through ``product.origin``:

    Delta(v2 | v, a) = P(s2 | s, a) and E(o | v, a) = E(o | s, a) when v = (s, q), v2 = (s2, q2) and a is a model
    action (Definition 4); mu_0(v) = mu_0(s). Every other entry (sinks, dummy actions) must be exactly 1 in the float
    product. The float product fixes the support; every lifted entry is checked to be within
    :data:`LIFT_TOLERANCE` of the float one, so tables of another model are refused, naming the entry."""
    if not isinstance(product, ProductPOMDP):
        raise InvalidModel(f"rational_product needs a ProductPOMDP; got {type(product).__name__}")
    if product.secret_classes.k != 2:
        raise InvalidArgument(f"the rational engine computes the one-bit secret's entropy only; this product's secret "
                              f"has {product.secret_classes.k} classes ({', '.join(product.secret_classes.names)}): "
                              f"use the float engines (evaluate)")
    if product.observations != model.observations:
        raise InvalidModel(f"the product's observations {product.observations} are not the model's "
                           f"{model.observations}")
    origin = product.origin
    model_action = {a: model.actions.index(a) for a in product.actions if a in model.actions}

    def lift(value: float, exact: dict, key: int | None, what: str) -> Fraction:
        if key is not None:
            q = exact.get(key, Fraction(0))
        elif value == 1.0:
            q = Fraction(1)
        else:
            raise NotRational(f"{what} is {value!r} in the product and has no exact source (no (s, q) origin, or "
                              f"an action the model lacks), and is not 1")
        if not abs(float(q) - value) <= LIFT_TOLERANCE:
            raise InvalidModel(f"{what} is {value!r} in the product but {q} in the rational model: the tables do not "
                               f"describe this product")
        return q

    def backed(v: int, a: str) -> bool:
        return origin[v] is not None and a in model_action

    transition, emission = [], []
    for ai, a in enumerate(product.actions):
        mat = product.transition[ai]
        rows, erows = [], []
        for v in range(product.n_states):
            exact = dict(model.transition[model_action[a]][origin[v][0]]) if backed(v, a) else {}
            lo, hi = mat.indptr[v], mat.indptr[v + 1]
            row = {}
            for v2, p in zip(mat.indices[lo:hi], mat.data[lo:hi]):
                key = origin[v2][0] if exact and origin[v2] is not None else None
                row[int(v2)] = lift(float(p), exact, key, f"Delta({product.states[v2]!r} | {product.states[v]!r}, {a!r})")
            rows.append(row)
            exact = dict(model.emission[model_action[a]][origin[v][0]]) if backed(v, a) else {}
            erows.append({int(o): lift(float(p), exact, int(o) if exact else None,
                                       f"E({product.observations[o]!r} | {product.states[v]!r}, {a!r})")
                          for o, p in enumerate(product.emission[ai, v]) if p > 0 or exact.get(o)})
        transition.append(rows)
        emission.append(erows)
    mu = dict(model.initial)
    initial = {int(v): lift(float(product.initial[v]), mu, origin[v][0] if origin[v] is not None else None,
                            f"mu_0({product.states[v]!r})") for v in np.flatnonzero(product.initial > 0)}
    return RationalProduct(states=product.states, actions=product.actions, observations=product.observations,
                           transition=transition, emission=emission, initial=initial,
                           final=tuple(product.final), secret=tuple(product.secret), origin=origin,
                           convention=product.convention)


__all__ = ["LIFT_TOLERANCE", "NotRational", "RationalModel", "RationalProduct", "exact_number", "rational_product"]
