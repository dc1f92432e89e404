"""A user's test file: a sampled estimator of H(C | Y) checked against the exact values with exact-perception's
documented testing API only (exact.testing, the pytest plugin's fixture exact_oracle and marker exact_estimator).

The estimator draws M sequences with numpy and filters the posterior along each. With ``uniform_start=True`` it
makes the authors' mistake: it draws s_0 uniformly over the initial states while its posterior starts from the
prior mu_0. The first test shows the property test catching it; the second passes on the corrected estimator.
"""

import math

import numpy as np
import pytest
from hypothesis import given, note
from hypothesis import strategies as st

from exact.testing import product_arrays, strategies

SAMPLES = 5000


def draw(rng, rows):
    """One index per row of ``rows`` (probability vectors), by inversion."""
    cumulative = np.cumsum(rows, axis=1)
    u = rng.random(len(rows)) * cumulative[:, -1]
    return (cumulative <= u[:, None]).sum(axis=1)


def sampled_entropy(problem, theta, samples=SAMPLES, seed=0, *, uniform_start=False):
    """H(C | Y) in nats as the mean of H(C | Y = y_k) over sampled y_k, and its standard error."""
    arrays = product_arrays(problem.product)
    controller = problem.controller()
    psi = controller.action_probabilities(theta)
    actions = np.array([problem.product.actions.index(a) for a in controller.actions])
    rng = np.random.default_rng(seed)
    start = (arrays.initial > 0) / np.count_nonzero(arrays.initial) if uniform_start else arrays.initial
    state = draw(rng, np.tile(start, (samples, 1)))
    memory = np.full(samples, controller.initial_memory)
    belief = np.tile(arrays.initial, (samples, 1))  # the posterior starts from the prior
    decisions = problem.convention.decisions(problem.horizon)
    for t in range(decisions):
        action = actions[draw(rng, psi[memory])]
        observation = draw(rng, arrays.emission[action, state])
        belief = belief * arrays.emission[action, :, observation]
        if problem.convention.moves(t, decisions):
            state = draw(rng, arrays.transition[action, state])
            for a in np.unique(action):  # one matrix product per action taken
                belief[action == a] = belief[action == a] @ arrays.transition[a]
        belief /= belief.sum(axis=1, keepdims=True)
        memory = controller.memory_update[memory, observation]
    posterior = belief @ np.eye(len(arrays.class_names))[arrays.class_of]
    terms = -np.where(posterior > 0, posterior * np.log(np.where(posterior > 0, posterior, 1.0)), 0.0).sum(axis=1)
    return terms.mean(), terms.std(ddof=1) / math.sqrt(samples)


def check(problem, data, exact_oracle, uniform_start):
    controller = problem.controller()
    theta = data.draw(strategies.thetas(controller), label="theta")
    note(problem.description)
    exact = exact_oracle.evaluate(problem, theta).entropy_nats
    estimate, standard_error = sampled_entropy(problem, theta, uniform_start=uniform_start)
    exact_oracle.assert_estimate_matches(
        estimate, standard_error, exact, samples=SAMPLES, value_range=math.log(problem.product.secret_classes.k)
    )


@pytest.mark.exact_estimator
@given(problem=strategies.problems(secrets=("initial",), max_horizon=4), data=st.data())
def test_uniform_start(problem, data, exact_oracle):
    check(problem, data, exact_oracle, uniform_start=True)


@pytest.mark.exact_estimator
@given(problem=strategies.problems(secrets=("initial",), max_horizon=4), data=st.data())
def test_prior_start(problem, data, exact_oracle):
    check(problem, data, exact_oracle, uniform_start=False)
