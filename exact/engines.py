"""One entry point for the exact engines: ``evaluate(..., engine="merged" | "tree")``.

- ``merged`` (default): :func:`exact.graph.compile_graph` then :meth:`~exact.graph.SequenceGraph.evaluate`, the
  graph of merged (memory, belief) nodes; fast. To evaluate one problem at many thetas, compile the graph once
  yourself (the optimizers do).
- ``tree``: :func:`exact.enumeration.evaluate_tree`, one leaf per observation-action sequence; the simple oracle the
  merged engine is tested against (``tests/test_merged.py``).

Both return the same :class:`~exact.result.Evaluation` (``engine`` says which ran; ``nodes`` is set by the merged
engine, ``sequences`` by both).

The engines' dense products are small (batches of belief rows against N x 3O read operators, N the product's
states; the transitions are CSR): a multi-threaded BLAS only adds overhead to them, and on a busy 2-core
machine made identical calls several times slower (docs/benchmarks.md). :func:`evaluate` therefore runs them with
BLAS limited to one thread (threadpoolctl), restoring the caller's setting afterwards.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Callable

import numpy as np
from threadpoolctl import ThreadpoolController

from .enumeration import DEFAULT_MAX_SEQUENCES, evaluate_tree
from .graph import DEFAULT_MAX_NODES, compile_graph
from .validation import choice, whole_number
from .policy import FiniteStateController
from .product import ProductPOMDP
from .result import Evaluation, TimeConvention, product_convention

ENGINES = ("merged", "tree")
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
    gradient: str = "true",
    max_sequences: int | None = DEFAULT_MAX_SEQUENCES,
    max_nodes: int | None = DEFAULT_MAX_NODES,
    max_memory: int | str | None = "auto",
    progress: Callable[[int, int], None] | None = None,
) -> Evaluation:
    """Exact H(Z_T|Y), P(W_T=1) and their gradients with the chosen engine (see the module docstring).

    The time convention is the product's own (``product.convention``); ``convention``, where given, is a check
    only: a different one raises :class:`~exact.errors.InvalidArgument`.
    ``max_sequences`` bounds the tree engine, ``max_nodes`` and ``max_memory`` (bytes; ``"auto"``: half the
    available memory) the merged one (:func:`~exact.graph.compile_graph`; ``None`` lifts a bound); ``progress``
    (merged only) is called with (layer, nodes) after each layer.
    """
    choice(engine, "engine", ENGINES)
    for name, budget in (("max_sequences", max_sequences), ("max_nodes", max_nodes)):
        if budget is not None:
            whole_number(budget, name, least=0)
    product_convention(product, convention)
    objective = dict(alpha=alpha, entropy_unit=entropy_unit, gradient=gradient)
    with single_blas_thread():
        if engine == "merged":
            graph = compile_graph(product, controller, horizon, max_nodes=max_nodes, max_memory=max_memory,
                                  progress=progress)
            return graph.evaluate(theta, **objective)
        return evaluate_tree(product, controller, theta, horizon, max_sequences=max_sequences, **objective)


def single_blas_thread():
    """A context in which BLAS runs on one thread (module docstring); the caller's setting is restored after."""
    return _blas_threads().limit(limits=1, user_api="blas")


@lru_cache(maxsize=1)
def _blas_threads() -> ThreadpoolController:
    """The BLAS libraries loaded in this process, found once (a later ``limit`` costs microseconds)."""
    return ThreadpoolController()
