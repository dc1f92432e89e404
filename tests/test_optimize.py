"""The fixed-step descent of eq. (4): its steps, its result object and its stopping rules."""

from __future__ import annotations

import numpy as np
import pytest

from exact.enumeration import evaluate
from exact.errors import EnumerationTooLarge, InvalidModel
from exact.examples import load_example
from exact.optimize import STATUS_MESSAGES, minimize_objective


@pytest.fixture(scope="module")
def example():
    pr = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
    return pr, pr.controller()


def test_each_step_is_theta_minus_step_times_the_exact_gradient(example):
    # The trajectory is rebuilt by hand from evaluate(): theta_{k+1} = theta_k - eta (grad H - alpha grad P).
    pr, c = example
    res = minimize_objective(pr.product, c, 3, convention=pr.convention, step=0.5, iterations=3, alpha=1.0)
    theta = c.zero_parameters()
    for k in range(3):
        ev = evaluate(pr.product, c, theta, 3, convention=pr.convention)
        assert res.history[k]["objective"] == pytest.approx(ev.entropy_bits - ev.success_probability, abs=1e-15)
        theta = theta - 0.5 * (ev.entropy_gradient_bits - ev.success_gradient)
    np.testing.assert_allclose(res.x, theta, rtol=0, atol=1e-15)
    assert (res.nit, res.nfev, res.status, res.success) == (3, 4, 0, True)
    assert res.message == STATUS_MESSAGES[0]
    assert len(res.history) == 4 and res.history[-1]["objective"] == pytest.approx(res.fun, abs=1e-15)


def test_descent_is_deterministic_and_decreases_the_objective(example):
    pr, c = example
    a = minimize_objective(pr.product, c, 4, convention=pr.convention, step=0.5, iterations=15)
    b = minimize_objective(pr.product, c, 4, convention=pr.convention, step=0.5, iterations=15)
    np.testing.assert_array_equal(a.x, b.x)
    objective = [h["objective"] for h in a.history]
    assert objective[-1] < objective[0] - 1e-3
    assert all(later <= earlier + 1e-12 for earlier, later in zip(objective, objective[1:]))


def test_nats_objective_uses_nats(example):
    pr, c = example
    res = minimize_objective(pr.product, c, 2, convention=pr.convention, iterations=0, entropy_unit="nats", alpha=2.0)
    h = res.history[0]
    assert res.fun == pytest.approx(h["entropy_nats"] - 2.0 * h["success_probability"], abs=1e-15)


def test_stopping_rules(example):
    pr, c = example
    res = minimize_objective(pr.product, c, 2, convention=pr.convention, iterations=50, gtol=1e9)
    assert (res.status, res.nit) == (1, 0)

    def stop_after_two(r):
        if r.nit == 2:
            raise StopIteration

    res = minimize_objective(pr.product, c, 2, convention=pr.convention, iterations=50, callback=stop_after_two)
    assert (res.status, res.nit, res.message) == (99, 2, STATUS_MESSAGES[99])


def test_misuse_is_refused_before_any_work(example):
    pr, c = example
    with pytest.raises(InvalidModel, match="unknown method 'adam'"):
        minimize_objective(pr.product, c, 2, convention=pr.convention, method="adam")
    with pytest.raises(InvalidModel, match="step"):
        minimize_objective(pr.product, c, 2, convention=pr.convention, step=-1.0)
    with pytest.raises(EnumerationTooLarge, match="horizon 9"):
        minimize_objective(pr.product, c, 9, convention=pr.convention, max_sequences=1000)
