"""Symbolic mode (:mod:`exact.engines.symbolic`): H and P in closed form in theta, exact gradients, exact stationary
points.

Where each expected number comes from:

- the float engine ``exact.evaluate(..., engine="tree")`` (checked against brute force and finite differences in
  tests/engines/test_enumeration.py): values and gradients at random theta, to 1e-10, on random tiny rational models
  and on the paper's example with K = 0;
- the rational engine at theta = 0 (same closed form, exactly);
- a look-or-skip coin whose objective and optimum are derived by hand in the docstrings below.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
import sympy
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from exact import evaluate
from exact.engines.rational import evaluate_rational
from exact.engines.symbolic import parameter_symbols, stationary_points, symbolic_evaluation
from exact.errors import EnumerationTooLarge, InvalidArgument
from exact.examples import load_example
from exact.model.controllers import SoftmaxController, last_observations_controller
from exact.model.product import ProductPOMDP, product_from_exact
from exact.model.tabular import TabularController
from exact.model.time import TimeConvention
from exact.testing.strategies import rational_cases

OBSERVE_LAST, TRANSITION_LAST = TimeConvention.OBSERVE_LAST, TimeConvention.TRANSITION_LAST
F = Fraction
t, s = sympy.symbols("t s", real=True)


def assert_symbolic_equals_float(
    product, controller, horizon, convention, theta: np.ndarray, *, objective_gradient: bool = True
) -> None:
    """H, P, P(Z), H_bits - P/2 and the gradients of H, P (and of the objective), lambdified at theta, equal the
    float engine's to 1e-10 (gradients reshaped to the parameter table: the default parameters are theta[x, a] row
    by row)."""
    ev = symbolic_evaluation(product.with_convention(convention), controller, horizon)
    got = evaluate(product.with_convention(convention), controller, theta, horizon, alpha=0.5, engine="tree")
    values = theta.ravel()
    objective = ev.objective_expression(sympy.Rational(1, 2))
    numeric = ev.numeric([ev.entropy_nats, ev.success_probability, ev.secret_probability, objective])(*values)
    np.testing.assert_allclose(
        numeric, [got.entropy_nats, got.success_probability, got.secret_probability, got.objective], rtol=0, atol=1e-10
    )
    checks = [(ev.entropy_nats, got.entropy_gradient_nats), (ev.success_probability, got.success_gradient)]
    for expression, gradient in checks + ([(objective, got.objective_gradient)] if objective_gradient else []):
        symbolic = ev.numeric(ev.gradient(expression))(*values).reshape(theta.shape)
        np.testing.assert_allclose(symbolic, gradient, rtol=0, atol=1e-10)
    assert ev.sequences == got.sequences


def test_symbolic_gradient_equals_float_engine_on_tiny_random_models() -> None:
    seen = {"gradient": 0, "cases": 0}

    @settings(max_examples=12, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
    @given(rational_cases(max_horizon=2), st.integers(0, 2**32 - 1))
    def run(case, seed) -> None:
        product, tabular, horizon, convention = case
        controller = tabular.structure
        assume(len(controller.actions) >= 2 and horizon >= 1)  # else the gradient is 0 by construction
        theta = np.random.default_rng(seed).uniform(-1.5, 1.5, controller.parameter_shape)
        assert_symbolic_equals_float(product, controller, horizon, convention, theta, objective_gradient=False)
        gradient = evaluate(
            product.with_convention(convention), controller, theta, horizon, engine="tree"
        ).entropy_gradient_nats
        seen["gradient"] += np.abs(gradient).max() > 1e-6
        seen["cases"] += 1

    run()
    assert seen["gradient"] >= 0.5 * seen["cases"], seen


@pytest.mark.parametrize("semantics, horizon", [("paper", 2), ("authors-code", 4)])
def test_symbolic_gradient_equals_float_engine_on_paper_example(semantics: str, horizon: int) -> None:
    """K = 0 (one memory state, 3 parameters), a seeded theta: H, P and all gradients to 1e-10."""
    problem = load_example("uav-ground-robot", goals="overlapping", semantics=semantics)
    exact = problem.exact_product()
    controller = problem.controller(memory=0)
    theta = np.random.default_rng(3).uniform(-1, 1, controller.parameter_shape)
    assert_symbolic_equals_float(exact, controller, horizon, problem.convention, theta)


def test_symbolic_at_zero_is_the_rational_closed_form() -> None:
    """At theta = 0 the symbolic H is the rational engine's sum_r c_r log r, and P its fraction, exactly."""
    problem = load_example("uav-ground-robot", goals="disjoint", semantics="authors-code")
    exact = problem.exact_product()
    controller = problem.controller(memory=1)
    ev = symbolic_evaluation(exact, controller, 4)
    zero = {p: 0 for p in ev.parameters}
    rational = evaluate_rational(exact, TabularController.uniform(controller), 4)
    assert sympy.expand(ev.entropy_nats.subs(zero) - rational.entropy_expression("nats")) == 0
    assert ev.success_probability.subs(zero) == sympy.Rational(1, 6) == rational.success_probability
    assert len(ev.parameters) == 8 * 3 and ev.parameters[:2] == tuple(parameter_symbols(controller)[0, :2])


