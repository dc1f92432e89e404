"""The constrained forms: min H(Z_T | Y) s.t. P(W_T = 1) >= p, and max P(W_T = 1) s.t. H(Z_T | Y) <= h.

Both run SLSQP (or trust-constr) on the exact values and the exact gradients of the objective and the constraint,
from the starts of :func:`exact.optimize.minimize.minimize_objective`, and take its solver keywords (``method``,
``theta0``, ``entropy_unit``, ``options``, ``callback``, ``starts``, ``seed``, ``engine``, ``graph``), written once
there. A run that ends infeasible by more than :data:`FEASIBILITY_TOLERANCE` is not a success; a multi-start
returns the best feasible run.
"""

from __future__ import annotations

import functools
import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.optimize import NonlinearConstraint

from .._validation import choice
from ..engines.graph.compiled import SequenceGraph
from ..engines.options import EngineOptions, as_engine_options
from ..engines.result import Evaluation
from ..errors import InvalidArgument
from ..model.controllers import FiniteStateController
from ..model.product import ProductPOMDP
from ._descent import DEFAULT_METHOD, SCIPY_DEFAULT_OPTIONS, SCIPY_METHODS, Callback, scipy_minimize
from ._objective import ExactObjective
from ._result import ControllerOptimizeResult, finish, multistart, start_points
from .minimize import minimize_objective

#: Constrained forms: methods that take nonlinear constraints.
CONSTRAINED_METHODS = ("SLSQP", "trust-constr")
#: Largest constraint violation a constrained result may have and still be reported a success.
FEASIBILITY_TOLERANCE = 1e-8

if TYPE_CHECKING:  # the distributed engine's graph, duck-typed like SequenceGraph
    from ..engines.distributed.graph import DistributedGraph


@dataclass(frozen=True)
class ConstrainedForm:
    """min ``value(ev)`` s.t. ``constraint(ev)[0] >= 0`` (its gradient ``constraint(ev)[1]``) when ``bound`` is
    given; ``what`` states the constraint in the result."""

    value: Callable[[Evaluation], tuple[float, np.ndarray]]
    constraint: Callable[[Evaluation], tuple[float, np.ndarray]]
    bound: float | None
    what: str


def _constraints(form: ConstrainedForm, method: str, objective: ExactObjective) -> tuple[object, ...]:
    """The constraint of ``form`` in the format of scipy's ``method`` (none without a bound)."""
    if form.bound is None:
        return ()

    def c_value(x: np.ndarray) -> float:
        return form.constraint(objective(x))[0]

    def c_jac(x: np.ndarray) -> np.ndarray:
        return np.asarray(form.constraint(objective(x))[1], dtype=float).ravel()

    if method == "SLSQP":
        return ({"type": "ineq", "fun": c_value, "jac": c_jac},)
    return (NonlinearConstraint(c_value, 0.0, np.inf, jac=lambda x: c_jac(x)[None, :]),)


def _constrained(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    form: ConstrainedForm,
    *,
    method: str | None,
    theta0: np.ndarray | None,
    entropy_unit: str,
    options: dict | None,
    callback: Callback | None,
    starts: int,
    seed: int | None,
    engine: str | EngineOptions,
    graph: SequenceGraph | DistributedGraph | None,
) -> ControllerOptimizeResult:
    """Shared body of :func:`minimize_entropy` and :func:`maximize_success`: minimise ``form.value`` subject to
    its constraint, from every start; feasible runs first, then the value."""
    method = method or ("SLSQP" if form.bound is not None else DEFAULT_METHOD)
    choice(method, "method", CONSTRAINED_METHODS if form.bound is not None else SCIPY_METHODS)
    starts_list = start_points(controller, theta0, starts, seed)
    objective = ExactObjective(
        product,
        controller,
        horizon,
        engine=as_engine_options(engine),
        alpha=0.0,
        entropy_unit=entropy_unit,
        gradient="true",
        graph=graph,
    )
    constraints = _constraints(form, method, objective)
    settings = {**SCIPY_DEFAULT_OPTIONS.get(method, {}), **(options or {})}

    def run(theta: np.ndarray) -> ControllerOptimizeResult:
        objective.new_run()
        result = scipy_minimize(objective, theta, method, settings, callback, form.value, constraints)
        ev = objective(result.x)
        out = finish(result, controller, objective, ev, method, "exact", objective.history)
        violation = 0.0 if form.bound is None else max(0.0, -form.constraint(ev)[0])
        out.update(constraint_violation=violation, constraint=form.what)
        if violation > FEASIBILITY_TOLERANCE:
            out.update(
                success=False,
                message=f"{out.message} (the constraint {form.what} is violated by "
                f"{violation:.3g}: infeasible, or not reached from this start)",
            )
        return out

    return multistart(
        run,
        starts_list,
        key=lambda r: (r.constraint_violation > FEASIBILITY_TOLERANCE, r.fun),
        summary=("constraint_violation",),
    )


#: The keywords of :func:`~exact.optimize.minimize.minimize_objective` that belong to its objective H - alpha P or
#: to the sampled estimator; the constrained forms take all its other keywords.
_OBJECTIVE_KEYWORDS = ("alpha", "gradient", "sampling")


