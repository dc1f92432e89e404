"""Storm's values against ours: the paper's example (both semantics, both goal settings, theta = 0 and a random
theta), random small models, the observation-splitting encoding, and the bounds.

Where each expected number comes from:

- Storm (stormpy 2.0), the judge, on our exports: equal to the exact forward pass to the last digit (rationals), and
  to the exact engine (exact.engines.tree / exact.engines.dispatch) within 1e-12 (floats);
- by hand: P(W_5 = 1) = 8/27 under authors-code at theta = 0 (tests/examples/test_examples.py), P(Z_T = 1) = 1/2
  under paper semantics (Z is the robot's type, docs/conventions.md);
- an oracle written here (:func:`split_oracle`) that runs a controller on the split POMDP *as Storm built it* from
  our DRN, under Storm's semantics (the policy sees the observation of the current state, then acts): it proves the
  encoding preserves P(W_T = 1) and P(Z_T = 1) by equality with the engine;
- an oracle written here (:func:`mdp_optimum`): backward induction with Fractions on the product MDP, for Storm's
  fully observable bound.
"""

from __future__ import annotations

import dataclasses
import importlib
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from exact import evaluate
from exact.examples import load_example
from exact.model.controllers import last_observations_controller
from exact.model.product import decimal_product
from exact.model.tables import float_tables
from exact.model.time import TimeConvention
from exact.testing.models import peek_coin
from exact.testing.strategies import eighths_products, finite_state_controllers, parameters, product_pomdps
from model_export import build_model, crosscheck, pomdp_drn, split_pomdp
from model_export.prism import action_identifiers

OBSERVE_LAST, TRANSITION_LAST = TimeConvention.OBSERVE_LAST, TimeConvention.TRANSITION_LAST
EXAMPLES = [(semantics, goals) for semantics in ("paper", "authors-code") for goals in ("overlapping", "disjoint")]


def storm_value(result, quantity: str, judge: str):
    """Storm's value of ``quantity`` in the comparison whose judge starts with ``judge``."""
    (value,) = {c.judge for c in result.comparisons if c.quantity == quantity and c.judge_source.startswith(judge)}
    return value


@pytest.mark.parametrize("semantics, goals", EXAMPLES)
def test_example_at_theta_zero_exact_and_float(semantics, goals):
    """Every comparison holds: Storm exact (PRISM and DRN) equals the exact forward pass, Storm float and the
    forward pass equal the engine within 1e-12, Storm builds the chain's states; the hand-derived values."""
    problem = load_example("uav-ground-robot", semantics=semantics, goals=goals)
    result = crosscheck(problem.product, problem.controller(), None, 5, bounds=False)
    assert result.exact and result.agrees
    quantities = {(c.quantity, c.source, c.judge_source.split(" P=?")[0]) for c in result.comparisons}
    for model_format in ("PRISM", "DRN"):
        for arithmetic, source in (("float", "tree engine"), ("exact", "exact forward pass")):
            assert ("P(W_T=1)", source, f"Storm {arithmetic} {model_format}") in quantities
            assert ("states", "induced DTMC", f"Storm {arithmetic} {model_format}") in quantities
    for model_format in ("PRISM", "DRN"):
        success = storm_value(result, "P(W_T=1)", f"Storm exact {model_format}")
        secret = storm_value(result, "P(Z_T=1)", f"Storm exact {model_format}")
        assert isinstance(success, Fraction) and float(success) == pytest.approx(result.success_probability, abs=1e-12)
        if semantics == "paper":
            assert secret == Fraction(1, 2)
        elif goals == "overlapping":
            assert success == Fraction(8, 27)


def test_storm_checks_every_class_of_a_categorical_secret():
    """Language-based opacity on the example (three classes of DFA states): the induced DTMC labels each class
    (class0..class2), and Storm's P(F<=D ("read" & "classc")) equals the engine's P(C = c) for every class, in
    PRISM and DRN; the three sum to 1 and class 0 is P(Z_T = 1)."""
    problem = load_example("uav-ground-robot")
    opacity = problem.product.with_dfa_secret(problem.dfa.states, {"a": ["q0", "q1"], "b": ["q2"], "c": ["q3", "q4"]})
    controller = problem.controller(1)
    theta = np.random.default_rng(11).normal(size=controller.parameter_shape)
    result = crosscheck(opacity, controller, theta, 3, bounds=False)
    assert result.agrees, [c for c in result.comparisons if not c.agrees]
    ev = evaluate(opacity, controller, theta, 3)
    for model_format in ("PRISM", "DRN"):
        storm = [storm_value(result, f"P(C={name})", f"Storm float {model_format}") for name in ("a", "b", "c")]
        assert storm == pytest.approx(list(ev.class_probabilities), abs=1e-12)
        assert sum(storm) == pytest.approx(1.0, abs=1e-12) and storm[0] == pytest.approx(
            ev.secret_probability, abs=1e-12
        )
    assert len(set(ev.class_probabilities)) == 3  # three different numbers: a label mix-up would show


