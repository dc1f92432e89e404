"""Optimising the controller: H(Z_T | Y) - alpha * P(W_T = 1) (paper, eq. 3), and its constrained forms.

:func:`minimize_objective` minimises f(theta) = H - alpha P over the controller's parameters with

- ``method="fixed-step"``: the paper's update theta_{k+1} = theta_k - eta * (grad H - alpha grad P), with exact
  gradients (``estimator="exact"``) or the paper's sampled ones (``estimator="sampled"``, the authors' algorithm);
- any gradient method of :func:`scipy.optimize.minimize` (:data:`SCIPY_METHODS`, default ``"L-BFGS-B"``), with the
  exact gradient as ``jac`` on the flattened parameters and scipy's ``options`` for the method's settings.

Exact values come from one :class:`~exact.engines.graph.compiled.SequenceGraph` compiled before the first step (``engine="merged"``)
and evaluated at every theta, or from the tree engine per call (``engine="tree"``, the oracle).

:func:`minimize_entropy` (min H s.t. P(W_T = 1) >= p) and :func:`maximize_success` (max P s.t. H <= h) use SLSQP (or
trust-constr) with the exact constraint gradients.

Every function returns a :class:`ControllerOptimizeResult`, a :class:`scipy.optimize.OptimizeResult` whose
``success`` and ``message`` mean what they mean in scipy (running out of iterations is not success), with ``x``
(theta, in the controller's parameter shape), ``fun``, ``jac``, ``nit``, ``nfev``, ``status``, plus ``history`` (one
entry per evaluated theta), ``entropy``, ``success_probability``, ``evaluation`` (the final
:class:`~exact.engines.result.Evaluation`), ``determinism_gap`` (the largest 1 - max_a psi(a | x) over the memory states the
graph reaches, including those whose choice changes nothing, which keep their start), ``rounding_change`` (how much
rounding psi to its likeliest actions moves H (bits) or P, evaluated exactly) and ``deterministic`` (the gap is at
most :data:`DETERMINISTIC_TOLERANCE` or rounding moves nothing beyond :data:`ROUNDING_TOLERANCE`: the usual optimum,
where theta runs off to infinity),
``method``, ``estimator``, and with ``starts > 1`` ``runs`` (a summary of every start). Multi-start: theta0 (default 0)
first, then ``starts - 1`` starts drawn from N(0, :data:`START_SCALE`^2) with ``seed``; the best run is returned.
Deterministic: the same inputs (and seeds) give the same result.
"""

from __future__ import annotations

import functools
import inspect
import math
import warnings
from collections.abc import Callable
from fractions import Fraction

import numpy as np
from scipy.optimize import NonlinearConstraint, OptimizeResult, minimize

from .._validation import choice, parameter_array, real_number, shown, whole_number
from ..engines.bounds.build import compile_bounded
from ..engines.dispatch import (
    DEFAULT_ENGINE,
    SINGLE_PROCESS_ENGINES,
    evaluate,
    single_blas_thread,
    theta_dependent_message,
)
from ..engines.graph.compiled import DEFAULT_MAX_NODES, SequenceGraph, compile_graph
from ..engines.percall import DEFAULT_OBSERVER, beliefs_depend_on_theta, check_observer
from ..engines.result import Evaluation
from ..engines.sampled import SampledEvaluation, Sampler, estimate, generator
from ..engines.tree import DEFAULT_MAX_SEQUENCES
from ..errors import InvalidArgument
from ..model.controllers import FiniteStateController, TabularController
from ..model.product import ProductPOMDP
from ..model.time import product_convention

