"""Rational mode: the exact engine in exact arithmetic, so that P(W_T = 1), every P(y) and every posterior
P(Z_T = 1 | y) are exact rationals and H(Z_T | Y) is an exact closed form, a sum of rational multiples of logarithms
of rationals.

Data. :class:`RationalModel` holds a labeled POMDP's exact tables (those of a model file, :class:`exact.io.ModelSpec`,
or of the built-in example, :func:`exact.examples.uav_ground_robot.rational_tables`); :class:`RationalProduct` is
the rational twin of a :class:`~exact.product.ProductPOMDP` (same states, actions, observations, masks and origin;
``transition[a][v]``, ``emission[a][v]`` and ``initial`` as sparse rows of ``(index, Fraction)`` pairs).
:func:`rational_product` lifts a float product to its twin through its origin map (s, q), so reachability and the
product's own structure (Definition 3, or the authors-code product) are reused, not rebuilt. Every entry must be a
rational (``Fraction``, ``int``, sympy ``Rational``) and every row must sum to exactly 1; a float is refused with
:class:`NotRational` naming the row and the entry, never converted.

Engine (:func:`evaluate_rational`). A layered pass over the decisions t = 0..D-1 (D = ``convention.decisions(T)``):
a node is the pair (x_t, b_t) of the controller memory and the exact normalised belief b_t(v) = P(v_t = v | y_{<t}),
with the mass P(y_{<t}) and the number of prefixes it stands for. A child (a, o) of a node has (Props. 1, 2)

    e(v) = b(v) E(o | v, a),   P(child) = P(node) psi(a | x) sum_v e(v),   b'(v') = sum_v e(v) Delta(v' | v, a) / sum_v e(v)

and prefixes that reach the same (x, b) have the same future up to their mass, so merging them is exact: the pass is
keyed by (memory, tuple of Fractions). At the last decision (Prop. 4) the read vector r is e (observe-last) or
e Delta^a (transition-last), and z_y = P(Z_T = 1 | y) = sum_{F_sec} r / sum r, w_y = sum_F r / sum r. Then

    P(W_T = 1) = sum_y P(y) w_y,    H(Z_T | Y) = -sum_y P(y) [z_y log z_y + (1 - z_y) log(1 - z_y)] = sum_r c_r log r

(Problem 2, with the sign of docs/errata.md 2), the c_r grouped by the rational argument r; the digits come from
mpmath, the closed form from sympy. :func:`sequence_posteriors` runs the same pass without merging and lists every
sequence y with its exact P(y), z_y and w_y.
"""

from __future__ import annotations

import math
import copy
import numbers
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction

import mpmath
import numpy as np
import scipy.sparse as sp
import sympy

from .operators import controller_action_indices
from .errors import EnumerationTooLarge, ExactError, InvalidArgument, InvalidModel
from .model import TabularPOMDP
from .policy import FiniteStateController, TabularController
from .product import ProductPOMDP
from .result import TimeConvention, product_convention
from .validation import check_names, entropy_unit as check_entropy_unit, whole_number

#: Most significant digits :meth:`RationalEvaluation.entropy` computes (10,000 digits of a few hundred logarithms
#: take seconds; more is refused rather than left to run for minutes).
MAX_DIGITS = 10_000
#: Default budget on the number of (memory, belief) nodes the rational pass expands.
DEFAULT_MAX_NODES = 200_000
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
    action (Definition 3); mu_0(v) = mu_0(s). Every other entry (sinks, dummy actions) must be exactly 1 in the float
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


def exact_action_probabilities(controller: FiniteStateController) -> tuple[tuple[Fraction, ...], ...]:
    """psi(a_i | x) as Fractions, from a :class:`~exact.policy.TabularController` holding rationals; a float entry or
    another kind of controller (a softmax) raises :class:`NotRational`."""
    if not isinstance(controller, TabularController):
        raise NotRational(
            f"rational mode needs exact action probabilities, and a {type(controller).__name__} has none in general "
            f"(softmax probabilities are not rational); give a TabularController: TabularController.uniform(c) for "
            f"theta = 0, TabularController.from_softmax(c, theta) when every row of theta is constant, or explicit "
            f"Fractions"
        )
    names = controller.memory_names
    for x, row in enumerate(controller.probabilities):
        for a, p in zip(controller.actions, row):
            exact_number(p, f"psi({a!r} | memory {names[x]!r})")
    return controller.probabilities


