"""Certified intervals (exact.engines.bounds): lower <= H(C | Y) <= upper with P(W_T = 1) and P(C = c) exact.

Expected numbers: the brute force over state paths (exact.testing.oracles) on random models of every secret kind
(the paper's bit, a categorical secret, an initial-state secret) under both conventions; the compiled graph
(exact.engines.graph.compiled) where the brute force is too slow; central finite differences for the gradient of
the upper bound.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from exact import EngineOptions, evaluate, load_example
from exact.engines.bounds.build import compile_bounded
from exact.engines.bounds.cut import nested_levels
from exact.engines.bounds.reads import initial_secret_lumps
from exact.engines.tree import estimate_sequences
from exact.errors import InvalidArgument
from exact.testing.oracles import brute_force
from exact.testing.strategies import evaluation_cases, initial_secret_cases, parameters, secret_partitions

TOL = 1e-12
KINDS = ("bit", "categorical", "initial")
BOUNDS = (1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 100)  # 7, 9, 11: off the nested series


@st.composite
def secret_cases(draw, max_horizon: int = 3, max_sequences: int = 3000, kind: str | None = None):
    """(product, controller, theta, horizon, kind) for kind = the bit, a categorical secret or an initial-state
    secret (drawn unless given), under either convention."""
    kind = kind or draw(st.sampled_from(KINDS))
    if kind == "initial":
        _, _, _, product, controller, theta, horizon = draw(initial_secret_cases(max_horizon=max_horizon))
    else:
        case = draw(evaluation_cases(max_horizon=max_horizon, max_sequences=max_sequences))
        product, controller, theta, horizon = case.product, case.controller, case.theta, case.horizon
        if kind == "categorical":
            product = product.with_secret(draw(secret_partitions(product)))
    while (
        horizon > product.convention.least_horizon
        and estimate_sequences(product, controller, theta, horizon)[0] > max_sequences
    ):
        horizon -= 1
    return product, controller, theta, horizon, kind


def check_contains(ev, want, tol: float = TOL) -> None:
    assert ev.entropy_nats_lower <= want.entropy_nats + tol
    assert want.entropy_nats <= ev.entropy_nats_upper + tol
    assert ev.success_probability == pytest.approx(want.success_probability, abs=tol)
    np.testing.assert_allclose(ev.class_probabilities, want.class_probabilities, rtol=0, atol=tol)
    assert ev.total_probability == pytest.approx(1.0, abs=tol)


@settings(max_examples=60)
@given(secret_cases())
def test_interval_contains_the_brute_force_for_every_bound(case):
    """lower <= exact <= upper and P, P(C = c) exact for every N; the width never grows with N; nothing cut (and
    the exact value) once N is at least every layer's size."""
    product, controller, theta, horizon, kind = case
    want = brute_force(product, controller, theta, horizon)
    widths = []
    for bound in BOUNDS:
        ev = compile_bounded(product, controller, horizon, bound, theta=theta).evaluate(theta)
        check_contains(ev, want)
        assert ev.residual_mass >= 0
        widths.append(ev.entropy_nats_upper - ev.entropy_nats_lower)
        assert widths[-1] >= -TOL
    assert all(b <= a + TOL for a, b in zip(widths, widths[1:], strict=False)), widths
    full = compile_bounded(product, controller, horizon, 10**6, theta=theta).evaluate(theta)
    assert full.exact and full.residual_mass == 0 and full.cut_nodes == 0
    assert full.entropy_nats_lower == full.entropy_nats_upper
    assert full.entropy_nats_lower == pytest.approx(want.entropy_nats, abs=TOL)


@settings(max_examples=40)
@given(secret_cases(), st.data())
def test_the_cut_chosen_at_one_theta_bounds_every_theta(case, data):
    """The cut set is fixed at compile time; the interval holds at another theta too."""
    product, controller, theta, horizon, kind = case
    other = data.draw(parameters(controller))
    want = brute_force(product, controller, other, horizon)
    for bound in (1, 2, 4):
        graph = compile_bounded(product, controller, horizon, bound, theta=theta)
        check_contains(graph.evaluate(other), want)