@pytest.mark.parametrize("semantics, goals", EXAMPLES)
def test_example_at_a_random_theta(semantics, goals):
    """A seeded random theta has no rational softmax: float comparisons only, all within 1e-12; F and F_sec are
    absorbing, so the classic ``F<=D "final"`` formula is checked too."""
    problem = load_example("uav-ground-robot", semantics=semantics, goals=goals)
    controller = problem.controller()
    theta = np.random.default_rng(7).normal(size=controller.parameter_shape)
    result = crosscheck(problem.product, controller, theta, 5, bounds=False)
    assert result.agrees and not result.exact and "theta row 0" in result.exact_skipped
    ev = evaluate(problem.product, controller, theta, 5, engine="tree")
    assert result.success_probability == ev.success_probability
    classic_formula = f'P=? [F<={problem.convention.decisions(5)} "final"]'
    classic = [c for c in result.comparisons if c.judge_source.endswith(classic_formula)]
    assert len(classic) == 2 and all(c.agrees for c in classic)


def test_example_bounds():
    """P(W_5 = 1) at theta = 0 <= the best observation-based policy (belief unfolding, completed) <= the fully
    observable MDP, which equals backward induction on the product MDP (:func:`mdp_optimum`), exactly."""
    for semantics in ("paper", "authors-code"):
        problem = load_example("uav-ground-robot", semantics=semantics)
        result = crosscheck(problem.product, problem.controller(), None, 5, formats=("drn",))
        assert result.agrees and result.bounds.belief_complete
        bounds = result.bounds
        assert bounds.fully_observable == mdp_optimum(problem.product, problem.controller_actions, 5)
        assert result.success_probability < bounds.observation_based < bounds.fully_observable
        assert [c.relation for c in result.comparisons].count("<=") == 3


def mdp_optimum(product, actions, horizon: int, tables=None):
    """Oracle: max over policies that see the state of P(v_T in F), by backward induction (in the arithmetic of
    ``tables``, default the product's exact numbers, or its decimals as Fractions): V_T = 1_F,
    V_t(v) = max_a sum_v' Delta(v'|v,a) V_{t+1}(v'), answer sum_v mu_0(v) V_0(v)."""
    tables = decimal_product(product).exact if tables is None else tables
    zero = Fraction(0) if tables.exact else 0.0
    acts = [product.actions.index(name) for name in actions]
    value = [zero + int(f) for f in product.final]
    for _ in range(horizon):
        value = [
            max(sum((p * value[w] for w, p in tables.transition[a][v]), start=zero) for a in acts)
            for v in range(product.n_states)
        ]
    return sum((mu * value[v] for v, mu in tables.initial), start=zero)


def split_oracle(product, controller, theta, horizon: int) -> tuple[float, float]:
    """Oracle: (P(v_T in F), P(v_T in F_sec)) of the softmax controller run on Storm's model of the split POMDP (built
    from our DRN): state and memory (s, x), x already updated with the observation of s; act a ~ psi(.|x) on Storm's
    choice labelled a; move by Storm's row; update x with the observation of the state entered (Storm's
    observation class, named by ``observation_names``; the draw and start classes update nothing). The draw step
    comes first, then ``horizon`` moves."""
    pomdp = split_pomdp(product, controller.actions)
    model = build_model(pomdp_drn(pomdp), "drn", exact=False, pomdp=True).model
    assert list(model.observations) == list(pomdp.observations)
    symbol = [product.observations.index(n) if n in product.observations else None for n in pomdp.observation_names]
    label_to_action = dict(zip(action_identifiers(controller.actions), range(len(controller.actions)), strict=True))
    psi = controller.action_probabilities(theta)
    matrix, choices = model.transition_matrix, model.choice_labeling
    mass = {(model.initial_states[0], controller.initial_memory): 1.0}
    for _ in range(horizon + 1):
        after: dict = {}
        for (s, x), p in mass.items():
            for k, action in enumerate(model.states[s].actions):
                (label,) = choices.get_labels_of_choice(matrix.get_row_group_start(s) + k)
                share = p * psi[x, label_to_action[label]]
                for entry in action.transitions:
                    o = symbol[model.observations[entry.column]]
                    x2 = x if o is None else int(controller.memory_update[x, o])
                    after[(entry.column, x2)] = after.get((entry.column, x2), 0.0) + share * entry.value
        mass = after
    return tuple(
        sum(p for (s, _), p in mass.items() if name in model.labeling.get_labels_of_state(s))
        for name in ("final", "secret")
    )


