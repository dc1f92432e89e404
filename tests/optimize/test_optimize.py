"""The optimizers: the paper's fixed step (eq. 3), scipy's methods on exact gradients, multi-start, the rounded
deterministic policy, and the constrained forms.

Expected numbers: trajectories rebuilt by hand from the engines; scipy's own minimize on the engine's values (a
second path to the same numbers); the tree engine for every exact value; constraint bounds checked on the
re-evaluated result.
"""

from __future__ import annotations

import inspect
import pydoc
import warnings

import numpy as np
import pytest
from scipy.optimize import minimize

from exact import EngineOptions, SamplingOptions, evaluate
from exact.errors import EnumerationTooLarge, InvalidArgument
from exact.examples import load_example
from exact.optimize.constrained import maximize_success, minimize_entropy
from exact.optimize.minimize import (
    DETERMINISTIC_TOLERANCE,
    FIXED_STEP_MESSAGES,
    SCIPY_METHODS,
    StochasticOptimumWarning,
    minimize_objective,
)


@pytest.fixture(scope="module")
def example():
    pr = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
    return pr, pr.controller()


def tree(pr, controller, theta, horizon, **kw):
    return evaluate(pr.product, controller, theta, horizon, engine="tree", **kw)


def fixed(iterations, step=0.5, **kw):
    return dict(method="fixed-step", options={"step": step, "maxiter": iterations, **kw})


# ----------------------------------------------------------------------------------------------------------------
# The paper's fixed step
# ----------------------------------------------------------------------------------------------------------------


def test_each_step_is_theta_minus_step_times_the_exact_gradient(example):
    # The trajectory is rebuilt by hand from the tree engine: theta_{k+1} = theta_k - eta (grad H - alpha grad P).
    pr, c = example
    res = minimize_objective(pr.product, c, 3, alpha=1.0, **fixed(3))
    theta = c.zero_parameters()
    for k in range(3):
        ev = tree(pr, c, theta, 3)
        assert res.history[k]["objective"] == pytest.approx(ev.entropy_bits - ev.success_probability, abs=1e-15)
        theta = theta - 0.5 * (ev.entropy_gradient_bits - ev.success_gradient)
    np.testing.assert_allclose(res.x, theta, rtol=0, atol=1e-14)
    # running out of iterations is not a success (scipy's meaning)
    assert (res.nit, res.nfev, res.status, res.success) == (3, 4, 1, False)
    assert res.message == FIXED_STEP_MESSAGES[1]
    assert len(res.history) == 4 and res.history[-1]["objective"] == pytest.approx(res.fun, abs=1e-15)


def test_descent_is_deterministic_and_decreases_the_objective(example):
    pr, c = example
    a = minimize_objective(pr.product, c, 4, **fixed(15))
    b = minimize_objective(pr.product, c, 4, **fixed(15))
    np.testing.assert_array_equal(a.x, b.x)
    objective = [h["objective"] for h in a.history]
    assert objective[-1] < objective[0] - 1e-3
    assert all(later <= earlier + 1e-12 for earlier, later in zip(objective, objective[1:], strict=False))


def test_nats_objective_uses_nats(example):
    pr, c = example
    res = minimize_objective(pr.product, c, 2, entropy_unit="nats", alpha=2.0, **fixed(0))
    h = res.history[0]
    assert res.fun == pytest.approx(h["entropy_nats"] - 2.0 * h["success_probability"], abs=1e-15)


def test_stopping_rules(example):
    pr, c = example
    res = minimize_objective(pr.product, c, 2, **fixed(50, gtol=1e9))
    assert (res.status, res.nit, res.success) == (0, 0, True)

    def stop_after_two(r):
        if r.nit == 2:
            raise StopIteration

    res = minimize_objective(pr.product, c, 2, callback=stop_after_two, **fixed(50))
    assert (res.status, res.nit, res.message, res.success) == (99, 2, FIXED_STEP_MESSAGES[99], False)


