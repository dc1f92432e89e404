"""The per-call engines (exact.engines.percall): observers that do not see the actions and controllers on the product
state, where the observer's beliefs depend on theta.

Expected numbers: the brute-force oracle over state paths (exact.testing.oracles.brute_force), which sums over the
hidden action sequences and multiplies psi(a | x) or psi(a | v) entry by entry; central finite differences of the
engine's own values; the compiled graph in the paper's setting; for a deterministic controller, the other observer
mode (the actions are a function of the observations, so hiding them changes nothing).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from exact import EngineOptions, evaluate
from exact.engines.graph.compiled import compile_graph
from exact.errors import InvalidArgument
from exact.examples import load_example
from exact.model.controllers import last_observations_controller, state_controller
from exact.model.tabular import TabularController
from exact.optimize.minimize import minimize_objective
from exact.testing import check_gradient
from exact.testing.oracles import assert_same_values, brute_force
from exact.testing.strategies import evaluation_cases, parameters, secret_partitions

TOL = dict(rtol=0.0, atol=1e-12)
OBSERVERS = ("observations+actions", "observations")


@st.composite
def per_call_cases(draw):
    """An evaluation case, its secret made categorical half the time, an observer, and either its finite-state
    controller or a state controller."""
    case = draw(evaluation_cases(max_horizon=3, max_sequences=400))
    product = case.product
    if draw(st.booleans()):
        product = product.with_secret(draw(secret_partitions(product, max_classes=3)))
    controller, theta = case.controller, case.theta
    if draw(st.booleans()):
        controller = state_controller(product)
        theta = draw(parameters(controller))
    return product, controller, theta, case.horizon, draw(st.sampled_from(OBSERVERS))


@settings(max_examples=40)
@given(per_call_cases())
def test_per_call_engines_equal_brute_force(case):
    product, controller, theta, horizon, observer = case
    want = brute_force(product, controller, theta, horizon, observer=observer)
    for engine in ("per-call", "per-call-tree"):
        got = evaluate(product, controller, theta, horizon, engine=EngineOptions(engine=engine, observer=observer))
        assert_same_values(got, want)
        assert got.observer == observer


@settings(max_examples=15)
@given(per_call_cases())
def test_per_call_gradients_equal_finite_differences(case):
    """The gradient through the posterior (hidden actions, state controllers) against central differences."""
    product, controller, theta, horizon, observer = case
    got = evaluate(product, controller, theta, horizon, engine=EngineOptions(engine="per-call", observer=observer))

    def value(which):
        return lambda th: getattr(
            evaluate(product, controller, th, horizon, engine=EngineOptions(engine="per-call", observer=observer)),
            which,
        )

    for which, gradient in (("entropy_nats", got.entropy_gradient_nats), ("success_probability", got.success_gradient)):
        error, _ = check_gradient(value(which), gradient, theta)
        assert error < 1e-5, which


@settings(max_examples=40)
@given(evaluation_cases(max_horizon=3, max_sequences=400))
def test_per_call_engine_equals_the_compiled_graph_in_the_papers_setting(case):
    got = evaluate(case.product, case.controller, case.theta, case.horizon, engine="per-call")
    want = evaluate(case.product, case.controller, case.theta, case.horizon, engine="merged")
    assert_same_values(got, want)


@settings(max_examples=40)
@given(st.data())
def test_deterministic_controller_gives_the_same_entropy_in_both_observer_modes(data):
    """A deterministic controller's actions are a function of the observations (its memory), so the observer learns
    nothing more from them: H is the same whether it sees them or not."""
    case = data.draw(evaluation_cases(max_horizon=3, max_sequences=400))
    controller = case.controller
    rows = []
    for _ in range(controller.n_memory):
        row = [0] * len(controller.actions)
        row[data.draw(st.integers(0, len(row) - 1))] = 1
        rows.append(row)
    if getattr(controller, "action_mask", None) is not None:
        return
    table = TabularController(controller, rows)
    hidden, seen = (
        evaluate(
            case.product,
            table,
            table.zero_parameters(),
            case.horizon,
            engine=EngineOptions(engine="per-call", observer=observer),
        )
        for observer in ("observations", "observations+actions")
    )
    compiled = evaluate(case.product, table, table.zero_parameters(), case.horizon, engine="merged")
    np.testing.assert_allclose(hidden.entropy_nats, seen.entropy_nats, **TOL)
    np.testing.assert_allclose(hidden.entropy_nats, compiled.entropy_nats, **TOL)


def test_memoryless_controller_with_hidden_actions_equals_the_sum_over_hidden_actions():
    """K = 0 (the controller ignores its memory) on the paper's example, observer without actions, T = 2: the
    brute force sums over every hidden action sequence."""
    problem = load_example("uav-ground-robot")
    controller = last_observations_controller(problem.product.observations, problem.controller_actions, 0)
    theta = np.array([[0.3, -0.2, 0.5]])
    want = brute_force(problem.product, controller, theta, 2, observer="observations")
    for engine in ("per-call", "per-call-tree"):
        assert_same_values(
            evaluate(
                problem.product, controller, theta, 2, engine=EngineOptions(engine=engine, observer="observations")
            ),
            want,
        )
    seen = evaluate(problem.product, controller, theta, 2)
    assert want.entropy_nats >= seen.entropy_nats - 1e-12  # the observer without actions knows less


@pytest.mark.parametrize("engine", ["merged", "tree"])
def test_theta_independent_engines_refuse_theta_dependent_beliefs(engine):
    problem = load_example("uav-ground-robot")
    controller = problem.controller(memory=1)
    theta = controller.zero_parameters()
    with pytest.raises(
        InvalidArgument,
        match=f"engine='{engine}' needs beliefs that do not depend on theta, but "
        "the actions are hidden from the observer",
    ):
        evaluate(problem.product, controller, theta, 2, engine=EngineOptions(engine=engine, observer="observations"))
    states = state_controller(problem.product, problem.controller_actions)
    with pytest.raises(InvalidArgument, match="the controller acts on the product state"):
        evaluate(problem.product, states, states.zero_parameters(), 2, engine=engine)
    with pytest.raises(InvalidArgument, match="StateController"):
        compile_graph(problem.product, states, 2)
    with pytest.raises(InvalidArgument, match="observer must be one of"):
        evaluate(problem.product, controller, theta, 2, engine=EngineOptions(engine="per-call", observer="actions"))


@pytest.mark.parametrize("setting", ["hidden actions", "state controller"])
def test_optimizer_runs_on_the_per_call_engine(setting):
    """minimize_objective with engine='per-call' descends where no graph can be compiled: L-BFGS-B lowers the
    objective from theta = 0, and its reported value is the engine's at the returned theta."""
    problem = load_example("uav-ground-robot")
    if setting == "hidden actions":
        controller, observer = problem.controller(memory=1), "observations"
    else:
        controller, observer = state_controller(problem.product, problem.controller_actions), "observations+actions"
    start = evaluate(
        problem.product,
        controller,
        controller.zero_parameters(),
        2,
        engine=EngineOptions(engine="per-call", observer=observer),
    )
    with pytest.raises(InvalidArgument, match="use engine='per-call'"):
        minimize_objective(problem.product, controller, 2, engine=EngineOptions(observer=observer))
    result = minimize_objective(
        problem.product,
        controller,
        2,
        method="L-BFGS-B",
        engine=EngineOptions(engine="per-call", observer=observer),
        options={"maxiter": 15},
    )
    assert result.fun < start.objective - 1e-3
    final = evaluate(
        problem.product, controller, result.x, 2, engine=EngineOptions(engine="per-call", observer=observer)
    )
    assert final.objective == pytest.approx(result.fun, abs=1e-12)


