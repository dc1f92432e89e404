"""The merged-prefix engine (exact.merged) against its oracle, the tree engine (exact.enumeration).

Expected numbers: the tree engine (itself checked against brute force in tests/test_enumeration.py); the merge rule
of merge_keys, by hand on small arrays.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from exact import merged
from exact.enumeration import evaluate
from exact.errors import EnumerationTooLarge
from exact.examples import load_example
from exact.merged import MERGE_TOLERANCE, evaluate_merged, merge_keys
from exact.result import TimeConvention
from exact.testing.strategies import controllers, parameters, product_pomdps, products

SETTINGS = dict(deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
TOL = dict(rtol=0.0, atol=1e-12)


def assert_same(a, b):
    for field in ("entropy_nats", "success_probability", "secret_probability", "total_probability"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), **TOL, err_msg=field)
    np.testing.assert_allclose(a.entropy_gradient_nats, b.entropy_gradient_nats, **TOL)
    np.testing.assert_allclose(a.success_gradient, b.success_gradient, **TOL)
    assert a.sequences == b.sequences


@st.composite
def cases(draw):
    sizes = dict(max_states=4, min_states=2, min_actions=2, min_observations=2, sparse=draw(st.booleans()))
    product = draw(products(max_dfa_states=3, min_dfa_states=2, min_propositions=1, **sizes)
                   if draw(st.booleans()) else product_pomdps(**sizes))
    controller = draw(controllers(product, max_memory=1))
    theta = draw(parameters(controller))
    convention = draw(st.sampled_from(list(TimeConvention)))
    horizon = draw(st.integers(1, 4))
    return product, controller, theta, horizon, convention


@settings(max_examples=150, **SETTINGS)
@given(cases())
def test_merged_equals_tree_on_random_models(case):
    product, controller, theta, horizon, convention = case
    tree = evaluate(product, controller, theta, horizon, convention=convention, max_sequences=None)
    graph = evaluate_merged(product, controller, theta, horizon, convention=convention)
    assert_same(graph, tree)
    assert graph.engine == "merged" and 1 <= graph.nodes


@settings(max_examples=60, **SETTINGS)
@given(cases())
def test_merged_biased_gradient_equals_tree(case):
    product, controller, theta, horizon, _ = case
    kw = dict(convention=TimeConvention.TRANSITION_LAST, gradient="biased")
    assert_same(evaluate_merged(product, controller, theta, horizon, **kw),
                evaluate(product, controller, theta, horizon, max_sequences=None, **kw))


@pytest.mark.parametrize("goals", ["overlapping", "disjoint"])
@pytest.mark.parametrize("semantics", ["paper", "authors-code"])
@pytest.mark.parametrize("memory, horizon", [(0, 6), (1, 5), (2, 6)])
def test_merged_equals_tree_on_the_paper_example(goals, semantics, memory, horizon):
    problem = load_example("uav-ground-robot", goals=goals, semantics=semantics)
    c = problem.controller(memory)
    for theta in (c.zero_parameters(), np.random.default_rng(memory + horizon).normal(0, 2, c.parameter_shape)):
        tree = evaluate(problem.product, c, theta, horizon, convention=problem.convention)
        graph = evaluate_merged(problem.product, c, theta, horizon, convention=problem.convention)
        assert_same(graph, tree)
        assert graph.nodes < tree.sequences  # merging does happen on the example
    if semantics == "authors-code":
        kw = dict(convention=problem.convention, gradient="biased")
        assert_same(evaluate_merged(problem.product, c, theta, horizon, **kw),
                    evaluate(problem.product, c, theta, horizon, **kw))


def test_merge_rule_by_hand():
    b = np.array([
        [0.5, 0.5, 0.0],
        [0.5 + 1e-14, 0.5 - 1e-14, 0.0],   # within the tolerance: merges with row 0
        [0.5, 0.5 - 1e-14, 1e-14],         # same entries to 1e-14 but a different support: its own node
        [0.5 + 1e-9, 0.5 - 1e-9, 0.0],     # 1e-9 apart: its own node
        [0.5, 0.5, 0.0],                   # equal to row 0 but another memory: its own node
        [0.5, 0.5, 0.0],                   # equal to row 0, same memory: merges
    ])
    memory = np.array([3, 3, 3, 3, 4, 3])
    node, first = merge_keys(memory, b)
    assert node.tolist() == [0, 0, 1, 2, 3, 0]
    assert first.tolist() == [0, 2, 3, 4]
    assert MERGE_TOLERANCE == 1e-12


def test_hash_collisions_fall_back_to_exact_comparison(monkeypatch):
    # With all hash weights equal, permuted rows collide; the verification must catch it and still merge right.
    class Constant:
        def __init__(self, seed):
            pass

        def random(self, n):
            return np.zeros(n)

    monkeypatch.setattr(merged.np.random, "default_rng", Constant)
    b = np.array([[0.25, 0.75], [0.75, 0.25], [0.25, 0.75]])
    node, first = merge_keys(np.zeros(3, dtype=int), b)
    assert node.tolist() == [0, 1, 0] and first.tolist() == [0, 1]


def test_refuses_with_a_projection_and_reports_layers():
    problem = load_example("uav-ground-robot")
    c = problem.controller()
    layers = []
    evaluate_merged(problem.product, c, c.zero_parameters(), 5, convention=problem.convention,
                    progress=lambda layer, nodes: layers.append((layer, nodes)))
    assert [layer for layer, _ in layers] == [1, 2, 3, 4, 5]
    with pytest.raises(EnumerationTooLarge, match="over the budget of 1,000") as refused:
        evaluate_merged(problem.product, c, c.zero_parameters(), 12, convention=problem.convention, max_nodes=1000)
    assert refused.value.estimate > 1000