def _constrained_form(form: Callable[..., ControllerOptimizeResult]) -> Callable[..., ControllerOptimizeResult]:
    """Decorator of the constrained forms, written ``form(product, controller, horizon, *, <bound>=None,
    **solver)``: their signature (``help()``, :func:`inspect.signature`) is ``form``'s own with ``**solver`` spelled
    out as the keywords of :func:`~exact.optimize.minimize.minimize_objective` less :data:`_OBJECTIVE_KEYWORDS`
    (``method`` defaulting to None: SLSQP with a bound, L-BFGS-B without), so those keywords are written and
    documented once, there. A call is bound to that signature (a wrong keyword is a TypeError naming the form) and
    ``form`` gets every keyword, the defaults filled in."""
    own = inspect.signature(form)
    shared = [
        p.replace(default=None, annotation="str | None") if p.name == "method" else p
        for p in inspect.signature(minimize_objective).parameters.values()
        if p.kind is p.KEYWORD_ONLY and p.name not in _OBJECTIVE_KEYWORDS
    ]
    signature = own.replace(parameters=[p for p in own.parameters.values() if p.kind is not p.VAR_KEYWORD] + shared)

    @functools.wraps(form)
    def bound_form(*args: object, **kwargs: object) -> ControllerOptimizeResult:
        try:
            call = signature.bind(*args, **kwargs)
        except TypeError as error:
            raise TypeError(f"{form.__name__}(): {error}") from None
        call.apply_defaults()
        return form(**call.arguments)

    bound_form.__signature__ = signature  # type: ignore[attr-defined]
    return bound_form


@_constrained_form
def minimize_entropy(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    *,
    min_success: float | None = None,
    **solver: Any,
) -> ControllerOptimizeResult:
    """min H(Z_T | Y) subject to P(W_T = 1) >= ``min_success``, with the exact gradients of both.

    Parameters
    ----------
    product, controller, horizon
        The problem, the controller and T.
    min_success : float or None
        p in [0, 1]; None: unconstrained (min H).
    **solver
        ``method`` (SLSQP, the default with a constraint, or trust-constr; L-BFGS-B, the default, without one),
        ``theta0``, ``entropy_unit``, ``options``, ``callback``, ``starts``, ``seed``, ``engine``, ``graph``: as
        in :func:`~exact.optimize.minimize.minimize_objective`.

    Returns
    -------
    ControllerOptimizeResult
        ``fun`` is H in ``entropy_unit``; ``constraint_violation`` = max(0, p - P) and ``constraint`` the
        constraint as text; the other fields as for :func:`~exact.optimize.minimize.minimize_objective`. A run
        that ends infeasible (by more than :data:`FEASIBILITY_TOLERANCE`) is not a success.

    Raises
    ------
    InvalidArgument
        ``min_success`` outside [0, 1], or a bad solver keyword.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> controller = problem.controller(1)
    >>> result = exact.minimize_entropy(problem.product, controller, 4, min_success=0.3)
    >>> print(f"{result.success_probability:.4f}", f"{result.evaluation.entropy_bits:.4f}", result.success)
    0.3000 0.6246 True
    """
    bound = _probability_bound("min_success", min_success)
    form = ConstrainedForm(
        value=lambda e: (e.entropy, e.entropy_gradient),
        constraint=lambda e: (e.success_probability - (bound or 0.0), e.success_gradient),
        bound=bound,
        what=f"P(W_T = 1) >= {bound}",
    )
    return _constrained(product, controller, horizon, form, **solver)


@_constrained_form
def maximize_success(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    *,
    max_entropy: float | None = None,
    **solver: Any,
) -> ControllerOptimizeResult:
    """max P(W_T = 1) subject to H(Z_T | Y) <= ``max_entropy``, with the exact gradients of both.

    Parameters
    ----------
    product, controller, horizon
        The problem, the controller and T.
    max_entropy : float or None
        h >= 0, in ``entropy_unit``; None: unconstrained (max P).
    **solver
        As for :func:`minimize_entropy`.

    Returns
    -------
    ControllerOptimizeResult
        ``fun`` is -P (what was minimised); ``success_probability`` is P; ``constraint_violation`` =
        max(0, H - h); otherwise as :func:`minimize_entropy`.

    Raises
    ------
    InvalidArgument
        ``max_entropy`` negative or not finite, or a bad solver keyword.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> controller = problem.controller(1)
    >>> result = exact.maximize_success(problem.product, controller, 3, max_entropy=0.9)
    >>> print(f"{result.success_probability:.4f}", f"{result.evaluation.entropy_bits:.4f}", result.success)
    0.5350 0.8737 True
    """
    if max_entropy is not None and (
        isinstance(max_entropy, bool)
        or not isinstance(max_entropy, (int, float))
        or not math.isfinite(max_entropy)
        or max_entropy < 0
    ):
        raise InvalidArgument(f"max_entropy must be a finite number >= 0 or None; got {max_entropy!r}")
    bound = None if max_entropy is None else float(max_entropy)
    form = ConstrainedForm(
        value=lambda e: (-e.success_probability, -e.success_gradient),
        constraint=lambda e: ((bound or 0.0) - e.entropy, -e.entropy_gradient),
        bound=bound,
        what=f"H(Z_T | Y) <= {bound} {solver['entropy_unit']}",
    )
    return _constrained(product, controller, horizon, form, **solver)


def _probability_bound(name: str, value: object) -> float | None:
    """``value`` as a probability in [0, 1], or None; anything else raises, naming ``name``."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= 1:
        raise InvalidArgument(f"{name} must be a probability in [0, 1] or None; got {value!r}")
    return float(value)


__all__ = [
    "CONSTRAINED_METHODS",
    "ConstrainedForm",
    "FEASIBILITY_TOLERANCE",
    "maximize_success",
    "minimize_entropy",
]