def test_equality_when_every_layer_fits_off_the_nested_series():
    """N = 7 is not a nested level (6 is): when every layer has at most 7 nodes nothing is cut."""
    assert nested_levels(7)[-1] == 6 and nested_levels(20_000)[-1] == 20_000 and nested_levels(2_000)[-1] == 2_000
    problem = load_example("uav-ground-robot")
    controller = problem.controller(1)
    theta = controller.zero_parameters()
    for horizon in range(2, 8):  # the first horizon whose largest cut-able layer is off the series
        graph = compile_bounded(problem.product, controller, horizon, 10**6, theta=theta)
        widest = max(layer.n_nodes for layer in graph.layers[1:-1])  # the last decision is never cut
        if nested_levels(widest)[-1] != widest:
            break
    assert nested_levels(widest)[-1] < widest
    want = evaluate(problem.product, controller, theta, horizon)
    ev = compile_bounded(problem.product, controller, horizon, widest, theta=theta).evaluate(theta)
    assert ev.exact and ev.entropy_nats_lower == ev.entropy_nats_upper
    assert ev.entropy_nats_lower == pytest.approx(want.entropy_nats, abs=TOL)
    assert not compile_bounded(problem.product, controller, horizon, widest - 1, theta=theta).exact


@pytest.mark.parametrize("rule", ["width", "mass"])
def test_paper_example_at_twelve_with_two_thousand_nodes(rule):
    problem = load_example("uav-ground-robot")
    controller = problem.controller(2)
    theta = np.random.default_rng(3).normal(size=controller.parameter_shape)
    want = evaluate(problem.product, controller, theta, 12)
    ev = compile_bounded(problem.product, controller, 12, 2000, theta=theta, rule=rule).evaluate(theta)
    assert not ev.exact and ev.nodes < want.nodes
    check_contains(ev, want, tol=1e-11)
    assert 0 < ev.width < 0.5  # measured 0.26 (width rule), docs/bounds.md


def test_the_grid_has_an_initial_secret_lower_bound():
    """The grid's product states (type, cell) move and emit alike for every type: the lumps are the cells, and the
    lower term H(C | r, z_t) is positive where the posterior over (type, cell) is not a product."""
    problem = load_example("active-perception")
    lumps = initial_secret_lumps(problem.product)
    assert lumps is not None and lumps.max() + 1 == 32
    assert initial_secret_lumps(load_example("uav-ground-robot").product) is None
    controller = problem.controller(2)
    theta = controller.zero_parameters()
    want = evaluate(problem.product, controller, theta, 5)
    graph = compile_bounded(problem.product, controller, 5, 100, theta=theta)
    assert all(cut.beliefs is None for cut in graph.cuts)  # no task and a fixed class: per-unit terms stored
    ev = graph.evaluate(theta)
    check_contains(ev, want)
    assert ev.residual_mass > 0.1 and ev.entropy_nats_lower > want.entropy_nats - 0.5 * ev.residual_mass
    other = np.random.default_rng(8).normal(size=controller.parameter_shape)  # the same cut at another theta
    check_contains(graph.evaluate(other), evaluate(problem.product, controller, other, 5))


@settings(max_examples=25)
@given(secret_cases(max_horizon=3))
def test_gradient_of_the_upper_bound_by_finite_differences(case):
    product, controller, theta, horizon, kind = case
    graph = compile_bounded(product, controller, horizon, 2, theta=theta)
    ev = graph.evaluate(theta, alpha=0.7, gradient=True)
    grad = ev.objective_gradient_upper
    h = 1e-6
    numeric = np.zeros_like(theta)
    for index in np.ndindex(theta.shape):
        up, down = theta.copy(), theta.copy()
        up[index] += h
        down[index] -= h
        numeric[index] = (
            graph.evaluate(up, alpha=0.7).objective_upper - graph.evaluate(down, alpha=0.7).objective_upper
        ) / (2 * h)
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-7)


