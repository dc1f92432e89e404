"""EngineOptions and SamplingOptions (exact/engines/options.py): checked when made, the field named; a name is
shorthand for EngineOptions(engine=name); the same options give the same numbers as the engine called directly.

Expected numbers: the tree engine and the compiled graph called without the options (a second path to the same
arithmetic, compared to the last bit); the sampled estimator called by hand with the same seed.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from exact import EngineOptions, SamplingOptions, compile_graph, evaluate, evaluate_tree, load_example
from exact.engines.graph.compiled import compile_graph as compile_sequence_graph
from exact.engines.options import as_engine_options
from exact.engines.sampled import Sampler
from exact.errors import EnumerationTooLarge, InvalidArgument


@pytest.fixture(scope="module")
def example():
    problem = load_example("uav-ground-robot")
    controller = problem.controller(1)
    theta = np.random.default_rng(3).normal(size=controller.parameter_shape)
    return problem, controller, theta


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"engine": "fast"}, r"^engine must be one of 'merged', .*'distributed'; got 'fast'"),
        ({"max_nodes": -1}, r"^max_nodes must be a whole number >= 0; got -1"),
        ({"max_sequences": 2.5}, r"^max_sequences must be a whole number >= 0; got 2.5"),
        ({"max_memory": 0}, r"^max_memory must be a number of bytes >= 1, 'auto' or None; got 0"),
        ({"observer": "actions"}, r"^observer must be one of 'observations\+actions', 'observations'; got 'actions'"),
        ({"progress": 3}, r"^progress must be callable or None; got 3"),
        ({"workers": 2}, r"^workers and address are options of engine='distributed'; engine is 'merged'"),
        ({"engine": "distributed", "workers": 0}, r"^workers must be a whole number >= 1; got 0"),
        ({"engine": "distributed", "address": 80}, r"^address must be a string HOST:PORT or None; got 80"),
        ({"bound": 0}, r"^bound must be a whole number >= 1; got 0"),
        ({"engine": "tree", "bound": 10}, r"^bound=N is built on the merged engine's graph; engine is 'tree'"),
        ({"bound_rule": "depth"}, r"^bound_rule must be one of 'width', 'mass'; got 'depth'"),
    ],
)
def test_engine_options_refuse_a_bad_field_naming_it(fields, message):
    with pytest.raises(InvalidArgument, match=message):
        EngineOptions(**fields)


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"samples": 1}, r"^samples must be a whole number >= 2 \(standard errors need two\)"),
        ({"samples": True}, r"^samples must be a whole number >= 2"),
        ({"rng": -1}, r"^rng must be a numpy.random.Generator, a whole-number seed >= 0 or None; got -1"),
        ({"rng": "seed"}, r"^rng must be a numpy.random.Generator"),
        ({"baseline": "mean"}, r"^baseline must be one of None, 'leave-one-out'; got 'mean'"),
        ({"success_estimator": "direct"}, r"^success_estimator must be one of 'posterior', 'indicator'"),
    ],
)
def test_sampling_options_refuse_a_bad_field_naming_it(fields, message):
    with pytest.raises(InvalidArgument, match=message):
        SamplingOptions(**fields)


def test_options_are_frozen_and_a_name_is_shorthand():
    options = EngineOptions(engine="tree")
    with pytest.raises(dataclasses.FrozenInstanceError):
        options.engine = "merged"  # type: ignore[misc]
    assert as_engine_options("tree") == options and as_engine_options(options) is options
    assert EngineOptions() == as_engine_options("merged")
    with pytest.raises(InvalidArgument, match=r"^engine must be an engine's name or an EngineOptions; got None"):
        as_engine_options(None)  # type: ignore[arg-type]
    generator = np.random.default_rng(0)
    assert SamplingOptions(rng=generator).rng is generator  # used as it is, not copied


def test_the_options_reach_the_engines(example):
    """The same numbers as the engines called directly, bit for bit; the budgets and the progress report act."""
    problem, controller, theta = example
    tree = evaluate(problem.product, controller, theta, 4, engine=EngineOptions(engine="tree", max_sequences=10**5))
    direct = evaluate_tree(problem.product, controller, theta, 4)
    assert (tree.entropy_nats, tree.success_probability) == (direct.entropy_nats, direct.success_probability)
    with pytest.raises(EnumerationTooLarge):
        evaluate(problem.product, controller, theta, 4, engine=EngineOptions(engine="tree", max_sequences=10))
    layers = []
    graph = compile_graph(problem.product, controller, 4, engine=EngineOptions(progress=lambda *a: layers.append(a)))
    reference = compile_sequence_graph(problem.product, controller, 4)
    assert graph.nodes == reference.nodes
    # progress(layer, nodes) after each layer built past the root's one node: decisions 1..4 of T = 4 (observe-last)
    assert [layer for layer, _ in layers] == [1, 2, 3, 4] and 1 + sum(n for _, n in layers) == graph.nodes
    assert graph.evaluate(theta).entropy_nats == reference.evaluate(theta).entropy_nats
    with pytest.raises(EnumerationTooLarge, match="over the budget of 3"):
        compile_graph(problem.product, controller, 4, engine=EngineOptions(max_nodes=3))
    with pytest.raises(InvalidArgument, match="compile_graph compiles the merged engine's graph; engine is 'tree'"):
        compile_graph(problem.product, controller, 4, engine="tree")


def test_sampling_options_reach_the_sampler(example):
    """One fixed step on SamplingOptions(samples=200, rng=4) starts from the estimate Sampler.estimate draws with
    the same seed and settings."""
    from exact import minimize_objective

    problem, controller, theta = example
    sampling = SamplingOptions(samples=200, rng=4, baseline="leave-one-out", success_estimator="indicator")
    result = minimize_objective(
        problem.product, controller, 3, theta0=theta, method="fixed-step", options={"maxiter": 0}, sampling=sampling
    )
    by_hand = Sampler(problem.product, controller, 3).estimate(
        theta, 200, np.random.default_rng(4), baseline="leave-one-out", success_estimator="indicator"
    )
    assert result.fun == by_hand.objective and result.evaluation.success_estimator == "indicator"