def assert_split_preserves(product, controller, theta, horizon: int, convention) -> None:
    """The split oracle's P(v_T in F), P(v_T in F_sec) equal the engine's P(W_T = 1), P(Z_T = 1) within 1e-12."""
    ev = evaluate(product.with_convention(convention), controller, theta, horizon, engine="tree")
    assert split_oracle(product, controller, theta, horizon) == pytest.approx(
        (ev.success_probability, ev.secret_probability), abs=1e-12
    )


@pytest.mark.parametrize("semantics", ["paper", "authors-code"])
def test_the_split_encoding_preserves_the_example_probabilities(semantics):
    problem = load_example("uav-ground-robot", semantics=semantics)
    controller = problem.controller()
    for theta in (controller.zero_parameters(), np.random.default_rng(3).normal(size=controller.parameter_shape)):
        assert_split_preserves(problem.product, controller, theta, 5, problem.convention)


def test_the_split_encoding_preserves_action_dependent_observations():
    """The peek coin (exact.testing.models.peek_coin): only peek shows the coin, so the observations depend on the
    action, which the example's do not; a controller with the last observation as memory, its actions in another
    order than the product's, and a seeded random theta."""
    product = peek_coin()
    controller = last_observations_controller(product.observations, ("guessH", "peek", "guessT"), 1)
    theta = np.random.default_rng(5).normal(size=controller.parameter_shape) * 2
    for horizon in (1, 2, 4):
        assert_split_preserves(product, controller, theta, horizon, TRANSITION_LAST)


@settings(max_examples=25)
@given(st.data())
def test_the_split_encoding_preserves_probabilities_on_random_models(data):
    """At least two actions and two observations, so that what a step shows depends on the action taken."""
    product = data.draw(
        product_pomdps(max_states=3, min_actions=2, max_actions=2, min_observations=2, max_observations=3)
    )
    controller = data.draw(finite_state_controllers(product, max_memory_states=3))
    theta = data.draw(parameters(controller))
    convention = data.draw(st.sampled_from([OBSERVE_LAST, TRANSITION_LAST]))
    assert_split_preserves(product, controller, theta, data.draw(st.integers(1, 3)), convention)


@settings(max_examples=25)
@given(st.data())
def test_storm_agrees_on_random_models(data):
    """Random products, controllers (memory update arbitrary, actions a subset) and theta: every float comparison
    of :func:`crosscheck` holds, including the bounds (the engine's P is at most both), and the fully observable
    bound is backward induction's."""
    product = data.draw(product_pomdps(max_states=3, max_actions=2, max_observations=3))
    controller = data.draw(finite_state_controllers(product, max_memory_states=3, subset=True))
    theta = data.draw(parameters(controller))
    convention = data.draw(st.sampled_from([OBSERVE_LAST, TRANSITION_LAST]))
    horizon = data.draw(st.integers(1, 3))
    result = crosscheck(product.with_convention(convention), controller, theta, horizon, arithmetic="float")
    assert result.agrees, [c for c in result.comparisons if not c.agrees]
    optimum = mdp_optimum(product, controller.actions, horizon, float_tables(product))
    assert result.bounds.fully_observable == pytest.approx(optimum, abs=1e-12)


@settings(max_examples=25)
@given(st.data())
def test_storm_agrees_exactly_on_rational_models(data):
    """Random models in eighths at theta = 0: the exact comparisons run and Storm's rationals equal the forward
    pass's; the fully observable bound equals backward induction exactly."""
    product = data.draw(eighths_products())
    controller = data.draw(finite_state_controllers(product, max_memory_states=2))
    convention = data.draw(st.sampled_from([OBSERVE_LAST, TRANSITION_LAST]))
    horizon = data.draw(st.integers(1, 3))
    result = crosscheck(
        product.with_convention(convention), controller, None, horizon, arithmetic="exact", belief=False
    )
    assert result.exact and result.agrees, [c for c in result.comparisons if not c.agrees]
    exact = [c for c in result.comparisons if c.judge_source.startswith("Storm exact") and c.quantity != "states"]
    assert len(exact) == 4 and all(c.judge == c.ours for c in exact)
    assert result.bounds.fully_observable == mdp_optimum(product, controller.actions, horizon)


def test_a_disagreement_is_reported(monkeypatch):
    """An engine that is off by 1e-9 must be caught (the tolerance is 1e-12)."""

    def shifted(*args, **kwargs):
        ev = evaluate(*args, **{k: v for k, v in kwargs.items() if k != "engine"}, engine="tree")
        return dataclasses.replace(ev, success_probability=ev.success_probability + 1e-9)

    monkeypatch.setattr(importlib.import_module("model_export.checks"), "evaluate", shifted)
    problem = load_example("uav-ground-robot", semantics="authors-code")
    result = crosscheck(problem.product, problem.controller(), None, 3, bounds=False)
    failed = [c for c in result.comparisons if not c.agrees]
    assert not result.agrees and failed and all(c.quantity == "P(W_T=1)" for c in failed)
    assert all(abs(abs(float(c.difference)) - 1e-9) < 1e-12 for c in failed)
