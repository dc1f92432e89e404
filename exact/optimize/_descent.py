"""The descents of the optimizers: the paper's fixed step (eq. 3) and scipy's gradient methods on exact values.

Each gets theta -> an evaluation (values and gradients) and returns a :class:`scipy.optimize.OptimizeResult`; the
user's callback sees parameter-shaped ``x`` and the evaluation after each iteration.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence

import numpy as np
from scipy.optimize import OptimizeResult, minimize

from .._validation import real_number, shown, whole_number
from ..engines.result import Evaluation
from ..engines.sampled import SampledEvaluation
from ..errors import InvalidArgument
from ._objective import ExactObjective
from ._result import MAX_ITERATIONS

#: The gradient methods of scipy.optimize.minimize that take an exact ``jac`` and need no Hessian.
SCIPY_METHODS = ("L-BFGS-B", "BFGS", "CG", "Newton-CG", "SLSQP", "trust-constr")
METHODS = ("fixed-step",) + SCIPY_METHODS
DEFAULT_METHOD = "L-BFGS-B"
#: The options of ``method="fixed-step"`` and their defaults: step eta, iterations, stop when max |grad| < gtol.
FIXED_STEP_OPTIONS = {"step": 0.5, "maxiter": 1000, "gtol": None}
FIXED_STEP_MESSAGES = {
    0: "the gradient's largest entry fell below gtol",
    1: "the maximum number of iterations was reached",
    2: "the objective became non-finite; stopped",
    99: "`callback` raised `StopIteration`.",
}
#: Package defaults of scipy's options, merged under the caller's: the objective is in bits, its gradients near a
#: saturated optimum are tiny, and scipy's own defaults (gtol 1e-5) stop L-BFGS-B far from it (docs/optimize.md).
SCIPY_DEFAULT_OPTIONS = {
    "L-BFGS-B": {"gtol": 1e-10, "ftol": 1e-15},
    "BFGS": {"gtol": 1e-10},
    "CG": {"gtol": 1e-10},
    "SLSQP": {"ftol": 1e-10, "maxiter": 500},
}


def method_options(method: str, options: dict | None) -> dict:
    """The options of ``method`` with the defaults filled in: :data:`FIXED_STEP_OPTIONS` (checked; an unknown
    one raises :class:`~exact.errors.InvalidArgument`) or :data:`SCIPY_DEFAULT_OPTIONS` under the caller's."""
    options = dict(options or {})
    if method != "fixed-step":
        return {**SCIPY_DEFAULT_OPTIONS.get(method, {}), **options}
    unknown = sorted(set(options) - set(FIXED_STEP_OPTIONS))
    if unknown:
        raise InvalidArgument(
            f"unknown option {unknown[0]!r} for method='fixed-step' (known: {', '.join(FIXED_STEP_OPTIONS)})"
        )
    options = {**FIXED_STEP_OPTIONS, **options}
    check_fixed_step_options(options)
    return options


def check_fixed_step_options(options: dict) -> None:
    """Check (and normalise, in place) the fixed step's ``step`` > 0, ``maxiter`` >= 0 and ``gtol`` >= 0 or None."""
    options["step"] = real_number(options["step"], "option step", positive=True)
    options["maxiter"] = whole_number(options["maxiter"], "option maxiter", least=0, most=MAX_ITERATIONS)
    if options["gtol"] is not None:
        options["gtol"] = real_number(options["gtol"], "option gtol")
        if options["gtol"] < 0:
            raise InvalidArgument(f"option gtol must be a number >= 0 or None; got {shown(options['gtol'])}")


#: A user's callback: called after each iteration with an OptimizeResult (``x``, ``fun``, ``nit``, ``evaluation``).
Callback = Callable[[OptimizeResult], None]


def fixed_step(
    evaluate_at: Callable[[np.ndarray], Evaluation | SampledEvaluation],
    theta: np.ndarray,
    options: dict,
    callback: Callback | None,
) -> tuple[OptimizeResult, Evaluation | SampledEvaluation]:
    """The loop of eq. (3): theta <- theta - step * objective_gradient, with the stopping rules of
    :data:`FIXED_STEP_MESSAGES`; ``evaluate_at(theta)`` gives the values and gradients at theta."""
    step, maxiter, gtol = options["step"], options["maxiter"], options["gtol"]
    ev = evaluate_at(theta)
    status, nit, nfev = 1, 0, 1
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
        if gtol is not None and np.max(np.abs(ev.objective_gradient), initial=0.0) < gtol:
            status = 0
            break
        if nit == maxiter:
            break
        theta = theta - step * ev.objective_gradient
        nit += 1
        ev = evaluate_at(theta)
        nfev += 1
    result = OptimizeResult(
        x=theta,
        fun=ev.objective,
        jac=ev.objective_gradient,
        nit=nit,
        nfev=nfev,
        status=status,
        success=status == 0,
        message=FIXED_STEP_MESSAGES[status],
    )
    return result, ev


def scipy_minimize(
    objective: ExactObjective,
    theta: np.ndarray,
    method: str,
    options: dict,
    callback: Callback | None,
    value: Callable[[Evaluation], tuple[float, np.ndarray]],
    constraints: Sequence[object] = (),
) -> OptimizeResult:
    """scipy.optimize.minimize on the flattened parameters, f and its exact gradient from ``value(evaluation)``;
    the user's callback sees parameter-shaped x and the evaluation."""
    shape = theta.shape
    iterations = [0]

    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        f, g = value(objective(x))
        return f, np.asarray(g, dtype=float).ravel()

    def on_iteration(intermediate_result: OptimizeResult) -> None:
        # scipy passes an OptimizeResult to a callback with this parameter name; SLSQP before scipy 1.16 the iterate
        x = getattr(intermediate_result, "x", intermediate_result)
        iterations[0] += 1
        ev = objective.mark_iteration(x)
        if callback is not None:
            callback(OptimizeResult(x=np.reshape(x, shape).copy(), fun=value(ev)[0], nit=iterations[0], evaluation=ev))

    with warnings.catch_warnings():
        # trust-constr warns that a jac-only problem's Hessian is approximated (its documented default)
        warnings.filterwarnings("ignore", message="delta_grad == 0.0", category=UserWarning)
        result = minimize(
            fun,
            theta.ravel(),
            jac=True,
            method=method,
            options=options or None,
            callback=on_iteration,
            constraints=constraints,
        )
    result.x = np.reshape(result.x, shape)
    result.jac = np.reshape(value(objective(result.x))[1], shape)
    if "nit" not in result:
        result.nit = iterations[0]
    return result


__all__ = [
    "Callback",
    "DEFAULT_METHOD",
    "FIXED_STEP_MESSAGES",
    "FIXED_STEP_OPTIONS",
    "METHODS",
    "SCIPY_DEFAULT_OPTIONS",
    "SCIPY_METHODS",
    "check_fixed_step_options",
    "fixed_step",
    "method_options",
    "scipy_minimize",
]
