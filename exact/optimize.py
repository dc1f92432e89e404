"""Gradient descent on the objective H(Z_T | Y) - alpha * P(W_T = 1) (paper, eq. 4).

    theta_{k+1} = theta_k - eta * (grad H(Z_T | Y; theta_k) - alpha * grad P_{theta_k}(W_T = 1))

with a fixed step eta. :func:`minimize_objective` returns a :class:`scipy.optimize.OptimizeResult`: ``x`` (final
theta), ``fun`` (final objective), ``jac`` (its gradient), ``nit``, ``nfev``, ``status``, ``success``, ``message``
(from :data:`STATUS_MESSAGES`), plus ``history`` (one entry per evaluated theta, the first at theta_0 and the last at
the final theta), ``entropy``, ``success_probability`` and ``evaluation`` (the final :class:`~exact.result.Evaluation`).
Deterministic: the same inputs give the same trajectory.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
from scipy.optimize import OptimizeResult

from .enumeration import DEFAULT_MAX_SEQUENCES, evaluate
from .errors import InvalidModel
from .policy import FiniteStateController
from .product import ProductPOMDP
from .result import Evaluation, TimeConvention

STATUS_MESSAGES = {
    0: "completed the requested number of iterations",
    1: "the gradient's largest entry fell below gtol",
    2: "the objective became non-finite; stopped",
    99: "stopped by the callback",
}
METHODS = ("exact",)


def history_entry(iteration: int, ev: Evaluation) -> dict:
    """One row of an optimisation history."""
    return {
        "iteration": iteration,
        "entropy_bits": ev.entropy_bits,
        "entropy_nats": ev.entropy_nats,
        "success_probability": ev.success_probability,
        "objective": ev.objective,
    }


def minimize_objective(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    *,
    convention: TimeConvention | str = TimeConvention.OBSERVE_LAST,
    theta0: np.ndarray | None = None,
    alpha: float = 1.0,
    step: float = 0.5,
    iterations: int = 1000,
    entropy_unit: str = "bits",
    gtol: float | None = None,
    method: str = "exact",
    callback: Callable[[OptimizeResult], None] | None = None,
    max_sequences: int | None = DEFAULT_MAX_SEQUENCES,
    gradient: str = "true",
) -> OptimizeResult:
    """Fixed-step gradient descent of eq. (4) from ``theta0`` (default 0, the uniform policy).

    ``gradient="biased"`` descends the exact expectation of the authors' biased estimator (transition-last only;
    see :func:`exact.enumeration.evaluate`); the history still records the true values.
    ``callback(intermediate)`` is called after every evaluation with an OptimizeResult holding ``x``, ``fun``,
    ``nit`` and ``evaluation``; raising ``StopIteration`` in it ends the run with status 99.
    """
    if method not in METHODS:
        raise InvalidModel(f"unknown method {method!r} (known: {', '.join(METHODS)})")
    if int(iterations) != iterations or iterations < 0:
        raise InvalidModel(f"iterations must be a whole number >= 0; got {iterations!r}")
    if not (math.isfinite(step) and step > 0):
        raise InvalidModel(f"step must be a finite number > 0; got {step!r}")
    theta = np.zeros(controller.parameter_shape) if theta0 is None else np.array(theta0, dtype=float)

    def run(th: np.ndarray, budget) -> Evaluation:
        return evaluate(
            product, controller, th, horizon, convention=convention, alpha=alpha,
            entropy_unit=entropy_unit, max_sequences=budget, gradient=gradient,
        )

    ev = run(theta, max_sequences)  # refuses an enumeration too large before any descent
    history = [history_entry(0, ev)]
    status, nit = 0, 0
    while True:
        if not math.isfinite(ev.objective):
            status = 2
            break
        if callback is not None:
            try:
                callback(OptimizeResult(x=theta.copy(), fun=ev.objective, nit=nit, evaluation=ev))
            except StopIteration:
                status = 99
                break
        if gtol is not None and np.max(np.abs(ev.objective_gradient)) < gtol:
            status = 1
            break
        if nit == iterations:
            break
        theta = theta - step * ev.objective_gradient
        nit += 1
        ev = run(theta, None)
        history.append(history_entry(nit, ev))
    return OptimizeResult(
        x=theta,
        fun=ev.objective,
        jac=ev.objective_gradient,
        nit=nit,
        nfev=len(history),
        status=status,
        success=status in (0, 1, 99),
        message=STATUS_MESSAGES[status],
        history=history,
        entropy=ev.entropy,
        success_probability=ev.success_probability,
        evaluation=ev,
        method=method,
        gradient=gradient,
    )
