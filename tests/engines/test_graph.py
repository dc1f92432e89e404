"""The compiled sequence graph (exact.engines.graph.compiled) against its oracle, the tree engine
(exact.engines.tree).

Expected numbers: the tree engine (itself checked against brute force in tests/engines/test_enumeration.py); the
merge rule of merge_keys, by hand on small arrays; sequence counts by hand (powers of the branching factor).
"""

from __future__ import annotations

import json
from fractions import Fraction

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from exact import EngineOptions, evaluate, minimize_objective
from exact.engines.graph.budgets import log_projection
from exact.engines.graph.compiled import compile_graph, load_graph
from exact.engines.graph.layers import exact_sum
from exact.engines.graph.merge import MERGE_TOLERANCE, merge_keys
from exact.engines.operators import format_log_size
from exact.errors import EnumerationTooLarge, InvalidArgument
from exact.examples import load_example
from exact.model.controllers import last_observations_controller
from exact.model.tabular import TabularController
from exact.model.time import TimeConvention
from exact.testing.models import hidden_coin
from exact.testing.strategies import controllers, evaluation_cases, parameters, product_pomdps, products

TOL = dict(rtol=0.0, atol=1e-12)


def assert_same(a, b):
    for field in ("entropy_nats", "success_probability", "secret_probability", "total_probability"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), **TOL, err_msg=field)
    np.testing.assert_allclose(a.entropy_gradient_nats, b.entropy_gradient_nats, **TOL)
    np.testing.assert_allclose(a.success_gradient, b.success_gradient, **TOL)
    assert a.sequences == b.sequences
    assert (a.horizon, a.convention, a.gradient) == (b.horizon, b.convention, b.gradient)


def tree(product, controller, theta, horizon, **kw):
    return evaluate(product, controller, theta, horizon, engine=EngineOptions(engine="tree", max_sequences=None), **kw)


@st.composite
def cases(draw):
    sizes = dict(max_states=4, min_states=2, min_actions=2, min_observations=2, sparse=draw(st.booleans()))
    product = draw(
        products(max_dfa_states=3, min_dfa_states=2, min_propositions=1, **sizes)
        if draw(st.booleans())
        else product_pomdps(**sizes)
    )
    controller = draw(controllers(product, max_memory=1))
    theta = draw(parameters(controller))
    convention = draw(st.sampled_from(list(TimeConvention)))
    horizon = draw(st.integers(1, 4))
    return product.with_convention(convention), controller, theta, horizon


@settings(max_examples=150)
@given(cases())
def test_graph_equals_tree_on_random_models(case):
    product, controller, theta, horizon = case
    got = evaluate(product, controller, theta, horizon)  # the default engine: compile, then evaluate
    assert_same(got, tree(product, controller, theta, horizon))
    assert got.engine == "merged" and 1 <= got.nodes


@settings(max_examples=60)
@given(evaluation_cases(max_horizon=3, max_sequences=2000))
def test_graph_equals_tree_on_library_cases_at_several_thetas(case):
    """The package's own strategy (both conventions, subsets of actions, finite-state controllers): one compiled
    graph evaluated at three thetas equals a fresh tree call at each, for alpha and both units."""
    product, controller, theta, horizon, _ = case
    graph = compile_graph(product, controller, horizon)
    rng = np.random.default_rng(horizon)
    for point in (theta, rng.normal(0, 3, theta.shape), np.zeros(theta.shape)):
        for kw in (dict(), dict(alpha=0.3, entropy_unit="nats")):
            got, want = graph.evaluate(point, **kw), tree(product, controller, point, horizon, **kw)
            assert_same(got, want)
            assert got.objective == pytest.approx(want.objective, abs=1e-12)


@settings(max_examples=60)
@given(cases())
def test_graph_biased_gradient_equals_tree(case):
    product, controller, theta, horizon = case
    product = product.with_convention(TimeConvention.TRANSITION_LAST)
    got = compile_graph(product, controller, horizon).evaluate(theta, gradient="biased")
    assert_same(got, tree(product, controller, theta, horizon, gradient="biased"))


