"""The result protocol (exact/engines/result.py): every result type answers the same attributes, declared once in the
bases of exact.engines.result, and they agree.

Where each expected number comes from: the hidden coin read once (observe-last, T = 0, prior 1/3, accuracy 3/4),
by hand: P(h) = 5/12, P(heads | h) = 3/5, P(heads | t) = 1/7, so P(W) = P(Z) = 1/3 and
H = 5/12 h(3/5) + 7/12 h(1/7) nats; each engine is compared with that and with the others.
"""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction

import pytest
import sympy

from exact import (
    BoundedEvaluation,
    Evaluation,
    ValueEvaluation,
    compile_bounded,
    estimate,
    evaluate,
    evaluate_per_call,
    evaluate_rational,
    evaluate_values,
    symbolic_evaluation,
)
from exact.engines.rational import RationalEvaluation
from exact.engines.result import FloatResult, GradientResult, Result, ResultFields
from exact.engines.sampled import SampledEvaluation
from exact.engines.symbolic import SymbolicEvaluation
from exact.errors import InvalidArgument
from exact.model.controllers import last_observations_controller
from exact.model.tabular import TabularController
from exact.testing.models import hidden_coin_rational
from exact.testing.oracles import brute_force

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
KINDS = ["merged", "tree", "per-call", "value", "brute-force", "sampled", "rational", "symbolic"]
EXACT_KINDS = ["merged", "tree", "per-call", "value", "brute-force", "rational", "symbolic"]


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
        "per-call": evaluate_per_call(floats, softmax, theta, 0, alpha=float(ALPHA), observer="observations"),
        "value": evaluate_values(floats, softmax, theta, 0, alpha=float(ALPHA)),
        "brute-force": dataclasses.replace(brute_force(floats, softmax, theta, 0), alpha=float(ALPHA)),
        "sampled": estimate(floats, softmax, theta, 0, samples=4000, rng=3, alpha=float(ALPHA)),
        "rational": evaluate_rational(exact, uniform, 0, alpha=ALPHA),
        "symbolic": symbolic_evaluation(exact, softmax, 0, alpha=sympy.Rational(1, 4)),
    }


@pytest.mark.parametrize("kind", KINDS)
def test_every_result_has_the_protocol(results, kind):
    result = results[kind]
    assert isinstance(result, Result)
    assert isinstance(result, ResultFields)
    for name in PROTOCOL:
        assert hasattr(result, name), f"{type(result).__name__} has no {name}"
    assert result.horizon == 0 and result.convention.value == "observe-last"
    assert result.entropy_unit == "bits" and result.alpha == ALPHA
    assert result.class_names == ("Z=1", "Z=0")
    assert float(result.entropy_bits) == pytest.approx(float(result.entropy_nats) / math.log(2), rel=1e-12)
    assert float(result.objective) == pytest.approx(
        float(result.entropy_bits) - float(ALPHA) * float(result.success_probability), rel=1e-12
    )


@pytest.mark.parametrize("kind", EXACT_KINDS)
def test_exact_results_give_the_hand_values(results, kind):
    result = results[kind]
    assert float(result.entropy_nats) == pytest.approx(HAND_NATS, abs=1e-14)
    assert float(result.success_probability) == pytest.approx(1 / 3, abs=1e-15)
    assert float(result.secret_probability) == pytest.approx(1 / 3, abs=1e-15)
    z, not_z = (float(p) for p in result.class_probabilities)  # P(Z = 1) = 1/3 by hand, P(Z = 0) = 2/3
    assert z == pytest.approx(1 / 3, abs=1e-15) and not_z == pytest.approx(2 / 3, abs=1e-15)


def test_the_exact_kinds_keep_their_numbers(results):
    rational, symbolic = results["rational"], results["symbolic"]
    assert rational.class_probabilities == (Fraction(1, 3), Fraction(2, 3)) and rational.alpha == Fraction(1, 4)
    assert symbolic.class_probabilities == (sympy.Rational(1, 3), sympy.Rational(2, 3))
    assert symbolic.alpha == sympy.Rational(1, 4) and isinstance(symbolic.objective, sympy.Expr)


# The shared fields live in one base each: a result class that declared one again would shadow it.
RESULTS = {
    Evaluation: GradientResult,
    SampledEvaluation: GradientResult,
    ValueEvaluation: FloatResult,
    BoundedEvaluation: ResultFields,
    RationalEvaluation: ResultFields,
    SymbolicEvaluation: ResultFields,
}
DERIVED = ("entropy_bits", "entropy", "objective", "entropy_gradient_bits", "entropy_gradient", "objective_gradient")


@pytest.mark.parametrize("cls", list(RESULTS), ids=lambda cls: cls.__name__)
def test_no_result_declares_a_shared_field_again(cls):
    assert issubclass(cls, RESULTS[cls])
    bases = [base for base in (ResultFields, FloatResult, GradientResult) if issubclass(cls, base)]
    shared = set().union(*(vars(base)["__annotations__"] for base in bases))
    own = set(vars(cls).get("__annotations__", {}))
    assert not own & shared, f"{cls.__name__} declares {sorted(own & shared)} again"
    if issubclass(cls, FloatResult):
        assert not set(DERIVED) & set(vars(cls)), f"{cls.__name__} redefines a derived quantity"


def test_the_certified_interval_shares_the_fields_but_is_no_single_value():
    """BoundedEvaluation holds an interval for H, so it has the shared fields but not the protocol's entropy."""
    exact = hidden_coin_rational()
    softmax = last_observations_controller(exact.observations, exact.actions, 0)
    theta = softmax.zero_parameters()
    bounded = compile_bounded(exact, softmax, 0, 5, theta=theta).evaluate(theta, alpha=float(ALPHA))
    assert isinstance(bounded, ResultFields) and not isinstance(bounded, Result)
    assert bounded.exact and bounded.entropy_nats_lower == pytest.approx(HAND_NATS, abs=1e-14)
    assert bounded.entropy_nats_upper == pytest.approx(HAND_NATS, abs=1e-14)
    assert bounded.success_probability == pytest.approx(1 / 3, abs=1e-15) and bounded.alpha == ALPHA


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
