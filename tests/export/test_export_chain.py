"""Tests of model_export's tables and induced DTMC, policies as exact.model.controllers.TabularController (no
Storm here; see test_storm_*.py).

Where each expected number comes from:

- the two-state "drift" model (exact.testing.models.drift_product), whose chains are derived by hand in the
  docstrings of the tests below;
- the exact engine (exact.evaluate(..., engine="tree")), a second algorithm, for the forward pass over the chain;
- a reachability oracle (:func:`exact.testing.oracles.reachable_layer_sizes`: kernel supports as Kronecker
  products, layers as vector-matrix products of supports), for the number of chain states of the paper's example;
- the paper example's facts documented in docs/conventions.md and derived by hand in tests/examples/test_examples.py:
  P(Z_T = 1) = 1/2 under paper semantics for every theta, P(W_5 = 1) = 8/27 under authors-code at theta = 0.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from exact import evaluate
from exact.engines.rational import NotRational
from exact.errors import InvalidArgument, InvalidModel
from exact.examples import load_example
from exact.io.model_file import parse_model
from exact.model.controllers import last_observations_controller
from exact.model.product import ProductPOMDP, decimal_product
from exact.model.tables import decimal_tables, float_tables
from exact.model.tabular import TabularController
from exact.model.time import TimeConvention
from exact.testing.models import drift_policy, drift_product, thirds_file
from exact.testing.oracles import reachable_layer_sizes
from exact.testing.strategies import eighths_products, finite_state_controllers, parameters, product_pomdps
from model_export import (
    ExportError,
    decimal_fraction,
    forward_probabilities,
    induced_dtmc,
    is_absorbing,
)
from model_export.checks import exact_inputs

OBSERVE_LAST, TRANSITION_LAST = TimeConvention.OBSERVE_LAST, TimeConvention.TRANSITION_LAST
EXAMPLES = [(semantics, goals) for semantics in ("paper", "authors-code") for goals in ("overlapping", "disjoint")]


def uniform(product, controller, horizon, convention):
    """The exact chain of the uniform policy (theta = 0) on the product's exact numbers (its own, or else its floats
    read as decimals)."""
    return induced_dtmc(
        decimal_product(product).with_convention(convention),
        TabularController.uniform(controller),
        None,
        horizon,
        exact=True,
    )


# ------------------------------------------------------------------------------------------- the chain, by hand


@pytest.mark.parametrize("convention, states", [(TRANSITION_LAST, 7), (OBSERVE_LAST, 11)])
def test_drift_chain_by_hand(convention, states):
    """Step 0 from A with memory (): stay surely, A shows x 3/4 / y 1/4 and stays: (A,x) 3/4, (A,y) 1/4.
    Step 1: (A,x) swaps w.p. 2/3 (shows x or y, lands on A or B, each 1/2) and stays w.p. 1/3; (A,y) stays.
    So P(v_2 = B) = 3/4 * 2/3 * 1/2 = 1/4 = P(W_2 = 1) and P(Z_2 = 1) = P(v_2 = A) = 3/4.
    States: start, layer 1 {(A,x), (A,y)}, layer 2 all four (v, last obs): 7 under transition-last (D = 2);
    observe-last adds layer 3, the observation of v_2 (v unchanged, memory = o_2): again four, 11 in all."""
    product = drift_product()
    controller = last_observations_controller(product.observations, product.actions, 1)
    dtmc = induced_dtmc(
        decimal_product(product).with_convention(convention), drift_policy(controller), None, 2, exact=True
    )
    assert dtmc.exact and dtmc.n_states == states and dtmc.decisions == convention.decisions(2)
    x, y = controller.memory_names.index(("x",)), controller.memory_names.index(("y",))
    start = {dtmc.states[j]: p for j, p in dtmc.rows[0]}
    assert start == {(0, x, 1): Fraction(3, 4), (0, y, 1): Fraction(1, 4)}
    assert forward_probabilities(dtmc) == (Fraction(1, 4), Fraction(3, 4))
    assert {dtmc.states[i][2] for i in dtmc.labels["read"]} == {dtmc.decisions}
    assert all(dtmc.rows[i] == ((i, 1),) for i in dtmc.labels["read"])  # the read layer is absorbing


@pytest.mark.parametrize("horizon, expected", [(1, Fraction(1, 4)), (2, Fraction(3, 8)), (3, Fraction(7, 16))])
def test_uniform_drift_is_a_two_state_chain(horizon, expected):
    """Under the uniform policy v moves alone: P(A -> A) = 1/2 * 1 + 1/2 * 1/2 = 3/4, so from A
    P(v_T = B) = (1 - (1/2)^T) / 2; every memory K gives the same."""
    product = drift_product()
    for memory in (0, 1, 2):
        controller = last_observations_controller(product.observations, product.actions, memory)
        for convention in (OBSERVE_LAST, TRANSITION_LAST):
            assert forward_probabilities(uniform(product, controller, horizon, convention)) == (expected, 1 - expected)


def test_observe_last_horizon_zero_reads_the_initial_state():
    """T = 0 under observe-last: one decision that only observes, W and Z read on v_0 ~ mu_0 = (1/4, 3/4)."""
    product = drift_product(initial=(0.25, 0.75))
    controller = last_observations_controller(product.observations, product.actions, 1)
    dtmc = uniform(product, controller, 0, OBSERVE_LAST)
    assert dtmc.decisions == 1 and forward_probabilities(dtmc) == (Fraction(3, 4), Fraction(1, 4))
    assert {v for v, _, t in dtmc.states if t == 1} == {0, 1}


def test_absorbing_sets():
    """F = {B} of the drift model is left by swap; the example's F and F_sec are absorbing under a, b, c (DFA states
    q2..q4 and the sinks only lead to themselves or to each other within the set, docs/conventions.md)."""
    product = drift_product()
    assert not is_absorbing(product, product.final) and not is_absorbing(product, product.secret)
    assert is_absorbing(product, product.final, ("stay",))
    for semantics, goals in EXAMPLES:
        problem = load_example("uav-ground-robot", semantics=semantics, goals=goals)
        assert is_absorbing(problem.product, problem.product.final, problem.controller_actions)
        assert is_absorbing(problem.product, problem.product.secret, problem.controller_actions)
    with pytest.raises(InvalidModel, match="unknown action 'jump'"):
        is_absorbing(product, product.final, ("jump",))


def test_an_unknown_label_is_refused_by_name():
    """The forward pass and the formulas name a label the chain does not carry, and the labels it does."""
    product = drift_product()
    controller = last_observations_controller(product.observations, product.actions, 0)
    dtmc = induced_dtmc(product, controller, controller.zero_parameters(), 1)
    for read in (lambda: forward_probabilities(dtmc, ("goal",)), lambda: dtmc.formula("goal")):
        with pytest.raises(ExportError, match=r"unknown label 'goal' \(labels: final, secret, read\)"):
            read()


# ------------------------------------------------------------------------------------ the chain, paper example


@pytest.mark.parametrize("semantics, goals", EXAMPLES)
def test_example_chain_size_and_values_at_theta_zero(semantics, goals):
    """At T = 5 and theta = 0 the exact pass equals the engine to 1e-12, P(Z_5 = 1) is exactly 1/2 under paper
    semantics and P(W_5 = 1) is exactly 8/27 under authors-code with overlapping goals (module docstring); the
    chain has as many states as the oracle's reachable (v, x, t). The example's own fractions (``product.exact``)
    and its floats read as decimals give the same tables."""
    problem = load_example("uav-ground-robot", semantics=semantics, goals=goals)
    controller = problem.controller()
    exact, decimals = problem.product.exact, decimal_tables(problem.product)
    assert (exact.transition, exact.emission, exact.initial) == (
        decimals.transition,
        decimals.emission,
        decimals.initial,
    )
    dtmc = uniform(problem.product, controller, 5, problem.convention)
    assert dtmc.n_states == sum(reachable_layer_sizes(problem.product, controller, 5, problem.convention))
    success, secret = forward_probabilities(dtmc)
    assert isinstance(success, Fraction) and isinstance(secret, Fraction)
    ev = evaluate(problem.product, controller, controller.zero_parameters(), 5, engine="tree")
    assert float(success) == pytest.approx(ev.success_probability, abs=1e-12)
    assert float(secret) == pytest.approx(ev.secret_probability, abs=1e-12)
    if semantics == "paper":
        assert secret == Fraction(1, 2)
    elif goals == "overlapping":
        assert success == Fraction(8, 27)


@pytest.mark.parametrize("semantics", ["paper", "authors-code"])
def test_example_float_chain_at_a_random_theta(semantics):
    """A seeded random theta: float chain, same size as at theta = 0 (softmax keeps every action), engine's values."""
    problem = load_example("uav-ground-robot", semantics=semantics)
    controller = problem.controller()
    theta = np.random.default_rng(4).normal(size=controller.parameter_shape)
    dtmc = induced_dtmc(problem.product, controller, theta, 5)
    assert not dtmc.exact
    assert dtmc.n_states == sum(reachable_layer_sizes(problem.product, controller, 5, problem.convention))
    ev = evaluate(problem.product, controller, theta, 5, engine="tree")
    assert forward_probabilities(dtmc) == pytest.approx((ev.success_probability, ev.secret_probability), abs=1e-12)