#: The gradient methods of scipy.optimize.minimize that take an exact ``jac`` and need no Hessian.
SCIPY_METHODS = ("L-BFGS-B", "BFGS", "CG", "Newton-CG", "SLSQP", "trust-constr")
METHODS = ("fixed-step",) + SCIPY_METHODS
DEFAULT_METHOD = "L-BFGS-B"
#: Constrained forms: methods that take nonlinear constraints.
CONSTRAINED_METHODS = ("SLSQP", "trust-constr")
ESTIMATORS = ("exact", "sampled")
#: The options of ``method="fixed-step"`` and their defaults: step eta, iterations, stop when max |grad| < gtol.
FIXED_STEP_OPTIONS = {"step": 0.5, "maxiter": 1000, "gtol": None}
FIXED_STEP_MESSAGES = {
    0: "the gradient's largest entry fell below gtol",
    1: "the maximum number of iterations was reached",
    2: "the objective became non-finite; stopped",
    99: "`callback` raised `StopIteration`.",
}
#: A policy counts as (numerically) deterministic when every reached memory state gives its likeliest action at
#: least 1 - this (the softmax saturates as theta runs off to infinity; |theta| ~ 14 gives 1 - 1e-6).
DETERMINISTIC_TOLERANCE = 1e-6
#: Rounding the policy to its likeliest actions counts as changing nothing below this change of H (bits) and P.
ROUNDING_TOLERANCE = 1e-9
#: Package defaults of scipy's options, merged under the caller's: the objective is in bits, its gradients near a
#: saturated optimum are tiny, and scipy's own defaults (gtol 1e-5) stop L-BFGS-B far from it (docs/optimize.md).
SCIPY_DEFAULT_OPTIONS = {
    "L-BFGS-B": {"gtol": 1e-10, "ftol": 1e-15},
    "BFGS": {"gtol": 1e-10},
    "CG": {"gtol": 1e-10},
    "SLSQP": {"ftol": 1e-10, "maxiter": 500},
}
#: Random starts of a multi-start run are theta ~ N(0, START_SCALE^2), entry by entry.
START_SCALE = 2.0
#: Samples per iteration of ``estimator="sampled"`` when not given (the paper's M).
DEFAULT_SAMPLES = 1000
#: Largest constraint violation a constrained result may have and still be reported a success.
FEASIBILITY_TOLERANCE = 1e-8
#: Most descent steps one call accepts (a larger count is a mistake, not a long run).
MAX_ITERATIONS = 10_000_000


class StochasticOptimumWarning(UserWarning):
    """Rounding an optimised policy to its likeliest actions changed H or P by more than 1e-9."""


class ControllerOptimizeResult(OptimizeResult):
    """A :class:`scipy.optimize.OptimizeResult` of this module (see the module docstring), with
    :meth:`deterministic_policy`."""

    def deterministic_policy(self) -> TabularController:
        """The likeliest action of psi_x(.) in each memory state (ties: the first action), as a
        :class:`~exact.model.controllers.TabularController` of exact 0/1 probabilities. It is evaluated exactly; the
        :class:`~exact.engines.result.Evaluation` is stored as ``self.deterministic_evaluation``, and a
        :class:`StochasticOptimumWarning` says when rounding changed H or P by more than 1e-9 (a stochastic
        optimum, or a run that stopped before saturating)."""
        policy, ev = _rounded(self.__dict__["_objective"], self.x)
        self["deterministic_evaluation"] = ev
        change_h = abs(ev.entropy_bits - self.evaluation.entropy_bits)
        change_p = abs(ev.success_probability - self.evaluation.success_probability)
        if max(change_h, change_p) > ROUNDING_TOLERANCE:
            warnings.warn(
                f"rounding the policy to its likeliest actions changes H by {change_h:.3g} bits and P by "
                f"{change_p:.3g}: the optimum found is stochastic (or not saturated)",
                StochasticOptimumWarning,
                stacklevel=2,
            )
        return policy


def _rounded(objective: ExactObjective, theta: np.ndarray) -> tuple[TabularController, Evaluation]:
    """The likeliest action in each memory state (ties: the first) as a 0/1 TabularController, evaluated exactly."""
    controller = objective.controller
    best = controller.action_probabilities(theta).argmax(axis=1)
    width = len(controller.actions)
    rows = [tuple(Fraction(int(i == b)) for i in range(width)) for b in best]
    policy = TabularController(controller, rows)
    return policy, objective.evaluate_other(policy)


#: The kinds of history row: the point an iteration accepted (the start is iteration 0), or a point the method
#: evaluated on the way (a line-search trial, a rejected step).
HISTORY_KINDS = ("iteration", "trial")


def history_entry(
    index: int, ev: Evaluation | SampledEvaluation, *, kind: str = "iteration", iteration: int | None = None
) -> dict:
    """One row of an optimisation history: the evaluation's index, its ``kind`` (:data:`HISTORY_KINDS`), the
    iteration it belongs to (an iteration's accepted point, or the iteration whose search tried it), and H, P and
    the objective; a sampled evaluation adds the standard errors of its estimates."""
    entry = {
        "evaluation": index,
        "kind": kind,
        "iteration": index if iteration is None else iteration,
        "entropy_bits": ev.entropy_bits,
        "entropy_nats": ev.entropy_nats,
        "success_probability": ev.success_probability,
        "objective": ev.objective,
    }
    if isinstance(ev, SampledEvaluation):
        entry.update(
            entropy_bits_se=ev.entropy_bits_se,
            success_probability_se=ev.success_probability_se,
            objective_se=ev.objective_se,
        )
    return entry


