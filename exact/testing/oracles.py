"""Oracles for the test suite: second algorithms, independent of the engines they check.

- :func:`sequence_joint`: the brute force, every state path with every action and observation, the joint law of
  the observation-action sequences with Z_T and W_T, in floats or Fractions (the one brute force of the tests);
- :func:`joint_values`: H, P, P(Z) and the score-function gradients (Lemma 1, Props. 3 and 5) from such a law;
- :func:`reachable_layer_sizes`: the number of induced-chain states per layer, from supports as Kronecker products.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from fractions import Fraction

import numpy as np
import scipy.sparse as sp

from ..closed_loop import observe_and_move
from ..product import ProductPOMDP
from ..product_tables import float_tables
from ..rational_tables import RationalProduct
from ..result import TimeConvention


def sequence_joint(
    product, horizon: int, actions_after: Callable[[tuple], Sequence[tuple]], convention=None,
) -> dict[tuple, list]:
    """``{(observations, actions): [P(y), P(y, Z_T = 1), P(y, Z_T = 0), P(y, W_T = 1)]}`` over every sequence
    y of positive probability, by walking every state path v_0..v_D with every action and observation and
    multiplying mu_0(v_0) and the closed-loop steps (:mod:`exact.closed_loop`) entry by entry.

    ``product``: a :class:`~exact.product.ProductPOMDP` (floats) or a
    :class:`~exact.rational_tables.RationalProduct` (Fractions, exact sums); ``convention`` defaults to the
    product's. ``actions_after(observations)`` gives the controller's choices after the observations so far, as
    ``(label, product action index, probability)`` triples; ``label`` is what ``actions`` records (e.g. the index
    among the controller's actions). W_T and Z_T are read on the last state (observe-last: the last decision emits
    and does not move)."""
    convention = TimeConvention(product.convention if convention is None else convention)
    decisions = convention.decisions(horizon)
    tables = float_tables(product) if isinstance(product, ProductPOMDP) else product
    one = Fraction(1) if isinstance(tables, RationalProduct) else 1.0
    joint: dict = {}

    def walk(t: int, v: int, prob, observations: tuple, actions: tuple) -> None:
        if t == decisions:
            entry = joint.setdefault((observations, actions), [0 * one, 0 * one, 0 * one, 0 * one])
            entry[0] += prob
            entry[1 if product.secret[v] else 2] += prob
            if product.final[v]:
                entry[3] += prob
            return
        moves = convention.moves(t, decisions)
        for label, a, p in actions_after(observations):
            if p == 0:
                continue
            for o, v2, q in observe_and_move(tables, a, v, moves, one):
                reached = prob * p * q
                if reached != 0:  # a float product can underflow: such a y has no positive probability
                    walk(t + 1, v2, reached, observations + (o,), actions + (label,))

    for v0, p0 in tables.initial:
        walk(0, v0, p0, (), ())
    return joint


def joint_values(joint: dict, score: Callable[[tuple, tuple], np.ndarray]) -> dict:
    """From a joint law ``{(observations, actions): [P(y), P(y, Z=1), P(y, Z=0), P(y, W=1)]}`` (floats), with
    ``score(observations, actions)`` = sum_t grad log psi(a_t | x_t) for y: ``{"entropy_nats", "success",
    "secret", "total", "entropy_gradient_nats", "success_gradient"}`` by the definitions,

        H = sum_y P(y) h(P(Z=1 | y)),   grad H = sum_y P(y) h(P(Z=1 | y)) score(y),   grad P = sum_y P(y, W=1) score(y)

    (Problem 2 with the sign of docs/errata.md; Lemma 1, Props. 3 and 5: the posteriors do not depend on theta)."""

    def plogp(q: float) -> float:
        return q * math.log(q) if q > 0 else 0.0

    out = dict(entropy_nats=0.0, success=0.0, secret=0.0, total=0.0, entropy_gradient_nats=0.0, success_gradient=0.0)
    for (observations, actions), (p_y, p_z, p_not_z, p_w) in joint.items():
        s = score(observations, actions)
        h_y = -plogp(p_z / p_y) - plogp(p_not_z / p_y)
        out["entropy_nats"] += p_y * h_y
        out["success"] += p_w
        out["secret"] += p_z
        out["total"] += p_y
        out["entropy_gradient_nats"] = out["entropy_gradient_nats"] + p_y * h_y * s
        out["success_gradient"] = out["success_gradient"] + p_w * s
    return out


def memory_after(controller, observations: tuple) -> int:
    """The memory of ``controller`` after ``observations`` (its update applied from the initial memory)."""
    x = controller.initial_memory
    for o in observations:
        x = int(controller.memory_update[x, o])
    return x


def reachable_layer_sizes(product, controller, horizon, convention) -> list[int]:
    """Oracle: the number of chain states per layer (start first), from the supports of one decision as Kronecker
    products over (v, x) and vector-matrix products of supports, independent of model_export's search.
    Every controller action has positive probability (softmax)."""
    N, X, O = product.n_states, controller.n_memory, product.n_observations
    move = look = sp.csr_array((N * X, N * X), dtype=float)
    for name in controller.actions:
        a = product.actions.index(name)
        support = product.transition[a].toarray() > 0
        for o in range(O):
            emits = product.emission[a, :, o] > 0
            update = sp.csr_array((np.ones(X), (np.arange(X), controller.memory_update[:, o])), shape=(X, X))
            move = move + sp.kron(sp.csr_array((emits[:, None] & support).astype(float)), update)
            look = look + sp.kron(sp.diags_array(emits.astype(float)), update)
    layer = np.zeros(N * X)
    layer[np.flatnonzero(product.initial > 0) * X + controller.initial_memory] = 1.0
    sizes = [1]
    convention = TimeConvention(convention)
    decisions = convention.decisions(horizon)
    for t in range(decisions):
        layer = ((move if convention.moves(t, decisions) else look).T @ layer > 0).astype(float)
        sizes.append(int(layer.sum()))
    return sizes
