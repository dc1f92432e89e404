"""The result protocol every engine's result follows, and the frozen bases that declare its fields once.

Every result -- :class:`Evaluation` (the merged, tree and per-call engines), the value-only pass's
:class:`~exact.engines.graph.forward.ValueEvaluation`, the estimates' :class:`~exact.engines.sampled.SampledEvaluation`,
:class:`~exact.engines.rational.RationalEvaluation` and :class:`~exact.engines.symbolic.SymbolicEvaluation` --
answers

- ``entropy_bits``, ``entropy_nats``: H(C | Y) in bits and in nats (H(Z_T | Y) for the paper's bit);
- ``success_probability``: P(W_T = 1); ``secret_probability``: P(Z_T = 1) (P(C = class 0) for a categorical secret);
- ``objective``: H(C | Y) - alpha P(W_T = 1) (Problem 2), H in the result's ``entropy_unit``, with its ``alpha``;
- ``horizon``: T; ``convention``: the :class:`~exact.model.time.TimeConvention`.

:class:`Result` states this as a :class:`typing.Protocol` (``isinstance(result, Result)`` checks it). The kind of
number is the result's: floats (estimates, with ``*_se`` standard errors beside them); for the rational result the
probabilities are Fractions and H and the objective floats; for the symbolic result all are sympy expressions. Forms
that take a precision or another unit have their own names: ``entropy_digits(n)``, ``entropy_value(n)``,
``objective_digits(n)``, ``entropy_expression(unit)`` (rational), ``entropy_expression(unit)`` and
``objective_expression(alpha, unit)`` (symbolic).

The fields are declared once, in three frozen bases: :class:`ResultFields` (every result, generic in its kind of
number; also the certified interval :class:`~exact.engines.bounds.compiled.BoundedEvaluation`, which has no single
H), :class:`FloatResult` (H in nats and the derived quantities, in floats) and :class:`GradientResult` (with the two
gradients). Their fields are keyword-only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from ..model.time import TimeConvention

LN2 = math.log(2.0)

#: The kind of a result's probabilities and ``alpha`` (float, Fraction, sympy expression).
NumberT = TypeVar("NumberT")
ProbabilityT_co = TypeVar("ProbabilityT_co", covariant=True)
EntropyT_co = TypeVar("EntropyT_co", covariant=True)


@runtime_checkable
class Result(Protocol[ProbabilityT_co, EntropyT_co]):
    """What every engine's result answers (module docstring), in its kinds of number.

    ``Result[P, H]``: ``P`` is the kind of the probabilities and of ``alpha``, ``H`` that of the entropy and the
    objective: ``Result[float, float]`` for the float engines, ``Result[Fraction, float]`` for the rational one.

    Examples
    --------
    >>> import exact
    >>> from exact.engines.result import Result
    >>> problem = exact.load_example("uav-ground-robot")
    >>> c = problem.controller()
    >>> ev = exact.evaluate(problem.product, c, c.zero_parameters(), 2)
    >>> isinstance(ev, Result), round(ev.objective, 6)
    (True, 0.833333)
    """

    @property
    def entropy_bits(self) -> EntropyT_co: ...

    @property
    def entropy_nats(self) -> EntropyT_co: ...

    @property
    def objective(self) -> EntropyT_co: ...

    @property
    def success_probability(self) -> ProbabilityT_co: ...

    @property
    def secret_probability(self) -> ProbabilityT_co: ...

    @property
    def alpha(self) -> ProbabilityT_co: ...

    @property
    def entropy_unit(self) -> str: ...

    @property
    def horizon(self) -> int: ...

    @property
    def convention(self) -> TimeConvention: ...


@dataclass(frozen=True, kw_only=True)
class ResultFields(Generic[NumberT]):
    """The fields every result holds, in its kind of number ``NumberT``.

    ``success_probability`` = P(W_T = 1); ``secret_probability`` = P(C = class 0) (P(Z_T = 1) for the bit);
    ``horizon`` = T; ``convention`` the time convention; ``alpha`` and ``entropy_unit`` ('bits' or 'nats') define
    the objective H - alpha P (Problem 2); ``class_names`` and ``class_probabilities`` are the secret's classes C and
    P(C = c) (:mod:`exact.model.secret`; for the paper's bit ('Z=1', 'Z=0')).
    """

    success_probability: NumberT
    secret_probability: NumberT
    horizon: int
    convention: TimeConvention
    alpha: NumberT
    entropy_unit: str = "bits"
    class_probabilities: tuple[NumberT, ...] = ()
    class_names: tuple[str, ...] = ()


@dataclass(frozen=True, kw_only=True)
class FloatResult(ResultFields[float]):
    """The fields of a float result: those of :class:`ResultFields` and ``entropy_nats`` = H(C | Y) in nats, with
    the derived ``entropy_bits`` = H / log 2, ``entropy`` (in ``entropy_unit``) and ``objective`` = H - alpha P."""

    entropy_nats: float

    @property
    def entropy_bits(self) -> float:
        """H(C | Y) in bits, H_nats / log 2."""
        return self.entropy_nats / LN2

    @property
    def entropy(self) -> float:
        """H(C | Y) in ``entropy_unit``."""
        return self.entropy_bits if self.entropy_unit == "bits" else self.entropy_nats

    @property
    def objective(self) -> float:
        """H(C | Y) - alpha * P(W_T = 1), H in ``entropy_unit`` (Problem 2)."""
        return self.entropy - self.alpha * self.success_probability

    def values_dict(self) -> dict[str, object]:
        """The values every float result reports, JSON-ready and in this order (the head of each ``to_dict``): H
        in bits and nats, P(W_T = 1), P(Z_T = 1), the objective, alpha and the entropy unit."""
        return {
            "entropy_bits": self.entropy_bits,
            "entropy_nats": self.entropy_nats,
            "success_probability": self.success_probability,
            "secret_probability": self.secret_probability,
            "objective": self.objective,
            "alpha": self.alpha,
            "entropy_unit": self.entropy_unit,
        }


@dataclass(frozen=True, kw_only=True)
class GradientResult(FloatResult):
    """A float result with gradients: ``entropy_gradient_nats`` = grad H (nats) and ``success_gradient`` = grad P
    in the controller's parameter shape; ``gradient`` is 'true', or 'biased' for the authors' estimator
    (docs/conventions.md)."""

    entropy_gradient_nats: NDArray[np.float64]
    success_gradient: NDArray[np.float64]
    gradient: str = "true"

    @property
    def entropy_gradient_bits(self) -> NDArray[np.float64]:
        """grad H in bits."""
        return self.entropy_gradient_nats / LN2

    @property
    def entropy_gradient(self) -> NDArray[np.float64]:
        """grad H in ``entropy_unit``."""
        return self.entropy_gradient_bits if self.entropy_unit == "bits" else self.entropy_gradient_nats

    @property
    def objective_gradient(self) -> NDArray[np.float64]:
        """grad H - alpha * grad P, the descent direction of eq. (3)."""
        return self.entropy_gradient - self.alpha * self.success_gradient


@dataclass(frozen=True, kw_only=True)
class Evaluation(GradientResult):
    """Exact values and gradients for one (product, controller, theta, horizon, convention).

    H(C | Y) = -sum_y P(y) sum_c P(c | y) log P(c | y) (Problem 2; H(Z_T | Y) for the paper's bit), P(W_T = 1) =
    sum_y P(y) P(W_T = 1 | y), and their gradients (Lemma 1, Props. 3 and 5); the objective is H - alpha P (eq. 3).

    Attributes
    ----------
    entropy_nats, success_probability, secret_probability : float
        H(C | Y) in nats, P(W_T = 1), P(C = class 0) (P(Z_T = 1) for the bit).
    entropy_gradient_nats, success_gradient : numpy.ndarray
        grad H (nats) and grad P, in the controller's parameter shape.
    sequences : int
        The number of observation-action sequences of positive probability.
    total_probability : float
        sum_y P(y), 1 up to rounding.
    horizon : int
        T.
    convention : TimeConvention
        The time convention (:mod:`exact.model.time`).
    engine : str
        The engine that ran.
    alpha : float
        The weight of P in the objective.
    entropy_unit : str
        'bits' or 'nats': the unit of H in ``entropy`` and ``objective``.
    gradient : str
        'true', or 'biased' for the exact expectation of the authors' estimator (docs/conventions.md).
    nodes : int or None
        The merged nodes the merged engine built (None for the tree engine, which visits ``sequences`` leaves).
    class_names, class_probabilities : tuple
        The secret's classes C and P(C = c) (:mod:`exact.model.secret`); for the paper's bit ('Z=1', 'Z=0').
    observer : str
        What Y holds: 'observations+actions' (the paper's) or 'observations' (:mod:`exact.engines.percall`).

    Examples
    --------
    The paper's example at horizon 2 under the uniform controller (theta = 0):

    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> c = problem.controller()
    >>> ev = exact.evaluate(problem.product, c, c.zero_parameters(), 2)
    >>> print(f"{ev.entropy_bits:.6f} {ev.success_probability:.6f} {ev.objective:.6f}")
    1.000000 0.166667 0.833333
    >>> ev.objective_gradient.shape == c.parameter_shape, ev.sequences
    (True, 51)
    """

    sequences: int
    total_probability: float
    engine: str
    nodes: int | None = None
    observer: str = "observations+actions"

    def to_dict(self) -> dict[str, object]:
        """Plain JSON-ready dict (gradients as nested lists in the parameter array's shape)."""
        return {
            **self.values_dict(),
            "sequences": self.sequences,
            "total_probability": self.total_probability,
            "horizon": self.horizon,
            "convention": self.convention.value,
            "engine": self.engine,
            "gradient": self.gradient,
            "nodes": self.nodes,
            "class_probabilities": dict(zip(self.class_names, self.class_probabilities, strict=True)),
            "observer": self.observer,
            "entropy_gradient": self.entropy_gradient.tolist(),
            "success_gradient": self.success_gradient.tolist(),
            "objective_gradient": self.objective_gradient.tolist(),
        }


__all__ = ["Evaluation", "FloatResult", "GradientResult", "LN2", "Result", "ResultFields"]