def test_bad_arguments_are_refused_by_name():
    problem = load_example("uav-ground-robot")
    controller = problem.controller(1)
    with pytest.raises(InvalidArgument, match="bound"):
        compile_bounded(problem.product, controller, 3, 0)
    with pytest.raises(InvalidArgument, match="rule"):
        compile_bounded(problem.product, controller, 3, 10, rule="lightest")


def test_evaluate_and_compile_graph_dispatch_to_the_bounded_graph():
    from exact import BoundedGraph, compile_graph

    problem = load_example("uav-ground-robot")
    controller = problem.controller(2)
    theta = np.random.default_rng(5).normal(size=controller.parameter_shape)
    direct = compile_bounded(problem.product, controller, 7, 200, theta=theta).evaluate(theta, alpha=0.5)
    via = evaluate(problem.product, controller, theta, 7, alpha=0.5, engine=EngineOptions(bound=200))
    assert via == direct  # one process: the same numbers bit for bit
    graph = compile_graph(problem.product, controller, 7, engine=EngineOptions(bound=200), theta=theta)
    assert isinstance(graph, BoundedGraph) and graph.evaluate(theta, alpha=0.5) == direct
    with pytest.raises(InvalidArgument, match="theta chooses the cut"):
        compile_graph(problem.product, controller, 7, theta=theta)
    with pytest.raises(InvalidArgument, match="merged engine"):
        evaluate(problem.product, controller, theta, 7, engine=EngineOptions(engine="tree", bound=200))
    with pytest.raises(InvalidArgument, match="observer without actions"):
        evaluate(problem.product, controller, theta, 7, engine=EngineOptions(bound=200, observer="observations"))


def test_cli_evaluate_bound_and_bound_width(run_json):
    out = run_json("evaluate", "--horizon", 8, "--memory", 2, "--bound", 500, "--json")
    want = evaluate(
        load_example("uav-ground-robot").product, load_example("uav-ground-robot").controller(2), np.zeros((57, 3)), 8
    )
    assert out["entropy_bits_lower"] <= want.entropy_bits + TOL <= out["entropy_bits_upper"] + 2 * TOL
    assert out["success_probability"] == pytest.approx(want.success_probability, abs=TOL)
    assert out["exact"] is False and out["residual_mass"] > 0 and out["kept_per_layer"] == 500
    found = run_json(
        "evaluate", "--example", "active-perception", "--horizon", 6, "--bound", 100, "--bound-width", 1e-3, "--json"
    )
    widths = [step["width"] for step in found["width_steps"]]
    assert found["width_reached"] and found["width"] <= 1e-3 < widths[0]
    assert widths == sorted(widths, reverse=True)
    exact_out = run_json("evaluate", "--horizon", 3, "--bound", 10**6, "--json")
    assert exact_out["exact"] and exact_out["entropy_bits_lower"] == exact_out["entropy_bits_upper"]


def test_cli_refuses_the_bound_where_it_does_not_apply(capsys):
    from exact.cli import main

    assert main(["evaluate", "--horizon", "4", "--bound", "10", "--observer", "observations"]) != 0
    assert "observer without actions" in capsys.readouterr().err
    assert main(["evaluate", "--horizon", "4", "--bound-rule", "mass"]) != 0
    assert "--bound-rule needs --bound" in capsys.readouterr().err
    assert main(["optimize", "--horizon", "4", "--bound", "10", "--method", "BFGS"]) != 0
    assert "L-BFGS-B" in capsys.readouterr().err