class ExactObjective:
    """theta -> the exact :class:`~exact.engines.result.Evaluation` of one problem: on a graph compiled once
    (``engine="merged"``) or by the tree engine per call (``engine="tree"``, whose size is checked on the first call
    only). Remembers the last evaluation (scipy asks for the value, the gradient and the constraints at one theta)
    and records every distinct theta evaluated in :attr:`history`."""

    def __init__(
        self,
        product: ProductPOMDP,
        controller: FiniteStateController,
        horizon: int,
        *,
        engine: str,
        max_nodes: int | None,
        max_sequences: int | None,
        alpha: float,
        entropy_unit: str,
        gradient: str,
        graph: SequenceGraph | None = None,
        max_memory: int | str | None = "auto",
        observer: str = DEFAULT_OBSERVER,
    ):
        if engine == "distributed":
            raise InvalidArgument(
                "the optimizers take the distributed engine as a compiled graph: pass "
                "graph=exact.engines.distributed.graph.compile_distributed_graph(...) (engine as default)"
            )
        choice(engine, "engine", SINGLE_PROCESS_ENGINES)
        if engine in ("merged", "tree") and beliefs_depend_on_theta(controller, observer):
            raise InvalidArgument(theta_dependent_message(engine, controller, observer))
        self.product, self.controller, self.horizon, self.engine = product, controller, horizon, engine
        self.observer, self._max_nodes = observer, max_nodes
        self.objective = dict(alpha=alpha, entropy_unit=entropy_unit, gradient=gradient)
        self.graph: SequenceGraph | None = None
        self._max_sequences = max_sequences
        if graph is not None:  # a graph compiled by the caller (one for all the solves of a front; a distributed one)
            if engine != "merged":
                raise InvalidArgument(f"a compiled graph is the merged engine; engine is {engine!r}")
            if graph.product is not product or graph.horizon != horizon:
                raise InvalidArgument("the graph was compiled for another product or horizon")
            self.graph = graph.with_controller(controller)
        with single_blas_thread():
            if engine == "merged" and self.graph is None:
                self.graph = compile_graph(product, controller, horizon, max_nodes=max_nodes, max_memory=max_memory)
        self._last: tuple[bytes, Evaluation] | None = None
        self.new_run()

    def new_run(self, *, every_call_an_iteration: bool = False) -> None:
        """Start a new :attr:`history` (one per start of a multi-start): its first evaluation is iteration 0; later
        ones are trials until :meth:`mark_iteration` names them accepted (or, for the fixed step, every call is one
        iteration)."""
        self.history: list[dict] = []
        self._rows: dict[bytes, int] = {}
        self._iterations = 0
        self._every_call_an_iteration = every_call_an_iteration

    def __call__(self, theta: np.ndarray) -> Evaluation:
        theta = np.asarray(theta, dtype=float).reshape(self.controller.parameter_shape)
        key = theta.tobytes()
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        ev = self._evaluate(self.controller, theta, self.graph, self._max_sequences, self.objective)
        self._max_sequences = None  # the tree's size was checked; later calls run unchecked
        self._last = (key, ev)
        if key not in self._rows:
            index = len(self.history)
            accepted = index == 0 or self._every_call_an_iteration
            self._rows[key] = index
            self.history.append(
                history_entry(
                    index,
                    ev,
                    kind="iteration" if accepted else "trial",
                    iteration=index if self._every_call_an_iteration else self._iterations + (0 if index == 0 else 1),
                )
            )
        return ev

    def mark_iteration(self, theta: np.ndarray) -> Evaluation:
        """Record that the method accepted ``theta`` as its next iterate: its history row becomes that iteration's
        (evaluated first if it never was)."""
        theta = np.asarray(theta, dtype=float).reshape(self.controller.parameter_shape)
        ev = self(theta)
        self._iterations += 1
        row = self.history[self._rows[theta.tobytes()]]
        row.update(kind="iteration", iteration=self._iterations)
        return ev

    def evaluate_other(self, controller: FiniteStateController) -> Evaluation:
        """The same problem under another controller of the same memory structure (e.g. a rounded policy)."""
        graph = None if self.graph is None else self.graph.with_controller(controller)
        return self._evaluate(
            controller, controller.zero_parameters(), graph, None, dict(self.objective, gradient="true")
        )

    def _evaluate(
        self, controller: FiniteStateController, theta: np.ndarray, graph, max_sequences, objective: dict
    ) -> Evaluation:
        """On ``graph`` (compiled once), or by :func:`exact.engines.dispatch.evaluate` with this problem's engine (tree,
        per-call) and budgets."""
        if graph is None:
            return evaluate(
                self.product,
                controller,
                theta,
                self.horizon,
                engine=self.engine,
                max_sequences=max_sequences,
                max_nodes=self._max_nodes,
                observer=self.observer,
                **objective,
            )
        with single_blas_thread():
            return graph.evaluate(theta, **objective)

    def reached_memory(self) -> np.ndarray:
        """Boolean mask of the memory states in which the controller acts with positive probability at some
        decision: from the graph's nodes; for the tree engine, the memory states reachable through the memory
        update within the horizon (an over-approximation; also for a distributed graph, whose nodes live on the
        workers)."""
        reached = np.zeros(self.controller.n_memory, dtype=bool)
        if getattr(self.graph, "layers", None) is not None:
            for layer in self.graph.layers:
                reached[layer.memory] = True
            return reached
        frontier = {int(self.controller.initial_memory)}
        update = self.controller.memory_update
        for _ in range(product_convention(self.product).decisions(self.horizon)):
            reached[list(frontier)] = True
            frontier = {int(x) for m in frontier for x in update[m]}
        return reached


