"""Argument checks (exact._validation) and the engines' refusals of bad arguments, from hostile examples:
each is an InvalidArgument (a ValueError and a TypeError) naming the argument, never numpy's or Python's own error."""

from __future__ import annotations

import numpy as np
import pytest

from exact._validation import MAX_HORIZON, horizon, name, real_number, shown, whole_number
from exact.engines.dispatch import evaluate
from exact.errors import ExactError, InvalidArgument, InvalidModel
from exact.examples import load_example
from exact.optimize.minimize import minimize_objective


@pytest.fixture(scope="module")
def example():
    problem = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
    return problem, problem.controller(1)


def test_invalid_argument_is_distinct_from_invalid_model():
    assert issubclass(InvalidArgument, ExactError) and issubclass(InvalidArgument, ValueError)
    assert issubclass(InvalidArgument, TypeError) and not issubclass(InvalidArgument, InvalidModel)


@pytest.mark.parametrize(
    "value, message",
    [
        (float("nan"), "got nan"),
        (float("inf"), "got inf"),
        (None, r"got None \(NoneType\)"),
        (True, r"got True \(bool\)"),
        ("3", r"got '3' \(str\)"),
        (2.5, "got 2.5"),
        (-1, "got -1"),
        (10**400, "got an integer of about 401 digits"),
        (MAX_HORIZON + 1, "got 100001"),
    ],
)
def test_bad_horizons_are_named(value, message):
    with pytest.raises(
        InvalidArgument,
        match=rf"^horizon must be a whole number >= 0 for observe-last \(at most "
        rf"100,000\); {message}$",
    ):
        horizon(value, convention="observe-last")


def test_good_numbers_pass_in_their_canonical_type():
    assert horizon(np.int64(5)) == 5 and type(horizon(5.0)) is int
    assert whole_number(0, "iterations") == 0
    assert real_number(np.float32(0.5), "alpha") == 0.5 and real_number(3, "alpha") == 3.0
    assert name("goal|x", "state") == "goal|x"


@pytest.mark.parametrize("value", ["1", 10**400, float("nan"), -float("inf"), None, True, [1.0], 1 + 2j])
def test_bad_alphas_are_named(example, value):
    problem, controller = example
    with pytest.raises(InvalidArgument, match=r"^alpha must be a finite number; got "):
        evaluate(
            problem.product, controller, controller.zero_parameters(), 1, convention=problem.convention, alpha=value
        )


@pytest.mark.parametrize("value", [float("nan"), float("inf"), None, True, "2", 1.5, -1])
def test_bad_horizons_reach_no_engine(example, value):
    problem, controller = example
    for engine in ("merged", "tree"):
        with pytest.raises(InvalidArgument, match=r"^horizon must be a whole number >= 0"):
            evaluate(
                problem.product,
                controller,
                controller.zero_parameters(),
                value,
                convention=problem.convention,
                engine=engine,
            )


@pytest.mark.parametrize("convention", ["observe-first", 3, ["observe-last"]])
def test_bad_conventions_are_named(example, convention):
    problem, controller = example
    with pytest.raises(InvalidArgument, match=r"^convention must be one of 'observe-last', 'transition-last'; got"):
        evaluate(problem.product, controller, controller.zero_parameters(), 1, convention=convention)


@pytest.mark.parametrize(
    "theta, message",
    [
        ("0", "theta must be an array of numbers; got str '0'"),
        ({"a": 1}, "theta must be an array of numbers; got dict"),
        ([["x"] * 3] * 13, "theta must be an array of numbers; it holds strings"),
        (np.zeros((13, 3)) + 1j, "theta must be an array of numbers; it holds complex numbers"),
        (np.zeros((13, 3), dtype=bool), "theta must be an array of numbers; it holds booleans"),
        ([[0.0, 0.0], [0.0]], "theta must be an array of numbers"),
        (np.zeros(0), r"theta has shape \(0,\); this controller expects \(8, 3\)"),
    ],
)
def test_bad_thetas_are_named(example, theta, message):
    """A complex theta is refused (not read with its imaginary part dropped), and strings and dicts raise
    InvalidArgument, not numpy's errors."""
    problem, controller = example
    with pytest.raises(InvalidArgument, match=message):
        evaluate(problem.product, controller, theta, 1, convention=problem.convention)


def test_optimizer_arguments_are_checked_before_any_work(example):
    problem, controller = example
    with pytest.raises(
        InvalidArgument, match=r"^option maxiter must be a whole number >= 0 \(at most 10,000,000\); got nan"
    ):
        minimize_objective(problem.product, controller, 1, method="fixed-step", options={"maxiter": float("nan")})
    with pytest.raises(InvalidArgument, match=r"^option step must be a finite number > 0; got '0.5' \(str\)"):
        minimize_objective(problem.product, controller, 1, method="fixed-step", options={"step": "0.5"})
    with pytest.raises(InvalidArgument, match=r"^theta0 must be an array of numbers; it holds complex numbers"):
        minimize_objective(
            problem.product,
            controller,
            1,
            theta0=np.zeros(controller.parameter_shape) + 1j,
        )


def test_shown_values_are_short():
    assert shown("x" * 1000) == repr("x" * 1000)[:30] + "..." + repr("x" * 1000)[-30:]
    assert shown(7 * 10**5000) == "an integer of about 5001 digits"
    nested: list = []
    for _ in range(100_000):
        nested = [nested]
    assert shown(nested) == "<list>"  # its repr exhausts the stack