@pytest.mark.parametrize("goals", ["overlapping", "disjoint"])
@pytest.mark.parametrize("semantics", ["paper", "authors-code"])
@pytest.mark.parametrize("memory, horizon", [(0, 6), (1, 5), (2, 6), (3, 4)])
def test_graph_equals_tree_on_the_paper_example(goals, semantics, memory, horizon):
    problem = load_example("uav-ground-robot", goals=goals, semantics=semantics)
    c = problem.controller(memory)
    graph = compile_graph(problem.product, c, horizon)
    for theta in (c.zero_parameters(), np.random.default_rng(memory + horizon).normal(0, 2, c.parameter_shape)):
        want = tree(problem.product, c, theta, horizon)
        assert_same(graph.evaluate(theta), want)
        assert graph.nodes < want.sequences  # merging does happen on the example
        if semantics == "authors-code":
            assert_same(
                graph.evaluate(theta, gradient="biased"), tree(problem.product, c, theta, horizon, gradient="biased")
            )


def test_one_graph_at_twenty_thetas_equals_fresh_engine_calls():
    problem = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
    c = problem.controller()
    graph = compile_graph(problem.product, c, 4)
    rng = np.random.default_rng(20261215)
    for _ in range(20):
        theta = rng.normal(0, 3, c.parameter_shape)
        assert_same(graph.evaluate(theta, alpha=2.0), tree(problem.product, c, theta, 4, alpha=2.0))


def test_the_product_carries_its_convention():
    """The authors-code example at theta = 0, T = 5, without any convention argument: H = 0.2969 bits over 1,434
    sequences (transition-last; docs/rational.md derives P = 8/27 exactly); the same arrays read observe-last are
    another problem (6,540 sequences), reachable only by saying so; a contradicting argument is refused."""
    problem = load_example("uav-ground-robot", goals="overlapping", semantics="authors-code")
    c = problem.controller()
    ev = evaluate(problem.product, c, c.zero_parameters(), 5)
    assert ev.convention is TimeConvention.TRANSITION_LAST and ev.sequences == 1434
    assert round(ev.entropy_bits, 4) == 0.2969
    assert ev.success_probability == pytest.approx(float(Fraction(8, 27)), abs=1e-15)
    other = evaluate(problem.product.with_convention("observe-last"), c, c.zero_parameters(), 5)
    assert other.sequences == 6540 and round(other.entropy_bits, 4) == 0.2623
    with pytest.raises(InvalidArgument, match="contradicts the product's own convention 'transition-last'"):
        evaluate(problem.product, c, c.zero_parameters(), 5, convention="observe-last")
    assert evaluate(problem.product, c, c.zero_parameters(), 5, convention="transition-last").sequences == 1434


def test_zero_probability_actions_keep_the_graph_and_drop_their_sequences():
    """A TabularController with exact zeros (and a softmax row that underflows) evaluates on the same graph as
    any other policy; the sequences of probability 0 are not counted. By hand on the coin-like drift model of
    the strategies: with one action forced (probability 1) the count is that of a one-action controller."""
    problem = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
    memory = problem.controller(1)
    rows = [(Fraction(1), Fraction(0), Fraction(0))] * memory.n_memory
    forced = TabularController(memory, rows)
    graph = compile_graph(problem.product, forced, 4)
    got = graph.evaluate(forced.zero_parameters())
    assert_same(got, tree(problem.product, forced, forced.zero_parameters(), 4))
    one_action = last_observations_controller(problem.product.observations, memory.actions[:1], 1)
    assert got.sequences == tree(problem.product, one_action, one_action.zero_parameters(), 4).sequences
    assert got.sequences < graph.sequences()  # the graph itself keeps every action's groups
    theta = np.zeros(memory.parameter_shape)
    theta[:, 0] = 800.0  # exp(-800) underflows: psi is exactly (1, 0, 0)
    soft = compile_graph(problem.product, memory, 4).evaluate(theta)
    assert_same(soft, tree(problem.product, memory, theta, 4))
    assert soft.sequences == got.sequences