@dataclass(frozen=True)
class SequencePosterior:
    """One sequence y and its exact values: at decision t the controller in memory ``memories[t]`` drew action
    ``actions[t]`` (an index into ``controller.actions``) and observed ``observations[t]`` (an index into
    ``product.observations``); ``probability`` = P(y), ``secret_posterior`` = P(Z_T = 1 | y),
    ``success_posterior`` = P(W_T = 1 | y)."""

    memories: tuple[int, ...]
    actions: tuple[int, ...]
    observations: tuple[int, ...]
    probability: Fraction
    secret_posterior: Fraction
    success_posterior: Fraction


@dataclass(frozen=True)
class RationalEvaluation:
    """Exact values for one (product, controller, horizon, convention).

    ``success_probability`` = P(W_T = 1), ``secret_probability`` = P(Z_T = 1), ``total_probability`` = sum_y P(y)
    (exactly 1), all Fractions; ``posterior_law`` = {z: P(P(Z_T = 1 | Y) = z)}, the exact law of the posterior, from
    which H is computed; ``sequences`` = number of sequences of positive probability; ``nodes`` = (memory, belief)
    nodes the merged pass expanded; ``alpha`` (a Fraction) and ``entropy_unit`` define the objective H - alpha P.

    The result protocol (:mod:`exact.result`): ``entropy_bits``, ``entropy_nats`` and ``objective`` are floats
    (correctly rounded from 20 digits); the precision-controlled forms are :meth:`entropy_digits`,
    :meth:`entropy_value`, :meth:`entropy_expression`, :meth:`objective_digits` and :meth:`objective_value`.
    """

    success_probability: Fraction
    secret_probability: Fraction
    total_probability: Fraction
    posterior_law: Mapping
    sequences: int
    nodes: int
    horizon: int
    convention: TimeConvention
    alpha: Fraction = Fraction(1)
    entropy_unit: str = "bits"

    def log_coefficients(self) -> dict[Fraction, Fraction]:
        """{r: c_r} with H(Z_T | Y) = sum_r c_r log r in nats: each posterior z of mass m adds -m z to c_z and
        -m (1 - z) to c_{1-z} (terms with z in {0, 1} vanish)."""
        coefficients: dict[Fraction, Fraction] = {}
        for z, mass in self.posterior_law.items():
            if 0 < z < 1:
                for r in (z, 1 - z):
                    coefficients[r] = coefficients.get(r, Fraction(0)) - mass * r
        return dict(sorted(coefficients.items()))

    def entropy_expression(self, unit: str = "nats") -> sympy.Expr:
        """H(Z_T | Y) as a sympy expression, sum_r c_r log r (nats) or that divided by log 2 (bits)."""
        nats = sympy.Add(*[sympy.Rational(c.numerator, c.denominator) * sympy.log(sympy.Rational(r.numerator,
                                                                                                   r.denominator))
                           for r, c in self.log_coefficients().items()])
        if check_entropy_unit(unit, "unit") == "nats":
            return nats
        return sympy.Add(*[term / sympy.log(2) for term in sympy.Add.make_args(nats)])

    def entropy_value(self, digits: int = 30, unit: str = "bits") -> mpmath.mpf:
        """H(Z_T | Y) as an mpmath number correct to ``digits`` significant digits (every term c_r log r is >= 0, so
        the sum has no cancellation: ``digits`` + 10 working digits suffice)."""
        return self._entropy(check_digits(digits), unit)

    def _entropy(self, digits: int, unit: str) -> mpmath.mpf:
        with mpmath.workdps(digits + 10):
            total = mpmath.fsum(_mpf(c) * mpmath.log(_mpf(r)) for r, c in self.log_coefficients().items())
            value = total if check_entropy_unit(unit, "unit") == "nats" else total / mpmath.log(2)
            return +value

    def entropy_digits(self, digits: int = 30, unit: str = "bits") -> str:
        """H(Z_T | Y) written with ``digits`` significant digits."""
        return decimal_digits(self.entropy_value(digits, unit), digits)

    def objective_value(self, digits: int = 30) -> mpmath.mpf:
        """H(Z_T | Y) - alpha P(W_T = 1) (Problem 2), H in ``entropy_unit``, to ``digits`` significant digits
        (``digits`` + 10 working digits: enough unless the two terms cancel to that depth)."""
        entropy = self._entropy(check_digits(digits) + 10, self.entropy_unit)
        with mpmath.workdps(digits + 20):
            return +(entropy - _mpf(self.alpha * self.success_probability))

    def objective_digits(self, digits: int = 30) -> str:
        """H(Z_T | Y) - alpha P(W_T = 1) written with ``digits`` significant digits."""
        return decimal_digits(self.objective_value(digits), digits)

    @property
    def entropy_nats(self) -> float:
        return float(self.entropy_value(20, "nats"))

    @property
    def entropy_bits(self) -> float:
        return float(self.entropy_value(20, "bits"))

    @property
    def objective(self) -> float:
        """H(Z_T | Y) - alpha P(W_T = 1) as a float (from 20 digits)."""
        return float(self.objective_value(20))


