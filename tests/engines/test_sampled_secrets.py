"""The sampled estimators for categorical secrets, hidden actions and state controllers,
against the exact engines: each estimate within 5 standard errors of the exact value (the per-call engine, itself
checked against the brute force over state paths in tests/engines/test_percall.py), seeded.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from exact import EngineOptions, evaluate
from exact.engines.sampled import estimate
from exact.examples import load_example
from exact.model.controllers import state_controller
from exact.testing.strategies import evaluation_cases, parameters, secret_partitions

SAMPLES = 4000


def assert_within(est, exact, z=5.0):
    pairs = [
        (est.entropy_nats, est.entropy_nats_se, exact.entropy_nats),
        (est.success_probability, est.success_probability_se, exact.success_probability),
    ]
    pairs += list(zip(est.class_probabilities, est.class_probabilities_se, exact.class_probabilities, strict=True))
    for value, se, want in pairs:
        assert abs(value - want) <= z * se + 1e-9, (value, se, want)
    for value, se, want in (
        (est.entropy_gradient_nats, est.entropy_gradient_nats_se, exact.entropy_gradient_nats),
        (est.success_gradient, est.success_gradient_se, exact.success_gradient),
    ):
        assert np.all(np.abs(value - want) <= z * se + 1e-9), (value, se, want)


@settings(max_examples=15)
@given(st.data())
def test_sampled_estimates_agree_with_the_exact_engines(data):
    case = data.draw(evaluation_cases(max_horizon=3, max_sequences=400))
    product = case.product.with_secret(data.draw(secret_partitions(case.product, max_classes=3)))
    controller, theta = case.controller, case.theta
    if data.draw(st.booleans()):
        controller = state_controller(product)
        theta = data.draw(parameters(controller))
    observer = data.draw(st.sampled_from(["observations+actions", "observations"]))
    baseline = data.draw(st.sampled_from([None, "leave-one-out"]))
    exact = evaluate(
        product, controller, theta, case.horizon, engine=EngineOptions(engine="per-call", observer=observer)
    )
    est = estimate(
        product,
        controller,
        theta,
        case.horizon,
        samples=SAMPLES,
        rng=data.draw(st.integers(0, 99)),
        observer=observer,
        baseline=baseline,
    )
    assert est.class_names == exact.class_names
    assert_within(est, exact)


def test_sampled_opacity_example_has_the_gradient_through_the_posterior():
    """The opacity example at p = psi(L | home) = 3/4: the estimate of grad H is unbiased only with the term
    through the posterior; the score term alone (h_k s_k) misses it by far more than its standard error."""
    problem = load_example("opacity")
    controller = problem.controller()
    theta = np.zeros(controller.parameter_shape)
    theta[controller.state_names.index("home|q0"), 0] = np.log(3)
    exact = evaluate(
        problem.product, controller, theta, 1, engine=EngineOptions(engine="per-call", observer="observations")
    )
    est = estimate(problem.product, controller, theta, 1, samples=20000, rng=1, observer="observations")
    assert_within(est, exact)
    from exact.engines.sampled import Sampler

    sampler = Sampler(problem.product, controller, 1, observer="observations")
    batch = sampler.draw(theta, 20000, 1)
    score_only = (batch.entropy_nats[:, None] * batch.posterior_terms["score"]).mean(axis=0)
    home = controller.state_names.index("home|q0") * 2
    assert abs(score_only[home] - exact.entropy_gradient_nats.ravel()[home]) > 0.1
