"""The result protocol (exact/engines/result.py): every result type answers the same attributes, and they agree.

Where each expected number comes from: the hidden coin read once (observe-last, T = 0, prior 1/3, accuracy 3/4),
by hand: P(h) = 5/12, P(heads | h) = 3/5, P(heads | t) = 1/7, so P(W) = P(Z) = 1/3 and
H = 5/12 h(3/5) + 7/12 h(1/7) nats; each engine is compared with that and with the others.
"""

from __future__ import annotations

import math
from fractions import Fraction

import pytest
import sympy

from exact import estimate, evaluate, evaluate_rational, symbolic_evaluation
from exact.errors import InvalidArgument
from exact.model.controllers import TabularController, last_observations_controller
from exact.testing.models import hidden_coin_rational

PROTOCOL = (
    "entropy_bits",
    "entropy_nats",
    "success_probability",
    "secret_probability",
    "objective",
    "horizon",
    "convention",
)
ALPHA = Fraction(1, 4)


def h(z: float) -> float:
    return -z * math.log(z) - (1 - z) * math.log(1 - z)


HAND_NATS = 5 / 12 * h(3 / 5) + 7 / 12 * h(1 / 7)


@pytest.fixture(scope="module")
def results() -> dict:
    exact = hidden_coin_rational()
    floats = exact  # the same product: floats for the float engines, product.exact for the exact ones
    softmax = last_observations_controller(floats.observations, floats.actions, 0)
    uniform = TabularController.uniform(softmax)  # theta = 0, exactly
    theta = softmax.zero_parameters()
    return {
        "merged": evaluate(floats, softmax, theta, 0, alpha=float(ALPHA)),
        "tree": evaluate(floats, softmax, theta, 0, alpha=float(ALPHA), engine="tree"),
        "sampled": estimate(floats, softmax, theta, 0, samples=4000, rng=3, alpha=float(ALPHA)),
        "rational": evaluate_rational(exact, uniform, 0, alpha=ALPHA),
        "symbolic": symbolic_evaluation(exact, softmax, 0, alpha=sympy.Rational(1, 4)),
    }


@pytest.mark.parametrize("kind", ["merged", "tree", "sampled", "rational", "symbolic"])
def test_every_result_has_the_protocol(results, kind):
    result = results[kind]
    for name in PROTOCOL:
        assert hasattr(result, name), f"{type(result).__name__} has no {name}"
    assert result.horizon == 0 and result.convention.value == "observe-last"
    assert float(result.entropy_bits) == pytest.approx(float(result.entropy_nats) / math.log(2), rel=1e-12)
    assert float(result.objective) == pytest.approx(
        float(result.entropy_bits) - float(ALPHA) * float(result.success_probability), rel=1e-12
    )


@pytest.mark.parametrize("kind", ["merged", "tree", "rational", "symbolic"])
def test_exact_results_give_the_hand_values(results, kind):
    result = results[kind]
    assert float(result.entropy_nats) == pytest.approx(HAND_NATS, abs=1e-14)
    assert float(result.success_probability) == pytest.approx(1 / 3, abs=1e-15)
    assert float(result.secret_probability) == pytest.approx(1 / 3, abs=1e-15)


def test_the_estimates_are_within_four_standard_errors(results):
    sampled = results["sampled"]
    assert abs(sampled.entropy_nats - HAND_NATS) <= 4 * sampled.entropy_nats_se
    assert abs(sampled.success_probability - 1 / 3) <= 4 * sampled.success_probability_se


def test_precision_forms_have_their_own_names(results):
    rational, symbolic = results["rational"], results["symbolic"]
    assert rational.success_probability == Fraction(1, 3)
    digits = rational.entropy_digits(25, "nats")
    assert len(digits) == 27 and float(digits) == pytest.approx(HAND_NATS, abs=1e-15)
    assert float(rational.objective_value(40)) == rational.objective
    assert float(rational.entropy_expression("nats")) == pytest.approx(HAND_NATS, abs=1e-15)
    assert sympy.simplify(symbolic.objective_expression(0, "nats") - symbolic.entropy_nats) == 0
    with pytest.raises(InvalidArgument, match="unit must be one of 'bits', 'nats'; got 'bit'"):
        rational.entropy_digits(10, "bit")
    with pytest.raises(InvalidArgument, match="unit must be one of 'bits', 'nats'; got 'bit'"):
        symbolic.entropy_expression("bit")