def test_sequence_counts_are_exact_integers_past_float_precision():
    """A model where every sequence is distinct: 3 actions x 4 observations that the memory keeps apart, so the
    count after T + 1 decisions is 12^(T+1) exactly; at T = 15, 12^16 > 2^53 (float64 would round it)."""
    problem = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
    c = problem.controller(0)
    graph = compile_graph(problem.product, c, 3)
    assert graph.sequences() == tree(problem.product, c, c.zero_parameters(), 3).sequences
    big = np.array([2**60, 3], dtype=object)
    assert exact_sum(big, np.array([5, 7])) == 5 * 2**60 + 21
    assert exact_sum(np.array([2.0**52]), np.array([4])) == 2**54


def test_saved_graph_gives_identical_output_and_refuses_another_problem(tmp_path):
    problem = load_example("uav-ground-robot", goals="overlapping", semantics="authors-code")
    c = problem.controller()
    graph = compile_graph(problem.product, c, 4)
    path = graph.save(tmp_path / "graph.npz")
    loaded = load_graph(path, problem.product, c)
    theta = np.random.default_rng(3).normal(0, 1, c.parameter_shape)
    for kw in (dict(), dict(gradient="biased", alpha=0.5)):
        assert json.dumps(loaded.evaluate(theta, **kw).to_dict()) == json.dumps(graph.evaluate(theta, **kw).to_dict())
    assert loaded.nbytes == graph.nbytes and loaded.nodes == graph.nodes
    with pytest.raises(InvalidArgument, match="its convention differs"):
        load_graph(path, problem.product.with_convention("observe-last"), c)
    with pytest.raises(InvalidArgument, match="its controller memory differs"):
        load_graph(path, problem.product, problem.controller(1))
    disjoint = load_example("uav-ground-robot", goals="disjoint", semantics="authors-code")
    with pytest.raises(InvalidArgument, match="its product differs"):
        load_graph(path, disjoint.product, disjoint.controller())
    other = compile_graph(problem.product, c, 3).save(tmp_path / "three.npz")
    assert load_graph(other, problem.product, c).horizon == 3
    (tmp_path / "junk.npz").write_bytes(b"not a graph")
    with pytest.raises(InvalidArgument, match="not a saved sequence graph"):
        load_graph(tmp_path / "junk.npz", problem.product, c)


def test_graph_saved_in_the_first_format_reads_back(tmp_path):
    """A file of the first format (the last decision's leaf with the columns q H, P(W), P(Z), q and no classes for
    a bit) gives the same values as the graph (the total is then the sum of the two classes: to 1e-15)."""
    problem = load_example("uav-ground-robot")
    c = problem.controller()
    graph = compile_graph(problem.product, c, 5)
    with np.load(graph.save(tmp_path / "new.npz")) as data:
        arrays = {name: data[name] for name in data.files}
    meta = json.loads(str(arrays.pop("meta")))
    last = f"layer{meta['decisions'] - 1}/"
    classes = arrays.pop(last + "leaf_classes")
    arrays[last + "leaf"] = np.column_stack([arrays[last + "leaf"], classes[:, 0], classes.sum(axis=1)])
    arrays[last + "leaf_sequences"] = arrays[last + "leaf_sequences"].astype(np.int64)
    meta["format"] = "exact-perception-graph/1"
    np.savez(tmp_path / "old.npz", meta=np.array(json.dumps(meta)), **arrays)
    old = load_graph(tmp_path / "old.npz", problem.product, c)
    theta = np.random.default_rng(4).normal(0, 1, c.parameter_shape)
    a, b = old.evaluate(theta), graph.evaluate(theta)
    assert a.entropy_bits == b.entropy_bits and a.success_probability == b.success_probability
    assert abs(a.total_probability - b.total_probability) < 1e-15
    np.testing.assert_allclose(a.class_probabilities, b.class_probabilities, rtol=0, atol=1e-15)
    assert a.sequences == b.sequences


def test_graph_reports_its_size():
    problem = load_example("uav-ground-robot")
    c = problem.controller()
    graph = compile_graph(problem.product, c, 5)
    assert graph.nodes == 375 == evaluate(problem.product, c, c.zero_parameters(), 5).nodes
    by_hand = sum(a.nbytes for layer in graph.layers for a in layer.arrays().values()) + 8 * graph.layers[-1].n_nodes
    assert graph.nbytes == by_hand
    assert all(layer.group_key.dtype == np.int32 for layer in graph.layers)