# ------------------------------------------------------------------------------------------ random models


@settings(max_examples=40)
@given(st.data())
def test_float_chain_equals_the_engine_on_random_models(data):
    """The forward pass over the float chain of a random product and controller equals the engine (1e-12)."""
    product = data.draw(product_pomdps(max_states=3, max_actions=2, max_observations=3))
    controller = data.draw(finite_state_controllers(product, max_memory_states=3, subset=True))
    theta = data.draw(parameters(controller))
    convention = data.draw(st.sampled_from([OBSERVE_LAST, TRANSITION_LAST]))
    horizon = data.draw(st.integers(0 if convention is OBSERVE_LAST else 1, 3))
    dtmc = induced_dtmc(product.with_convention(convention), controller, theta, horizon)
    ev = evaluate(product.with_convention(convention), controller, theta, horizon, engine="tree")
    assert forward_probabilities(dtmc) == pytest.approx((ev.success_probability, ev.secret_probability), abs=1e-12)


@settings(max_examples=40)
@given(st.data())
def test_exact_chain_equals_the_float_chain_and_the_engine_on_rational_models(data):
    """A random model in eighths, uniform policy: the exact chain's values are Fractions equal (1e-12) to the float
    chain's and to the engine's at theta = 0, and both chains have the same states."""
    product = data.draw(eighths_products())
    controller = data.draw(finite_state_controllers(product, max_memory_states=3))
    convention = data.draw(st.sampled_from([OBSERVE_LAST, TRANSITION_LAST]))
    horizon = data.draw(st.integers(1, 3))
    exact = uniform(product, controller, horizon, convention)
    floats = induced_dtmc(product.with_convention(convention), controller, controller.zero_parameters(), horizon)
    assert exact.exact and not floats.exact and exact.states == floats.states
    values = forward_probabilities(exact)
    assert all(isinstance(v, Fraction) for v in values)
    ev = evaluate(product.with_convention(convention), controller, controller.zero_parameters(), horizon, engine="tree")
    assert [float(v) for v in values] == pytest.approx(list(forward_probabilities(floats)), abs=1e-12)
    assert [float(v) for v in values] == pytest.approx([ev.success_probability, ev.secret_probability], abs=1e-12)


