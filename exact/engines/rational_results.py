"""The results of the rational engine (:mod:`exact.engines.rational`): :class:`RationalEvaluation` (exact P, the exact law of
the posterior, H in closed form and to any number of digits) and :class:`SequencePosterior` (one sequence's exact
values), with the decimal formatting they use (:func:`decimal_digits`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from fractions import Fraction

import mpmath
import sympy

from .._validation import entropy_unit as check_entropy_unit
from .._validation import whole_number
from ..errors import InvalidArgument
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


__all__ = ["MAX_DIGITS", "RationalEvaluation", "SequencePosterior", "check_digits", "decimal_digits"]