def test_merge_rule_by_hand():
    b = np.array(
        [
            [0.5, 0.5, 0.0],
            [0.5 + 1e-14, 0.5 - 1e-14, 0.0],  # within the tolerance: merges with row 0
            [0.5, 0.5 - 1e-14, 1e-14],  # same entries to 1e-14 but a different support: its own node
            [0.5 + 1e-9, 0.5 - 1e-9, 0.0],  # 1e-9 apart: its own node
            [0.5, 0.5, 0.0],  # equal to row 0 but another memory: its own node
            [0.5, 0.5, 0.0],  # equal to row 0, same memory: merges
        ]
    )
    memory = np.array([3, 3, 3, 3, 4, 3])
    node, first = merge_keys(memory, b)
    assert node.tolist() == [0, 0, 1, 2, 3, 0]
    assert first.tolist() == [0, 2, 3, 4]
    assert MERGE_TOLERANCE == 1e-12


@pytest.mark.parametrize("rows", [np.array, sp.csr_array], ids=["dense", "csr"])
def test_hash_collisions_fall_back_to_exact_comparison(monkeypatch, rows):
    # With all hash weights equal, permuted rows collide; the verification must catch it and still merge right
    # (for CSR rows also rows of one length with other columns: the last row).
    class Constant:
        def __init__(self, seed):
            pass

        def random(self, n):
            return np.zeros(n)

    monkeypatch.setattr(np.random, "default_rng", Constant)
    b = rows(np.array([[0.25, 0.75, 0.0], [0.75, 0.25, 0.0], [0.25, 0.75, 0.0], [0.0, 0.25, 0.75]]))
    node, first = merge_keys(np.zeros(4, dtype=int), b)
    assert node.tolist() == [0, 1, 0, 2] and first.tolist() == [0, 1, 3]


def test_refuses_with_a_projection_and_reports_layers():
    problem = load_example("uav-ground-robot")
    c = problem.controller()
    layers = []
    compile_graph(problem.product, c, 5, progress=lambda layer, nodes: layers.append((layer, nodes)))
    assert [layer for layer, _ in layers] == [1, 2, 3, 4, 5]
    with pytest.raises(EnumerationTooLarge, match="over the budget of 1,000") as refused:
        compile_graph(problem.product, c, 12, max_nodes=1000)
    assert refused.value.estimate > 1000
    with pytest.raises(EnumerationTooLarge, match="over the budget of 100"):
        compile_graph(problem.product, c, 5, max_nodes=100)  # the layers built already exceed it


def test_projection_is_in_logarithms_and_follows_the_recent_growth():
    """Geometric growth 3x per layer: 800 more layers after 81 nodes add 81 (3 + ... + 3^800) = 81 * 3 (3^800 - 1)
    / 2 nodes, projected without overflow (about 10^383.8). A linearly growing graph (sizes 1000, ..., 4000, the
    ratio falling) is projected polynomially (power log 4 / log 4 = 1): 20 more layers add 4000 / 4 x
    (24.5^2 - 4.5^2) / 2 = 290,000 by the midpoint rule, exactly the true 5000 + ... + 24000, where compounding the
    last ratio 4/3 would give about 4000 x (4/3)^20 x 4 = 5e6."""
    log_geometric = log_projection([1, 3, 9, 27, 81], 800)
    assert log_geometric == pytest.approx(805 * np.log(3) - np.log(2), rel=1e-12)
    assert format_log_size(log_geometric) == "10^383.8"
    sizes = [1, 1000, 2000, 3000, 4000]
    log_linear = log_projection(sizes, 20)
    assert np.exp(log_linear) == pytest.approx(sum(4000 + 1000 * k for k in range(1, 21)), rel=1e-12)


