"""Optimising the controller: H(Z_T | Y) - alpha * P(W_T = 1) (paper, eq. 3).

:func:`minimize_objective` minimises f(theta) = H - alpha P over the controller's parameters with

- ``method="fixed-step"``: the paper's update theta_{k+1} = theta_k - eta * (grad H - alpha grad P), with exact
  gradients, or the paper's sampled ones (``sampling=SamplingOptions(...)``, the authors' algorithm);
- any gradient method of :func:`scipy.optimize.minimize` (:data:`SCIPY_METHODS`, default ``"L-BFGS-B"``), with the
  exact gradient as ``jac`` on the flattened parameters and scipy's ``options`` for the method's settings.

Exact values come from one :class:`~exact.engines.graph.compiled.SequenceGraph` compiled before the first step
(``engine="merged"``) and evaluated at every theta, or from the engine per call (``"tree"``, the oracle;
``"per-call"``, ``"per-call-tree"``). ``engine`` is a name or an :class:`~exact.engines.options.EngineOptions`
(budgets, observer), as for :func:`exact.evaluate`; the product's own time convention is used. The constrained
forms are in :mod:`exact.optimize.constrained`, the descent of a certified upper bound in
:mod:`exact.optimize.upper_bound`.

Every function returns a :class:`ControllerOptimizeResult`, a :class:`scipy.optimize.OptimizeResult` whose
``success`` and ``message`` mean what they mean in scipy (running out of iterations is not success), with ``x``
(theta, in the controller's parameter shape), ``fun``, ``jac``, ``nit``, ``nfev``, ``status``, plus ``history`` (one
entry per evaluated theta), ``entropy``, ``success_probability``, ``evaluation`` (the final
:class:`~exact.engines.result.Evaluation`), ``determinism_gap`` (the largest 1 - max_a psi(a | x) over the memory
states the graph reaches, including those whose choice changes nothing, which keep their start),
``rounding_change`` (how much rounding psi to its likeliest actions moves H (bits) or P, evaluated exactly) and
``deterministic`` (the gap is at most :data:`DETERMINISTIC_TOLERANCE` or rounding moves nothing beyond
:data:`ROUNDING_TOLERANCE`: the usual optimum, where theta runs off to infinity), ``method``, ``estimator``
(``"exact"`` or ``"sampled"``), and with ``starts > 1`` ``runs`` (a summary of every start). Multi-start: theta0
(default 0) first, then ``starts - 1`` starts drawn from N(0, :data:`START_SCALE`^2) with ``seed``; the best run
is returned. Deterministic: the same inputs (and seeds) give the same result.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from .._validation import choice, shown
from ..engines.graph.compiled import SequenceGraph
from ..engines.options import DEFAULT_ENGINE, EngineOptions, SamplingOptions, as_engine_options
from ..engines.sampled import SampledEvaluation, Sampler, generator
from ..errors import InvalidArgument
from ..model.controllers import FiniteStateController
from ..model.product import ProductPOMDP
from ._descent import (
    DEFAULT_METHOD,
    FIXED_STEP_MESSAGES,
    FIXED_STEP_OPTIONS,
    METHODS,
    SCIPY_METHODS,
    Callback,
    fixed_step,
    method_options,
    scipy_minimize,
)
from ._objective import ExactObjective, history_entry
from ._result import (
    DETERMINISTIC_TOLERANCE,
    ROUNDING_TOLERANCE,
    START_SCALE,
    ControllerOptimizeResult,
    StochasticOptimumWarning,
    finish,
    multistart,
    start_points,
)

#: One run of a multi-start: theta0 -> its result.
Run = Callable[[np.ndarray], ControllerOptimizeResult]

if TYPE_CHECKING:  # the distributed engine's graph, duck-typed like SequenceGraph
    from ..engines.distributed.graph import DistributedGraph


def minimize_objective(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    *,
    method: str = DEFAULT_METHOD,
    theta0: np.ndarray | None = None,
    alpha: float = 1.0,
    entropy_unit: str = "bits",
    gradient: str = "true",
    options: dict | None = None,
    callback: Callback | None = None,
    starts: int = 1,
    seed: int | None = None,
    engine: str | EngineOptions = DEFAULT_ENGINE,
    sampling: SamplingOptions | None = None,
    graph: SequenceGraph | DistributedGraph | None = None,
) -> ControllerOptimizeResult:
    """Minimise f(theta) = H(Z_T | Y) - alpha * P(W_T = 1) over the controller's parameters (paper, eq. 3).

    Parameters
    ----------
    product, controller, horizon
        The problem (in the product's own time convention), the controller psi_theta and T.
    method : str
        ``"fixed-step"`` (the paper's update theta <- theta - step grad f) or one of :data:`SCIPY_METHODS`.
    theta0 : numpy.ndarray or None
        The first start (default 0).
    alpha, entropy_unit
        The objective H - alpha P, H in ``entropy_unit`` (``"bits"`` or ``"nats"``).
    gradient : {"true", "biased"}
        The exact gradient, or the exact expectation (or the samples) of the authors' biased estimator
        (transition-last only).
    options : dict or None
        The method's options: for ``"fixed-step"`` ``step`` (0.5), ``maxiter`` (1000), ``gtol`` (None); for
        scipy's methods, passed to :func:`scipy.optimize.minimize` as they are (e.g. ``{"maxiter": 200}``) over
        the package's tighter tolerances.
    callback : callable or None
        Called after each iteration with an OptimizeResult (``x``, ``fun``, ``nit``, ``evaluation``); raising
        ``StopIteration`` ends the run (status 99, not a success, as in scipy).
    starts, seed
        Multi-start: theta0, then ``starts - 1`` starts drawn from N(0, :data:`START_SCALE`^2) with ``seed``.
    engine : str or EngineOptions
        The exact engine (``"merged"``, ``"tree"``, ``"per-call"``, ``"per-call-tree"``) and its budgets and
        observer, as for :func:`exact.evaluate`. An observer without actions and controllers on the product state
        need ``"per-call"`` (or ``"per-call-tree"``), whose beliefs are recomputed at every theta.
    sampling : SamplingOptions or None
        None: exact values. Given: the paper's algorithm (``method="fixed-step"`` only): each step descends an
        estimate from ``sampling.samples`` fresh sequences (:meth:`~exact.engines.sampled.Sampler.estimate`),
        seen by ``engine``'s observer; no other engine option applies.
    graph : SequenceGraph or None
        A graph already compiled for this product, horizon and the controller's memory (a distributed one, or
        one shared by many solves), used instead of compiling one.

    Returns
    -------
    ControllerOptimizeResult
        The fields of the module docstring (``x``, ``fun``, ``history``, ``evaluation``, ``deterministic``, ...).

    Raises
    ------
    InvalidArgument
        An unknown method or option, ``sampling`` with a method other than ``"fixed-step"``, or an engine that
        does not apply (the distributed one as a name, a bound, the merged or tree engine where the observer's
        beliefs depend on theta).
    EnumerationTooLarge
        The graph or tree beyond its budget, before the first step.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> controller = problem.controller(1)
    >>> result = exact.minimize_objective(problem.product, controller, 3, options={"maxiter": 3})
    >>> print(result.method, result.nit, f"{result.fun:.6f}")
    L-BFGS-B 3 0.338949
    """
    choice(method, "method", METHODS)
    engine = as_engine_options(engine)
    settings = method_options(method, options)
    starts_list = start_points(controller, theta0, starts, seed)
    objective: dict[str, Any] = dict(alpha=alpha, entropy_unit=entropy_unit, gradient=gradient)
    if sampling is None:
        exact = ExactObjective(product, controller, horizon, engine=engine, graph=graph, **objective)
        run = _exact_run(exact, method, settings, callback)
    else:
        _check_sampling(method, engine, sampling, graph)
        sampler = Sampler(product, controller, horizon, observer=engine.observer)
        run = _sampled_run(sampler, sampling, objective, settings, callback)
    return multistart(run, starts_list, key=lambda r: r.fun)


def _exact_run(objective: ExactObjective, method: str, settings: dict, callback: Callback | None) -> Run:
    """One run of ``method`` on the exact objective."""

    def run(theta: np.ndarray) -> ControllerOptimizeResult:
        objective.new_run(every_call_an_iteration=method == "fixed-step")
        if method == "fixed-step":
            result, ev = fixed_step(objective, theta, settings, callback)
        else:
            result = scipy_minimize(
                objective, theta, method, settings, callback, value=lambda e: (e.objective, e.objective_gradient)
            )
            ev = objective(result.x)
        return finish(result, objective.controller, objective, ev, method, "exact", objective.history)

    return run


def _check_sampling(
    method: str, engine: EngineOptions, sampling: SamplingOptions, graph: SequenceGraph | DistributedGraph | None
) -> None:
    """Refuse what the sampled estimator does not take: a method other than the fixed step, an engine option
    other than the observer, a compiled graph."""
    if not isinstance(sampling, SamplingOptions):
        raise InvalidArgument(f"sampling must be a SamplingOptions or None; got {shown(sampling)}")
    if method != "fixed-step":
        raise InvalidArgument(
            f"sampling needs method='fixed-step' (the paper's algorithm); {method!r} needs exact values for its "
            f"line searches"
        )
    if engine != EngineOptions(observer=engine.observer) or graph is not None:
        raise InvalidArgument(
            "sampling draws sequences instead of running an exact engine: of the engine options only the "
            "observer applies, and no graph"
        )


def _sampled_run(
    sampler: Sampler, sampling: SamplingOptions, objective: dict[str, Any], settings: dict, callback: Callback | None
) -> Run:
    """One run of the fixed step on the sampled estimates (every sampled step is an iteration)."""
    draws = generator(sampling.rng)

    def run(theta: np.ndarray) -> ControllerOptimizeResult:
        history: list[dict] = []

        def estimate_at(point: np.ndarray) -> SampledEvaluation:
            est = sampler.estimate(point, sampling.samples, draws, **objective, **sampling.estimator_options())
            history.append(history_entry(len(history), est))
            return est

        result, ev = fixed_step(estimate_at, theta, settings, callback)
        out = finish(result, sampler.controller, None, ev, "fixed-step", "sampled", history)
        out["samples"] = sampling.samples
        return out

    return run


__all__ = [
    "ControllerOptimizeResult",
    "DEFAULT_METHOD",
    "DETERMINISTIC_TOLERANCE",
    "FIXED_STEP_MESSAGES",
    "FIXED_STEP_OPTIONS",
    "METHODS",
    "ROUNDING_TOLERANCE",
    "SCIPY_METHODS",
    "START_SCALE",
    "StochasticOptimumWarning",
    "minimize_objective",
]
