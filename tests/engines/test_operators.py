"""Dense and sparse (CSR) belief rows (exact.engines.operators, exact.engines.graph.compiled.merge_keys): the same
graph and the same tree.

Expected numbers: the dense path (the graph it builds is tested against the tree engine in
tests/engines/test_graph.py, the tree against brute force in tests/engines/test_enumeration.py) for the sparse one;
equal rows merging, by hand.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
import stormpy.examples.files as storm_files
from hypothesis import given, settings
from hypothesis import strategies as st

from exact.engines.graph.compiled import compile_graph
from exact.engines.graph.layers import structure_weights
from exact.engines.graph.merge import merge_keys
from exact.engines.operators import StepOperators, normalise_rows, sparse_rows_pay
from exact.engines.tree import evaluate_tree
from exact.errors import EnumerationTooLarge, InvalidArgument
from exact.examples import load_example
from exact.io.storm import from_drn, from_prism
from exact.model.controllers import last_observations_controller
from exact.model.product import ProductPOMDP
from exact.testing.strategies import evaluation_cases

POMDPS = Path(storm_files.prism_pomdp_maze).parent


def assert_same_graph(one, two):
    """Same layers, nodes, groups, edges (their children and observations) and counts; floats to 1e-15."""
    assert len(one.layers) == len(two.layers)
    for t, (a, b) in enumerate(zip(one.layers, two.layers, strict=True)):
        x, y = a.arrays(), b.arrays()
        assert x.keys() == y.keys()
        for name in x:
            if x[name].dtype.kind == "f":
                np.testing.assert_allclose(x[name], y[name], rtol=0, atol=1e-15, err_msg=f"layer {t}: {name}")
            else:
                np.testing.assert_array_equal(x[name], y[name], err_msg=f"layer {t}: {name}")
    assert one.sequences() == two.sequences()


def graphs(product, controller, horizon):
    return {b: compile_graph(product, controller, horizon, beliefs=b) for b in ("dense", "sparse", "auto")}


@settings(max_examples=50)
@given(evaluation_cases(max_horizon=5, max_sequences=3000, max_states=6))
def test_sparse_and_dense_rows_build_the_same_graph_on_random_models(case):
    product, controller, theta, horizon, _ = case
    built = graphs(product, controller, horizon)
    assert_same_graph(built["dense"], built["sparse"])
    assert_same_graph(built["dense"], built["auto"])
    # and the tree engine through either representation (its forward vectors are unnormalised)
    merged = built["sparse"].evaluate(theta)
    for beliefs in ("dense", "sparse", "auto"):
        got = _tree(product, controller, theta, horizon, beliefs)
        for field in ("entropy_nats", "success_probability", "secret_probability", "total_probability"):
            assert getattr(got, field) == pytest.approx(getattr(merged, field), abs=1e-12)
        np.testing.assert_allclose(got.entropy_gradient_nats, merged.entropy_gradient_nats, rtol=0, atol=1e-12)
        assert got.sequences == merged.sequences


def _tree(product, controller, theta, horizon, beliefs):
    return evaluate_tree(product, controller, theta, horizon, max_sequences=None, beliefs=beliefs)


@pytest.mark.parametrize("semantics", ["paper", "authors-code"])
@pytest.mark.parametrize("memory, horizon", [(0, 8), (2, 8)])
def test_sparse_and_dense_rows_build_the_same_graph_on_the_paper_example(semantics, memory, horizon):
    """The example's beliefs are products of decimals: many entries lie exactly on a cell boundary of the merge grid
    (0.0132625390625 is 13262539062.5 x 1e-12), where one unit in the last place decides the cell; the two paths
    add the same products in the same order, so they agree to the last bit and merge alike."""
    problem = load_example("uav-ground-robot", semantics=semantics)
    built = graphs(problem.product, problem.controller(memory), horizon)
    assert_same_graph(built["dense"], built["sparse"])
    assert_same_graph(built["dense"], built["auto"])


def storm_problems():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # their reward models
        yield (
            "maze_2",
            from_prism(
                POMDPS / "maze_2.prism", task="F goal", secret="X west", labels={"west": "s=0 | s=5 | s=8 | s=11"}
            ),
            12,
        )
        yield (
            "3x3grid",
            from_prism(POMDPS / "3x3grid.prism", task="F goal", secret="X left", labels={"left": "x=0"}),
            10,
        )
        yield (
            "maze-concise",
            from_prism(
                POMDPS / "maze-concise.prism", task="F goal", secret="X west", labels={"goal": "goal", "west": "x=0"}
            ),
            7,
        )
        yield "maze.drn", from_drn(storm_files.drn_pomdp_maze, task="F goal"), 12


def test_sparse_and_dense_rows_build_the_same_graph_on_the_models_stormpy_ships():
    for name, problem, horizon in storm_problems():
        built = graphs(problem.product, problem.controller(1), horizon)
        assert_same_graph(built["dense"], built["sparse"])
        assert_same_graph(built["dense"], built["auto"])
        assert built["dense"].nodes > 100, name
    # maze-concise (274 product states, beliefs of ~12 entries): the rule chooses CSR rows once batches are large
    ops = StepOperators(problem.product, problem.controller(1), np.ones((1, 1)), 5)
    assert ops.sparse_rows(sp.csr_array(np.eye(problem.product.n_states)[:1])) is False  # one row: dense
    assert not sparse_rows_pay(20, 2.0, 10_000) and sparse_rows_pay(274, 12.3, 10_000)


def test_the_tree_engine_through_sparse_rows_on_maze_concise():
    """A real model where the tree engine's batches go through CSR rows: the same numbers as the dense tree."""
    _, problem, _ = list(storm_problems())[2]
    controller = problem.controller(1)
    theta = np.random.default_rng(0).normal(0, 1, controller.zero_parameters().shape)
    dense = _tree(problem.product, controller, theta, 4, "dense")
    sparse = _tree(problem.product, controller, theta, 4, "sparse")
    assert dense.sequences == sparse.sequences > 1000
    for field in ("entropy_nats", "success_probability", "secret_probability", "total_probability"):
        assert getattr(sparse, field) == pytest.approx(getattr(dense, field), abs=1e-14)
    np.testing.assert_allclose(sparse.success_gradient, dense.success_gradient, rtol=0, atol=1e-14)


