"""The fixed-step descent of eq. (4): its steps, its result object and its stopping rules."""

from __future__ import annotations

import numpy as np
import pytest

from exact.enumeration import evaluate
from exact.errors import EnumerationTooLarge, InvalidArgument
from exact.examples import load_example
from exact.optimize import STATUS_MESSAGES, minimize_objective


@pytest.fixture(scope="module")
def example():
    pr = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
    return pr, pr.controller()


def test_each_step_is_theta_minus_step_times_the_exact_gradient(example):
    # The trajectory is rebuilt by hand from evaluate(): theta_{k+1} = theta_k - eta (grad H - alpha grad P).
    pr, c = example
    res = minimize_objective(pr.product, c, 3, convention=pr.convention, step=0.5, iterations=3, alpha=1.0)
    theta = c.zero_parameters()
    for k in range(3):
        ev = evaluate(pr.product, c, theta, 3, convention=pr.convention)
        assert res.history[k]["objective"] == pytest.approx(ev.entropy_bits - ev.success_probability, abs=1e-15)
        theta = theta - 0.5 * (ev.entropy_gradient_bits - ev.success_gradient)
    np.testing.assert_allclose(res.x, theta, rtol=0, atol=1e-15)
    assert (res.nit, res.nfev, res.status, res.success) == (3, 4, 0, True)
    assert res.message == STATUS_MESSAGES[0]
    assert len(res.history) == 4 and res.history[-1]["objective"] == pytest.approx(res.fun, abs=1e-15)


def test_descent_is_deterministic_and_decreases_the_objective(example):
    pr, c = example
    a = minimize_objective(pr.product, c, 4, convention=pr.convention, step=0.5, iterations=15)
    b = minimize_objective(pr.product, c, 4, convention=pr.convention, step=0.5, iterations=15)
    np.testing.assert_array_equal(a.x, b.x)
    objective = [h["objective"] for h in a.history]
    assert objective[-1] < objective[0] - 1e-3
    assert all(later <= earlier + 1e-12 for earlier, later in zip(objective, objective[1:]))


def test_nats_objective_uses_nats(example):
    pr, c = example
    res = minimize_objective(pr.product, c, 2, convention=pr.convention, iterations=0, entropy_unit="nats", alpha=2.0)
    h = res.history[0]
    assert res.fun == pytest.approx(h["entropy_nats"] - 2.0 * h["success_probability"], abs=1e-15)


def test_stopping_rules(example):
    pr, c = example
    res = minimize_objective(pr.product, c, 2, convention=pr.convention, iterations=50, gtol=1e9)
    assert (res.status, res.nit) == (1, 0)

    def stop_after_two(r):
        if r.nit == 2:
            raise StopIteration

    res = minimize_objective(pr.product, c, 2, convention=pr.convention, iterations=50, callback=stop_after_two)
    assert (res.status, res.nit, res.message) == (99, 2, STATUS_MESSAGES[99])


def test_misuse_is_refused_before_any_work(example):
    pr, c = example
    with pytest.raises(InvalidArgument, match="unknown method 'adam'"):
        minimize_objective(pr.product, c, 2, convention=pr.convention, method="adam")
    with pytest.raises(InvalidArgument, match="step"):
        minimize_objective(pr.product, c, 2, convention=pr.convention, step=-1.0)
    with pytest.raises(EnumerationTooLarge, match="horizon 9"):
        minimize_objective(pr.product, c, 9, convention=pr.convention, engine="tree", max_sequences=1000)
    with pytest.raises(EnumerationTooLarge, match="over the budget of 1,000"):
        minimize_objective(pr.product, c, 12, convention=pr.convention, max_nodes=1000)
    with pytest.raises(InvalidArgument, match="unknown engine 'fast'"):
        minimize_objective(pr.product, c, 2, convention=pr.convention, engine="fast")


def test_both_engines_give_the_same_descent(example):
    pr, c = example
    runs = [minimize_objective(pr.product, c, 4, convention=pr.convention, iterations=5, engine=engine)
            for engine in ("merged", "tree")]
    np.testing.assert_allclose(runs[0].x, runs[1].x, rtol=0, atol=1e-12)
    assert runs[0].evaluation.engine == "merged" and runs[1].evaluation.engine == "tree"


# ----------------------------------------------------------------------------------------------------------------
# method="sampled": the paper's algorithm on the same loop
# ----------------------------------------------------------------------------------------------------------------


