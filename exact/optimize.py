"""Gradient descent on the objective H(Z_T | Y) - alpha * P(W_T = 1) (paper, eq. 4).

    theta_{k+1} = theta_k - eta * (grad H(Z_T | Y; theta_k) - alpha * grad P_{theta_k}(W_T = 1))

with a fixed step eta. :func:`minimize_objective` returns a :class:`scipy.optimize.OptimizeResult`: ``x`` (final
theta), ``fun`` (final objective), ``jac`` (its gradient), ``nit``, ``nfev``, ``status``, ``success``, ``message``
(from :data:`STATUS_MESSAGES`), plus ``history`` (one entry per evaluated theta, the first at theta_0 and the last at
the final theta), ``entropy``, ``success_probability``, ``evaluation`` (the final :class:`~exact.result.Evaluation`, or
:class:`~exact.estimators.SampledEvaluation` for ``method="sampled"``), ``method`` and ``gradient``.
Deterministic: the same inputs (with a seeded ``rng`` for ``method="sampled"``) give the same trajectory.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
from scipy.optimize import OptimizeResult

from .engines import DEFAULT_ENGINE, evaluate
from .enumeration import DEFAULT_MAX_SEQUENCES
from .merged import DEFAULT_MAX_NODES
from .errors import InvalidArgument
from .estimators import SampledEvaluation, Sampler, generator
from .policy import FiniteStateController
from .product import ProductPOMDP
from .result import Evaluation, TimeConvention
from .validation import parameter_array, real_number, shown, whole_number

STATUS_MESSAGES = {
    0: "completed the requested number of iterations",
    1: "the gradient's largest entry fell below gtol",
    2: "the objective became non-finite; stopped",
    99: "stopped by the callback",
}
METHODS = ("exact", "sampled")
#: Samples per iteration of ``method="sampled"`` when not given (the paper's M).
DEFAULT_SAMPLES = 1000
#: Most descent steps one call accepts (a larger count is a mistake, not a long run).
MAX_ITERATIONS = 10_000_000


def history_entry(iteration: int, ev: Evaluation | SampledEvaluation) -> dict:
    """One row of an optimisation history; a sampled evaluation adds the standard errors of its estimates."""
    entry = {
        "iteration": iteration,
        "entropy_bits": ev.entropy_bits,
        "entropy_nats": ev.entropy_nats,
        "success_probability": ev.success_probability,
        "objective": ev.objective,
    }
    if isinstance(ev, SampledEvaluation):
        entry.update(entropy_bits_se=ev.entropy_bits_se, success_probability_se=ev.success_probability_se,
                     objective_se=ev.objective_se)
    return entry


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
    engine: str = DEFAULT_ENGINE,
    max_nodes: int | None = DEFAULT_MAX_NODES,
    samples: int | None = None,
    rng: np.random.Generator | int | None = None,
    baseline: str | None = None,
    success_estimator: str | None = None,
) -> OptimizeResult:
    """Fixed-step gradient descent of eq. (4) from ``theta0`` (default 0, the uniform policy).

    ``method="exact"`` descends the exact gradients of :func:`exact.engines.evaluate` with ``engine`` ('merged', the
    default, or 'tree'; ``max_nodes`` and ``max_sequences`` bound them). ``method="sampled"`` is the paper's algorithm: every iteration draws ``samples`` fresh sequences
    (default :data:`DEFAULT_SAMPLES`) from ``rng`` (a Generator, a seed, or None for fresh entropy; seeded runs are
    deterministic) and descends the estimates of :func:`exact.estimators.estimate` with ``baseline`` (default None,
    the paper's) and ``success_estimator`` (default 'posterior'); its history records the estimates and their
    standard errors, and ``evaluation`` is the last :class:`~exact.estimators.SampledEvaluation`.

    ``gradient="biased"`` descends the authors' biased estimator (transition-last only): its exact expectation
    (exact) or its samples (sampled); the history still records the values, which it does not change.
    ``callback(intermediate)`` is called after every evaluation with an OptimizeResult holding ``x``, ``fun``,
    ``nit`` and ``evaluation``; raising ``StopIteration`` in it ends the run with status 99.
    """
    if method not in METHODS:
        raise InvalidArgument(f"unknown method {shown(method)} (known: {', '.join(METHODS)})")
    iterations = whole_number(iterations, "iterations", least=0, most=MAX_ITERATIONS)
    step = real_number(step, "step", positive=True)
    if gtol is not None:
        gtol = real_number(gtol, "gtol")
    theta = np.zeros(controller.parameter_shape) if theta0 is None else parameter_array(theta0, "theta0").copy()
    loop = dict(theta=theta, step=step, iterations=int(iterations), gtol=gtol, callback=callback)
    objective = dict(alpha=alpha, entropy_unit=entropy_unit, gradient=gradient)
    if method == "exact":
        sampling = {"samples": samples, "rng": rng, "baseline": baseline, "success_estimator": success_estimator}
        given = [name for name, value in sampling.items() if value is not None]
        if given:
            raise InvalidArgument(f"{', '.join(given)} apply to method='sampled' only; method is 'exact'")
        budgets = dict(engine=engine, max_sequences=max_sequences, max_nodes=max_nodes)
        result = _descend_exact(product, controller, horizon, convention, objective, loop, budgets)
    else:
        estimators = dict(baseline=baseline, success_estimator=success_estimator or "posterior")
        result = _descend_sampled(product, controller, horizon, convention, objective, loop,
                                  DEFAULT_SAMPLES if samples is None else samples, rng, estimators)
    result.update(method=method, gradient=gradient)
    return result


def _descend_exact(product, controller, horizon, convention, objective: dict, loop: dict, budgets: dict) -> OptimizeResult:
    """The descent on :func:`~exact.engines.evaluate`; the first call refuses an evaluation too large before any
    descent, the later ones run without the size checks."""

    def evaluate_at(theta: np.ndarray, first: bool) -> Evaluation:
        limits = budgets if first else {**budgets, "max_sequences": None, "max_nodes": None}
        return evaluate(product, controller, theta, horizon, convention=convention, **limits, **objective)

    return _descend(evaluate_at, **loop)


def _descend_sampled(
    product, controller, horizon, convention, objective: dict, loop: dict, samples: int, rng, estimators: dict
) -> OptimizeResult:
    """The paper's algorithm: the descent on :meth:`~exact.estimators.Sampler.estimate`, ``samples`` fresh sequences
    an iteration, all drawn from one generator."""
    sampler = Sampler(product, controller, horizon, convention)
    draws = generator(rng)

    def estimate_at(theta: np.ndarray, first: bool) -> SampledEvaluation:
        return sampler.estimate(theta, samples, draws, **objective, **estimators)

    result = _descend(estimate_at, **loop)
    result.update(samples=samples)
    return result


def _descend(
    evaluate_at: Callable[[np.ndarray, bool], Evaluation | SampledEvaluation],
    *,
    theta: np.ndarray,
    step: float,
    iterations: int,
    gtol: float | None,
    callback: Callable[[OptimizeResult], None] | None,
) -> OptimizeResult:
    """The loop of eq. (4) shared by every method: theta <- theta - step * objective_gradient, with the stopping
    rules of :data:`STATUS_MESSAGES`; ``evaluate_at(theta, first)`` gives the values and gradients at theta."""
    ev = evaluate_at(theta, True)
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
        ev = evaluate_at(theta, False)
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
    )