@settings(max_examples=50)
@given(st.integers(1, 40), st.integers(1, 30), st.integers(0, 2**32 - 1))
def test_merge_keys_on_csr_rows_equal_the_dense_ones(n_states, rows, seed):
    """Random rows with exact copies, near copies (1e-14 apart: merge) and copies with one more entry (do not)."""
    rng = np.random.default_rng(seed)
    b = rng.random((rows, n_states)) * (rng.random((rows, n_states)) < 0.4)
    b[b.sum(axis=1) == 0, 0] = 1.0
    b /= b.sum(axis=1, keepdims=True)
    copies = rng.integers(0, rows, rows)
    near = b[copies] + 1e-14 * (b[copies] > 0)
    extra = b[copies].copy()
    extra[:, -1] += 1e-14
    belief = np.vstack([b, b[copies], near, extra])
    memory = rng.integers(0, 2, len(belief))
    dense_node, dense_first = merge_keys(memory, belief)
    sparse_node, sparse_first = merge_keys(memory, sp.csr_array(belief))
    np.testing.assert_array_equal(dense_node, sparse_node)
    np.testing.assert_array_equal(dense_first, sparse_first)


@pytest.mark.parametrize("batch_rows", [1, 3, 7, 1001])
@pytest.mark.parametrize("n_states", [17, 59, 274])
def test_equal_rows_merge_wherever_they_are_in_the_batch(batch_rows, n_states):
    """Regression: the dense hash was BLAS's grid @ weights, which adds in another order for rows at other
    positions of the batch (its kernels work on blocks of rows), so equal beliefs got different hashes and were
    not merged (on 3 equal rows of 59 states, 2 nodes)."""
    rng = np.random.default_rng(n_states)
    row = rng.random(n_states)
    row /= row.sum()
    belief = np.vstack([rng.random((3, n_states)), np.tile(row, (batch_rows, 1))])
    for rows in (belief, np.asfortranarray(belief), sp.csr_array(belief)):
        node, first = merge_keys(np.zeros(len(belief), dtype=int), rows)
        assert len(first) == 4 and set(node[3:].tolist()) == {3}


@pytest.mark.parametrize("order", ["C", "F"])
def test_equal_rows_merge_across_the_hash_chunks(order):
    """Regression: the hash sums rows in chunks of 4,096; an F-ordered batch summed a lone row of its last chunk
    pairwise and the others in column order, so 4,097 equal rows made 2 nodes."""
    row = np.random.default_rng(0).random(59)
    belief = np.asarray(np.tile(row / row.sum(), (4097, 1)), order=order)
    node, first = merge_keys(np.zeros(4097, dtype=int), belief)
    assert len(first) == 1 and not node.any()


