"""Rational mode: the exact engine in exact arithmetic, so that P(W_T = 1), every P(y) and every posterior
P(Z_T = 1 | y) are exact rationals and H(Z_T | Y) is an exact closed form, a sum of rational multiples of logarithms
of rationals.

Data: the product's exact numbers, ``product.exact`` (:mod:`exact.model.tables`: carried forward from a model file's
fractions or the example's own numbers, or read as decimals by :func:`exact.model.product.decimal_product`); results:
:class:`RationalEvaluation` (exact P, the exact law of the posterior, H in closed form and to any number of digits)
and :class:`SequencePosterior` (one sequence's exact values), with the decimal formatting they use
(:func:`decimal_digits`).

Engine (:func:`evaluate_rational`). A layered pass over the decisions t = 0..D-1 (D = ``convention.decisions(T)``):
a node is the pair (x_t, b_t) of the controller memory and the exact normalised belief b_t(v) = P(v_t = v | y_{<t}),
with the mass P(y_{<t}) and the number of prefixes it stands for. A child (a, o) of a node has (Props. 1, 2)

    e(v) = b(v) E(o | v, a),   P(child) = P(node) psi(a | x) sum_v e(v),
    b'(v') = sum_v e(v) Delta(v' | v, a) / sum_v e(v)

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
import numbers
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from fractions import Fraction

import mpmath
import sympy

from .._validation import entropy_unit as check_entropy_unit
from .._validation import whole_number
from ..errors import EnumerationTooLarge, InvalidArgument
from ..model.controllers import FiniteStateController
from ..model.product import ProductPOMDP
from ..model.tables import NotRational, Tables, exact_number, tables_of
from ..model.tabular import TabularController
from ..model.time import TimeConvention, product_convention
from .closed_loop import observation_children
from .operators import controller_action_indices
from .result import ResultFields

#: Most significant digits :meth:`RationalEvaluation.entropy_value` computes (10,000 digits of a few hundred
#: logarithms take seconds; more is refused rather than left to run for minutes).
MAX_DIGITS = 10_000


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


@dataclass(frozen=True, kw_only=True)
class RationalEvaluation(ResultFields[Fraction]):
    """Exact values for one (product, controller, horizon, convention).

    ``success_probability`` = P(W_T = 1), ``secret_probability`` = P(Z_T = 1), ``total_probability`` = sum_y P(y)
    (exactly 1), all Fractions; ``posterior_law`` = {z: P(P(Z_T = 1 | Y) = z)}, the exact law of the posterior, from
    which H is computed; ``sequences`` = number of sequences of positive probability; ``nodes`` = (memory, belief)
    nodes the merged pass expanded; ``alpha`` (a Fraction) and ``entropy_unit`` define the objective H - alpha P.

    The result protocol (:mod:`exact.engines.result`): ``entropy_bits``, ``entropy_nats`` and ``objective`` are floats
    (correctly rounded from 20 digits); the precision-controlled forms are :meth:`entropy_digits`,
    :meth:`entropy_value`, :meth:`entropy_expression`, :meth:`objective_digits` and :meth:`objective_value`.
    """

    total_probability: Fraction
    posterior_law: Mapping[Fraction, Fraction]
    sequences: int
    nodes: int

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
        nats = sympy.Add(
            *[
                sympy.Rational(c.numerator, c.denominator) * sympy.log(sympy.Rational(r.numerator, r.denominator))
                for r, c in self.log_coefficients().items()
            ]
        )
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


def check_digits(digits: object) -> int:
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


#: Default budget on the number of (memory, belief) nodes the rational pass expands.
RATIONAL_MAX_NODES = 200_000


def exact_action_probabilities(controller: FiniteStateController) -> tuple[tuple[Fraction, ...], ...]:
    """psi(a_i | x) as Fractions, from a :class:`~exact.model.tabular.TabularController` holding rationals; a
    float entry or another kind of controller (a softmax) raises :class:`NotRational`."""
    if not isinstance(controller, TabularController):
        raise NotRational(
            f"rational mode needs exact action probabilities, and a {type(controller).__name__} has none in general "
            f"(softmax probabilities are not rational); give a TabularController: TabularController.uniform(c) for "
            f"theta = 0, TabularController.from_softmax(c, theta) when every row of theta is constant, or explicit "
            f"Fractions"
        )
    names = controller.memory_names
    return tuple(
        tuple(
            exact_number(p, f"psi({a!r} | memory {names[x]!r})") for a, p in zip(controller.actions, row, strict=True)
        )
        for x, row in enumerate(controller.probabilities)
    )


def exact_tables_of(product: ProductPOMDP) -> Tables:
    """``product.exact``, the product's exact numbers (:mod:`exact.model.tables`), for exact arithmetic on the one-bit
    secret; raises :class:`~exact.errors.InvalidArgument` saying how to get them when the product has none, and for
    a categorical secret (its entropy is computed by the float engines)."""
    if not isinstance(product, ProductPOMDP):
        raise InvalidArgument(f"exact arithmetic needs a ProductPOMDP; got {type(product).__name__}")
    if product.secret_classes.k != 2:
        raise InvalidArgument(
            f"the rational engine computes the one-bit secret's entropy only; this product's secret "
            f"has {product.secret_classes.k} classes ({', '.join(product.secret_classes.names)}): "
            f"use the float engines (evaluate)"
        )
    return tables_of(product, exact=True)


class _Pass:
    """One layered pass (module docstring): the decisions, the exact policy and the product's rows as Python lists."""

    def __init__(
        self,
        product: ProductPOMDP,
        controller: FiniteStateController,
        horizon: int,
        convention: TimeConvention | str | None = None,
    ) -> None:
        self.tables = exact_tables_of(product)
        self.convention = product_convention(product, convention)
        if isinstance(horizon, float):  # exact mode takes exact numbers
            raise InvalidArgument(
                f"horizon must be a whole number >= {self.convention.least_horizon} for "
                f"{self.convention.value}; got {horizon!r}"
            )
        self.horizon = self.convention.check_horizon(horizon)
        self.decisions = self.convention.decisions(self.horizon)
        self.act = [int(a) for a in controller_action_indices(product, controller)]
        self.psi = exact_action_probabilities(controller)
        self.update = controller.memory_update.tolist()
        self.x0 = int(controller.initial_memory)
        self.final = product.final.tolist()
        self.secret = product.secret.tolist()
        self.initial = self.tables.initial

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
                        f"(max_nodes=...)",
                        estimate=self.nodes,
                        budget=max_nodes,
                    )
                for i, a in enumerate(self.act):
                    if not self.psi[x][i]:
                        continue
                    weight = mass * self.psi[x][i]
                    moves = self.convention.moves(t, self.decisions)
                    for o, p_o, read in observation_children(self.tables, belief, a, moves):
                        step = path + ((x, i, o),) if not merge else ()
                        if last:
                            z = sum((r for v, r in read.items() if self.secret[v]), Fraction(0)) / p_o
                            w = sum((r for v, r in read.items() if self.final[v]), Fraction(0)) / p_o
                            yield (step or None), weight * p_o, count, z, w
                            continue
                        child = tuple(sorted((v, u / p_o) for v, u in read.items()))
                        entry = following.setdefault((self.update[x][o], child, step), [Fraction(0), 0])
                        entry[0] += weight * p_o
                        entry[1] += count
            layer = following