def test_constrained_optimizers_run_on_the_per_call_engine():
    """minimize_entropy / maximize_success take the observer too: with the actions hidden, min H s.t. P >= p ends
    feasible (re-evaluated by the engine at the returned theta) below the uniform start's H, and max P never ends
    below the start's P; without engine='per-call' the setting is refused, never evaluated as the paper's."""
    from exact.optimize.constrained import maximize_success, minimize_entropy

    problem = load_example("uav-ground-robot")
    controller, observer = problem.controller(memory=1), "observations"
    start = evaluate(
        problem.product,
        controller,
        controller.zero_parameters(),
        4,
        engine=EngineOptions(engine="per-call", observer=observer),
    )
    with pytest.raises(InvalidArgument, match="use engine='per-call'"):
        minimize_entropy(problem.product, controller, 4, min_success=0.1, engine=EngineOptions(observer=observer))
    level = start.success_probability / 2
    low = minimize_entropy(
        problem.product,
        controller,
        4,
        min_success=level,
        engine=EngineOptions(engine="per-call", observer=observer),
        options={"maxiter": 30},
    )
    final = evaluate(problem.product, controller, low.x, 4, engine=EngineOptions(engine="per-call", observer=observer))
    assert final.success_probability >= level - 1e-6 and final.entropy_bits < start.entropy_bits - 1e-3
    assert final.entropy_bits == pytest.approx(low.fun, abs=1e-12)
    high = maximize_success(
        problem.product,
        controller,
        4,
        engine=EngineOptions(engine="per-call", observer=observer),
        options={"maxiter": 15},
    )
    assert high.success_probability >= start.success_probability - 1e-12