def ring_product(n_states: int) -> ProductPOMDP:
    """N states on a ring, two actions moving 1-2 or 3-4 steps on, observation v mod 4 with probability 0.9:
    beliefs keep a support of a few states whatever N."""
    transition = []
    for a in range(2):
        rows = np.repeat(np.arange(n_states), 2)
        cols = (rows + 1 + 2 * a + np.tile([0, 1], n_states)) % n_states
        transition.append(sp.csr_array((np.tile([0.7, 0.3], n_states), (rows, cols)), shape=(n_states, n_states)))
    emission = np.full((2, n_states, 4), 0.1 / 3)
    emission[:, np.arange(n_states), np.arange(n_states) % 4] = 0.9
    return ProductPOMDP(
        states=tuple(f"v{k}" for k in range(n_states)),
        actions=("a", "b"),
        observations=("o0", "o1", "o2", "o3"),
        transition=tuple(transition),
        emission=emission,
        initial=np.eye(n_states)[0],
        final=np.arange(n_states) % 7 == 0,
        secret=np.arange(n_states) % 2 == 0,
    )


def test_the_memory_projection_follows_the_representation():
    """On a 2,000-state ring the dense rows' projected peak (8 bytes a state a row) is refused by a 150 MB budget
    that CSR rows (a few stored entries a row) fit in; the message names the projection and the budget. The CSR
    projection does not grow with N: 9 steps are refused at the same size on a ring 4 times longer."""
    product = ring_product(2_000)
    controller = last_observations_controller(product.observations, product.actions, 0)
    with pytest.raises(
        EnumerationTooLarge,
        match=r"horizon 7 would need about .* of memory to build and evaluate "
        r".* over the memory budget of 150 MB",
    ) as dense:
        compile_graph(product, controller, 7, beliefs="dense", max_memory=150 * 2**20)
    assert dense.value.estimate > 150 * 2**20
    graph = compile_graph(product, controller, 7, beliefs="sparse", max_memory=150 * 2**20)
    small = compile_graph(ring_product(200), controller, 7, beliefs="sparse")
    assert graph.nodes == small.nodes  # the same beliefs on a longer ring (it never wraps round in 7 steps)
    estimates = []
    for n_states in (2_000, 8_000):
        with pytest.raises(
            EnumerationTooLarge,
            match=r"horizon 9 would need about .* over the memory budget of "
            r"150 MB",
        ) as refused:
            compile_graph(
                ring_product(n_states), controller, 9, beliefs="sparse", max_nodes=None, max_memory=150 * 2**20
            )
        estimates.append(refused.value.estimate)
    assert estimates[1] == pytest.approx(estimates[0], rel=1e-9)


def test_children_are_canonical_csr_and_equal_to_the_dense_ones_to_the_bit():
    product = ring_product(300)
    controller = last_observations_controller(product.observations, product.actions, 1)
    weights = structure_weights(controller)
    dense, sparse = (StepOperators(product, controller, weights, 6, b) for b in ("dense", "sparse"))
    rows, memory = product.initial[None, :].copy(), np.array([controller.initial_memory])
    for t in range(4):
        parent, action, obs, child = dense.children(rows, memory, t)
        got = sparse.children(sp.csr_array(rows), memory, t)
        for a, b in zip((parent, action, obs), got[:3], strict=True):
            np.testing.assert_array_equal(a, b)
        csr = got[3]
        assert sp.issparse(csr) and csr.has_canonical_format and np.all(csr.data > 0)
        np.testing.assert_array_equal(csr.toarray(), child)
        np.testing.assert_array_equal(normalise_rows(csr), normalise_rows(child))
        np.testing.assert_array_equal(csr.toarray(), child)
        rows, memory = child, dense.update[memory[parent], obs]


def test_unknown_belief_representations_are_refused():
    problem = load_example("uav-ground-robot")
    with pytest.raises(InvalidArgument, match="beliefs must be one of 'auto', 'dense', 'sparse'; got 'csr'"):
        compile_graph(problem.product, problem.controller(0), 3, beliefs="csr")


@pytest.mark.parametrize("rows", [1, 2, 5])
def test_row_sums_are_the_same_bits_for_dense_and_csr_rows(rows):
    """Regression: numpy sums one-row batches pairwise (an F-ordered batch of several rows in column order), so a
    single dense child's q differed from its CSR twin in the last bit; both now add in column order."""
    rng = np.random.default_rng(rows)
    for n_states in (9, 59, 300):
        b = rng.random((rows, n_states)) * (rng.random((rows, n_states)) < 0.5) + np.eye(rows, n_states)
        for dense in (b.copy(), np.asfortranarray(b)):
            csr = sp.csr_array(b)
            np.testing.assert_array_equal(normalise_rows(dense), normalise_rows(csr))
            np.testing.assert_array_equal(dense, csr.toarray())