def _check_starts(starts, seed) -> np.random.Generator:
    whole_number(starts, "starts", least=1, most=MAX_ITERATIONS)
    return np.random.default_rng(None if seed is None else whole_number(seed, "seed", least=0))


def _start_points(controller, theta0, starts: int, seed) -> list[np.ndarray]:
    rng = _check_starts(starts, seed)
    shape = controller.parameter_shape
    first = np.zeros(shape) if theta0 is None else controller.check_parameters(parameter_array(theta0, "theta0")).copy()
    return [first] + [rng.normal(0.0, START_SCALE, shape) for _ in range(starts - 1)]


def _finish(
    result: OptimizeResult,
    controller: FiniteStateController,
    objective: ExactObjective | None,
    ev,
    method: str,
    estimator: str,
    history: list[dict],
) -> ControllerOptimizeResult:
    """The common fields of every result (module docstring)."""
    out = ControllerOptimizeResult(result)
    out.update(
        x=np.asarray(result.x, dtype=float).reshape(controller.parameter_shape),
        evaluation=ev,
        entropy=ev.entropy,
        success_probability=ev.success_probability,
        history=history,
        method=method,
        estimator=estimator,
    )
    if objective is not None:
        out.__dict__["_objective"] = objective
        psi = objective.controller.action_probabilities(out.x)
        gap = float(np.max(1.0 - psi.max(axis=1)[objective.reached_memory()], initial=0.0))
        _, rounded = _rounded(objective, out.x)
        change = max(
            abs(rounded.entropy_bits - ev.entropy_bits), abs(rounded.success_probability - ev.success_probability)
        )
        out.update(
            determinism_gap=gap,
            rounding_change=change,
            deterministic=bool(gap <= DETERMINISTIC_TOLERANCE or change <= ROUNDING_TOLERANCE),
        )
    return out


