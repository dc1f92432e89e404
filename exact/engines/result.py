"""What every engine shares: the time convention, the result type and the result protocol.

Time conventions (the one definition all engines use; horizon T >= 1 for ``TRANSITION_LAST``, T >= 0 for
``OBSERVE_LAST``). At every decision step t the controller draws a_t ~ psi(.|x_t) with the memory x_t of
o_0..o_{t-1}, the current state v_t emits o_t ~ E(.|v_t, a_t), the memory is updated with o_t, and the state moves
to v_{t+1} ~ Delta(.|v_t, a_t).

- ``OBSERVE_LAST`` (``"observe-last"``, the paper, Problem 2 and Prop. 4): T + 1 decisions t = 0..T,
  y = (o_{0:T}, a_{0:T}); the last step emits o_T from v_T but does not move; W_T and Z_T are read on v_T,
  so P(Z_T = 1 | y) = sum_{v in F_sec} E(o_T|v,a_T) alpha_T(v) / sum_v E(o_T|v,a_T) alpha_T(v).
- ``TRANSITION_LAST`` (``"transition-last"``, what the authors' code computes): T decisions t = 0..T-1,
  y = (o_{0:T-1}, a_{0:T-1}); W_T and Z_T are read on the state v_T reached by the last transition, which emits
  nothing: P(Z_T = 1 | y) = sum_{v in F_sec} alpha_T(v) / sum_v alpha_T(v). (Their trailing dummy pair
  (a_T = e, o_T = n) is deterministic and carries no information, so it is left out of y.)

Here alpha_t(v) = P(v_t = v, o_{0:t-1} | a_{0:t-1}) is the forward vector of Prop. 1.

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
from enum import Enum

import numpy as np

from .._validation import horizon as validated_horizon
from .._validation import shown
from ..errors import InvalidArgument

LN2 = math.log(2.0)


class TimeConvention(str, Enum):
    """The two time conventions (module docstring). A :class:`~exact.model.product.ProductPOMDP` carries its own
    (``product.convention``); every engine, estimator and exporter reads it from there. This class owns the rules
    that follow from a convention: how many decisions a horizon has, which horizons are valid, which steps move."""

    OBSERVE_LAST = "observe-last"
    TRANSITION_LAST = "transition-last"

    @property
    def least_horizon(self) -> int:
        """The smallest valid horizon: 0 for observe-last (one decision, no move), 1 for transition-last."""
        return 0 if self is TimeConvention.OBSERVE_LAST else 1

    def decisions(self, horizon: int) -> int:
        """Number of decision steps (actions drawn from the controller) for horizon T: T + 1 or T."""
        return horizon + 1 if self is TimeConvention.OBSERVE_LAST else horizon

    def moves(self, t: int, decisions: int) -> bool:
        """Whether decision t (0-based, of ``decisions``) moves the state: every one, except the last decision
        under observe-last (it emits o_T from v_T and stops)."""
        return t < decisions - 1 or self is TimeConvention.TRANSITION_LAST

    def check_horizon(self, horizon) -> int:
        """``horizon`` as an int, refused (:class:`~exact.errors.InvalidArgument`) unless it is a whole number from
        :attr:`least_horizon` to :data:`exact._validation.MAX_HORIZON` (:func:`exact._validation.horizon`)."""
        return validated_horizon(horizon, least=self.least_horizon, convention=self.value)


def product_convention(product, convention=None) -> TimeConvention:
    """The convention of ``product`` (``product.convention``). ``convention``, where a caller still states one, is
    a check only: a different one is refused (:class:`~exact.errors.InvalidArgument`), never an override, because
    the same product under the other convention is another problem (docs/conventions.md)."""
    own = TimeConvention(product.convention)
    if convention is not None:
        stated = time_convention(convention)
        if stated is not own:
            raise InvalidArgument(
                f"convention={stated.value!r} contradicts the product's own convention {own.value!r}; the product "
                f"carries its convention (give a product built with the one you mean, e.g. "
                f"product.with_convention({stated.value!r}), or drop the argument)"
            )
    return own


def time_convention(value) -> TimeConvention:
    """``value`` (a :class:`TimeConvention` or its string) as a TimeConvention; anything else raises
    :class:`~exact.errors.InvalidArgument` naming the known ones."""
    try:
        return TimeConvention(value)
    except (ValueError, TypeError):
        known = ", ".join(repr(c.value) for c in TimeConvention)
        raise InvalidArgument(f"convention must be one of {known}; got {shown(value)}") from None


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