def check_digits(digits) -> int:
    """``digits`` checked to be a whole number between 1 and :data:`MAX_DIGITS` (an int, not a float)."""
    if isinstance(digits, float):
        raise InvalidArgument(f"digits must be a whole number >= 1 (at most {MAX_DIGITS:,}); got {digits!r}")
    return whole_number(digits, "digits", least=1, most=MAX_DIGITS)


def _mpf(value: Fraction) -> mpmath.mpf:
    return mpmath.mpf(value.numerator) / value.denominator


def decimal_digits(value: Fraction | mpmath.mpf, digits: int) -> str:
    """``value`` (a Fraction or an mpmath number) written in fixed notation with ``digits`` significant digits."""
    digits = check_digits(digits)
    with mpmath.workdps(digits + 10):
        number = _mpf(value) if isinstance(value, Fraction) else value
        return mpmath.nstr(number, digits, strip_zeros=False, min_fixed=-math.inf, max_fixed=math.inf)


class _Pass:
    """One layered pass (module docstring): the decisions, the exact policy and the product's rows as Python lists."""

    def __init__(self, product: RationalProduct, controller: FiniteStateController, horizon: int, convention=None):
        if not isinstance(product, RationalProduct):
            raise InvalidArgument(f"rational mode needs a RationalProduct (see rational_product); got "
                               f"{type(product).__name__}")
        self.convention = product_convention(product, convention)
        if isinstance(horizon, float):  # exact mode takes exact numbers
            raise InvalidArgument(f"horizon must be a whole number >= {self.convention.least_horizon} for "
                                  f"{self.convention.value}; got {horizon!r}")
        self.horizon = self.convention.check_horizon(horizon)
        self.decisions = self.convention.decisions(self.horizon)
        self.act = [int(a) for a in controller_action_indices(product, controller)]
        self.psi = exact_action_probabilities(controller)
        self.update = controller.memory_update.tolist()
        self.x0 = int(controller.initial_memory)
        self.transition = [[dict(row) for row in rows] for rows in product.transition]
        self.emission = product.emission
        self.final = product.final
        self.secret = product.secret
        self.initial = product.initial

    def children(self, belief: Row, a: int) -> Iterator[tuple[int, Fraction, dict]]:
        """(o, sum_v e(v), e) for every observation o of positive probability, e(v) = b(v) E(o | v, a)."""
        weighted: dict[int, dict[int, Fraction]] = {}
        for v, b in belief:
            for o, e in self.emission[a][v]:
                weighted.setdefault(o, {})[v] = b * e
        for o, e in sorted(weighted.items()):
            yield o, sum(e.values()), e

    def move(self, weighted: dict, a: int) -> dict[int, Fraction]:
        """(e Delta^a)(v') = sum_v e(v) Delta(v' | v, a)."""
        out: dict[int, Fraction] = {}
        rows = self.transition[a]
        for v, e in weighted.items():
            for v2, p in rows[v].items():
                out[v2] = out.get(v2, 0) + e * p
        return out

    def leaves(self, merge: bool, max_nodes: int | None) -> Iterator[tuple]:
        """(path, P(y), count, z, w) for every leaf: with ``merge``, leaves of merged prefixes (``path`` None,
        ``count`` prefixes each); without, one per sequence y (``path`` = ((x_t, i_t, o_t), ...), count 1)."""
        layer: dict = {(self.x0, self.initial, ()): [Fraction(1), 1]}
        self.nodes = 0
        for t in range(self.decisions):
            last = t == self.decisions - 1
            following: dict = {}
            for (x, belief, path), (mass, count) in layer.items():
                self.nodes += 1
                if max_nodes is not None and self.nodes > max_nodes:
                    raise EnumerationTooLarge(
                        f"the rational pass at horizon {self.horizon} needs more than {max_nodes:,} (memory, belief) "
                        f"nodes (reached at decision {t}); use a smaller horizon or memory, or raise the budget "
                        f"(max_nodes=...)", estimate=self.nodes, budget=max_nodes)
                for i, a in enumerate(self.act):
                    if not self.psi[x][i]:
                        continue
                    weight = mass * self.psi[x][i]
                    for o, p_o, e in self.children(belief, a):
                        step = path + ((x, i, o),) if not merge else ()
                        if last:
                            read = self.move(e, a) if self.convention.moves(t, self.decisions) else e
                            z = sum((r for v, r in read.items() if self.secret[v]), Fraction(0)) / p_o
                            w = sum((r for v, r in read.items() if self.final[v]), Fraction(0)) / p_o
                            yield (step or None), weight * p_o, count, z, w
                            continue
                        child = tuple(sorted((v, u / p_o) for v, u in self.move(e, a).items()))
                        entry = following.setdefault((self.update[x][o], child, step), [Fraction(0), 0])
                        entry[0] += weight * p_o
                        entry[1] += count
            layer = following