def _multistart(
    run: Callable[[np.ndarray], ControllerOptimizeResult],
    starts: list[np.ndarray],
    key: Callable[[ControllerOptimizeResult], object],
    summary: tuple[str, ...] = (),
) -> ControllerOptimizeResult:
    """Run from every start; the best result by ``key`` (ties: the earliest start) with ``runs`` summarising them
    all (the fields ``summary`` names after ``success_probability``)."""
    results = [run(theta) for theta in starts]
    best = min(range(len(results)), key=lambda i: (key(results[i]), i))
    out = results[best]
    if len(results) > 1:
        out["runs"] = [
            {
                "start": i,
                "fun": r.fun,
                "entropy": r.entropy,
                "success_probability": r.success_probability,
                **{name: r[name] for name in summary},
                "nit": r.nit,
                "nfev": r.nfev,
                "success": bool(r.success),
                "message": r.message,
            }
            for i, r in enumerate(results)
        ]
        out["best_start"] = best
    return out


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
    callback: Callable[[OptimizeResult], None] | None = None,
    starts: int = 1,
    seed: int | None = None,
    estimator: str = "exact",
    engine: str = DEFAULT_ENGINE,
    max_nodes: int | None = DEFAULT_MAX_NODES,
    max_memory: int | str | None = "auto",
    max_sequences: int | None = DEFAULT_MAX_SEQUENCES,
    samples: int | None = None,
    rng: np.random.Generator | int | None = None,
    baseline: str | None = None,
    success_estimator: str | None = None,
    convention=None,
    graph: SequenceGraph | None = None,
    observer: str = DEFAULT_OBSERVER,
) -> ControllerOptimizeResult:
    """Minimise H(Z_T | Y) - alpha * P(W_T = 1) over theta (module docstring) from ``theta0`` (default 0).

    ``method``: ``"fixed-step"`` (the paper's update; ``options`` ``step`` (0.5), ``maxiter`` (1000), ``gtol``
    (None)) or one of :data:`SCIPY_METHODS` (``options`` passed to scipy as they are, e.g. ``{"maxiter": 200}``).
    ``estimator="sampled"`` (fixed-step only) is the paper's algorithm: each step draws ``samples`` sequences
    (default :data:`DEFAULT_SAMPLES`) from ``rng`` and descends :meth:`~exact.engines.sampled.Sampler.estimate` with
    ``baseline`` and ``success_estimator`` (default 'posterior'). ``gradient="biased"`` descends the exact
    expectation (or the samples) of the authors' biased estimator (transition-last only). ``callback`` gets an
    OptimizeResult with ``x``, ``fun``, ``nit`` and ``evaluation`` after each iteration; raising ``StopIteration``
    ends the run (status 99, not a success, as in scipy). ``starts``/``seed``: multi-start (module docstring).
    The product's own convention is used (``convention``, if given, is a check only). ``graph``: a
    :class:`~exact.engines.graph.compiled.SequenceGraph` already compiled for this product and horizon (and this controller's
    memory), used instead of compiling one. ``max_nodes``, ``max_memory``, ``max_sequences``: the engines' size
    budgets, as in :func:`~exact.engines.dispatch.evaluate`. ``observer="observations"`` (the actions hidden from the
    observer) and controllers on the product state need ``engine="per-call"`` (or ``"per-call-tree"``), whose
    beliefs are recomputed at every theta (:mod:`exact.engines.percall`); the sampled estimator handles them as well.
    """
    product_convention(product, convention)
    check_observer(observer)
    choice(method, "method", METHODS)
    choice(estimator, "estimator", ESTIMATORS)
    sampling = {"samples": samples, "rng": rng, "baseline": baseline, "success_estimator": success_estimator}
    if estimator == "exact":
        given = [name for name, value in sampling.items() if value is not None]
        if given:
            raise InvalidArgument(f"{', '.join(given)} apply to estimator='sampled' only; estimator is 'exact'")
    elif method != "fixed-step":
        raise InvalidArgument(
            f"estimator='sampled' needs method='fixed-step' (the paper's algorithm); {method!r} "
            f"needs exact values for its line searches"
        )
    options = dict(options or {})
    if method == "fixed-step":
        unknown = sorted(set(options) - set(FIXED_STEP_OPTIONS))
        if unknown:
            raise InvalidArgument(
                f"unknown option {unknown[0]!r} for method='fixed-step' (known: {', '.join(FIXED_STEP_OPTIONS)})"
            )
        options = {**FIXED_STEP_OPTIONS, **options}
        _check_fixed_step_options(options)
    else:
        options = {**SCIPY_DEFAULT_OPTIONS.get(method, {}), **options}
    starts_list = _start_points(controller, theta0, starts, seed)
    objective_options = dict(alpha=alpha, entropy_unit=entropy_unit, gradient=gradient)
    if estimator == "sampled":
        sampler = Sampler(product, controller, horizon, observer=observer)
        samples = DEFAULT_SAMPLES if samples is None else samples
        draws = generator(rng)
        estimators = dict(baseline=baseline, success_estimator=success_estimator or "posterior")

        def run_sampled(theta: np.ndarray) -> ControllerOptimizeResult:
            history: list[dict] = []

            def estimate_at(point: np.ndarray) -> SampledEvaluation:
                est = sampler.estimate(point, samples, draws, **objective_options, **estimators)
                history.append(history_entry(len(history), est))  # every sampled step is an iteration
                return est

            result, ev = _fixed_step(estimate_at, theta, options, callback)
            out = _finish(result, controller, None, ev, method, estimator, history)
            out["samples"] = samples
            return out

        return _multistart(run_sampled, starts_list, key=lambda r: r.fun)

    objective = ExactObjective(
        product,
        controller,
        horizon,
        engine=engine,
        max_nodes=max_nodes,
        max_memory=max_memory,
        max_sequences=max_sequences,
        graph=graph,
        observer=observer,
        **objective_options,
    )

    def run_exact(theta: np.ndarray) -> ControllerOptimizeResult:
        objective.new_run(every_call_an_iteration=method == "fixed-step")
        if method == "fixed-step":
            result, ev = _fixed_step(objective, theta, options, callback)
        else:
            result = _scipy_minimize(
                objective, theta, method, options, callback, value=lambda e: (e.objective, e.objective_gradient)
            )
            ev = objective(result.x)
        return _finish(result, controller, objective, ev, method, estimator, objective.history)

    return _multistart(run_exact, starts_list, key=lambda r: r.fun)


def _check_fixed_step_options(options: dict) -> None:
    options["step"] = real_number(options["step"], "option step", positive=True)
    options["maxiter"] = whole_number(options["maxiter"], "option maxiter", least=0, most=MAX_ITERATIONS)
    if options["gtol"] is not None:
        options["gtol"] = real_number(options["gtol"], "option gtol")
        if options["gtol"] < 0:
            raise InvalidArgument(f"option gtol must be a number >= 0 or None; got {shown(options['gtol'])}")


