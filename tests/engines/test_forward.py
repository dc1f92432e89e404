"""The value-only pass (exact.engines.graph.forward) against the compiled graph's evaluate and the brute-force
oracle; the CLI's --no-gradient and --dry-run."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings

from exact import compile_graph, evaluate
from exact.cli import main
from exact.engines.graph.forward import evaluate_values
from exact.examples import load_example
from exact.model.tabular import TabularController
from exact.testing.strategies import evaluation_cases


def assert_values(got, want, tol=1e-12):
    assert got.entropy_nats == pytest.approx(want.entropy_nats, abs=tol)
    assert got.success_probability == pytest.approx(want.success_probability, abs=tol)
    assert got.secret_probability == pytest.approx(want.secret_probability, abs=tol)
    assert got.total_probability == pytest.approx(want.total_probability, abs=tol)
    assert np.allclose(got.class_probabilities, want.class_probabilities, atol=tol, rtol=0)
    assert got.objective == pytest.approx(want.objective, abs=tol)


@settings(max_examples=40, deadline=None)
@given(evaluation_cases(max_horizon=4, max_sequences=3000))
def test_the_value_pass_equals_the_graph_on_random_models(case):
    product, controller, theta, horizon, _ = case
    want = compile_graph(product, controller, horizon).evaluate(theta, alpha=0.7)
    assert_values(evaluate_values(product, controller, theta, horizon, alpha=0.7, chunk_bytes=500), want)


@pytest.mark.parametrize("name, horizon", [("uav-ground-robot", 8), ("active-perception", 6)])
def test_the_value_pass_equals_the_graph_on_the_examples_with_a_tabular_policy(name, horizon):
    """At a random theta and at its tabular controller (zeros in the table: pruned by the value pass, kept with no
    mass by the graph)."""
    problem = load_example(name)
    c = problem.controller()
    theta = np.random.default_rng(5).normal(0, 2, c.parameter_shape)
    graph = compile_graph(problem.product, c, horizon)
    assert_values(evaluate(problem.product, c, theta, horizon, gradient=False), graph.evaluate(theta))
    table = c.action_probabilities(theta)
    table[table < 0.2] = 0
    table /= table.sum(axis=1, keepdims=True)
    tabular = TabularController(structure=c, probabilities=table.tolist())
    zero = tabular.zero_parameters()
    assert_values(
        evaluate_values(problem.product, tabular, zero, horizon), graph.with_controller(tabular).evaluate(zero)
    )


def test_the_cli_prints_values_without_gradients_and_a_dry_run(capsys):
    assert main(["evaluate", "--example", "uav-ground-robot", "--horizon", "6", "--no-gradient", "--json"]) == 0
    values = json.loads(capsys.readouterr().out)
    assert main(["evaluate", "--example", "uav-ground-robot", "--horizon", "6", "--json"]) == 0
    full = json.loads(capsys.readouterr().out)
    assert values["entropy_bits"] == pytest.approx(full["entropy_bits"], abs=1e-12)
    assert values["gradient"] == "none" and "entropy_gradient" not in values
    assert main(["evaluate", "--example", "uav-ground-robot", "--horizon", "9", "--dry-run", "--json"]) == 0
    dry = json.loads(capsys.readouterr().out)
    nodes = compile_graph(
        load_example("uav-ground-robot").product, load_example("uav-ground-robot").controller(), 9
    ).nodes
    assert 0.67 <= dry["projected_nodes"] / nodes <= 1.5
    assert dry["projected_peak_bytes"] > 0 and dry["projected_seconds"] > 0


def test_a_policy_file_on_the_command_line_takes_the_value_only_pass(tmp_path, capsys):
    """evaluate --policy runs the value-only pass by itself (engine "value", no gradients) and its numbers equal the
    compiled graph's evaluate (value and both gradients) of the same table to 1e-12."""
    from exact.io.policy_file import memory_label, policy_from_dict

    problem = load_example("uav-ground-robot")
    c = problem.controller(1)
    rows = {
        "(0)": {"a": 0.5, "b": 0.25, "c": 0.25},
        "(3)": {"a": 1},
        "(n)": {"b": 0.1, "c": 0.9},
        "*": {"a": 0.2, "b": 0.3, "c": 0.5},
    }
    path = tmp_path / "policy.json"
    path.write_text(json.dumps(rows))
    assert {"(0)", "(3)", "(n)"} <= {memory_label(n) for n in c.memory_names}
    assert (
        main(
            [
                "evaluate",
                "--example",
                "uav-ground-robot",
                "--memory",
                "1",
                "--horizon",
                "7",
                "--policy",
                str(path),
                "--json",
            ]
        )
        == 0
    )
    payload = json.loads(capsys.readouterr().out)
    assert payload["engine"] == "value" and payload["gradient"] == "none" and "entropy_gradient" not in payload
    table = policy_from_dict(rows, c)
    zero = table.zero_parameters()
    want = compile_graph(problem.product, c, 7).with_controller(table).evaluate(zero)
    assert want.engine == "merged" and want.entropy_gradient_nats is not None
    for key in ("entropy_bits", "success_probability", "secret_probability", "total_probability", "objective"):
        assert payload[key] == pytest.approx(getattr(want, key), abs=1e-12)


def test_the_value_pass_is_refused_over_its_memory_budget_by_its_projection():
    """A budget below the projected peak refuses the pass with the projection and the way out; the projection
    (nodes per merged decision, peak bytes) of the first layers holds against the measured run."""
    from exact.engines.graph.forward import ValuePass, project_value_pass, project_values
    from exact.errors import EnumerationTooLarge

    problem = load_example("uav-ground-robot")
    c = problem.controller()
    theta = c.zero_parameters()
    with pytest.raises(
        EnumerationTooLarge, match="value-only pass at horizon 11 would need about .* over the memory budget of 1 MB"
    ):
        evaluate_values(problem.product, c, theta, 11, max_memory=2**20)
    grid = load_example("active-perception")
    c = grid.controller(2)
    theta = c.zero_parameters()
    run = ValuePass(grid.product, c, theta, 8)
    while not run.done:
        run.step()
    measured = project_values(run)
    assert measured.nodes == tuple(run.sizes) and measured.built == len(run.sizes)
    assert measured.seconds == pytest.approx(sum(run.seconds))
    early = project_value_pass(grid.product, c, theta, 8, build_nodes=15_000)
    assert early.built < len(run.sizes)
    assert early.nodes[: early.built] == measured.nodes[: early.built]
    assert 0.67 <= early.total_nodes / measured.total_nodes <= 1.5
    assert 0.67 <= early.own_bytes / measured.own_bytes <= 1.5
    assert early.seconds > sum(run.seconds[: early.built - 1])