# ----------------------------------------------------------------------------------------------------------------
# Hand-derived optimum: look or skip
# ----------------------------------------------------------------------------------------------------------------


def look_or_skip(accuracy: Fraction) -> ProductPOMDP:
    """A fair hidden coin c (secret: c = 1) and a counter k. ``L`` (look) reads c correctly with probability
    ``accuracy`` (observations 0, 1) and keeps k; ``S`` (skip) shows n and sets k = 1. F = {k = 1}. Observe-last,
    T = 1: two decisions a_0, a_1, one move (after a_0), so W = [a_0 = S]."""
    wrong = 1 - accuracy
    keep = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    skip = [[0, 1, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1], [0, 0, 0, 1]]
    read = [[accuracy, wrong, 0], [accuracy, wrong, 0], [wrong, accuracy, 0], [wrong, accuracy, 0]]
    return product_from_exact(
        states=("c0k0", "c0k1", "c1k0", "c1k1"),
        actions=("L", "S"),
        observations=("0", "1", "n"),
        transition=[keep, skip],
        emission=[read, [[0, 0, 1]] * 4],
        initial=[F(1, 2), 0, F(1, 2), 0],
        final=[False, True, False, True],
        secret=[False, False, True, True],
    )


def one_parameter(accuracy: Fraction):
    """theta = [[t, 0]] on one memory state (K = 0): p = psi(L) = e^t / (e^t + 1)."""
    product = look_or_skip(accuracy)
    controller = last_observations_controller(product.observations, product.actions, 0)
    return symbolic_evaluation(product, controller, 1, theta=sympy.Matrix([[t, 0]]))


def test_perfect_sensor_optimum_by_hand() -> None:
    """Perfect sensor: one look reveals c, so H = P(no look) = (1 - p)^2 bits, and P(W = 1) = P(a_0 = S) = 1 - p.
    f = (1 - p)^2 - alpha (1 - p) has f'(p) = alpha - 2 (1 - p) = 0 at p* = 1 - alpha / 2 (f'' = 2 > 0: the minimum);
    alpha = 2/3 gives p* = 2/3, t* = log(p* / (1 - p*)) = log 2."""
    ev = one_parameter(F(1))
    p = sympy.exp(t) / (sympy.exp(t) + 1)
    assert sympy.simplify(ev.entropy_bits - (1 - p) ** 2) == 0
    assert sympy.simplify(ev.success_probability - (1 - p)) == 0
    assert stationary_points(ev, ev.objective_expression(sympy.Rational(2, 3))) == [{t: sympy.log(2)}]
    assert stationary_points(ev, ev.objective_expression(1)) == [{t: 0}]  # p* = 1/2
    assert stationary_points(ev, ev.objective_expression(3)) == []  # p* = -1/2: no interior point


def noisy_optimum(alpha):
    """The noisy sensor (correct w.p. 3/4). Two looks that agree (w.p. 9/16 + 1/16 = 5/8) leave P(c = 1 | y) in
    {9/10, 1/10}, two that disagree 1/2; one look 3/4 or 1/4; none 1/2. With a = h(1/4), b = 5/8 h(1/10) + 3/8
    (bits), H = p^2 b + 2 p (1 - p) a + (1 - p)^2, and f = H - alpha (1 - p) has
    f'(p) = 2 p (1 - 2 a + b) - (2 - 2 a - alpha) = 0 at p* = (2 - 2a - alpha) / (2 (1 - 2a + b)), the minimum as
    1 - 2a + b > 0. Returns (H as a function of p, p*)."""
    log2 = lambda q: sympy.log(q) / sympy.log(2)  # noqa: E731
    h = lambda q: -q * log2(q) - (1 - q) * log2(1 - q)  # noqa: E731
    a = h(sympy.Rational(1, 4))
    b = sympy.Rational(5, 8) * h(sympy.Rational(1, 10)) + sympy.Rational(3, 8)
    return (lambda p: p**2 * b + 2 * p * (1 - p) * a + (1 - p) ** 2), (2 - 2 * a - alpha) / (2 * (1 - 2 * a + b))


def assert_same_number(x, y, digits: int = 60) -> None:
    """Two closed forms equal to ``digits`` digits."""
    assert abs(sympy.N(x - y, digits)) < sympy.Float(10) ** (5 - digits)


