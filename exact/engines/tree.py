"""Exact evaluation by enumerating the tree of observation-action sequences (the oracle engine).

For horizon T and a controller with parameters theta, every sequence y of positive probability is visited once.
Along a branch the engine carries the unnormalised forward vector

    f_{t+1} = T^{a_t} diag(O^{a_t}_{o_t}) f_t * psi(a_t | x_t) = psi(a_t|x_t) A_{o_t|a_t} f_t   (Prop. 1)

so that at a leaf ``sum(f) = P_theta(y) = P(o|a) * prod_t psi(a_t|x_t)`` (Prop. 2, *without* the paper's
division by P(o_0|a_0), see docs/errata.md) and the normalised leaf vector is the posterior over v_T
(Prop. 4). With z_y = P(Z_T = 1 | y) and w_y = P(W_T = 1 | y):

    H(Z_T | Y) = sum_y P(y) H(Z_T | Y = y),   H(Z_T | Y = y) = -z_y log z_y - (1 - z_y) log(1 - z_y)
    P(W_T = 1) = sum_y P(y) w_y
    grad H     = sum_y P(y) H(Z_T|Y=y) sum_t grad log psi(a_t | x_t)      (Lemma 1 with Prop. 3)
    grad P     = sum_y P(y) w_y        sum_t grad log psi(a_t | x_t)      (Prop. 5)

The gradients are accumulated without storing one score vector per sequence: each decision edge (x_t, a_t) of the
tree receives the sum of P(y) H(y) (resp. P(y) w_y) over the leaves below it, and the controller contracts the
resulting (memory, action) weight table with grad log psi (``score_gradient``).

The tree is expanded depth-first over batches of nodes (a whole layer at once while it fits in
:data:`BATCH_FLOATS` floats), one vectorised operation per action and layer. The leaves (about 4/5 of all nodes on
the paper's example) are never materialised: their three sufficient numbers (mass in F_sec, outside it, in F) are one
matrix product per action with precomputed read operators.
"""

from __future__ import annotations

import math

import numpy as np

from .._validation import parameter_array
from ..errors import EnumerationTooLarge
from ..model.controllers import FiniteStateController
from ..model.product import ProductPOMDP
from ..model.time import TimeConvention, product_convention
from .operators import (
    FloatArray,
    IndexArray,
    Rows,
    StepOperators,
    check_engine_arguments,
    outside_action_score,
)
from .result import Evaluation

#: Default budget on the number of sequences; :func:`evaluate_tree` refuses larger enumerations up front.
DEFAULT_MAX_SEQUENCES = 5_000_000
#: Largest batch of forward vectors (in floats) expanded at once.
BATCH_FLOATS = 1 << 22
#: Layers are counted exactly by :func:`estimate_sequences` while they have at most this many nodes.
_COUNT_LAYER_LIMIT = 500