def _fixed_step(evaluate_at: Callable, theta: np.ndarray, options: dict, callback) -> tuple[OptimizeResult, object]:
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


def _scipy_minimize(
    objective: ExactObjective,
    theta: np.ndarray,
    method: str,
    options: dict,
    callback,
    value: Callable[[Evaluation], tuple[float, np.ndarray]],
    constraints=(),
) -> OptimizeResult:
    """scipy.optimize.minimize on the flattened parameters, f and its exact gradient from ``value(evaluation)``;
    the user's callback sees parameter-shaped x and the evaluation."""
    shape = theta.shape
    iterations = [0]

    def fun(x: np.ndarray):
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


def _constrained(
    product,
    controller,
    horizon,
    *,
    value,
    constraint,
    bound,
    what: str,
    method,
    theta0,
    starts,
    seed,
    options,
    callback,
    engine,
    max_nodes,
    max_memory,
    max_sequences,
    entropy_unit,
    convention,
    graph,
    observer,
):
    """Shared body of :func:`minimize_entropy` and :func:`maximize_success`: minimise ``value(ev)`` subject to
    ``constraint(ev)[0] >= 0`` (with its gradient ``constraint(ev)[1]``) when ``bound`` is given; ``what`` states
    the constraint in the result."""
    product_convention(product, convention)
    method = method or ("SLSQP" if bound is not None else DEFAULT_METHOD)
    choice(method, "method", CONSTRAINED_METHODS if bound is not None else SCIPY_METHODS)
    starts_list = _start_points(controller, theta0, starts, seed)
    objective = ExactObjective(
        product,
        controller,
        horizon,
        engine=engine,
        max_nodes=max_nodes,
        max_memory=max_memory,
        max_sequences=max_sequences,
        alpha=0.0,
        entropy_unit=entropy_unit,
        gradient="true",
        graph=graph,
        observer=observer,
    )
    constraints = ()
    if bound is not None:

        def c_value(x):
            return constraint(objective(x))[0]

        def c_jac(x):
            return np.asarray(constraint(objective(x))[1], dtype=float).ravel()

        if method == "SLSQP":
            constraints = ({"type": "ineq", "fun": c_value, "jac": c_jac},)
        else:
            constraints = (NonlinearConstraint(c_value, 0.0, np.inf, jac=lambda x: c_jac(x)[None, :]),)

    def run(theta: np.ndarray) -> ControllerOptimizeResult:
        objective.new_run()
        result = _scipy_minimize(
            objective,
            theta,
            method,
            {**SCIPY_DEFAULT_OPTIONS.get(method, {}), **(options or {})},
            callback,
            value=value,
            constraints=constraints,
        )
        ev = objective(result.x)
        out = _finish(result, controller, objective, ev, method, "exact", objective.history)
        violation = 0.0 if bound is None else max(0.0, -constraint(ev)[0])
        out["constraint_violation"] = violation
        out["constraint"] = what
        if violation > FEASIBILITY_TOLERANCE:
            out.update(
                success=False,
                message=f"{out.message} (the constraint {what} is violated by "
                f"{violation:.3g}: infeasible, or not reached from this start)",
            )
        return out

    # feasible runs first, then the value
    return _multistart(
        run,
        starts_list,
        key=lambda r: (r.constraint_violation > FEASIBILITY_TOLERANCE, r.fun),
        summary=("constraint_violation",),
    )


#: The keywords of :func:`minimize_objective` that belong to its objective H - alpha P or to the sampled estimator;
#: the constrained forms take all its other keywords.
_OBJECTIVE_KEYWORDS = ("alpha", "gradient", "estimator", "samples", "rng", "baseline", "success_estimator")


def _constrained_form(form: Callable) -> Callable:
    """Decorator of the constrained forms, written ``form(product, controller, horizon, *, <bound>=None,
    **solver)``: their signature (``help()``, :func:`inspect.signature`) is ``form``'s own with ``**solver`` spelled
    out as the keywords of :func:`minimize_objective` less :data:`_OBJECTIVE_KEYWORDS` (``method`` defaulting to
    None: SLSQP with a bound, L-BFGS-B without), so those keywords are written and documented once, there. A call
    is bound to that signature (a wrong keyword is a TypeError naming the form) and ``form`` gets every keyword,
    the defaults filled in."""
    own = inspect.signature(form)
    shared = [
        p.replace(default=None, annotation="str | None") if p.name == "method" else p
        for p in inspect.signature(minimize_objective).parameters.values()
        if p.kind is p.KEYWORD_ONLY and p.name not in _OBJECTIVE_KEYWORDS
    ]
    signature = own.replace(parameters=[p for p in own.parameters.values() if p.kind is not p.VAR_KEYWORD] + shared)

    @functools.wraps(form)
    def bound_form(*args, **kwargs):
        try:
            call = signature.bind(*args, **kwargs)
        except TypeError as error:
            raise TypeError(f"{form.__name__}(): {error}") from None
        call.apply_defaults()
        return form(**call.arguments)

    bound_form.__signature__ = signature
    return bound_form


