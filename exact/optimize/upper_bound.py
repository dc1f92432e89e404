"""The certified objective beyond the exact reach: the upper bound of H - alpha P on a bounded graph, descended.

A bounded graph (:func:`exact.engines.bounds.build.compile_bounded`) keeps at most N nodes a layer; its upper
bound of H - alpha P is valid at every theta (docs/bounds.md), so minimising it by L-BFGS-B on its exact gradient
minimises a certified objective. The cut is chosen at the start and chosen again where each descent ended.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import numpy as np
from scipy.optimize import OptimizeResult, minimize

from .._validation import parameter_array, real_number, shown, whole_number
from ..engines.bounds.compiled import BoundedEvaluation, BoundedGraph
from ..engines.dispatch import check_bounded, compile_graph, single_blas_thread
from ..engines.options import EngineOptions, SamplingOptions
from ..engines.sampled import SampledEvaluation, estimate
from ..errors import InvalidArgument
from ..model.controllers import FiniteStateController
from ..model.product import ProductPOMDP

#: Descents of :func:`minimize_upper_bound`, each on a graph cut where the last one ended (grid at T = 12, N =
#: 2,000, from 0: one round ends at an upper bound of 0.2528 bits, certified 0.16254 +- 1e-6 after re-cutting;
#: three at 0.141939, 1e-10 wide).
DEFAULT_BOUND_ROUNDS = 3


class _UpperBound:
    """theta -> the bounded evaluation on the current graph (given by :meth:`cut`; the last evaluation cached),
    every evaluation recorded in :attr:`history` with its round, its bounds and the objective's upper bound."""

    def __init__(self, shape: tuple[int, ...], alpha: float, entropy_unit: str):
        self.shape = shape
        self.objective: dict[str, Any] = dict(alpha=alpha, entropy_unit=entropy_unit, gradient=True)
        self.history: list[dict] = []
        self.graph: BoundedGraph | None = None
        self.round = 0
        self._cache: dict[bytes, BoundedEvaluation] = {}

    def cut(self, graph: BoundedGraph, round_: int) -> None:
        """Descend on ``graph`` (a new cut) from now on."""
        self.graph, self.round = graph, round_
        self._cache.clear()

    def at(self, x: np.ndarray) -> BoundedEvaluation:
        """The bounded evaluation at ``x`` (flat or parameter-shaped), with gradients."""
        key = np.asarray(x, dtype=float).tobytes()
        if key not in self._cache:
            ev = cast(BoundedGraph, self.graph).evaluate(np.reshape(x, self.shape), **self.objective)
            self._cache.clear()
            self._cache[key] = ev
            self.history.append(
                {
                    "evaluation": len(self.history),
                    "round": self.round,
                    "entropy_bits_lower": ev.entropy_bits_lower,
                    "entropy_bits_upper": ev.entropy_bits_upper,
                    "success_probability": ev.success_probability,
                    "objective_upper": ev.objective_upper,
                }
            )
        return self._cache[key]

    def fun(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """The upper bound and its gradient, flattened (scipy's ``jac=True``)."""
        ev = self.at(x)
        return ev.objective_upper, np.asarray(ev.objective_gradient_upper, dtype=float).ravel()


def minimize_upper_bound(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    engine: EngineOptions,
    *,
    theta0: np.ndarray | None = None,
    alpha: float = 1.0,
    entropy_unit: str = "bits",
    options: dict | None = None,
    callback: Callable[[OptimizeResult], None] | None = None,
    sampling: SamplingOptions | None = None,
    rounds: int = DEFAULT_BOUND_ROUNDS,
) -> OptimizeResult:
    """Minimise the certified upper bound of H - alpha P by L-BFGS-B on its exact gradient, then certify the end.

    f(theta) = sum_{kept leaves} M_g (h_g - alpha' w_g)
               + sum_{cut r} p_r(theta) (H_theta(C | r) - alpha' P_theta(W | r))

    on one bounded graph a round (at most ``engine.bound`` nodes a layer, the cut chosen by ``engine.bound_rule``
    at the theta the round starts from); the upper bound is valid at every theta (docs/bounds.md).

    Parameters
    ----------
    product, controller, horizon
        The problem.
    engine : EngineOptions
        With ``bound`` = N (required), ``bound_rule``, ``max_memory`` and ``progress`` of the bounded graphs.
    theta0
        The start, which also chooses the first cut (default 0).
    alpha, entropy_unit
        The objective H - alpha P, H in ``entropy_unit``.
    options
        scipy's L-BFGS-B options (``maxiter``, ``gtol``, ...).
    callback
        Called after each iteration with an OptimizeResult (``x``, ``fun``, ``nit``).
    sampling
        The plain sampled estimate at the final theta (:func:`exact.engines.sampled.estimate`); None: none.
    rounds
        Descents, each on a graph cut at the theta the one before reached (the first at ``theta0``).

    Returns
    -------
    OptimizeResult
        ``x`` (theta), ``fun`` (the upper bound at x on the graph of the last descent), ``jac``, ``nit``, ``nfev``,
        ``success``, ``message`` (of the last round), ``rounds``, ``history`` (per evaluation: its round, the bounds
        and the objective's upper bound),
        ``evaluation`` (the :class:`~exact.engines.bounds.compiled.BoundedEvaluation` of x on a graph whose cut is
        chosen at x) and ``sampled`` (the :class:`~exact.engines.sampled.SampledEvaluation` at x, or None).

    Raises
    ------
    InvalidArgument
        ``engine`` without a bound, an observer whose beliefs depend on theta, or a bad argument.

    Examples
    --------
    >>> from exact import EngineOptions, load_example
    >>> problem = load_example("uav-ground-robot")
    >>> controller = problem.controller(1)
    >>> engine = EngineOptions(bound=20)
    >>> result = minimize_upper_bound(problem.product, controller, 5, engine, options={"maxiter": 5})
    >>> result.evaluation.entropy_bits_lower <= result.evaluation.entropy_bits_upper
    True
    """
    if not isinstance(engine, EngineOptions) or engine.bound is None:
        raise InvalidArgument(
            f"minimize_upper_bound descends a bounded graph: give engine=EngineOptions(bound=N); got {shown(engine)}"
        )
    check_bounded(engine, controller)
    theta = controller.zero_parameters() if theta0 is None else parameter_array(theta0, "theta0")
    real_number(alpha, "alpha")
    whole_number(rounds, "rounds", least=1)
    if sampling is not None and not isinstance(sampling, SamplingOptions):
        raise InvalidArgument(f"sampling must be a SamplingOptions or None; got {shown(sampling)}")
    shape = theta.shape
    bounded = _UpperBound(shape, alpha, entropy_unit)
    iterations = [0]

    def on_iteration(intermediate: OptimizeResult) -> None:
        iterations[0] += 1
        if callback is not None:
            x = np.reshape(intermediate.x, shape).copy()
            callback(OptimizeResult(x=x, fun=bounded.at(intermediate.x).objective_upper, nit=iterations[0]))

    nfev = 0
    with single_blas_thread():
        for round_ in range(rounds):  # each round cuts at the theta the last one reached
            bounded.cut(_bounded_graph(product, controller, horizon, engine, theta), round_)
            result = minimize(
                bounded.fun, theta.ravel(), jac=True, method="L-BFGS-B", options=options or None, callback=on_iteration
            )
            nfev += int(result.nfev)
            theta = np.reshape(result.x, shape)
        result.update(x=theta, jac=np.reshape(result.jac, shape), nit=iterations[0], nfev=nfev, rounds=rounds)
        result.history = bounded.history
        final = _bounded_graph(product, controller, horizon, engine, theta)
        result.evaluation = final.evaluate(theta, alpha=alpha, entropy_unit=entropy_unit)
    result.sampled = (
        None if sampling is None else _sampled(product, controller, theta, horizon, sampling, alpha, entropy_unit)
    )
    return result


def _sampled(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: np.ndarray,
    horizon: int,
    sampling: SamplingOptions,
    alpha: float,
    entropy_unit: str,
) -> SampledEvaluation:
    """The plain sampled estimate at ``theta`` (:func:`exact.engines.sampled.estimate`) with ``sampling``."""
    return estimate(
        product,
        controller,
        theta,
        horizon,
        samples=sampling.samples,
        rng=sampling.rng,
        alpha=alpha,
        entropy_unit=entropy_unit,
        **sampling.estimator_options(),
    )


def _bounded_graph(
    product: ProductPOMDP, controller: FiniteStateController, horizon: int, engine: EngineOptions, theta: np.ndarray
) -> BoundedGraph:
    """The bounded graph of ``engine`` with its cut chosen at ``theta``."""
    return cast(BoundedGraph, compile_graph(product, controller, horizon, engine=engine, theta=theta))


__all__ = ["DEFAULT_BOUND_ROUNDS", "minimize_upper_bound"]