# ------------------------------------------------------------------------------------------ exact numbers


def test_floats_are_read_as_the_decimals_written():
    """The one rule (exact.model.tables.decimal_fraction): the shortest decimal that reads back to the float. A
    written 0.1 is 1/10 and a written 16-digit decimal is kept (rounding to 15 digits would change it); 0.9 * 0.1,
    computed in floats, is 0.09000000000000001 and is not guessed to be 9/100, so a row built from it is refused."""
    assert decimal_fraction(0.1) == Fraction(1, 10) and decimal_fraction(1.0) == 1
    assert decimal_fraction(0.375) == Fraction(3, 8)
    assert decimal_fraction(0.1234567890123456) == Fraction("0.1234567890123456")
    assert decimal_fraction(0.9 * 0.1) == Fraction(9000000000000001, 10**17)
    product = ProductPOMDP(
        states=("v0", "v1"),
        actions=("a0",),
        observations=("o0",),
        transition=np.array([[[0.9 * 0.1, 1 - 0.9 * 0.1], [0.0, 1.0]]]),
        emission=np.ones((1, 2, 1)),
        initial=np.array([1.0, 0.0]),
        final=np.array([False, True]),
        secret=np.array([True, False]),
    )
    with pytest.raises(InvalidModel, match=r"transition row Delta\(\.\|v='v0', a='a0'\) sums to"):
        decimal_product(product)