@_constrained_form
def minimize_entropy(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    *,
    min_success: float | None = None,
    **solver,
) -> ControllerOptimizeResult:
    """min H(Z_T | Y) subject to P(W_T = 1) >= ``min_success`` (unconstrained when None), with the exact gradients
    of both; ``method`` SLSQP (default with a constraint) or trust-constr, L-BFGS-B (default) without one.
    ``fun`` is H in ``entropy_unit``; ``constraint_violation`` = max(0, p - P); a run that ends infeasible (by
    more than :data:`FEASIBILITY_TOLERANCE`) is not a success. The other keywords (multi-start, engines, budgets,
    ``graph``, ``observer``) are those of :func:`minimize_objective`, and mean what they mean there."""
    bound = _probability_bound("min_success", min_success)
    return _constrained(
        product,
        controller,
        horizon,
        value=lambda e: (e.entropy, e.entropy_gradient),
        constraint=lambda e: (e.success_probability - bound, e.success_gradient),
        bound=bound,
        what=f"P(W_T = 1) >= {bound}",
        **solver,
    )


@_constrained_form
def maximize_success(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    *,
    max_entropy: float | None = None,
    **solver,
) -> ControllerOptimizeResult:
    """max P(W_T = 1) subject to H(Z_T | Y) <= ``max_entropy`` (in ``entropy_unit``; unconstrained when None).
    ``fun`` is -P (what was minimised); ``success_probability`` is P. Otherwise as :func:`minimize_entropy`."""
    if max_entropy is not None and (
        isinstance(max_entropy, bool)
        or not isinstance(max_entropy, (int, float))
        or not math.isfinite(max_entropy)
        or max_entropy < 0
    ):
        raise InvalidArgument(f"max_entropy must be a finite number >= 0 or None; got {max_entropy!r}")
    bound = None if max_entropy is None else float(max_entropy)
    return _constrained(
        product,
        controller,
        horizon,
        value=lambda e: (-e.success_probability, -e.success_gradient),
        constraint=lambda e: (bound - e.entropy, -e.entropy_gradient),
        bound=bound,
        what=f"H(Z_T | Y) <= {bound} {solver['entropy_unit']}",
        **solver,
    )


def _probability_bound(name: str, value) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= 1:
        raise InvalidArgument(f"{name} must be a probability in [0, 1] or None; got {value!r}")
    return float(value)


# ------------------------------------------------------------------------------------------------------------------
# The certified objective beyond the exact reach: the upper bound of H - alpha P on a bounded graph (exact.engines.bounds.compiled)

#: Descents of :func:`minimize_upper_bound`, each on a graph cut where the last one ended (grid at T = 12, N =
#: 2,000, from 0: one round ends at an upper bound of 0.2528 bits, certified 0.16254 +- 1e-6 after re-cutting;
#: three at 0.141939, 1e-10 wide).
DEFAULT_BOUND_ROUNDS = 3