def evaluate_rational(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    *,
    convention: TimeConvention | str | None = None,
    alpha: numbers.Rational | int = 1,
    entropy_unit: str = "bits",
    max_nodes: int | None = RATIONAL_MAX_NODES,
) -> RationalEvaluation:
    """P(W_T = 1), P(Z_T = 1) and the law of P(Z_T = 1 | Y) exactly, hence H(Z_T | Y) in closed form.

    A layered pass over (memory, exact belief) nodes in Fractions, merging the prefixes that reach the same node;
    at the leaves z_y = P(Z_T = 1 | y) and w_y = P(W_T = 1 | y), so P(W_T = 1) = sum_y P(y) w_y and
    H(Z_T | Y) = -sum_y P(y) [z_y log z_y + (1 - z_y) log(1 - z_y)] = sum_r c_r log r (Problem 2; module
    docstring).

    Parameters
    ----------
    product : ProductPOMDP
        The product, with its exact numbers (``product.exact``) and a one-bit secret.
    controller : FiniteStateController
        A :class:`~exact.model.tabular.TabularController` of rational action probabilities.
    horizon : int
        T.
    convention : TimeConvention, str or None
        A check only: it must be the product's.
    alpha : rational
        The weight of P in the objective H - alpha P: an int or a Fraction, not a float.
    entropy_unit : {'bits', 'nats'}
        The unit of H in the objective.
    max_nodes : int or None
        Refuse once the merged pass has expanded more nodes; None lifts the budget.

    Returns
    -------
    RationalEvaluation
        Exact probabilities (Fractions), the exact law of the posterior, and H in closed form and to any digits.

    Raises
    ------
    NotRational
        A float in the model or the policy, or a controller that is not tabular.
    InvalidArgument
        A product without exact numbers, a categorical secret, a float ``alpha``, a bad horizon or unit.
    EnumerationTooLarge
        More nodes than ``max_nodes``.

    Examples
    --------
    The uniform controller on the paper's example at horizon 3:

    >>> import exact
    >>> from exact.model.tabular import TabularController
    >>> problem = exact.load_example("uav-ground-robot")
    >>> ev = evaluate_rational(problem.product, TabularController.uniform(problem.controller()), 3)
    >>> ev.success_probability, ev.entropy_digits(15)
    (Fraction(8, 27), '0.843755480906480')
    """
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
        success_probability=success,
        secret_probability=secret,
        total_probability=total,
        posterior_law=dict(sorted(law.items())),
        sequences=sequences,
        nodes=run.nodes,
        horizon=run.horizon,
        convention=run.convention,
        alpha=alpha,
        entropy_unit=unit,
        class_probabilities=(secret, total - secret),
        class_names=product.secret_classes.names,
    )


def sequence_posteriors(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    *,
    convention: TimeConvention | str | None = None,
    max_nodes: int | None = RATIONAL_MAX_NODES,
) -> list[SequencePosterior]:
    """Every sequence y of positive probability with its exact P(y), P(Z_T = 1 | y) and P(W_T = 1 | y) (the pass of
    :func:`evaluate_rational` without merging; ``max_nodes`` bounds the prefixes expanded)."""
    run = _Pass(product, controller, horizon, convention)
    return [
        SequencePosterior(
            memories=tuple(x for x, _, _ in path),
            actions=tuple(i for _, i, _ in path),
            observations=tuple(o for _, _, o in path),
            probability=mass,
            secret_posterior=z,
            success_posterior=w,
        )
        for path, mass, _, z, w in run.leaves(merge=False, max_nodes=max_nodes)
    ]


__all__ = [
    "MAX_DIGITS",
    "NotRational",
    "RATIONAL_MAX_NODES",
    "RationalEvaluation",
    "SequencePosterior",
    "check_digits",
    "decimal_digits",
    "evaluate_rational",
    "exact_action_probabilities",
    "exact_number",
    "exact_tables_of",
    "sequence_posteriors",
]