def test_sampled_steps_are_theta_minus_step_times_the_estimate(example):
    # Rebuilt by hand from Sampler.estimate with one generator seeded alike: theta_{k+1} = theta_k - eta * estimate.
    from exact.estimators import Sampler

    pr, c = example
    res = minimize_objective(pr.product, c, 3, convention=pr.convention, step=0.5, iterations=3, method="sampled",
                             samples=200, rng=9, baseline="leave-one-out")
    sampler, draws, theta = Sampler(pr.product, c, 3, pr.convention), np.random.default_rng(9), c.zero_parameters()
    for k in range(4):
        est = sampler.estimate(theta, 200, draws, baseline="leave-one-out")
        assert res.history[k]["objective"] == est.objective and res.history[k]["objective_se"] == est.objective_se
        if k < 3:
            theta = theta - 0.5 * est.objective_gradient
    np.testing.assert_array_equal(res.x, theta)
    assert (res.nit, res.nfev, res.status, res.method, res.samples) == (3, 4, 0, "sampled", 200)
    assert res.evaluation.baseline == "leave-one-out" and res.evaluation.samples == 200
    again = minimize_objective(pr.product, c, 3, convention=pr.convention, step=0.5, iterations=3, method="sampled",
                               samples=200, rng=9, baseline="leave-one-out")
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
    common = dict(convention=pr.convention, step=0.5, iterations=150)
    exact = minimize_objective(pr.product, c, horizon, **common)
    first_steps = []
    sampled = minimize_objective(pr.product, c, horizon, method="sampled", samples=1000, rng=1,
                                 callback=lambda r: first_steps.append(r) if r.nit <= 1 else None, **common)
    start, estimate0 = exact.history[0], sampled.history[0]
    for key in ("entropy_bits", "success_probability", "objective"):
        assert abs(estimate0[key] - start[key]) <= 4 * estimate0[key + "_se"]
    assert np.array_equal(first_steps[0].x, c.zero_parameters())
    est0 = first_steps[0].evaluation
    exact_step = 0.5 * evaluate(pr.product, c, c.zero_parameters(), horizon, convention=pr.convention).objective_gradient
    # per-sample terms (H_bits - P) s_k have entries of size <= decisions: the unseen-outcome slack of test_estimators
    unseen = pr.convention.decisions(horizon) / 1000
    assert np.all(np.abs(first_steps[1].x + exact_step) <= 0.5 * (4 * est0.objective_gradient_se + unseen))
    final = evaluate(pr.product, c, sampled.x, horizon, convention=pr.convention)
    assert abs(final.objective - exact.fun) <= 0.005
    assert start["objective"] - exact.fun > 30 * 0.005


def test_sampling_options_need_the_sampled_method(example):
    pr, c = example
    with pytest.raises(InvalidArgument, match="samples, rng apply to method='sampled' only"):
        minimize_objective(pr.product, c, 2, convention=pr.convention, samples=10, rng=0)
    with pytest.raises(InvalidArgument, match="samples must be a whole number >= 2"):
        minimize_objective(pr.product, c, 2, convention=pr.convention, method="sampled", samples=1)
    with pytest.raises(InvalidArgument, match="transition-last"):
        minimize_objective(pr.product, c, 2, convention=pr.convention, method="sampled", gradient="biased")


def test_cli_sampled_gradient_equals_the_library(capsys, tmp_path):
    """--gradient sampled --samples M --seed S is minimize_objective(method='sampled', samples=M, rng=S); the history
    (CSV too) carries the standard errors; the same seed gives the same numbers; --samples without it is refused."""
    import csv
    import json

    from exact.cli import main

    argv = ["optimize", "--semantics", "authors-code", "--horizon", "3", "--iterations", "4", "--gradient", "sampled",
            "--samples", "300", "--seed", "5", "--json", "--out", str(tmp_path)]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    pr = load_example("uav-ground-robot", semantics="authors-code")
    res = minimize_objective(pr.product, pr.controller(), 3, convention=pr.convention, iterations=4,
                             method="sampled", samples=300, rng=5)
    assert out["objective"] == res.fun and out["samples"] == 300 and out["seed"] == 5
    assert [h["objective_se"] for h in out["history"]] == [h["objective_se"] for h in res.history]
    np.testing.assert_array_equal(np.load(tmp_path / "theta.npy"), res.x)
    with open(tmp_path / "history.csv") as f:
        assert float(list(csv.DictReader(f))[-1]["objective_se"]) == pytest.approx(res.history[-1]["objective_se"])
    assert main(argv) == 0 and json.loads(capsys.readouterr().out)["objective"] == res.fun
    for bad, message in [(["--samples", "10"], "--samples and --seed need --gradient sampled"),
                         (["--gradient", "sampled", "--seed", "-3"], "--seed must be a whole number >= 0; got -3"),
                         (["--gradient", "sampled", "--samples", "1"], "samples must be a whole number >= 2")]:
        assert main(["optimize", "--iterations", "1", "--horizon", "2", *bad]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err