def test_a_linearly_growing_graph_is_not_refused():
    """The hidden coin (heads w.p. 1/2) read by one action: after t readings the belief depends only on the number
    of heads seen, so layer t has up to t + 1 beliefs (until they come within the merge tolerance of 0 or 1), and
    every one of the 2^(t+1) observation sequences has positive probability. accuracy 0.505: the log-odds move by
    log(101/99) per reading, so beliefs stay apart for over 1,000 layers and the layers grow linearly (layer t
    has t + 1 nodes), past the 1,000 nodes from which the build projects its size. Under a budget 2% above the
    true total the build must finish: the projection follows the linear growth (compounding the growth ratio 1.001
    of layer 1,000 would overshoot the true remainder); 2% below, it is refused before the last layer is built."""
    product = hidden_coin(0.505)
    c = last_observations_controller(product.observations, product.actions, 0)
    sizes = []
    graph = compile_graph(product, c, 1100, max_nodes=None, progress=lambda t, n: sizes.append(n))
    assert sizes == list(range(2, 1102))  # linear: layer t has t + 1 nodes
    assert compile_graph(product, c, 1100, max_nodes=int(graph.nodes * 1.02)).nodes == graph.nodes
    built = []
    with pytest.raises(EnumerationTooLarge):
        compile_graph(product, c, 1100, max_nodes=int(graph.nodes * 0.98), progress=lambda t, n: built.append(t))
    assert len(built) < 1100
    ev = graph.evaluate(c.zero_parameters())
    assert ev.total_probability == pytest.approx(1.0, abs=1e-12)


def test_long_horizon_on_a_near_deterministic_model_finishes_with_exact_counts():
    """accuracy 0.99 at T = 500 (observe-last: 501 readings): the beliefs saturate within a few dozen layers, so
    the graph stays small; the sequence count is 2^501 exactly (far past float64), and P(Z_T = 1) = 1/2."""
    product = hidden_coin(0.99)
    c = last_observations_controller(product.observations, product.actions, 0)
    graph = compile_graph(product, c, 500)
    ev = graph.evaluate(c.zero_parameters())
    assert ev.sequences == 2**501
    # merged beliefs may differ by the merge tolerance (1e-12) per layer: over 500 layers the drift stays below 1e-9
    assert ev.secret_probability == pytest.approx(0.5, abs=1e-9) and ev.entropy_nats < 1e-9
    assert graph.nodes < 50_000


def test_memory_budget_refuses_with_bytes_named():
    problem = load_example("uav-ground-robot")
    c = problem.controller()
    with pytest.raises(
        EnumerationTooLarge,
        match=r"would need about .* of memory .* over the memory budget of "
        r"50 MB \(max_memory\)",
    ) as refused:
        compile_graph(problem.product, c, 12, max_memory=50 * 2**20)
    assert refused.value.budget == 50 * 2**20 and refused.value.estimate > refused.value.budget
    assert compile_graph(problem.product, c, 6, max_memory=50 * 2**20).nodes == 1195
    with pytest.raises(InvalidArgument, match="max_memory must be a number of bytes"):
        compile_graph(problem.product, c, 3, max_memory=-1)
    # the budget the message names is an argument of everything that compiles a graph (it used to be compile_graph's
    # only: evaluate(..., max_memory=None), as the message says, was a TypeError)
    theta = c.zero_parameters()
    with pytest.raises(EnumerationTooLarge, match=r"\(max_memory\)"):
        evaluate(problem.product, c, theta, 8, engine=EngineOptions(max_memory=50 * 2**10))
    with pytest.raises(EnumerationTooLarge, match=r"\(max_memory\)"):
        minimize_objective(problem.product, c, 8, engine=EngineOptions(max_memory=50 * 2**10))
    assert evaluate(problem.product, c, theta, 6, engine=EngineOptions(max_memory=None)).nodes == 1195


def test_saturated_thetas_raise_no_warnings():
    """Line searches try huge |theta|: psi underflows to exact zeros, the graph's passes divide by nothing, so
    there is no RuntimeWarning, and the values equal the tree engine's."""
    import warnings

    problem = load_example("uav-ground-robot", goals="overlapping", semantics="authors-code")
    c = problem.controller()
    graph = compile_graph(problem.product, c, 4)
    theta = np.random.default_rng(5).normal(0, 1e6, c.parameter_shape)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = graph.evaluate(theta)
        biased = graph.evaluate(theta, gradient="biased")
    assert_same(got, tree(problem.product, c, theta, 4))
    assert np.all(np.isfinite(biased.entropy_gradient_nats)) and got.sequences < graph.sequences()
