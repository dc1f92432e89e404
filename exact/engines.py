"""One entry point for the exact engines: ``evaluate(..., engine="merged" | "tree")``.

- ``merged`` (default): :func:`exact.merged.evaluate_merged`, layers of merged (memory, belief) nodes; fast.
- ``tree``: :func:`exact.enumeration.evaluate`, one leaf per observation-action sequence; the simple oracle the
  merged engine is tested against (``tests/test_merged.py``).

Both return the same :class:`~exact.result.Evaluation` (``engine`` says which ran; ``nodes`` is set by the merged
engine, ``sequences`` by both).

The engines' dense products are small (N x N with N the product's states, at most
:data:`~exact.operators.DENSE_STATES`): a multi-threaded BLAS only adds overhead to them, and on a busy 2-core
machine made identical calls several times slower (docs/benchmarks.md). :func:`evaluate` therefore runs them with
BLAS limited to one thread (threadpoolctl), restoring the caller's setting afterwards.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Callable

import numpy as np
from threadpoolctl import ThreadpoolController

from .enumeration import DEFAULT_MAX_SEQUENCES
from .enumeration import evaluate as evaluate_tree
from .errors import InvalidArgument
from .validation import shown, whole_number
from .merged import DEFAULT_MAX_NODES, evaluate_merged
from .policy import FiniteStateController
from .product import ProductPOMDP
from .result import Evaluation, TimeConvention

ENGINES = ("merged", "tree")
DEFAULT_ENGINE = "merged"


def evaluate(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: np.ndarray,
    horizon: int,
    *,
    engine: str = DEFAULT_ENGINE,
    convention: TimeConvention | str = TimeConvention.OBSERVE_LAST,
    alpha: float = 1.0,
    entropy_unit: str = "bits",
    gradient: str = "true",
    max_sequences: int | None = DEFAULT_MAX_SEQUENCES,
    max_nodes: int | None = DEFAULT_MAX_NODES,
    progress: Callable[[int, int], None] | None = None,
) -> Evaluation:
    """Exact H(Z_T|Y), P(W_T=1) and their gradients with the chosen engine (see the module docstring).

    ``max_sequences`` bounds the tree engine, ``max_nodes`` the merged one (``None`` lifts a bound); ``progress``
    (merged only) is called with (layer, nodes) after each layer.
    """
    common = dict(convention=convention, alpha=alpha, entropy_unit=entropy_unit, gradient=gradient)
    if engine not in ENGINES:
        raise InvalidArgument(f"unknown engine {shown(engine)} (known: {', '.join(ENGINES)})")
    for name, budget in (("max_sequences", max_sequences), ("max_nodes", max_nodes)):
        if budget is not None:
            whole_number(budget, name, least=0)
    with _blas_threads().limit(limits=1, user_api="blas"):
        if engine == "merged":
            return evaluate_merged(product, controller, theta, horizon, max_nodes=max_nodes, progress=progress,
                                   **common)
        return evaluate_tree(product, controller, theta, horizon, max_sequences=max_sequences, **common)


@lru_cache(maxsize=1)
def _blas_threads() -> ThreadpoolController:
    """The BLAS libraries loaded in this process, found once (a later ``limit`` costs microseconds)."""
    return ThreadpoolController()