def test_noisy_sensor_optimum_by_hand() -> None:
    """alpha = 1/3 puts p* (about 0.484) inside (0, 1) (see :func:`noisy_optimum`); t* = log(p* / (1 - p*))."""
    ev = one_parameter(F(3, 4))
    entropy, p_star = noisy_optimum(sympy.Rational(1, 3))
    p = sympy.exp(t) / (sympy.exp(t) + 1)
    for point in (sympy.Rational(-7, 10), sympy.Rational(3, 10), 2):
        assert_same_number(ev.entropy_bits.subs(t, point), entropy(p).subs(t, point))
    points = stationary_points(ev, ev.objective_expression(sympy.Rational(1, 3)))
    assert len(points) == 1
    assert_same_number(points[0][t], sympy.log(p_star / (1 - p_star)))
    assert 0.48 < float(p_star) < 0.49


def two_contexts() -> tuple[ProductPOMDP, SoftmaxController]:
    """A fair context (A or B) is shown at t = 0 whatever the action; then the look-or-skip coin of
    :func:`look_or_skip` runs for two decisions, with a perfect sensor in A and a sensor correct w.p. 3/4 in B.
    States: ('A' or 'B', c) at the start (emitting the context), then (context, c, k). The controller's memory is the
    context once seen (m0 -> mA on A, -> mB on B, then kept). Observe-last, T = 2: three decisions, W = [a_1 = S]."""
    start = [(ctx, c) for ctx in "AB" for c in (0, 1)]
    coin = [(ctx, c, k) for ctx in "AB" for c in (0, 1) for k in (0, 1)]
    names = tuple(f"{ctx}{c}" for ctx, c in start) + tuple(f"{ctx}{c}k{k}" for ctx, c, k in coin)
    observations = ("A", "B", "0", "1", "n")
    accuracy = {"A": F(1), "B": F(3, 4)}

    def row(target: str) -> list:
        return [1 if name == target else 0 for name in names]

    def reading(correct: Fraction, c: int) -> list:
        return [0, 0, correct if c == 0 else 1 - correct, correct if c == 1 else 1 - correct, 0]

    look, skip, emit_look, emit_skip = [], [], [], []
    for name in names:
        if len(name) == 2:  # a start state: both actions move to (context, c, k = 0) and show the context
            look.append(row(name + "k0"))
            skip.append(row(name + "k0"))
            shown = [1 if o == name[0] else 0 for o in observations]
            emit_look.append(shown)
            emit_skip.append(shown)
        else:
            look.append(row(name))
            skip.append(row(name[:2] + "k1"))
            emit_look.append(reading(accuracy[name[0]], int(name[1])))
            emit_skip.append([0, 0, 0, 0, 1])
    product = product_from_exact(
        states=names,
        actions=("L", "S"),
        observations=observations,
        transition=[look, skip],
        emission=[emit_look, emit_skip],
        initial=[F(1, 4)] * 4 + [0] * 8,
        final=[name.endswith("k1") for name in names],
        secret=[len(name) > 1 and name[1] == "1" for name in names],
    )
    update = np.array([[1, 2, 0, 0, 0], [1] * 5, [2] * 5])
    controller = SoftmaxController(
        memory_names=("m0", "mA", "mB"), actions=("L", "S"), observations=observations, memory_update=update
    )
    return product, controller


def test_two_parameter_stationary_point_by_hand() -> None:
    """theta rows m0 = [0, 0], mA = [t, 0], mB = [s, 0]: each context is an independent one-parameter problem of
    weight 1/2, f(p, q) = [(1 - p)^2 - alpha (1 - p)] / 2 + [H_noisy(q) - alpha (1 - q)] / 2, so with alpha = 1/3 the
    stationary point is p* = 1 - alpha / 2 = 5/6 (t* = log 5) and q* of :func:`noisy_optimum`."""
    product, controller = two_contexts()
    theta = sympy.Matrix([[0, 0], [t, 0], [s, 0]])
    ev = symbolic_evaluation(product, controller, 2, theta=theta)
    alpha = sympy.Rational(1, 3)
    _, q_star = noisy_optimum(alpha)
    points = stationary_points(ev, ev.objective_expression(alpha))
    assert ev.parameters == (t, s) and len(points) == 1
    assert points[0][t] == sympy.log(5)
    assert_same_number(points[0][s], sympy.log(q_star / (1 - q_star)))
    full = symbolic_evaluation(product, controller, 2)
    with pytest.raises(InvalidArgument, match="one- and two-parameter problems; this one has 6 parameters"):
        stationary_points(full, full.objective_expression(1))


def test_shape_and_budget_are_checked() -> None:
    product = look_or_skip(F(1))
    controller = last_observations_controller(product.observations, product.actions, 0)
    with pytest.raises(InvalidArgument, match=r"theta has shape \(1, 3\); this controller needs \(1, 2\)"):
        symbolic_evaluation(product, controller, 1, theta=sympy.Matrix([[t, 0, 0]]))
    with pytest.raises(EnumerationTooLarge):
        symbolic_evaluation(product, controller, 6, max_prefixes=10)
    ev = symbolic_evaluation(product, controller, 1, theta=sympy.Matrix([[t, t**2]]))
    with pytest.raises(InvalidArgument, match=r"not a function of exp\(t\) alone"):
        stationary_points(ev, ev.objective_expression(1))