class _Tree(StepOperators):
    """One enumeration: the shared operators plus the accumulators of the depth-first expansion. With
    ``final_memory``, also the leaf sums of P(y)H(y) and P(y)w_y per memory x_T after the last observation (the
    authors' biased score needs them, see :func:`evaluate_tree`)."""

    def __init__(
        self,
        product: ProductPOMDP,
        controller: FiniteStateController,
        theta: FloatArray,
        horizon: int,
        beliefs: str = "auto",
        final_memory: bool = False,
    ) -> None:
        super().__init__(product, controller, controller.action_probabilities(theta), horizon, beliefs)
        X, A = self.pi.shape
        self.edge_entropy = np.zeros(X * A)
        self.edge_success = np.zeros(X * A)
        self.entropy = self.success = self.secret_mass = self.total = 0.0
        self.class_mass = np.zeros(self.classes)
        self.sequences = 0
        self.final_memory = final_memory
        self.final_memory_entropy = np.zeros(X)
        self.final_memory_success = np.zeros(X)

    def leaves(self, forward: Rows, memory: IndexArray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The last decision: per leaf (parent, action), P(y) H(Z_T|Y=y) and P(y) P(W_T=1|y); adds to the sums."""
        leaf = self.leaf_edges(forward, memory)
        h, w = leaf["entropy"], leaf["final"]
        self.entropy += h.sum()
        self.success += w.sum()
        self.secret_mass += leaf["classes"][:, 0].sum()
        self.class_mass += leaf["classes"].sum(axis=0)
        self.total += leaf["total"].sum()
        self.sequences += len(h)
        if self.final_memory:  # the authors' spurious term needs x_T, see evaluate_tree()
            x_last = self.update[memory[leaf["parent"]], leaf["obs"]]
            size = len(self.final_memory_entropy)
            self.final_memory_entropy += np.bincount(x_last, weights=h, minlength=size)
            self.final_memory_success += np.bincount(x_last, weights=w, minlength=size)
        return leaf["parent"], leaf["action"], h, w

    def expand(self, forward: Rows, memory: IndexArray, t: int) -> tuple[np.ndarray, np.ndarray]:
        """Visit the subtrees of a batch of nodes at step t; return, per node, the sums over its leaves of
        P(y) H(Z|y) and of P(y) P(W|y); accumulate the edge weights of every decision below."""
        n = forward.shape[0]  # dense or CSR rows (StepOperators.children)
        limit = max(1, BATCH_FLOATS // (self.N * len(self.act) * self.O))
        if n > limit:
            parts = [self.expand(forward[i : i + limit], memory[i : i + limit], t) for i in range(0, n, limit)]
            return np.concatenate([h for h, _ in parts]), np.concatenate([w for _, w in parts])
        if t == self.decisions - 1:
            parent, action, h, w = self.leaves(forward, memory)
        else:
            parent, action, obs, child = self.children(forward, memory, t)
            h, w = self.expand(child, self.update[memory[parent], obs], t + 1)
        edge = memory[parent] * len(self.act) + action
        size = len(self.edge_entropy)
        self.edge_entropy += np.bincount(edge, weights=h, minlength=size)
        self.edge_success += np.bincount(edge, weights=w, minlength=size)
        return np.bincount(parent, weights=h, minlength=n), np.bincount(parent, weights=w, minlength=n)


def estimate_sequences(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: FloatArray,
    horizon: int,
    convention: TimeConvention | str | None = None,
) -> tuple[float, bool]:
    """The number of observation-action sequences of positive probability, counted or estimated before enumerating.

    The layers of the tree are built while they hold at most 500 nodes; the leaves are counted without building
    them. Past that, the count is extrapolated geometrically from the growth g of the last counted layer:
    n_T ~ n_t g^(D - 1 - t), D the number of decisions.

    Parameters
    ----------
    product : ProductPOMDP
        The product; its convention is used.
    controller : FiniteStateController
        The controller.
    theta : numpy.ndarray
        Its parameters (zeros of psi cut branches).
    horizon : int
        T.
    convention : TimeConvention, str or None
        A check only: it must be the product's.

    Returns
    -------
    tuple of (float, bool)
        ``(count, True)`` when every layer could be counted exactly, else ``(estimate, False)`` (``inf`` past
        floats).

    Raises
    ------
    InvalidArgument
        A horizon the convention does not allow, or a convention other than the product's.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> c = problem.controller()
    >>> estimate_sequences(problem.product, c, c.zero_parameters(), 3)
    (294.0, True)
    """
    horizon = product_convention(product, convention).check_horizon(horizon)
    tree = StepOperators(product, controller, controller.action_probabilities(theta), horizon)
    forward, memory = product.initial[None, :], np.array([controller.initial_memory])
    sizes = [1]
    for t in range(tree.decisions):
        if t == tree.decisions - 1:  # the leaves: count them without building their vectors
            return float(np.count_nonzero(tree.masses(forward, memory))), True
        parent, action, obs, child = tree.children(forward, memory, t)
        sizes.append(child.shape[0])
        if child.shape[0] > _COUNT_LAYER_LIMIT:
            growth = sizes[-1] / max(sizes[-2], 1)
            log_estimate = math.log(sizes[-1]) + (tree.decisions - 1 - t) * math.log(max(growth, 1e-300))
            return (math.exp(log_estimate) if log_estimate < 709 else math.inf), False  # in logs: never overflows
        forward, memory = child, tree.update[memory[parent], obs]
    return float(sizes[-1]), True


def evaluate_tree(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: FloatArray,
    horizon: int,
    *,
    convention: TimeConvention | str | None = None,
    alpha: float = 1.0,
    entropy_unit: str = "bits",
    max_sequences: int | None = DEFAULT_MAX_SEQUENCES,
    gradient: str = "true",
    beliefs: str = "auto",
) -> Evaluation:
    """H(C | Y), P(W_T = 1), their gradients and the objective H - alpha P, exactly, by visiting every sequence.

    H(Z_T | Y) = sum_y P(y) h(z_y), P(W_T = 1) = sum_y P(y) w_y, grad H = sum_y P(y) h(z_y) sum_t grad log
    psi(a_t | x_t) (Lemma 1 with Prop. 3) and grad P likewise with w_y (Prop. 5), the forward vectors carried
    along each branch (Props. 1, 2, 4; module docstring).

    Parameters
    ----------
    product : ProductPOMDP
        The product; its time convention (``product.convention``) is used.
    controller : FiniteStateController
        A finite-state controller (a controller on the product's states needs :mod:`exact.engines.percall`).
    theta : numpy.ndarray
        Its parameters, of shape ``controller.parameter_shape``.
    horizon : int
        T.
    convention : TimeConvention, str or None
        A check only: it must be the product's.
    alpha : float
        The weight of P in the objective H - alpha P (eq. 3).
    entropy_unit : {'bits', 'nats'}
        The unit of H in ``entropy`` and ``objective``.
    max_sequences : int or None
        Refuse up front when the enumeration would visit more sequences (:func:`estimate_sequences`); None
        lifts the budget.
    gradient : {'true', 'biased'}
        'biased' (transition-last only) returns, in place of the true gradients, the exact expectation of the
        authors' sampled estimator (docs/conventions.md): their score for y adds to sum_t grad log psi(a_t | x_t)
        the score of the dummy action e at the memory x_T after the last real observation,
        ``controller.outside_action_score`` (for the softmax, -psi(. | x_T) in row x_T). So grad_biased H =
        grad H + sum_y P(y) H(y) s_e(x_T(y)), likewise for P with w_y. Values are unchanged.
    beliefs : {'auto', 'dense', 'sparse'}
        Dense or CSR forward vectors (:class:`~exact.engines.operators.StepOperators`; 'auto': the measured
        rule); the numbers agree to 1e-15.

    Returns
    -------
    Evaluation
        The values and gradients, ``engine='tree'`` and ``sequences`` the leaves visited.

    Raises
    ------
    EnumerationTooLarge
        More sequences than ``max_sequences``, with the estimate.
    InvalidArgument
        A bad horizon, unit, gradient or convention, or a controller on the product's states.
    InvalidModel
        A controller that does not fit the product.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> c = problem.controller()
    >>> ev = evaluate_tree(problem.product, c, c.zero_parameters(), 3)
    >>> print(f"{ev.entropy_bits:.6f} {ev.success_probability:.6f} {ev.sequences}")
    0.843755 0.296296 294
    """
    _, horizon = check_engine_arguments(product, convention, horizon, alpha, entropy_unit, gradient)
    theta = parameter_array(theta)
    if max_sequences is not None:
        _check_budget(product, controller, theta, horizon, max_sequences)
    tree = _Tree(product, controller, theta, horizon, beliefs, final_memory=gradient == "biased")
    tree.expand(product.initial[None, :].copy(), np.array([controller.initial_memory]), 0)
    shape = tree.pi.shape
    entropy_gradient = controller.score_gradient(theta, tree.edge_entropy.reshape(shape))
    success_gradient = controller.score_gradient(theta, tree.edge_success.reshape(shape))
    if gradient == "biased":
        outside = outside_action_score(controller)
        entropy_gradient = entropy_gradient + outside(theta, tree.final_memory_entropy)
        success_gradient = success_gradient + outside(theta, tree.final_memory_success)
    return Evaluation(
        entropy_nats=float(tree.entropy),
        success_probability=float(tree.success),
        secret_probability=float(tree.secret_mass),
        entropy_gradient_nats=entropy_gradient,
        success_gradient=success_gradient,
        gradient=gradient,
        sequences=tree.sequences,
        total_probability=float(tree.total),
        horizon=int(horizon),
        convention=tree.convention,
        alpha=float(alpha),
        entropy_unit=entropy_unit,
        engine="tree",
        class_probabilities=tuple(tree.class_mass.tolist()),
        class_names=product.secret_classes.names,
    )


def _check_budget(
    product: ProductPOMDP, controller: FiniteStateController, theta: FloatArray, horizon: int, max_sequences: int
) -> None:
    """Raise :class:`~exact.errors.EnumerationTooLarge` when the tree would visit more than ``max_sequences``."""
    estimate, exact = estimate_sequences(product, controller, theta, horizon)
    if estimate <= max_sequences:
        return
    size = (
        f"exactly {int(estimate):,}"
        if exact
        else (f"about {estimate:.3g}" if math.isfinite(estimate) else "more than 1e308")
    )
    raise EnumerationTooLarge(
        f"exact enumeration at horizon {horizon} would visit {size} sequences, over the budget "
        f"of {max_sequences:,}; use a smaller horizon or memory, or raise the budget "
        f"(max_sequences=...; None lifts it) if you can wait (roughly 1e6 sequences per second), or "
        f"use the merged engine (engine='merged')",
        estimate=estimate,
        budget=max_sequences,
    )


__all__ = ["BATCH_FLOATS", "DEFAULT_MAX_SEQUENCES", "estimate_sequences", "evaluate_tree"]
