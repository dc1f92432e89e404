"""Exact evaluation on the graph of merged prefixes (the fast engine; the tree engine is its oracle).

The future of a prefix depends only on (time t, memory x_t, normalised forward vector b_t), so H and P are sums over
prefixes of (prefix mass) x (a value-to-go of that triple). Prefixes reaching the same triple are merged, and the
engine works on layers of distinct nodes instead of the tree of sequences.

Forward pass, layer by layer: a node (x, b) with mass m has children (a, o) with edge probability
q = psi(a|x) sum_v E(o|v,a) b(v) and belief b' = (b * E(o|.,a)) T^a / q (Prop. 1, normalised); children with the
same memory and belief are merged and their masses m q summed. The number of sequences through each node is carried
along, so the result still reports how many sequences the tree would enumerate.

Backward pass: with V(n) the value-to-go of a node per unit mass (V_H for the entropy, V_W for the task),
V(n) = sum over edges n -> c of q V(c), and at the last decision V is the leaf's own value. The gradient is
sum over edges of m(n) q V(c) grad log psi(a|x) (Lemma 1, Props. 3 and 5 regrouped), accumulated per
(memory, action) and contracted by the controller, exactly as in the tree engine.

Merging floating-point beliefs: two beliefs merge when they have the same support and every entry rounds to the
same multiple of :data:`MERGE_TOLERANCE` (so they differ by at most that much, absolute, entry by entry). The rows
are hashed, and every merge is verified against the rounded rows themselves, so a hash collision can never merge
two different beliefs.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from .errors import EnumerationTooLarge
from .operators import StepOperators, check_engine_arguments
from .validation import parameter_array
from .policy import FiniteStateController
from .product import ProductPOMDP
from .result import Evaluation, TimeConvention

#: Beliefs merge when every entry agrees to within this (absolute; beliefs sum to 1) and the supports are equal.
MERGE_TOLERANCE = 1e-12
#: Default budget on the number of merged nodes over all layers.
DEFAULT_MAX_NODES = 5_000_000
_HASH_WEIGHTS_SEED = 20261213
#: The budget is extrapolated from a layer's growth once the layer has at least this many nodes.
_PROJECT_FROM_LAYER = 1000


def merge_keys(memory: np.ndarray, belief: np.ndarray, tolerance: float = MERGE_TOLERANCE) -> tuple:
    """Merge rows: ``(node, first)`` where ``node[i]`` is the merged node of row i (nodes numbered by first
    occurrence) and ``first[k]`` the row that represents node k. Rows merge when their memories are equal, their
    supports are equal and every belief entry rounds to the same multiple of ``tolerance``."""
    grid = np.multiply(belief, 1.0 / tolerance)
    np.rint(grid, out=grid)
    grid += belief > 0  # the support is part of the key (integers below 2^53: exact in float64)
    weights = np.random.default_rng(_HASH_WEIGHTS_SEED).random(grid.shape[1] + 1) + 0.5
    digest = grid @ weights[:-1] + memory * weights[-1]  # a hash; every merge is verified below
    _, first, inverse = np.unique(digest, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    merged = np.flatnonzero(first[inverse] != np.arange(len(inverse)))  # rows represented by another row
    rep = first[inverse[merged]]
    if not (np.array_equal(grid[rep], grid[merged]) and np.array_equal(memory[rep], memory[merged])):
        # a hash collision: fall back to exact row comparison (correct, slower)
        _, first, inverse = np.unique(np.column_stack([memory, grid]), axis=0, return_index=True,
                                      return_inverse=True)
    order = np.argsort(first, kind="stable")  # renumber nodes by first occurrence
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return rank[inverse.ravel()], first[order]


class _Layers(StepOperators):
    """Forward pass over merged layers, keeping the edges for the backward pass."""

    def forward(self, initial, initial_memory, *, max_nodes, progress):
        beliefs, memory = initial[None, :].copy(), np.array([initial_memory])
        mass, count = np.ones(1), np.ones(1)
        self.layers = []  # per non-last decision: dict(memory, mass, parent, action, q, child)
        total_nodes, sizes = 1, [1]
        for t in range(self.decisions - 1):
            parent, action, obs, child = self.children(beliefs, memory, t)
            q = child.sum(axis=1)
            belief = child
            belief /= q[:, None]
            child_memory = self.update[memory[parent], obs]
            key, first = merge_keys(child_memory, belief)
            n = len(first)
            self.layers.append({"memory": memory, "mass": mass, "parent": parent, "action": action, "q": q,
                                "child": key})
            beliefs, memory = belief[first], child_memory[first]
            mass = np.bincount(key, weights=mass[parent] * q, minlength=n)
            count = np.bincount(key, weights=count[parent], minlength=n)
            total_nodes += n
            sizes.append(n)
            if progress is not None:
                progress(t + 1, n)
            remaining = self.decisions - 2 - t
            if max_nodes is not None:
                # extrapolate once a layer is large enough for its growth to mean something; always check the total
                growth = sizes[-1] / max(sizes[-2], 1)
                ahead = sum(n * growth**k for k in range(1, remaining + 1)) if n >= _PROJECT_FROM_LAYER else 0.0
                projected = total_nodes + ahead
                if projected > max_nodes:
                    raise EnumerationTooLarge(
                        f"the merged engine would build about {projected:.3g} nodes (layer {t + 1} has {n:,}, "
                        f"growing {growth:.2f}x per step), over the budget of {max_nodes:,}; use a smaller "
                        f"horizon or memory, the sampled estimators (--gradient sampled), or raise the budget "
                        f"(max_nodes=..., --max-nodes N, or --force to lift it)",
                        estimate=projected, budget=max_nodes)
        self.last = {"beliefs": beliefs, "memory": memory, "mass": mass, "count": count}
        self.nodes = total_nodes


def evaluate_merged(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: np.ndarray,
    horizon: int,
    *,
    convention: TimeConvention | str = TimeConvention.OBSERVE_LAST,
    alpha: float = 1.0,
    entropy_unit: str = "bits",
    max_nodes: int | None = DEFAULT_MAX_NODES,
    gradient: str = "true",
    progress: Callable[[int, int], None] | None = None,
) -> Evaluation:
    """H(Z_T|Y), P(W_T=1), their gradients and the objective, exactly, on merged prefixes (module docstring).

    Same arguments and result as :func:`exact.enumeration.evaluate` (``gradient="biased"`` included), plus
    ``max_nodes`` (refuses, with an extrapolated estimate, as soon as the layers are projected to exceed it) and
    ``progress(layer, nodes)``, called after each layer. ``result.nodes`` is the number of merged nodes built.
    """
    convention = check_engine_arguments(convention, horizon, alpha, entropy_unit, gradient)
    theta = parameter_array(theta)
    g = _Layers(product, controller, theta, horizon, convention)
    g.forward(product.initial, controller.initial_memory, max_nodes=max_nodes, progress=progress)
    X, A = g.pi.shape
    edge_entropy, edge_success = np.zeros(X * A), np.zeros(X * A)

    last = g.last
    leaf = g.leaf_edges(last["beliefs"], last["memory"])  # values per unit mass of the parent node
    p = leaf["parent"]
    weight = last["mass"][p]
    n_last = len(last["mass"])
    entropy = float(np.dot(weight, leaf["entropy"]))
    success = float(np.dot(weight, leaf["final"]))
    secret = float(np.dot(weight, leaf["positive"]))
    total = float(np.dot(weight, leaf["positive"] + leaf["negative"]))
    sequences = int(round(float(last["count"][p].sum())))
    edge = last["memory"][p] * A + leaf["action"]
    edge_entropy += np.bincount(edge, weights=weight * leaf["entropy"], minlength=X * A)
    edge_success += np.bincount(edge, weights=weight * leaf["final"], minlength=X * A)
    value_h = np.bincount(p, weights=leaf["entropy"], minlength=n_last)
    value_w = np.bincount(p, weights=leaf["final"], minlength=n_last)
    if gradient == "biased":
        x_last = g.update[last["memory"][p], leaf["obs"]]
        final_memory_entropy = np.bincount(x_last, weights=weight * leaf["entropy"], minlength=X)
        final_memory_success = np.bincount(x_last, weights=weight * leaf["final"], minlength=X)

    for layer in reversed(g.layers):
        p, q, c = layer["parent"], layer["q"], layer["child"]
        down_h, down_w = q * value_h[c], q * value_w[c]
        weight = layer["mass"][p]
        edge = layer["memory"][p] * A + layer["action"]
        edge_entropy += np.bincount(edge, weights=weight * down_h, minlength=X * A)
        edge_success += np.bincount(edge, weights=weight * down_w, minlength=X * A)
        n = len(layer["mass"])
        value_h = np.bincount(p, weights=down_h, minlength=n)
        value_w = np.bincount(p, weights=down_w, minlength=n)

    entropy_gradient = controller.score_gradient(theta, edge_entropy.reshape(X, A))
    success_gradient = controller.score_gradient(theta, edge_success.reshape(X, A))
    if gradient == "biased":
        entropy_gradient = entropy_gradient + controller.outside_action_score(theta, final_memory_entropy)
        success_gradient = success_gradient + controller.outside_action_score(theta, final_memory_success)
    return Evaluation(
        entropy_nats=entropy,
        success_probability=success,
        secret_probability=secret,
        entropy_gradient_nats=entropy_gradient,
        success_gradient=success_gradient,
        sequences=sequences,
        total_probability=total,
        horizon=int(horizon),
        convention=convention,
        alpha=float(alpha),
        entropy_unit=entropy_unit,
        engine="merged",
        gradient=gradient,
        nodes=g.nodes,
    )
