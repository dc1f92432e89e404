"""The authors' 6 x 6 grid (arXiv 2409.16439) as the built-in example ``active-perception``: its shape, its numbers
re-derived here from the paper's description with plain numpy (value iteration, softmax, noise), and H(S_0 | Y)
against a forward pass over every observation-action sequence written here, independent of the package."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exact import evaluate, load_example
from exact.errors import InvalidArgument
from exact.examples.active_perception import SWEEP_ORDER

WIDTH = 6
WALLS = [(2, 1), (5, 1), (0, 2), (3, 3)]
STEPS = np.array([(1, 0), (-1, 0), (0, 1), (0, -1), (0, 0)])
WATCHED = [
    [(1, 3), (1, 4), (2, 3), (2, 4)],
    [(4, 3), (4, 4), (5, 3), (5, 4)],
    [(3, 1), (3, 2), (4, 1), (4, 2)],
    [(1, 5), (2, 5), (3, 5), (4, 5)],
    [(0, 1), (1, 1), (1, 2), (2, 2)],
]


@pytest.fixture(scope="module")
def problem():
    return load_example("active-perception")


def test_shape_and_rows_are_distributions(problem):
    model, product = problem.model, problem.product
    assert (model.n_states, model.n_actions, model.n_observations) == (32, 5, 6)
    assert (product.n_states, len(product.transition), product.emission.shape[2]) == (96, 5, 6)
    for pomdp in (model, product):
        for a in range(len(pomdp.transition)):
            rows = pomdp.transition[a].toarray()
            assert (rows >= 0).all() and np.allclose(rows.sum(axis=1), 1.0, rtol=0, atol=1e-12)
        assert (pomdp.emission >= 0).all() and np.allclose(pomdp.emission.sum(axis=2), 1.0, rtol=0, atol=1e-12)
        assert pomdp.initial.sum() == pytest.approx(1.0, abs=1e-15)
    assert problem.controller().parameter_shape == (43, 5)
    assert problem.horizon == 9 and problem.product.exact is None and "softmax" in problem.exact_missing
    prior = {model.states[s]: model.initial[s] for s in np.flatnonzero(model.initial)}
    assert prior == {"s30": 0.1, "s03": 0.4, "s52": 0.5}


@pytest.mark.parametrize("horizon", [-1, 2.5, "9"])
def test_a_bad_horizon_is_refused_by_name(horizon):
    with pytest.raises(InvalidArgument, match="horizon must be a whole number"):
        load_example("active-perception", horizon=horizon)


def _grid():
    """Cells, the authors' state list (a set difference: its iteration order is their sweep order), and the
    move tensor P[m, s, s'] built from coordinates with numpy."""
    cells = [(i, j) for i in range(WIDTH) for j in range(WIDTH) if (i, j) not in WALLS]
    authors_order = list(set((i, j) for i in range(WIDTH) for j in range(WIDTH)) - set(WALLS))
    idx = {c: k for k, c in enumerate(cells)}
    P = np.zeros((5, len(cells), len(cells)))
    for m, step in enumerate(STEPS):
        perpendicular = np.array([[0, 1], [0, -1]]) if step[1] == 0 else np.array([[1, 0], [-1, 0]])
        for s, c in enumerate(cells):
            if not step.any():
                P[m, s, s] = 1.0
                continue
            for d, p in zip([step, *perpendicular], [0.8, 0.1, 0.1], strict=True):
                to = tuple(np.array(c) + d)
                P[m, s, idx.get(to, s)] += p
    return cells, authors_order, idx, P


def _rederive():
    """The target's policy and chain from the paper's description: Gauss-Seidel value iteration in the authors'
    order (stop when no value rose by more than 0.01), Q, softmax at tau = 0.01."""
    cells, order, idx, P = _grid()
    r = np.array([1.0 if c in [(0, 5), (5, 5)] else 0.0 for c in cells])
    V = np.zeros(len(cells))
    while True:
        old = V.copy()
        for c in order:
            s = idx[c]
            V[s] = np.max(r[s] + 0.8 * P[:, s, :] @ V)
        if (V - old).max() <= 0.01:
            break
    Q = r[:, None] + 0.8 * np.einsum("msj,j->sm", P, V)
    pi = np.exp(Q / 0.01) / np.exp(Q / 0.01).sum(axis=1, keepdims=True)
    return cells, order, idx, P, pi, np.einsum("sm,msj->sj", pi, P)


def test_numbers_rederived_from_the_description(problem):
    cells, order, idx, P, pi, chain = _rederive()
    assert tuple(order) == SWEEP_ORDER and sorted(order) == sorted(cells)
    model = problem.model
    assert [model.states[idx[c]] for c in cells] == [f"s{i}{j}" for i, j in cells]
    np.testing.assert_allclose(model.transition[0].toarray(), chain, rtol=0, atol=1e-12)
    for a in range(5):
        np.testing.assert_array_equal(model.transition[a].toarray(), model.transition[0].toarray())
    # at a goal the target stays (Q of staying beats a move by about 0.1, softmax at tau = 0.01): a few entries
    for goal in [(0, 5), (5, 5)]:
        assert 0.99999 < chain[idx[goal], idx[goal]] < 1
    assert pi[idx[(0, 4)]].argmax() == 2  # next to the goal (0, 5): move (0, 1)
    s = idx[(1, 3)]
    assert model.emission[0, s].tolist() == [0.9, 0, 0, 0, 0, 0.1]
    assert model.emission[1, s].tolist() == [0, 0, 0, 0, 0, 1.0]
    for k, watched in enumerate(WATCHED):
        shown = {cells[s] for s in np.flatnonzero(model.emission[k, :, k])}
        assert shown == set(watched) and np.allclose(model.emission[k, :, k][[idx[c] for c in watched]], 0.9)


def _forward(problem, theta, horizon, start_weights=None, lagged=False):
    """sum_y Q(y) H(S_0 | Y = y) in bits, the posterior p(s_0 | y) ~ mu_0(s_0) P(y | s_0) of the model, by
    depth-first enumeration of every (a_t, o_t) of positive probability (one forward vector per type, the last-2
    memory kept as a tuple). Q is the law of y when s_0 is drawn from ``start_weights`` (default mu_0) and, with
    ``lagged``, the target's move out of s_t (t >= 1) is drawn from pi(. | s_{t-1}) instead of pi(. | s_t), as in
    the authors' sampler; the defaults give H(S_0 | Y)."""
    model = problem.model
    P, E = model.transition[0].toarray(), model.emission
    starts = np.flatnonzero(model.initial)
    prior = model.initial[starts]
    weights = prior if start_weights is None else np.asarray(start_weights)
    rows = {name: x for x, name in enumerate(problem.controller().memory_names)}
    psi = np.exp(theta) / np.exp(theta).sum(axis=1, keepdims=True)
    S = model.n_states
    alpha0 = np.zeros((len(starts), S))
    alpha0[np.arange(len(starts)), starts] = 1.0
    if lagged:  # the sampler's state is (s_t, the move it will make), the move drawn at the cell before
        _, _, _, moves, pi, _ = _rederive()
        L = np.einsum("msj,sk->smjk", moves, pi).reshape(S * 5, S * 5)
        sampler_emission = np.repeat(E, 5, axis=1)
        beta0 = np.zeros((len(starts), S, 5))
        beta0[np.arange(len(starts)), starts] = pi[starts]
        beta0 = beta0.reshape(len(starts), S * 5)
    total = 0.0

    def visit(alpha, beta, memory, t, policy_mass):
        nonlocal total
        for a in range(5):
            w = psi[rows[memory], a]
            for o in range(6):
                reached = alpha * E[a, :, o]  # (types, cells): P(s_t, o_0..o_t | s_0) without the psi factors
                seen = beta * sampler_emission[a, :, o] if lagged else reached
                if not reached.any():
                    assert not seen.any()
                    continue
                if t == horizon:
                    lik = reached.sum(axis=1)
                    post = prior * lik / (prior * lik).sum()
                    h = -sum(p * math.log2(p) for p in post if p > 0)
                    total += policy_mass * w * (weights @ seen.sum(axis=1)) * h
                else:
                    visit(
                        reached @ P,
                        seen @ L if lagged else None,
                        (memory + (model.observations[o],))[-2:],
                        t + 1,
                        policy_mass * w,
                    )

    visit(alpha0, beta0 if lagged else None, (), 0, 1.0)
    return total


@pytest.mark.parametrize("horizon", [2, 3])
def test_entropy_matches_an_independent_forward_pass(problem, horizon):
    c = problem.controller()
    theta = np.random.default_rng(horizon).normal(0.0, 1.0, c.parameter_shape)
    ev = evaluate(problem.product, c, theta, horizon, alpha=0.0)
    assert ev.entropy_bits == pytest.approx(_forward(problem, theta, horizon), abs=1e-12)
    np.testing.assert_allclose(ev.class_probabilities, [0.1, 0.4, 0.5], rtol=0, atol=1e-12)


def test_what_the_authors_sampler_estimates(problem):
    """The authors' sampler draws s_0 uniformly (the posterior keeps the prior) and moves the target out of s_t by
    a move drawn at s_{t-1} (docs/secrets.md). Their estimate's expectation is sum_y Q(y) H(S_0 | y): at T = 0 the
    posterior is the prior whatever Q is; at T = 1 only the first move (drawn at s_0 either way) matters, so the lag
    changes nothing; from T = 2 on it does. Values at theta = 0 against the correct H(S_0 | Y) of exact.evaluate."""
    c = problem.controller()
    theta = c.zero_parameters()
    uniform = [1 / 3] * 3
    prior_entropy = -sum(p * math.log2(p) for p in (0.1, 0.4, 0.5))
    assert _forward(problem, theta, 0, uniform, lagged=True) == pytest.approx(prior_entropy, abs=1e-12)
    assert _forward(problem, theta, 1, uniform, lagged=True) == pytest.approx(
        _forward(problem, theta, 1, uniform), abs=1e-12
    )
    assert _forward(problem, theta, 1, lagged=True) == pytest.approx(_forward(problem, theta, 1), abs=1e-12)
    exact = evaluate(problem.product, c, theta, 2, alpha=0.0).entropy_bits
    assert exact == pytest.approx(1.0212289781, abs=1e-9)
    assert _forward(problem, theta, 2, uniform) == pytest.approx(1.0533208347, abs=1e-9)
    assert _forward(problem, theta, 2, uniform, lagged=True) == pytest.approx(1.0532439279, abs=1e-9)