def evaluate_rational(
    product: RationalProduct,
    controller: FiniteStateController,
    horizon: int,
    *,
    convention: TimeConvention | str | None = None,
    alpha: numbers.Rational = 1,
    entropy_unit: str = "bits",
    max_nodes: int | None = DEFAULT_MAX_NODES,
) -> RationalEvaluation:
    """P(W_T = 1), P(Z_T = 1) and the law of P(Z_T = 1 | Y) exactly, hence H(Z_T | Y) in closed form (module
    docstring); ``controller`` must give rational action probabilities (a :class:`~exact.policy.TabularController`).
    ``alpha`` (rational: an int, a Fraction, not a float) and ``entropy_unit`` define the result's objective.
    ``max_nodes``: refuse (:class:`~exact.errors.EnumerationTooLarge`) once the merged pass has expanded more nodes;
    ``None`` lifts the budget."""
    alpha = exact_number(alpha, "alpha", error=InvalidArgument)
    unit = check_entropy_unit(entropy_unit)
    run = _Pass(product, controller, horizon, convention)
    success = secret = total = Fraction(0)
    law: dict[Fraction, Fraction] = {}
    sequences = 0
    for _, mass, count, z, w in run.leaves(merge=True, max_nodes=max_nodes):
        success += mass * w
        secret += mass * z
        total += mass
        law[z] = law.get(z, Fraction(0)) + mass
        sequences += count
    return RationalEvaluation(
        success_probability=success, secret_probability=secret, total_probability=total,
        posterior_law=dict(sorted(law.items())), sequences=sequences, nodes=run.nodes, horizon=run.horizon,
        convention=run.convention, alpha=alpha, entropy_unit=unit,
    )


def sequence_posteriors(
    product: RationalProduct,
    controller: FiniteStateController,
    horizon: int,
    *,
    convention: TimeConvention | str | None = None,
    max_nodes: int | None = DEFAULT_MAX_NODES,
) -> list[SequencePosterior]:
    """Every sequence y of positive probability with its exact P(y), P(Z_T = 1 | y) and P(W_T = 1 | y) (the pass of
    :func:`evaluate_rational` without merging; ``max_nodes`` bounds the prefixes expanded)."""
    run = _Pass(product, controller, horizon, convention)
    return [
        SequencePosterior(memories=tuple(x for x, _, _ in path), actions=tuple(i for _, i, _ in path),
                          observations=tuple(o for _, _, o in path), probability=mass, secret_posterior=z,
                          success_posterior=w)
        for path, mass, _, z, w in run.leaves(merge=False, max_nodes=max_nodes)
    ]


__all__ = [
    "DEFAULT_MAX_NODES", "LIFT_TOLERANCE", "NotRational", "RationalEvaluation", "RationalModel", "RationalProduct",
    "SequencePosterior", "decimal_digits", "evaluate_rational", "exact_action_probabilities", "exact_number",
    "rational_product",
    "sequence_posteriors",
]