def test_optimize_bound_lowers_the_certified_objective(run_json, tmp_path):
    """optimize --bound: the final interval contains the exact value at the final theta (the compiled graph), the
    descent lowered the upper bound from theta_0, and the sampled estimate is reported."""
    out = run_json(
        "optimize", "--horizon", 7, "--memory", 1, "--bound", 50, "--samples", 500, "--json", "--out", tmp_path
    )
    problem = load_example("uav-ground-robot")
    theta = np.load(tmp_path / "theta.npy")
    want = evaluate(problem.product, problem.controller(1), theta, 7)
    assert out["entropy_bits_lower"] <= want.entropy_bits + TOL <= out["entropy_bits_upper"] + 2 * TOL
    assert out["history"][-1]["objective_upper"] < out["history"][0]["objective_upper"] - 0.05
    assert out["rounds"] == 3 and {row["round"] for row in out["history"]} == {0, 1, 2}
    assert out["sampled"]["samples"] == 500 and out["sampled"]["entropy_bits_se"] > 0


@pytest.mark.parametrize("kind", KINDS)
@settings(max_examples=6)
@given(data=st.data(), seed=st.integers(0, 2**16))
def test_sampled_band_overlaps_the_interval_where_exact_is_refused(kind, data, seed):
    """At a horizon where the exact graph is refused (a budget of 300 nodes), the sampled estimate's +-5 SE band
    overlaps the certified interval and its P(W_T = 1) is within 5 SE of the exact one."""
    from hypothesis import assume

    from exact import EnumerationTooLarge, estimate

    product, controller, theta, first, _ = data.draw(secret_cases(max_horizon=2, max_sequences=400, kind=kind))
    for horizon in range(first, 14):
        try:
            evaluate(product, controller, theta, horizon, engine=EngineOptions(max_nodes=300))
        except EnumerationTooLarge:
            break
    else:
        assume(False)  # a model whose graph stays small at every horizon (nothing beyond the exact reach)
    ev = compile_bounded(product, controller, horizon, 20, theta=theta).evaluate(theta)
    assert not ev.exact
    est = estimate(product, controller, theta, horizon, samples=2000, rng=seed)
    band = 5 * est.entropy_nats_se + 1e-12
    assert est.entropy_nats - band <= ev.entropy_nats_upper and ev.entropy_nats_lower <= est.entropy_nats + band
    assert abs(est.success_probability - ev.success_probability) <= 5 * est.success_probability_se + 1e-12


@settings(max_examples=30)
@given(secret_cases())
def test_deeper_lower_terms_stay_below_the_brute_force(case):
    """The end-secret lower terms solve the last d decisions exactly from each state (d up to 4): still valid, and
    with the cut fixed the lower bound only rises with d (each depth adds a valid term, the max is taken)."""
    product, controller, theta, horizon, kind = case
    want = brute_force(product, controller, theta, horizon)
    graph = compile_bounded(product, controller, horizon, 2, theta=theta, lower_depth=0)
    lowers = []
    for depth in (0, 1, 2, 4):
        graph.lower_depth = depth  # the same cut, deeper lower terms
        ev = graph.evaluate(theta)
        check_contains(ev, want)
        lowers.append(ev.entropy_nats_lower)
        check_contains(
            compile_bounded(product, controller, horizon, 2, theta=theta, lower_depth=depth).evaluate(theta), want
        )
    assert all(b >= a - TOL for a, b in zip(lowers, lowers[1:], strict=False)), lowers


def test_grid_under_an_optimised_controller_is_certified_where_the_value_pass_reaches():
    """The authors' grid at T = 8 under the controller optimize finds at T = 6 (K = 2, from 0): with N = 2,000 the
    interval is narrower than 1e-9 and contains the exact value of the value-only pass (exact.engines.graph.forward)."""
    from exact.optimize.minimize import minimize_objective

    problem = load_example("active-perception")
    controller = problem.controller(2)
    theta = minimize_objective(problem.product, controller, 6, alpha=problem.alpha).x
    want = evaluate(problem.product, controller, theta, 8, gradient=False)
    ev = compile_bounded(problem.product, controller, 8, 2000, theta=theta).evaluate(theta)
    assert ev.residual_mass > 0.3 and ev.width < 1e-9
    assert ev.entropy_nats_lower <= want.entropy_nats + 1e-12 and want.entropy_nats <= ev.entropy_nats_upper + 1e-12