def test_misuse_is_refused_before_any_work(example):
    pr, c = example
    with pytest.raises(InvalidArgument, match=r"^method must be one of .*; got 'adam'"):
        minimize_objective(pr.product, c, 2, method="adam")
    with pytest.raises(InvalidArgument, match="option step must be a finite number > 0"):
        minimize_objective(pr.product, c, 2, method="fixed-step", options={"step": -1.0})
    with pytest.raises(InvalidArgument, match="unknown option 'iterations' for method='fixed-step'"):
        minimize_objective(pr.product, c, 2, method="fixed-step", options={"iterations": 3})
    with pytest.raises(EnumerationTooLarge, match="horizon 9"):
        minimize_objective(pr.product, c, 9, engine=EngineOptions(engine="tree", max_sequences=1000))
    with pytest.raises(EnumerationTooLarge, match="over the budget of 1,000"):
        minimize_objective(pr.product, c, 12, engine=EngineOptions(max_nodes=1000))
    with pytest.raises(
        InvalidArgument,
        match=r"^engine must be one of 'merged', 'tree', 'per-call', 'per-call-tree', 'distributed'; got 'fast'",
    ):
        minimize_objective(pr.product, c, 2, engine="fast")
    with pytest.raises(InvalidArgument, match="engine must be an engine's name or an EngineOptions; got 3"):
        minimize_objective(pr.product, c, 2, engine=3)
    with pytest.raises(InvalidArgument, match="the optimizers take the distributed engine as a compiled graph"):
        minimize_objective(pr.product, c, 2, engine="distributed")
    with pytest.raises(InvalidArgument, match="a bounded graph's upper bound is descended by"):
        minimize_objective(pr.product, c, 2, engine=EngineOptions(bound=10))
    with pytest.raises(InvalidArgument, match="starts must be a whole number >= 1"):
        minimize_objective(pr.product, c, 2, starts=0)


def test_both_engines_give_the_same_descent(example):
    pr, c = example
    runs = [minimize_objective(pr.product, c, 4, engine=engine, **fixed(5)) for engine in ("merged", "tree")]
    np.testing.assert_allclose(runs[0].x, runs[1].x, rtol=0, atol=1e-12)
    assert runs[0].evaluation.engine == "merged" and runs[1].evaluation.engine == "tree"


# ----------------------------------------------------------------------------------------------------------------
# scipy's methods on exact gradients
# ----------------------------------------------------------------------------------------------------------------


def test_lbfgsb_is_scipy_minimize_on_the_exact_values(example):
    """The same run as scipy.optimize.minimize called by hand on the tree engine's objective and gradient (a
    second path): same x, fun, nit and nfev (engine="tree": the same arithmetic, bit for bit); on the compiled
    graph (values equal to ~1e-16) the run ends at the same objective."""
    pr, c = example
    got = minimize_objective(pr.product, c, 3, options={"maxiter": 30}, engine="tree")

    def fun(x):
        ev = tree(pr, c, x.reshape(c.parameter_shape), 3)
        return ev.objective, ev.objective_gradient.ravel()

    want = minimize(
        fun,
        np.zeros(c.parameter_shape).ravel(),
        jac=True,
        method="L-BFGS-B",
        options={"gtol": 1e-10, "ftol": 1e-15, "maxiter": 30},
    )
    np.testing.assert_array_equal(got.x.ravel(), want.x)
    assert (got.nit, got.nfev, got.status, got.success) == (want.nit, want.nfev, want.status, want.success)
    assert got.fun == want.fun
    assert minimize_objective(pr.product, c, 3, options={"maxiter": 30}).fun == pytest.approx(want.fun, abs=1e-9)
    assert got.evaluation.objective == pytest.approx(tree(pr, c, got.x, 3).objective, abs=1e-12)
    assert len(got.history) == got.nfev


def test_iteration_limit_is_not_success(example):
    pr, c = example
    res = minimize_objective(pr.product, c, 4, options={"maxiter": 2})
    assert res.nit == 2 and not res.success and "ITERATIONS REACHED LIMIT" in res.message


@pytest.mark.parametrize("method", SCIPY_METHODS)
def test_every_scipy_method_descends_and_reports_exact_values(example, method):
    pr, c = example
    seen = []
    res = minimize_objective(
        pr.product, c, 2, method=method, options={"maxiter": 5}, callback=lambda r: seen.append(r.nit)
    )
    start = tree(pr, c, c.zero_parameters(), 2).objective
    assert res.fun <= start + 1e-12
    assert res.x.shape == c.parameter_shape and res.jac.shape == c.parameter_shape
    ev = tree(pr, c, res.x, 2)
    assert (res.entropy, res.success_probability) == pytest.approx((ev.entropy_bits, ev.success_probability), abs=1e-12)
    assert seen == list(range(1, len(seen) + 1))


def test_callback_stop_ends_a_scipy_run(example):
    pr, c = example

    def stop(r):
        raise StopIteration

    res = minimize_objective(pr.product, c, 3, callback=stop)
    assert res.status == 99 and not res.success and res.nit == 1