def minimize_upper_bound(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    bound: int,
    *,
    theta0: np.ndarray | None = None,
    alpha: float = 1.0,
    entropy_unit: str = "bits",
    rule: str = "width",
    options: dict | None = None,
    callback: Callable | None = None,
    samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
    max_memory: int | str | None = "auto",
    rounds: int = DEFAULT_BOUND_ROUNDS,
) -> OptimizeResult:
    """Minimise the certified upper bound of H - alpha P by L-BFGS-B on its exact gradient, on one bounded graph
    (:func:`exact.engines.bounds.compiled.compile_bounded`, at most ``bound`` nodes a layer, its cut chosen at ``theta0``; the
    upper bound is valid at every theta: docs/bounds.md), then certify the final theta.

    f(theta) = sum_{kept leaves} M_g (h_g - alpha' w_g)
               + sum_{cut r} p_r(theta) (H_theta(C | r) - alpha' P_theta(W | r))

    Parameters
    ----------
    product, controller, horizon, bound
        The problem and N.
    theta0
        The start, which also chooses the cut (default 0).
    alpha, entropy_unit
        The objective H - alpha P, H in ``entropy_unit``.
    rule
        The cut rule (:data:`exact.engines.bounds.compiled.CUT_RULES`).
    options
        scipy's L-BFGS-B options (``maxiter``, ``gtol``, ...).
    callback
        Called after each iteration with an OptimizeResult (``x``, ``fun``, ``nit``).
    samples, seed
        The plain sampled estimate at the final theta (:func:`exact.engines.sampled.estimate`; 0 samples: none).
    max_memory
        As for :func:`exact.engines.bounds.compiled.compile_bounded`.
    rounds
        Descents, each on a graph cut at the theta the one before reached (the first at ``theta0``).

    Returns
    -------
    OptimizeResult
        ``x`` (theta), ``fun`` (the upper bound at x on the graph of the last descent), ``jac``, ``nit``, ``nfev``,
        ``success``, ``message`` (of the last round), ``rounds``, ``history`` (per evaluation: its round, the bounds
        and the objective's upper bound),
        ``evaluation`` (the :class:`~exact.engines.bounds.compiled.BoundedEvaluation` of x on a graph whose cut is chosen at x) and
        ``sampled`` (the :class:`~exact.engines.sampled.SampledEvaluation` at x, or None).

    Examples
    --------
    >>> from exact.examples import load_example
    >>> problem = load_example("uav-ground-robot")
    >>> controller = problem.controller(1)
    >>> result = minimize_upper_bound(problem.product, controller, 5, 20, options={"maxiter": 5}, samples=0)
    >>> result.evaluation.entropy_bits_lower <= result.evaluation.entropy_bits_upper
    True
    """
    theta = controller.zero_parameters() if theta0 is None else parameter_array(theta0, "theta0")
    real_number(alpha, "alpha")
    whole_number(samples, "samples", least=0)
    whole_number(rounds, "rounds", least=1)
    shape = theta.shape
    history: list[dict] = []
    cache: dict = {}
    current: dict = {}

    def at(x: np.ndarray):
        key = np.asarray(x, dtype=float).tobytes()
        if key not in cache:
            ev = current["graph"].evaluate(np.reshape(x, shape), alpha=alpha, entropy_unit=entropy_unit, gradient=True)
            cache.clear()
            cache[key] = ev
            history.append(
                {
                    "evaluation": len(history),
                    "round": current["round"],
                    "entropy_bits_lower": ev.entropy_bits_lower,
                    "entropy_bits_upper": ev.entropy_bits_upper,
                    "success_probability": ev.success_probability,
                    "objective_upper": ev.objective_upper,
                }
            )
        return cache[key]

    def fun(x: np.ndarray):
        ev = at(x)
        return ev.objective_upper, np.asarray(ev.objective_gradient_upper, dtype=float).ravel()

    iterations = [0]

    def on_iteration(intermediate: OptimizeResult) -> None:
        iterations[0] += 1
        if callback is not None:
            callback(
                OptimizeResult(
                    x=np.reshape(intermediate.x, shape).copy(),
                    fun=at(intermediate.x).objective_upper,
                    nit=iterations[0],
                )
            )

    nfev = 0
    with single_blas_thread():
        for round_ in range(rounds):  # each round cuts at the theta the last one reached
            current.update(
                graph=compile_bounded(
                    product, controller, horizon, bound, theta=theta, rule=rule, max_memory=max_memory
                ),
                round=round_,
            )
            cache.clear()
            result = minimize(
                fun, theta.ravel(), jac=True, method="L-BFGS-B", options=options or None, callback=on_iteration
            )
            nfev += int(result.nfev)
            theta = np.reshape(result.x, shape)
        result.x = theta
        result.jac = np.reshape(result.jac, shape)
        result.nit, result.nfev, result.rounds = iterations[0], nfev, rounds
        result.history = history
        final = compile_bounded(product, controller, horizon, bound, theta=result.x, rule=rule, max_memory=max_memory)
        result.evaluation = final.evaluate(result.x, alpha=alpha, entropy_unit=entropy_unit)
    result.sampled = (
        estimate(
            product, controller, result.x, horizon, samples=samples, rng=seed, alpha=alpha, entropy_unit=entropy_unit
        )
        if samples
        else None
    )
    return result


__all__ = [
    "CONSTRAINED_METHODS",
    "ControllerOptimizeResult",
    "DEFAULT_METHOD",
    "DEFAULT_SAMPLES",
    "DETERMINISTIC_TOLERANCE",
    "ESTIMATORS",
    "ExactObjective",
    "FIXED_STEP_MESSAGES",
    "FIXED_STEP_OPTIONS",
    "METHODS",
    "ROUNDING_TOLERANCE",
    "SCIPY_METHODS",
    "START_SCALE",
    "StochasticOptimumWarning",
    "history_entry",
    "maximize_success",
    "minimize_entropy",
    "minimize_objective",
    "minimize_upper_bound",
    "DEFAULT_BOUND_ROUNDS",
]
