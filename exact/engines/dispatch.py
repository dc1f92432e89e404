"""One entry point for the exact engines: ``evaluate(..., engine="merged" | "tree")``.

- ``merged`` (default): :func:`exact.engines.graph.compiled.compile_graph` then :meth:`~exact.engines.graph.compiled.SequenceGraph.evaluate`, the
  graph of merged (memory, belief) nodes; fast. To evaluate one problem at many thetas, compile the graph once
  yourself (the optimizers do).
- ``tree``: :func:`exact.engines.tree.evaluate_tree`, one leaf per observation-action sequence; the simple oracle the
  merged engine is tested against (``tests/test_merged.py``).
- ``distributed``: the merged engine's graph sharded over the workers of a Ray cluster
  (:mod:`exact.engines.distributed.graph`): a local cluster of ``workers`` processes started and stopped by the call, or the
  cluster at ``address``. To evaluate at many thetas, compile a
  :func:`~exact.engines.distributed.graph.compile_distributed_graph` once yourself.
- ``per-call`` and ``per-call-tree``: :func:`exact.engines.percall.evaluate_per_call`, the forward and reverse passes at
  each theta, merged or not; the only engines where the observer's beliefs depend on theta (hidden actions, a
  controller on the product state).

With ``bound=N`` (the merged engine only), :func:`exact.engines.bounds.compiled.compile_bounded` keeps at most N nodes a layer and
the call returns a :class:`~exact.engines.bounds.compiled.BoundedEvaluation`: a certified interval for H, P exact
(:func:`compile_graph` likewise returns a :class:`~exact.engines.bounds.compiled.BoundedGraph`).

All other calls return the same :class:`~exact.engines.result.Evaluation` (``engine`` says which ran; ``nodes`` is set by
the merged engine, ``sequences`` by both).

The engines' dense products are small (batches of belief rows against N x 3O read operators, N the product's
states; the transitions are CSR): a multi-threaded BLAS only adds overhead to them, and on a busy 2-core
machine made identical calls several times slower (docs/benchmarks.md). :func:`evaluate` therefore runs them with
BLAS limited to one thread (threadpoolctl), restoring the caller's setting afterwards.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import numpy as np
from threadpoolctl import ThreadpoolController

from .._validation import choice, shown, whole_number
from ..errors import InvalidArgument
from ..model.controllers import FiniteStateController
from ..model.product import ProductPOMDP
from ..model.time import TimeConvention, product_convention
from .bounds.build import compile_bounded
from .bounds.compiled import BoundedEvaluation, BoundedGraph
from .bounds.cut import DEFAULT_CUT_RULE
from .graph.compiled import DEFAULT_MAX_NODES, SequenceGraph
from .graph.compiled import compile_graph as compile_merged_graph
from .graph.forward import ValueEvaluation, evaluate_values
from .percall import DEFAULT_OBSERVER, beliefs_depend_on_theta, evaluate_per_call
from .result import Evaluation
from .tree import DEFAULT_MAX_SEQUENCES, evaluate_tree

#: The engines that run in this process (what the optimizers accept).
SINGLE_PROCESS_ENGINES = ("merged", "tree", "per-call", "per-call-tree")
ENGINES = SINGLE_PROCESS_ENGINES + ("distributed",)
DEFAULT_ENGINE = "merged"


def evaluate(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: np.ndarray,
    horizon: int,
    *,
    engine: str = DEFAULT_ENGINE,
    convention: TimeConvention | str | None = None,
    alpha: float = 1.0,
    entropy_unit: str = "bits",
    gradient: str | bool = "true",
    max_sequences: int | None = DEFAULT_MAX_SEQUENCES,
    max_nodes: int | None = DEFAULT_MAX_NODES,
    max_memory: int | str | None = "auto",
    progress: Callable | None = None,
    observer: str = DEFAULT_OBSERVER,
    workers: int | None = None,
    address: str | None = None,
    bound: int | None = None,
    bound_rule: str = DEFAULT_CUT_RULE,
) -> Evaluation | ValueEvaluation | BoundedEvaluation:
    """Exact H(Z_T|Y), P(W_T=1) and their gradients with the chosen engine (see the module docstring).

    The time convention is the product's own (``product.convention``); ``convention``, where given, is a check
    only: a different one raises :class:`~exact.errors.InvalidArgument`.
    ``max_sequences`` bounds the tree engine, ``max_nodes`` and ``max_memory`` (bytes; ``"auto"``: half the
    available memory) the merged one (:func:`~exact.engines.graph.compiled.compile_graph`; ``None`` lifts a bound) and the
    distributed one (``max_memory`` per worker: :func:`~exact.engines.distributed.graph.compile_distributed_graph`);
    ``progress`` is called after each layer: with (layer, nodes) by the merged engine, with a
    :class:`~exact.engines.distributed.graph.LayerReport` by the distributed one. ``workers`` or ``address``: the distributed
    engine's cluster (see the module docstring).

    ``observer``: what Y holds, ``"observations+actions"`` (the paper's) or ``"observations"`` (the actions hidden).
    Where the observer's beliefs depend on theta (hidden actions, or a controller on the product state:
    :mod:`exact.engines.percall`) only the per-call engines apply, ``"per-call"`` (merged at each call; ``max_nodes`` bounds
    it) and ``"per-call-tree"``; ``"merged"`` and ``"tree"`` refuse, naming them.

    ``gradient=False``: the values only, by the forward pass that keeps only the frontier
    (:func:`exact.engines.graph.forward.evaluate_values`, a :class:`~exact.engines.graph.forward.ValueEvaluation`; ``engine="merged"`` only).

    ``bound``: at most this many nodes a layer (:func:`exact.engines.bounds.compiled.compile_bounded`, the cut chosen by
    ``bound_rule`` at ``theta``); returns a :class:`~exact.engines.bounds.compiled.BoundedEvaluation` (the interval for H, P and the
    class probabilities exact, no gradients), for the merged engine and the observer who sees the actions.
    """
    choice(engine, "engine", ENGINES)
    if bound is not None:
        check_bounded(engine, controller, observer)
        with single_blas_thread():
            graph = compile_bounded(
                product,
                controller,
                horizon,
                bound,
                theta=theta,
                rule=bound_rule,
                max_memory=max_memory,
                progress=progress,
            )
            return graph.evaluate(theta, alpha=alpha, entropy_unit=entropy_unit)
    if gradient is False:
        if engine != "merged" or beliefs_depend_on_theta(controller, observer):
            raise InvalidArgument(
                f"gradient=False (the value-only pass) needs engine='merged' and beliefs that do "
                f"not depend on theta; got engine={shown(engine)}, observer={shown(observer)}"
            )
        product_convention(product, convention)
        with single_blas_thread():
            return evaluate_values(
                product, controller, theta, horizon, alpha=alpha, entropy_unit=entropy_unit, max_memory=max_memory
            )
    if engine in ("merged", "tree", "distributed") and beliefs_depend_on_theta(controller, observer):
        raise InvalidArgument(theta_dependent_message(engine, controller, observer))
    for name, budget in (("max_sequences", max_sequences), ("max_nodes", max_nodes)):
        if budget is not None:
            whole_number(budget, name, least=0)
    product_convention(product, convention)
    objective = dict(alpha=alpha, entropy_unit=entropy_unit, gradient=gradient)
    if engine == "distributed":
        from .distributed.cluster import RayCluster
        from .distributed.graph import compile_distributed_graph

        with RayCluster(workers, address=address) as cluster:
            graph = compile_distributed_graph(
                product, controller, horizon, cluster, max_nodes=max_nodes, max_memory=max_memory, progress=progress
            )
            try:
                return graph.evaluate(theta, **objective)
            finally:
                graph.close()
    if workers is not None or address is not None:
        raise InvalidArgument(f"workers and address are options of engine='distributed'; engine is {shown(engine)}")
    with single_blas_thread():
        if engine in ("per-call", "per-call-tree"):
            return evaluate_per_call(
                product,
                controller,
                theta,
                horizon,
                observer=observer,
                merge=engine == "per-call",
                max_nodes=max_nodes,
                **objective,
            )
        if engine == "merged":
            graph = compile_merged_graph(
                product, controller, horizon, max_nodes=max_nodes, max_memory=max_memory, progress=progress
            )
            return graph.evaluate(theta, **objective)
        return evaluate_tree(product, controller, theta, horizon, max_sequences=max_sequences, **objective)


def compile_graph(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    *,
    max_nodes: int | None = DEFAULT_MAX_NODES,
    max_memory: int | str | None = "auto",
    progress: Callable[[int, int], None] | None = None,
    beliefs: str = "auto",
    bound: int | None = None,
    theta: np.ndarray | None = None,
    bound_rule: str = DEFAULT_CUT_RULE,
) -> SequenceGraph | BoundedGraph:
    """The sequence graph (:func:`exact.engines.graph.compiled.compile_graph`, the arguments up to ``beliefs``), or with ``bound``
    the bounded graph of at most that many nodes a layer (:func:`exact.engines.bounds.compiled.compile_bounded`, its cut chosen by
    ``bound_rule`` at ``theta``; ``max_nodes`` does not apply to it)."""
    if bound is None:
        if theta is not None:
            raise InvalidArgument(
                "theta chooses the cut of a bounded graph; give bound=N with it (the sequence "
                "graph does not depend on theta)"
            )
        return compile_merged_graph(
            product, controller, horizon, max_nodes=max_nodes, max_memory=max_memory, progress=progress, beliefs=beliefs
        )
    return compile_bounded(
        product,
        controller,
        horizon,
        bound,
        theta=theta,
        rule=bound_rule,
        beliefs=beliefs,
        max_memory=max_memory,
        progress=progress,
    )


def check_bounded(engine: str, controller, observer: str) -> None:
    """Refuse (:class:`~exact.errors.InvalidArgument`) a bound with an engine other than the merged one, or where
    the observer's beliefs depend on theta."""
    if engine != "merged":
        raise InvalidArgument(
            f"bound=N is built on the merged engine's graph; engine is {shown(engine)} (drop engine or bound)"
        )
    if beliefs_depend_on_theta(controller, observer):
        why = (
            "the observer without actions (observer='observations')"
            if observer == "observations"
            else "a controller on the product state"
        )
        raise InvalidArgument(
            f"bound=N is not supported for {why}: the observer's beliefs depend on theta, so a "
            f"cut fixed at compile time is not one; use engine='per-call' without a bound, or "
            f"the sampled estimators"
        )


def theta_dependent_message(engine: str, controller, observer: str) -> str:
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


def single_blas_thread():
    """A context in which BLAS runs on one thread (module docstring); the caller's setting is restored after."""
    return _blas_threads().limit(limits=1, user_api="blas")


@lru_cache(maxsize=1)
def _blas_threads() -> ThreadpoolController:
    """The BLAS libraries loaded in this process, found once (a later ``limit`` costs microseconds)."""
    return ThreadpoolController()