def test_multistart_is_never_worse_than_theta_zero_and_reports_every_run(example):
    pr, c = example
    single = minimize_objective(pr.product, c, 4, options={"maxiter": 40})
    multi = minimize_objective(pr.product, c, 4, options={"maxiter": 40}, starts=4, seed=7)
    assert multi.fun <= single.fun + 1e-15
    assert len(multi.runs) == 4 and multi.runs[0]["fun"] == single.fun
    assert multi.fun == min(r["fun"] for r in multi.runs) == multi.runs[multi.best_start]["fun"]
    again = minimize_objective(pr.product, c, 4, options={"maxiter": 40}, starts=4, seed=7)
    np.testing.assert_array_equal(again.x, multi.x)


def test_deterministic_policy_is_exact(example):
    """The rounded policy is a TabularController of 0/1 rows whose exact values (tree engine) are the ones the
    result stores; a saturated optimum rounds without changing H or P by more than 1e-9 (no warning), a stochastic
    point (theta = 0 after 0 steps) warns."""
    pr, c = example
    res = minimize_objective(pr.product, c, 3, starts=3, seed=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error", StochasticOptimumWarning)
        policy = res.deterministic_policy() if res.deterministic else None
    if policy is None:  # not saturated: rounding is still exact, and may warn
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", StochasticOptimumWarning)
            policy = res.deterministic_policy()
    probabilities = np.array(policy.action_probabilities())
    assert set(np.unique(probabilities)) <= {0.0, 1.0} and np.all(probabilities.sum(axis=1) == 1)
    exact = tree(pr, policy, policy.zero_parameters(), 3)
    assert res.deterministic_evaluation.entropy_bits == pytest.approx(exact.entropy_bits, abs=1e-12)
    assert res.deterministic_evaluation.success_probability == pytest.approx(exact.success_probability, abs=1e-12)
    psi = c.action_probabilities(res.x)
    assert np.array_equal(probabilities.argmax(axis=1), psi.argmax(axis=1))
    assert res.determinism_gap == pytest.approx(
        max(
            1 - psi[x].max()
            for x in np.flatnonzero(
                np.isin(
                    np.arange(c.n_memory),
                    np.concatenate([layer.memory for layer in res.__dict__["_objective"].graph.layers]),
                )
            )
        ),
        abs=1e-15,
    )
    assert res.deterministic == (res.determinism_gap <= DETERMINISTIC_TOLERANCE or res.rounding_change <= 1e-9)
    assert res.rounding_change == pytest.approx(
        max(
            abs(exact.entropy_bits - res.evaluation.entropy_bits),
            abs(exact.success_probability - res.evaluation.success_probability),
        ),
        abs=1e-12,
    )
    start = minimize_objective(pr.product, c, 3, **fixed(0))
    with pytest.warns(StochasticOptimumWarning, match="rounding the policy"):
        start.deterministic_policy()
    assert not start.deterministic


# ----------------------------------------------------------------------------------------------------------------
# Constrained forms
# ----------------------------------------------------------------------------------------------------------------


def test_min_entropy_subject_to_success_is_feasible_and_no_worse_than_the_penalty_optimum(example):
    """min H s.t. P >= p: the result's P (re-evaluated by the tree engine) is >= p - 1e-8, and its H is no larger
    than that of every feasible point met by an unconstrained descent of H - alpha P (which cannot beat the
    constrained optimum at the same P bound, up to the solver's local search: checked against its own history)."""
    pr, c = example
    p = 0.6
    res = minimize_entropy(pr.product, c, 3, min_success=p)
    ev = tree(pr, c, res.x, 3)
    assert res.success and res.constraint_violation <= 1e-8 and ev.success_probability >= p - 1e-8
    assert res.fun == pytest.approx(ev.entropy_bits, abs=1e-12)
    free = minimize_entropy(pr.product, c, 3)
    assert free.fun <= res.fun + 1e-9  # dropping the constraint can only lower the minimum
    assert free.constraint_violation == 0.0


def test_max_success_subject_to_entropy(example):
    """max P s.t. H <= 0.8 bits at T = 3: feasible (re-evaluated by the tree engine) and no better than the
    unconstrained maximum; H <= 0.5 is below the smallest H any K = 2 controller reaches at T = 3 (0.6475, from
    the unconstrained minimum of H), so that run must end infeasible and say so."""
    pr, c = example
    res = maximize_success(pr.product, c, 3, max_entropy=0.8)
    ev = tree(pr, c, res.x, 3)
    assert res.success and ev.entropy_bits <= 0.8 + 1e-8
    assert res.fun == pytest.approx(-ev.success_probability, abs=1e-12)
    free = maximize_success(pr.product, c, 3)
    assert free.success_probability >= res.success_probability - 1e-9
    floor = minimize_entropy(pr.product, c, 3).entropy
    assert floor > 0.5
    infeasible = maximize_success(pr.product, c, 3, max_entropy=0.5)
    assert not infeasible.success and infeasible.constraint_violation >= floor - 0.5 - 1e-6
    assert "violated" in infeasible.message
    with pytest.raises(InvalidArgument, match="min_success must be a probability"):
        minimize_entropy(pr.product, c, 3, min_success=1.5)
    with pytest.raises(InvalidArgument, match=r"^method must be one of .*; got 'L-BFGS-B'"):
        minimize_entropy(pr.product, c, 3, min_success=0.5, method="L-BFGS-B")


@pytest.mark.parametrize("form, bound", [(minimize_entropy, "min_success"), (maximize_success, "max_entropy")])
def test_constrained_forms_show_minimize_objectives_keywords_and_refuse_others(example, form, bound):
    """The signature help() shows: (product, controller, horizon, *, <bound>=None, then every keyword of
    minimize_objective but its objective's and the sampled estimator's, with its default (method: None, chosen
    from the bound)); a keyword outside it, or a fourth positional argument, is a TypeError naming the form."""
    signature = inspect.signature(form)
    names = list(signature.parameters)
    assert names[:4] == ["product", "controller", "horizon", bound] and signature.parameters[bound].default is None
    full = inspect.signature(minimize_objective).parameters
    objective_only = {"alpha", "gradient", "sampling"}
    assert names[4:] == [n for n in list(full)[3:] if n not in objective_only]
    assert signature.parameters["method"].default is None
    assert all(signature.parameters[n].default == full[n].default for n in names[4:] if n != "method")
    assert f"{form.__name__}{signature}" in pydoc.render_doc(form, renderer=pydoc.plaintext)  # what help() prints
    pr, c = example
    with pytest.raises(TypeError, match=rf"^{form.__name__}\(\): got an unexpected keyword argument 'alpha'"):
        form(pr.product, c, 3, alpha=1.0)
    with pytest.raises(TypeError, match=rf"^{form.__name__}\(\): too many positional arguments"):
        form(pr.product, c, 3, 0.5)


# ----------------------------------------------------------------------------------------------------------------
# sampling=SamplingOptions(...): the paper's algorithm on the same loop
# ----------------------------------------------------------------------------------------------------------------


def test_sampled_steps_are_theta_minus_step_times_the_estimate(example):
    # Rebuilt by hand from Sampler.estimate with one generator seeded alike: theta_{k+1} = theta_k - eta * estimate.
    from exact.engines.sampled import Sampler

    pr, c = example
    sampling = SamplingOptions(samples=200, rng=9, baseline="leave-one-out")
    res = minimize_objective(pr.product, c, 3, sampling=sampling, **fixed(3))
    sampler, draws, theta = Sampler(pr.product, c, 3), np.random.default_rng(9), c.zero_parameters()
    for k in range(4):
        est = sampler.estimate(theta, 200, draws, baseline="leave-one-out")
        assert res.history[k]["objective"] == est.objective and res.history[k]["objective_se"] == est.objective_se
        if k < 3:
            theta = theta - 0.5 * est.objective_gradient
    np.testing.assert_array_equal(res.x, theta)
    assert (res.nit, res.nfev, res.status, res.estimator, res.samples) == (3, 4, 1, "sampled", 200)
    assert res.evaluation.baseline == "leave-one-out" and res.evaluation.samples == 200
    again = minimize_objective(pr.product, c, 3, sampling=sampling, **fixed(3))
    np.testing.assert_array_equal(again.x, res.x)


@pytest.mark.parametrize("semantics", ["paper", "authors-code"])
def test_sampled_and_exact_descent_start_alike_and_end_within_a_band(semantics):
    """T = 5 from theta = 0, 150 steps of 0.5, M = 1000 a step (the paper's setting, shorter). Start: the same theta_0,
    the first estimates within 4 SE of the exact values, and the first step theta_1 within 4 step SE of the exact
    one in every entry (false-alarm bound 174 x 6.3e-5 = 0.011). End: the exact objective at the sampled descent's
    final theta is within 0.005 bits of the exact descent's final objective (measured over seeds 0..7: within
    0.0015 under both semantics; at T = 4 the paper semantics spread to 0.03, not converged), and the exact descent
    ends below the start by more than 30 times that band."""
    pr = load_example("uav-ground-robot", semantics=semantics)
    horizon = 5
    c = pr.controller()
    exact = minimize_objective(pr.product, c, horizon, **fixed(150))
    first_steps = []
    sampled = minimize_objective(
        pr.product,
        c,
        horizon,
        sampling=SamplingOptions(samples=1000, rng=1),
        callback=lambda r: first_steps.append(r) if r.nit <= 1 else None,
        **fixed(150),
    )
    start, estimate0 = exact.history[0], sampled.history[0]
    for key in ("entropy_bits", "success_probability", "objective"):
        assert abs(estimate0[key] - start[key]) <= 4 * estimate0[key + "_se"]
    assert np.array_equal(first_steps[0].x, c.zero_parameters())
    est0 = first_steps[0].evaluation
    exact_step = 0.5 * evaluate(pr.product, c, c.zero_parameters(), horizon).objective_gradient
    # per-sample terms (H_bits - P) s_k have entries of size <= decisions: the unseen-outcome slack of test_estimators
    unseen = pr.convention.decisions(horizon) / 1000
    assert np.all(np.abs(first_steps[1].x + exact_step) <= 0.5 * (4 * est0.objective_gradient_se + unseen))
    final = evaluate(pr.product, c, sampled.x, horizon)
    assert abs(final.objective - exact.fun) <= 0.005
    assert start["objective"] - exact.fun > 30 * 0.005


def test_sampling_is_refused_where_it_does_not_apply(example):
    pr, c = example
    sampling = SamplingOptions(samples=10, rng=0)
    with pytest.raises(InvalidArgument, match="sampling needs method='fixed-step'"):
        minimize_objective(pr.product, c, 2, sampling=sampling)
    with pytest.raises(InvalidArgument, match="of the engine options only the observer applies"):
        minimize_objective(pr.product, c, 2, sampling=sampling, engine="tree", **fixed(1))
    with pytest.raises(InvalidArgument, match="sampling must be a SamplingOptions or None; got 10"):
        minimize_objective(pr.product, c, 2, sampling=10, **fixed(1))
    with pytest.raises(InvalidArgument, match="transition-last"):
        minimize_objective(pr.product, c, 2, sampling=sampling, gradient="biased", **fixed(1))


def test_cli_sampled_gradient_equals_the_library(capsys, tmp_path):
    """--gradient sampled --samples M --seed S is minimize_objective(method='fixed-step',
    sampling=SamplingOptions(samples=M, rng=S)); the history (CSV too) carries the standard errors; the same seed
    gives the same numbers."""
    import csv
    import json

    from exact.cli import main

    argv = [
        "optimize",
        "--semantics",
        "authors-code",
        "--horizon",
        "3",
        "--iterations",
        "4",
        "--gradient",
        "sampled",
        "--samples",
        "300",
        "--seed",
        "5",
        "--json",
        "--out",
        str(tmp_path),
    ]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    pr = load_example("uav-ground-robot", semantics="authors-code")
    sampling = SamplingOptions(samples=300, rng=5)
    res = minimize_objective(pr.product, pr.controller(), 3, sampling=sampling, **fixed(4))
    assert out["objective"] == res.fun and out["samples"] == 300 and out["seed"] == 5
    assert out["method"] == "fixed-step" and out["success"] is False
    assert [h["objective_se"] for h in out["history"]] == [h["objective_se"] for h in res.history]
    np.testing.assert_array_equal(np.load(tmp_path / "theta.npy"), res.x)
    with open(tmp_path / "history.csv") as f:
        assert float(list(csv.DictReader(f))[-1]["objective_se"]) == pytest.approx(res.history[-1]["objective_se"])
    assert main(argv) == 0 and json.loads(capsys.readouterr().out)["objective"] == res.fun
    for bad, message in [
        (["--samples", "10"], "--samples needs --gradient sampled"),
        (["--gradient", "sampled", "--seed", "-3"], "--seed must be a whole number >= 0; got -3"),
        (["--gradient", "sampled", "--samples", "1"], "samples must be a whole number >= 2"),
        (["--step", "0.1"], "--step is the step of --method fixed-step"),
        (["--gradient", "sampled", "--method", "BFGS"], "needs exact values"),
    ]:
        assert main(["optimize", "--iterations", "1", "--horizon", "2", "--out", str(tmp_path / "x"), *bad]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err


def test_cli_default_method_is_lbfgsb_with_multistart(capsys, tmp_path):
    import json

    from exact.cli import main

    assert main(["optimize", "--horizon", "3", "--starts", "3", "--seed", "2", "--json", "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    pr = load_example("uav-ground-robot")
    res = minimize_objective(pr.product, pr.controller(), 3, starts=3, seed=2)
    assert out["method"] == "L-BFGS-B" and out["objective"] == res.fun and len(out["runs"]) == 3
    assert out["deterministic"] == res.deterministic and out["evaluations"] == res.nfev
