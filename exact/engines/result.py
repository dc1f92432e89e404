"""What every engine shares: the result type and the result protocol (the time conventions are
:mod:`exact.model.time`).

The result protocol (the one place it is written). Every result type -- :class:`Evaluation` (the merged and tree
engines), :class:`~exact.engines.sampled.SampledEvaluation` (estimates), :class:`~exact.engines.rational_results.RationalEvaluation`
and :class:`~exact.engines.symbolic.SymbolicEvaluation` -- has the attributes

- ``entropy_bits``, ``entropy_nats``: H(Z_T | Y) in bits and in nats;
- ``success_probability``: P(W_T = 1); ``secret_probability``: P(Z_T = 1);
- ``objective``: H(Z_T | Y) - alpha P(W_T = 1) (Problem 2), H in the result's ``entropy_unit``, with its ``alpha``;
- ``horizon``: T; ``convention``: the :class:`TimeConvention`.

Their type is the result's kind of number: floats (estimates, with ``*_se`` standard errors beside them); for the
rational result the probabilities are Fractions and H and the objective floats; for the symbolic result all are
sympy expressions. Forms that take a precision or another unit have their own names: ``entropy_digits(n)``,
``entropy_value(n)``, ``objective_digits(n)``, ``entropy_expression(unit)`` (rational), ``entropy_expression(unit)``
and ``objective_expression(alpha, unit)`` (symbolic).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.time import TimeConvention

LN2 = math.log(2.0)


@dataclass(frozen=True)
class Evaluation:
    """Exact values and gradients for one (product, controller, theta, horizon, convention).

    Fields: ``entropy_nats`` = H(Z_T | Y) in nats; ``success_probability`` = P(W_T = 1); ``secret_probability`` =
    P(Z_T = 1); ``entropy_gradient_nats`` and ``success_gradient`` in the controller's parameter shape;
    ``alpha`` and ``entropy_unit`` ('bits' or 'nats') define the objective H - alpha * P (eq. 3);
    ``sequences`` = number of observation-action sequences of positive probability;
    ``total_probability`` = sum_y P(y) (1 up to rounding); ``engine`` names the engine that ran; ``gradient`` is
    'true', or 'biased' for the exact expectation of the authors' estimator (docs/conventions.md); ``nodes`` is the number of
    merged nodes the merged engine built (None for the tree engine, which visits ``sequences`` leaves);
    ``class_names`` and ``class_probabilities`` are the secret's classes C and P(C = c) (:mod:`exact.model.secret`; for the
    paper's bit ('Z=1', 'Z=0'), so ``secret_probability`` = P(C = class 0)), and the entropy is H(C | Y);
    ``observer`` says what Y holds: 'observations+actions' (the paper's) or 'observations' (:mod:`exact.engines.percall`).
    """

    entropy_nats: float
    success_probability: float
    secret_probability: float
    entropy_gradient_nats: np.ndarray
    success_gradient: np.ndarray
    sequences: int
    total_probability: float
    horizon: int
    convention: TimeConvention
    engine: str
    alpha: float = 1.0
    entropy_unit: str = "bits"
    gradient: str = "true"
    nodes: int | None = None
    class_probabilities: tuple[float, ...] = ()
    class_names: tuple[str, ...] = ()
    observer: str = "observations+actions"

    @property
    def entropy_bits(self) -> float:
        return self.entropy_nats / LN2

    @property
    def entropy_gradient_bits(self) -> np.ndarray:
        return self.entropy_gradient_nats / LN2

    @property
    def entropy(self) -> float:
        """H(Z_T | Y) in ``entropy_unit``."""
        return self.entropy_bits if self.entropy_unit == "bits" else self.entropy_nats

    @property
    def entropy_gradient(self) -> np.ndarray:
        return self.entropy_gradient_bits if self.entropy_unit == "bits" else self.entropy_gradient_nats

    @property
    def objective(self) -> float:
        """H(Z_T | Y) - alpha * P(W_T = 1), H in ``entropy_unit`` (Problem 2)."""
        return self.entropy - self.alpha * self.success_probability

    @property
    def objective_gradient(self) -> np.ndarray:
        """grad H - alpha * grad P, the descent direction of eq. (3)."""
        return self.entropy_gradient - self.alpha * self.success_gradient

    def to_dict(self) -> dict:
        """Plain JSON-ready dict (gradients as nested lists in the parameter array's shape)."""
        return {
            "entropy_bits": self.entropy_bits,
            "entropy_nats": self.entropy_nats,
            "success_probability": self.success_probability,
            "secret_probability": self.secret_probability,
            "objective": self.objective,
            "alpha": self.alpha,
            "entropy_unit": self.entropy_unit,
            "sequences": self.sequences,
            "total_probability": self.total_probability,
            "horizon": self.horizon,
            "convention": self.convention.value,
            "engine": self.engine,
            "gradient": self.gradient,
            "nodes": self.nodes,
            "class_probabilities": dict(zip(self.class_names, self.class_probabilities)),
            "observer": self.observer,
            "entropy_gradient": self.entropy_gradient.tolist(),
            "success_gradient": self.success_gradient.tolist(),
            "objective_gradient": self.objective_gradient.tolist(),
        }
