"""One entry point for the exact engines: ``evaluate(..., engine=name or EngineOptions(...))``.

``engine`` names the engine, or is an :class:`~exact.engines.options.EngineOptions` that adds its budgets, the
observer, the progress report, the cluster and the bound (:mod:`exact.engines.options`):

- ``merged`` (default): :func:`exact.engines.graph.compiled.compile_graph` then
  :meth:`~exact.engines.graph.compiled.SequenceGraph.evaluate`, the graph of merged (memory, belief) nodes; fast.
  To evaluate one problem at many thetas, compile the graph once yourself (:func:`compile_graph`; the optimizers
  do).
- ``tree``: :func:`exact.engines.tree.evaluate_tree`, one leaf per observation-action sequence; the simple oracle
  the merged engine is tested against.
- ``distributed``: the merged engine's graph sharded over the workers of a Ray cluster
  (:mod:`exact.engines.distributed.graph`): a local cluster of ``workers`` processes started and stopped by the
  call, or the cluster at ``address``. To evaluate at many thetas, compile a
  :func:`~exact.engines.distributed.graph.compile_distributed_graph` once yourself.
- ``per-call`` and ``per-call-tree``: :func:`exact.engines.percall.evaluate_per_call`, the forward and reverse
  passes at each theta, merged or not; the only engines where the observer's beliefs depend on theta (hidden
  actions, a controller on the product state).

With ``EngineOptions(bound=N)`` (the merged engine only), :func:`exact.engines.bounds.build.compile_bounded`
keeps at most N nodes a layer and the call returns a :class:`~exact.engines.bounds.compiled.BoundedEvaluation`: a
certified interval for H, P exact (:func:`compile_graph` likewise returns a
:class:`~exact.engines.bounds.compiled.BoundedGraph`).

All other calls return the same :class:`~exact.engines.result.Evaluation` (``engine`` says which ran; ``nodes`` is
set by the merged engine, ``sequences`` by both).

The engines' dense products are small (batches of belief rows against N x 3O read operators, N the product's
states; the transitions are CSR): a multi-threaded BLAS only adds overhead to them, and on a busy 2-core
machine made identical calls several times slower (docs/benchmarks.md). :func:`evaluate` therefore runs them with
BLAS limited to one thread (threadpoolctl), restoring the caller's setting afterwards.
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from functools import lru_cache
from typing import Any

import numpy as np
from threadpoolctl import ThreadpoolController

from .._validation import shown
from ..errors import InvalidArgument
from ..model.controllers import FiniteStateController
from ..model.product import ProductPOMDP
from ..model.time import TimeConvention, product_convention
from .bounds.build import compile_bounded
from .bounds.compiled import BoundedEvaluation, BoundedGraph
from .graph.compiled import SequenceGraph
from .graph.compiled import compile_graph as compile_merged_graph
from .graph.forward import ValueEvaluation, evaluate_values
from .options import DEFAULT_ENGINE, EngineOptions, as_engine_options
from .percall import beliefs_depend_on_theta, evaluate_per_call
from .result import Evaluation
from .tree import evaluate_tree


def evaluate(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: np.ndarray,
    horizon: int,
    *,
    engine: str | EngineOptions = DEFAULT_ENGINE,
    convention: TimeConvention | str | None = None,
    alpha: float = 1.0,
    entropy_unit: str = "bits",
    gradient: str | bool = "true",
) -> Evaluation | ValueEvaluation | BoundedEvaluation:
    """Exact H(Z_T | Y), P(W_T = 1) and their gradients, by the engine ``engine`` names (module docstring).

    The objective is f(theta) = H(Z_T | Y) - alpha P(W_T = 1) (paper, eq. 3), with H summed over the observer's
    sequences y as sum_y P(y) H(Z_T | y) and the gradients of Lemma 1 and Props. 3 and 5.

    Parameters
    ----------
    product : ProductPOMDP
        The problem; its own time convention is used.
    controller : FiniteStateController
        The policy psi_theta(a | x).
    theta : numpy.ndarray
        The parameters, in ``controller.parameter_shape``.
    horizon : int
        T.
    engine : str or EngineOptions
        An engine's name (shorthand for ``EngineOptions(engine=name)``), or :class:`EngineOptions` with the
        budgets, the observer, the progress report, the cluster and the bound.
    convention : TimeConvention, str or None
        A check only: a convention other than the product's raises.
    alpha : float
        The weight of P in the objective.
    entropy_unit : {"bits", "nats"}
        The unit of H in the objective and its gradient.
    gradient : {"true", "biased"} or False
        The exact gradient, the exact expectation of the authors' biased estimator (transition-last only), or
        ``False``: the values only, by the forward pass that keeps only the frontier
        (:func:`exact.engines.graph.forward.evaluate_values`; the merged engine only).

    Returns
    -------
    Evaluation or ValueEvaluation or BoundedEvaluation
        An :class:`~exact.engines.result.Evaluation` (``engine`` says which ran; ``nodes`` is set by the merged
        engine, ``sequences`` by both); with ``gradient=False`` a
        :class:`~exact.engines.graph.forward.ValueEvaluation`; with ``bound`` a
        :class:`~exact.engines.bounds.compiled.BoundedEvaluation` (an interval for H, P and the class
        probabilities exact, no gradients).

    Raises
    ------
    InvalidArgument
        A bad argument; ``"merged"``, ``"tree"`` or ``"distributed"`` where the observer's beliefs depend on theta
        (hidden actions, a controller on the product state: use ``"per-call"``).
    EnumerationTooLarge
        A graph or tree beyond its budget (``max_nodes``, ``max_memory``, ``max_sequences``).

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> controller = problem.controller(1)
    >>> ev = exact.evaluate(problem.product, controller, controller.zero_parameters(), 3)
    >>> print(ev.engine, f"{ev.entropy_bits:.6f}", f"{ev.success_probability:.6f}", ev.nodes)
    merged 0.843755 0.296296 28
    """
    options = as_engine_options(engine)
    product_convention(product, convention)
    if options.bound is not None:
        check_bounded(options, controller)
        with single_blas_thread():
            bounded = compile_graph(product, controller, horizon, engine=options, theta=theta)
            return bounded.evaluate(theta, alpha=alpha, entropy_unit=entropy_unit)
    if gradient is False:
        if options.engine != "merged" or beliefs_depend_on_theta(controller, options.observer):
            raise InvalidArgument(
                f"gradient=False (the value-only pass) needs engine='merged' and beliefs that do "
                f"not depend on theta; got engine={shown(options.engine)}, observer={shown(options.observer)}"
            )
        with single_blas_thread():
            return evaluate_values(
                product,
                controller,
                theta,
                horizon,
                alpha=alpha,
                entropy_unit=entropy_unit,
                max_memory=options.max_memory,
            )
    if options.engine in ("merged", "tree", "distributed") and beliefs_depend_on_theta(controller, options.observer):
        raise InvalidArgument(theta_dependent_message(options.engine, controller, options.observer))
    objective: dict[str, Any] = dict(alpha=alpha, entropy_unit=entropy_unit, gradient=gradient)
    if options.engine == "distributed":
        return _evaluate_distributed(product, controller, theta, horizon, options, objective)
    with single_blas_thread():
        if options.engine in ("per-call", "per-call-tree"):
            return evaluate_per_call(
                product,
                controller,
                theta,
                horizon,
                observer=options.observer,
                merge=options.engine == "per-call",
                max_nodes=options.max_nodes,
                **objective,
            )
        if options.engine == "merged":
            return compile_graph(product, controller, horizon, engine=options).evaluate(theta, **objective)
        return evaluate_tree(product, controller, theta, horizon, max_sequences=options.max_sequences, **objective)


def _evaluate_distributed(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: np.ndarray,
    horizon: int,
    options: EngineOptions,
    objective: dict[str, Any],
) -> Evaluation:
    """The distributed engine: a graph sharded over the cluster of ``options``, compiled, evaluated once, closed."""
    from .distributed.cluster import RayCluster
    from .distributed.graph import compile_distributed_graph

    with RayCluster(options.workers, address=options.address) as cluster:
        graph = compile_distributed_graph(
            product,
            controller,
            horizon,
            cluster,
            max_nodes=options.max_nodes,
            max_memory=options.max_memory,
            progress=options.progress,
        )
        try:
            return graph.evaluate(theta, **objective)
        finally:
            graph.close()


def compile_graph(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    *,
    engine: str | EngineOptions = DEFAULT_ENGINE,
    beliefs: str = "auto",
    theta: np.ndarray | None = None,
) -> SequenceGraph | BoundedGraph:
    """The merged engine's sequence graph, compiled once, to evaluate at any theta; or a bounded graph.

    The graph's nodes are the distinct (decision t, memory x, belief b) and do not depend on theta; evaluating it
    at theta sums H = sum_g M_g h_g and P = sum_g M_g w_g over its last groups (module docstring of
    :mod:`exact.engines.graph.compiled`).

    Parameters
    ----------
    product, controller, horizon
        The problem, the controller's memory structure and T.
    engine : str or EngineOptions
        ``"merged"`` or :class:`EngineOptions` of the merged engine: ``max_nodes``, ``max_memory`` and
        ``progress`` bound and report the build; with ``bound``, at most that many nodes a layer
        (:func:`exact.engines.bounds.build.compile_bounded`, the cut chosen by ``bound_rule``; ``max_nodes``
        does not apply to it).
    beliefs : {"auto", "dense", "sparse"}
        The representation of the belief rows.
    theta : numpy.ndarray or None
        Where a bounded graph chooses its cut (default 0); only with ``bound``.

    Returns
    -------
    SequenceGraph or BoundedGraph
        :class:`~exact.engines.graph.compiled.SequenceGraph`, or with ``bound``
        :class:`~exact.engines.bounds.compiled.BoundedGraph`.

    Raises
    ------
    InvalidArgument
        An engine other than the merged one, an observer whose beliefs depend on theta, or ``theta`` without
        ``bound``.
    EnumerationTooLarge
        A graph beyond ``max_nodes`` or ``max_memory``.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> controller = problem.controller(1)
    >>> graph = exact.compile_graph(problem.product, controller, 3, engine=exact.EngineOptions(max_nodes=100))
    >>> ev = graph.evaluate(controller.zero_parameters())
    >>> print(f"{ev.entropy_bits:.6f}", f"{ev.success_probability:.6f}", ev.nodes)
    0.843755 0.296296 28
    """
    options = as_engine_options(engine)
    if options.engine != "merged":
        raise InvalidArgument(
            f"compile_graph compiles the merged engine's graph; engine is {shown(options.engine)} (the distributed "
            f"one: exact.engines.distributed.graph.compile_distributed_graph)"
        )
    if beliefs_depend_on_theta(controller, options.observer):
        raise InvalidArgument(theta_dependent_message(options.engine, controller, options.observer))
    budgets: dict[str, Any] = dict(max_memory=options.max_memory, progress=options.progress, beliefs=beliefs)
    if options.bound is None:
        if theta is not None:
            raise InvalidArgument(
                "theta chooses the cut of a bounded graph; give bound=N with it (the sequence "
                "graph does not depend on theta)"
            )
        return compile_merged_graph(product, controller, horizon, max_nodes=options.max_nodes, **budgets)
    return compile_bounded(product, controller, horizon, options.bound, theta=theta, rule=options.bound_rule, **budgets)


def check_bounded(options: EngineOptions, controller: FiniteStateController) -> None:
    """Refuse (:class:`~exact.errors.InvalidArgument`) a bound where the observer's beliefs depend on theta (the
    engine is checked by :class:`EngineOptions`)."""
    if beliefs_depend_on_theta(controller, options.observer):
        why = (
            "the observer without actions (observer='observations')"
            if options.observer == "observations"
            else "a controller on the product state"
        )
        raise InvalidArgument(
            f"bound=N is not supported for {why}: the observer's beliefs depend on theta, so a "
            f"cut fixed at compile time is not one; use engine='per-call' without a bound, or "
            f"the sampled estimators"
        )


def theta_dependent_message(engine: str, controller: FiniteStateController, observer: str) -> str:
    """Why ``engine`` (the compiled graph or the tree engine) cannot evaluate this setting."""
    why = (
        "the actions are hidden from the observer (observer='observations')"
        if observer == "observations"
        else "the controller acts on the product state"
    )
    return (
        f"engine={engine!r} needs beliefs that do not depend on theta, but {why}: the observer's posterior "
        f"depends on the policy; use engine='per-call' (or 'per-call-tree')"
    )


def single_blas_thread() -> AbstractContextManager[object]:
    """A context in which BLAS runs on one thread (module docstring); the caller's setting is restored after."""
    return _blas_threads().limit(limits=1, user_api="blas")


@lru_cache(maxsize=1)
def _blas_threads() -> ThreadpoolController:
    """The BLAS libraries loaded in this process, found once (a later ``limit`` costs microseconds)."""
    return ThreadpoolController()
