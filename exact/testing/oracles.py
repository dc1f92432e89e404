"""Oracles for the test suite: second algorithms, independent of the engines they check.

- :func:`sequence_joint`: the brute force, every state path with every action and observation, the joint law of
  the observation-action sequences with Z_T and W_T, in floats or Fractions;
- :func:`joint_values`: H, P, P(Z) and the score-function gradients (Lemma 1, Props. 3 and 5) from such a law;
- :func:`reachable_layer_sizes`: the number of induced-chain states per layer, from supports as Kronecker products.
- :func:`brute_force`: H(C | Y), P(C = c), P(W_T = 1) and both gradients by summing over every state path, for any
  secret partition, observer and controller (issue 16); :func:`assert_same_values`: two evaluations equal to 1e-12.

Two brute forces, both oracles, not engines: :func:`sequence_joint` walks the closed-loop step in floats or
Fractions for the one-bit secret under observation-action observers; :func:`brute_force` covers what issue 16 added
(k-class secrets, observers without actions, state controllers) in floats. (To be made one: the second generalises
the first except for Fractions.)

Brute force over state paths (:func:`brute_force`): every path (v_0..v_T, a_0.., o_0..) of positive probability is
enumerated under the product's time convention (:mod:`exact.result`); its probability is

    P(path) = mu_0(v_0) prod_t psi(a_t | r_t) E(o_t | v_t, a_t) Delta(v_{t+1} | v_t, a_t)

(no move at the last decision under observe-last), with the controller's row r_t = x_t, the memory of o_0..o_{t-1}
(a finite-state controller), or r_t = v_t (a state controller, ``controller.reads == "state"``). The observer's y
is (o, a) (``observer="observations+actions"``) or o alone (``"observations"``: the actions are summed over). With
the joint P(y, c) of y and the secret's class c = class(v_T) (:mod:`exact.secret`):

    H(C | Y) = -sum_{y, c} P(y, c) log(P(y, c) / P(y)),      P(W_T = 1) = sum_{paths, v_T in F} P(path),
    grad H   = -sum_{y, c} log(P(y, c) / P(y)) grad P(y, c)   (the terms of grad P(y) sum to 0 over c),

and grad P(y, c) = sum over its paths of P(path) sum_t grad log psi(a_t | r_t), by the controller's
``score_gradient`` of the (row, action) visit counts weighted by P(path).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable, Sequence
from fractions import Fraction

import numpy as np
import scipy.sparse as sp

from ..closed_loop import observe_and_move
from ..product import ProductPOMDP
from ..tables import float_tables
from ..result import Evaluation, TimeConvention


def sequence_joint(
    product, horizon: int, actions_after: Callable[[tuple], Sequence[tuple]], convention=None, *, exact: bool = False,
) -> dict[tuple, list]:
    """``{(observations, actions): [P(y), P(y, Z_T = 1), P(y, Z_T = 0), P(y, W_T = 1)]}`` over every sequence
    y of positive probability, by walking every state path v_0..v_D with every action and observation and
    multiplying mu_0(v_0) and the closed-loop steps (:mod:`exact.closed_loop`) entry by entry.

    ``product``: a :class:`~exact.product.ProductPOMDP`, walked in floats, or its exact numbers
    (``product.exact``, Fractions, exact sums) when ``exact``; ``convention`` defaults to the
    product's. ``actions_after(observations)`` gives the controller's choices after the observations so far, as
    ``(label, product action index, probability)`` triples; ``label`` is what ``actions`` records (e.g. the index
    among the controller's actions). W_T and Z_T are read on the last state (observe-last: the last decision emits
    and does not move)."""
    convention = TimeConvention(product.convention if convention is None else convention)
    decisions = convention.decisions(horizon)
    tables = product.exact if exact else float_tables(product)
    one = tables.one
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

OBSERVERS = ("observations+actions", "observations")


def brute_force(product: ProductPOMDP, controller, theta, horizon: int, *,
                observer: str = "observations+actions", max_paths: int = 200_000) -> Evaluation:
    """H(C | Y), P(C = c), P(W_T = 1) and both gradients by summing over every state path (module docstring),
    as an :class:`~exact.result.Evaluation` with ``engine="brute-force"``; ``sequences`` counts the y of positive
    probability. Refuses (ValueError) to walk more than ``max_paths`` paths."""
    if observer not in OBSERVERS:
        raise ValueError(f"observer must be one of {OBSERVERS}; got {observer!r}")
    convention = TimeConvention(product.convention)
    decisions = convention.decisions(int(horizon))
    delta = np.stack([m.toarray() for m in product.transition])
    emit = product.emission
    acts = [product.actions.index(name) for name in controller.actions]
    psi = controller.action_probabilities(theta)
    by_state = getattr(controller, "reads", "observations") == "state"
    partition = product.secret_classes
    joint: dict = defaultdict(float)  # (y, c) -> P(y, c)
    weights: dict = {}  # (y, c) -> sum over paths of P(path) * visits(row, action)
    success, success_weights = 0.0, np.zeros(psi.shape)
    paths = 0

    def walk(t, v, x, prob, observations, actions, visits):
        nonlocal success, success_weights, paths
        if t == decisions:
            paths += 1
            if paths > max_paths:
                raise ValueError(f"brute_force: more than {max_paths:,} paths")
            y = (observations, actions) if observer == "observations+actions" else observations
            key = (y, int(partition.class_of[v]))
            joint[key] += prob
            table = weights.setdefault(key, np.zeros(psi.shape))
            for row, i in visits:
                table[row, i] += prob
            if product.final[v]:
                success += prob
                for row, i in visits:
                    success_weights[row, i] += prob
            return
        row = v if by_state else x
        for i, a in enumerate(acts):
            for o in range(product.n_observations):
                p = prob * psi[row, i] * emit[a, v, o]
                if p == 0.0:
                    continue
                x2 = int(controller.memory_update[x, o]) if not by_state else x
                step = (observations + (o,), actions + (i,), visits + ((row, i),))
                if not convention.moves(t, decisions):
                    walk(t + 1, v, x2, p, *step)
                    continue
                for v2 in np.flatnonzero(delta[a, v]):
                    walk(t + 1, int(v2), x2, p * delta[a, v, v2], *step)

    start = 0 if by_state else controller.initial_memory
    for v0 in np.flatnonzero(product.initial > 0):
        walk(0, int(v0), start, float(product.initial[v0]), (), (), ())

    marginal: dict = defaultdict(float)
    for (y, _), p in joint.items():
        marginal[y] += p
    entropy, classes = 0.0, np.zeros(partition.k)
    entropy_weights = np.zeros(psi.shape)
    for (y, c), p in joint.items():
        classes[c] += p
        if p > 0:
            log_posterior = math.log(p / marginal[y])
            entropy -= p * log_posterior
            entropy_weights -= log_posterior * weights[(y, c)]
    return Evaluation(
        entropy_nats=entropy, success_probability=success, secret_probability=float(classes[0]),
        entropy_gradient_nats=controller.score_gradient(theta, entropy_weights),
        success_gradient=controller.score_gradient(theta, success_weights),
        sequences=sum(1 for p in marginal.values() if p > 0), total_probability=float(sum(marginal.values())),
        horizon=int(horizon), convention=convention, engine="brute-force",
        class_probabilities=tuple(classes.tolist()), class_names=partition.names,
    )


def assert_same_values(got: Evaluation, want: Evaluation, *, atol: float = 1e-12) -> None:
    """Raise AssertionError unless ``got`` and ``want`` agree to ``atol`` (absolute) on H, P(W_T = 1), P(C = c),
    sum_y P(y) and both gradients, and exactly on the class names and the number of sequences."""
    for name in ("entropy_nats", "success_probability", "secret_probability", "total_probability"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=0.0, atol=atol, err_msg=name)
    np.testing.assert_allclose(got.class_probabilities, want.class_probabilities, rtol=0.0, atol=atol)
    np.testing.assert_allclose(got.entropy_gradient_nats, want.entropy_gradient_nats, rtol=0.0, atol=atol)
    np.testing.assert_allclose(got.success_gradient, want.success_gradient, rtol=0.0, atol=atol)
    assert got.class_names == want.class_names, (got.class_names, want.class_names)
    assert got.sequences == want.sequences, (got.sequences, want.sequences)
