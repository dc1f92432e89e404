"""The chunked build (exact.engines.graph.merge, exact.engines.graph.build.LayerBuild): the graph is the same for
every chunk size, array for array and bit for bit (both built here, in one process); the merge table's collision
path; spilling to disk; the projection of a build against the build."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from exact.engines.graph.budgets import EVALUATION_SECONDS_PER_GROUP, LAST_STEP_SECONDS, project_build
from exact.engines.graph.build import LayerBuild, project_compile
from exact.engines.graph.compiled import SequenceGraph, compile_graph
from exact.engines.graph.merge import MergeTable, RowStore, merge_keys
from exact.errors import InvalidArgument
from exact.examples import load_example
from exact.model.time import TimeConvention
from exact.testing.strategies import controllers, product_pomdps, products

WHOLE = 2**40  # one chunk a layer and action


def assert_identical(a, b) -> None:
    """Every stored array of every layer equal, with its dtype, and the sequence counts equal."""
    assert len(a.layers) == len(b.layers)
    for x, y in zip(a.layers, b.layers, strict=True):
        arrays_x, arrays_y = x.arrays(), y.arrays()
        assert arrays_x.keys() == arrays_y.keys()
        for name in arrays_x:
            u, v = np.asarray(arrays_x[name]), np.asarray(arrays_y[name])
            assert u.dtype == v.dtype and u.shape == v.shape and np.array_equal(u, v), name
    assert np.array_equal(a._node_sequences, b._node_sequences)


@pytest.mark.parametrize("semantics", ["paper", "authors-code"])
def test_chunks_build_the_same_graph_on_the_example(semantics):
    """K = 0..3 at T = 6, one chunk a layer against chunks of a few rows (tens of chunks a layer)."""
    problem = load_example("uav-ground-robot", goals="overlapping", semantics=semantics)
    for memory in range(4):
        c = problem.controller(memory)
        whole = compile_graph(problem.product, c, 6, chunk_bytes=WHOLE)
        small = compile_graph(problem.product, c, 6, chunk_bytes=3000)
        assert_identical(whole, small)
        assert whole.nodes > 300


def test_chunks_build_the_same_graph_on_the_grid_in_both_row_forms():
    """The 96-state grid (dense rows) and the same build forced to CSR rows, chunked and not."""
    problem = load_example("active-perception")
    c = problem.controller()
    for beliefs in ("dense", "sparse"):
        whole = compile_graph(problem.product, c, 4, chunk_bytes=WHOLE, beliefs=beliefs)
        assert_identical(whole, compile_graph(problem.product, c, 4, chunk_bytes=3000, beliefs=beliefs))
    assert whole.nodes == 1 + 1 + 7 + 40 + 238


@pytest.mark.parametrize("semantics", ["paper", "authors-code"])
def test_two_workers_build_the_same_graph_as_one(semantics):
    """Threads over a layer's chunks (workers = 2, 3) against one: the same arrays bit for bit, in one process, on
    the example (K = 2, small chunks: many chunks in flight) and on the grid (dense rows, leaf sums on the pool)."""
    problem = load_example("uav-ground-robot", goals="overlapping", semantics=semantics)
    c = problem.controller(2)
    one = compile_graph(problem.product, c, 7, chunk_bytes=10_000)
    for workers in (2, 3):
        assert_identical(one, compile_graph(problem.product, c, 7, chunk_bytes=10_000, workers=workers))
    grid = load_example("active-perception")
    c = grid.controller(2)
    one = compile_graph(grid.product, c, 5, chunk_bytes=50_000)
    assert_identical(one, compile_graph(grid.product, c, 5, chunk_bytes=50_000, workers=2))
    with pytest.raises(InvalidArgument, match="workers must be a whole number >= 1; got 0"):
        compile_graph(grid.product, c, 3, workers=0)


@st.composite
def cases(draw):
    sizes = dict(max_states=5, min_states=2, min_actions=2, min_observations=2, sparse=draw(st.booleans()))
    product = draw(
        products(max_dfa_states=3, min_dfa_states=2, min_propositions=1, **sizes)
        if draw(st.booleans())
        else product_pomdps(**sizes)
    )
    controller = draw(controllers(product, max_memory=2))
    convention = draw(st.sampled_from(list(TimeConvention)))
    return product.with_convention(convention), controller, draw(st.integers(1, 5)), draw(st.integers(1, 400))


@settings(max_examples=40, deadline=None)
@given(cases())
def test_chunks_build_the_same_graph_on_random_models(case):
    product, controller, horizon, chunk = case
    assert_identical(
        compile_graph(product, controller, horizon, chunk_bytes=WHOLE),
        compile_graph(product, controller, horizon, chunk_bytes=chunk),
    )


def test_merge_table_with_colliding_digests_merges_as_merge_keys():
    """Digest weights of 0 make every digest 0: every merge goes through the exact comparison, and the table, fed
    in chunks, numbers the rows as merge_keys numbers them all at once (rows drawn with many repeats)."""
    rng = np.random.default_rng(3)
    base = rng.dirichlet(np.ones(6), size=15)
    base[rng.random(base.shape) < 0.3] = 0
    base /= base.sum(axis=1, keepdims=True)
    pick = rng.integers(0, 15, 200)
    memory = rng.integers(0, 2, 200)
    rows = base[pick]
    for sparse in (False, True):
        want_node, want_first = merge_keys(memory, sp.csr_array(rows) if sparse else rows)
        store = RowStore(6, sparse)
        table = MergeTable(6, store)
        table.weights = np.zeros(7)
        got = []
        for lo in range(0, 200, 37):
            chunk = sp.csr_array(rows[lo : lo + 37]) if sparse else rows[lo : lo + 37]
            node, _ = table.add(memory[lo : lo + 37], chunk)
            got.append(node)
        assert np.array_equal(np.concatenate(got), want_node)
        assert table.collided and table.n == len(want_first)
        stored = store.finish().all()
        assert np.array_equal(stored.toarray() if sparse else stored, rows[want_first])


def test_a_spilled_build_is_the_same_graph_on_memory_mapped_files(tmp_path):
    problem = load_example("uav-ground-robot", goals="overlapping", semantics="authors-code")
    c = problem.controller()
    held = compile_graph(problem.product, c, 8)
    spilled = compile_graph(problem.product, c, 8, spill_after=0, spill_directory=tmp_path, chunk_bytes=20_000)
    assert_identical(held, spilled)
    assert isinstance(spilled.layers[-1].leaf, np.memmap) and isinstance(spilled.layers[3].memory, np.memmap)
    assert list(tmp_path.rglob("*.npy"))
    theta = np.random.default_rng(0).normal(size=c.parameter_shape)
    a, b = held.evaluate(theta, gradient="biased"), spilled.evaluate(theta, gradient="biased")
    assert a.entropy_nats == b.entropy_nats and np.array_equal(a.entropy_gradient_nats, b.entropy_gradient_nats)


@pytest.mark.parametrize("name, horizon", [("uav-ground-robot", 11), ("active-perception", 7)])
def test_the_projection_from_the_first_layers_holds_on_the_built_graph(name, horizon):
    """Projected from the layers a dry run builds (while the next is projected under 20,000 nodes), the nodes and
    the stored bytes are within [0.67, 1.5] of the built graph's; once built, the projection is the graph's nodes
    and bytes exactly."""
    problem = load_example(name)
    c = problem.controller()
    early = project_compile(problem.product, c, horizon, build_nodes=20_000)
    assert early.built < horizon + 1
    build = LayerBuild(problem.product, c, horizon)
    while not build.done:
        build.step()
    graph = SequenceGraph.from_build(build)
    done = project_build(build)
    assert (
        done.nodes == tuple(layer.n_nodes for layer in graph.layers)
        and done.graph_bytes == graph.nbytes - graph._node_sequences.nbytes
    )
    assert 0.67 <= early.total_nodes / graph.nodes <= 1.5
    assert 0.67 <= early.graph_bytes / done.graph_bytes <= 1.5
    assert early.peak_bytes > early.base_bytes + graph.nbytes / 1.5
    # seconds: once built, the CPU seconds measured per step plus one evaluation at the constant per group; from
    # the first layers, those built plus every edge ahead at the last step's seconds per edge (the step into the
    # last decision LAST_STEP_SECONDS times that), never less than what was built
    evaluation = EVALUATION_SECONDS_PER_GROUP * graph.groups
    assert done.seconds == pytest.approx(sum(build.seconds) + evaluation, rel=1e-12)
    dry = LayerBuild(problem.product, c, horizon)
    for _ in range(early.built - 1):
        dry.step()
    again = project_build(dry)
    sizes, edges_per_node = again.nodes, dry.edges_per_node
    ahead = sum(
        sizes[t] * edges_per_node * (LAST_STEP_SECONDS if t == len(sizes) - 2 else 1.0)
        for t in range(dry.t, len(sizes) - 1)
    )
    groups = sum(sizes) * dry.groups_per_node
    assert again.seconds == pytest.approx(
        sum(dry.seconds) + ahead * dry.seconds_per_edge + EVALUATION_SECONDS_PER_GROUP * groups, rel=1e-9
    )
    assert again.seconds > sum(dry.seconds) and early.seconds > 0