def test_thirds_in_floats_are_refused_in_exact_arithmetic():
    """A row 1/3, 1/3, 1/3 in floats reads as 3 x 0.3333333333333333, which sums to 1 - 10^-16: refused, the row
    named; float tables keep the floats."""
    product = ProductPOMDP(
        states=("v0", "v1", "v2"),
        actions=("a0",),
        observations=("o0",),
        transition=np.full((1, 3, 3), 1 / 3),
        emission=np.ones((1, 3, 1)),
        initial=np.array([1.0, 0.0, 0.0]),
        final=np.array([False, False, True]),
        secret=np.array([True, False, False]),
    )
    with pytest.raises(
        InvalidModel,
        match=r"transition row Delta\(\.\|v='v0', a='a0'\) sums to "
        r"9999999999999999/10000000000000000, not exactly 1",
    ):
        decimal_product(product)
    assert float_tables(product).transition[0][0] == ((0, 1 / 3), (1, 1 / 3), (2, 1 / 3))


def test_model_file_fractions_are_used_exactly():
    """With the file's fractions: from s0, s2 (g, hence q1, final) is reached in one step w.p. 1/3 and via s1 in two,
    so P(v_2 in F) = 1/3 + 1/3 + 1/3 * 1/3 = 7/9 (s0 -> s2; s0 -> s1 -> s2; s0 -> s0 -> s2)."""
    spec = parse_model(thirds_file(), source="thirds.json")
    problem = spec.problem()
    dtmc = uniform(problem.exact_product(), problem.controller(0), 2, OBSERVE_LAST)
    assert forward_probabilities(dtmc)[0] == Fraction(7, 9)
    with pytest.raises(InvalidModel, match="transition row"):
        decimal_tables(problem.product)  # the floats alone are not exact decimals
    drift = last_observations_controller(("x", "y"), ("stay", "swap"), 0)
    with pytest.raises(InvalidArgument, match=r"this product has no exact numbers \(product.exact is None\)"):
        induced_dtmc(drift_product(), TabularController.uniform(drift), None, 2, exact=True)


def test_exact_inputs():
    """'auto' falls back to floats naming why; 'exact' refuses; 'float' skips; a policy row that does not sum to 1
    is refused before any export."""
    product = drift_product()
    controller = last_observations_controller(product.observations, product.actions, 1)
    theta = np.array([[2.0, 2.0], [0.0, 1.0], [-1.0, -1.0]])
    policy, exact, skipped = exact_inputs(product, controller, theta)
    assert policy is None and exact is None and "theta row 1 (memory ('x',)) is not constant" in skipped
    with pytest.raises(InvalidModel, match="theta row 1"):
        exact_inputs(product, controller, theta, arithmetic="exact")
    skipped = "float arithmetic was asked for"
    assert exact_inputs(product, controller, theta, arithmetic="float") == (None, None, skipped)
    theta[1, 1] = 0.0
    policy, exact, skipped = exact_inputs(product, controller, theta, arithmetic="exact")
    assert skipped is None and policy.probabilities == ((Fraction(1, 2),) * 2,) * 3
    assert exact.exact.transition[1][0] == ((0, Fraction(1, 2)), (1, Fraction(1, 2)))
    with pytest.raises(InvalidModel, match=r"memory \('x',\) sum to 0.9 \(must be 1 within"):
        TabularController(controller, [[0.5, 0.5], [0.5, 0.4], [1.0, 0.0]])
    with pytest.raises(InvalidModel, match="unknown arithmetic 'decimal'"):
        exact_inputs(product, controller, theta, arithmetic="decimal")


def test_bad_inputs_of_the_chain_are_refused():
    product = drift_product()
    controller = last_observations_controller(product.observations, product.actions, 1)
    with pytest.raises(InvalidArgument, match="horizon must be a whole number >= 1"):
        induced_dtmc(product.with_convention(TRANSITION_LAST), controller, controller.zero_parameters(), 0)
    with pytest.raises(NotRational, match="a SoftmaxController has none"):
        induced_dtmc(decimal_product(product), controller, controller.zero_parameters(), 2, exact=True)
    with pytest.raises(NotRational, match=r"psi\('stay' \| memory \(\)\) is the float 0.5"):
        induced_dtmc(decimal_product(product), TabularController(controller, [[0.5, 0.5]] * 3), None, 2, exact=True)
    other = last_observations_controller(product.observations, ("stay", "jump"), 1)
    with pytest.raises(InvalidModel, match="'jump' is not an action of the product"):
        induced_dtmc(product, other, other.zero_parameters(), 2)
