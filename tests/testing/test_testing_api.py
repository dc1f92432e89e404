"""The public testing API (exact.testing, the pytest plugin exact_pytest) checked against independent numbers.

Where each expected number comes from:

- false-alarm rates: erfc(z / sqrt 2) by hand (z = 2: 0.0455), measured over seeded runs of the package's own
  estimator (exact.estimate) and of synthetic normal estimates, each within 4 binomial standard deviations
  sqrt(n p (1 - p)) of the stated rate (one such check fails by chance with probability 6e-5);
- from_arrays: the same arrays written by hand as a model file (format exact-perception/1, read by
  exact.io.model_file) and the example's own product, both evaluated by the exact engine, equal to 1e-12;
- Storm (stormpy, the judge) on the chain a from_arrays controller induces;
- the user's test file runs in a fresh directory against the installed package, through the entry point.
"""

from __future__ import annotations

import collections
import doctest
import importlib
import json
import math
import shutil
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import nbformat
import numpy as np
import pytest
from hypothesis import find, given, settings
from hypothesis import strategies as st
from nbclient import NotebookClient

from exact import estimate, evaluate, last_observations_controller, load_example
from exact.io.model_file import problem_from_dict
from exact.testing import (
    ExactOracle,
    assert_estimate_matches,
    assert_gradient_matches,
    assert_storm_agrees,
    false_alarm_rate,
    from_arrays,
    product_arrays,
    strategies,
)
from exact.testing.models import drift_product

ROOT = Path(__file__).resolve().parents[2]
USER_TESTS = ROOT / "tests" / "data" / "estimator_property_tests.py"
NOTEBOOK = ROOT / "notebooks" / "testing-your-estimator.ipynb"


def binomial_band(n: int, p: float) -> float:
    """Four standard deviations of a Binomial(n, p) count."""
    return 4 * math.sqrt(n * p * (1 - p))


def test_the_stated_rate_by_hand():
    assert false_alarm_rate(2.0) == pytest.approx(0.04550026, abs=1e-8)  # 2 (1 - Phi(2))
    assert false_alarm_rate(5.0) == pytest.approx(5.733e-7, rel=1e-3)


def test_the_false_alarm_rates_on_the_package_estimator():
    """exact.estimate on the two-state drift chain (T = 2, K = 1, a random theta), 1,000 seeds of M = 400, at z = 2:
    the normal test of H fails on alpha = 4.55% of them, the bound for bounded terms (z = 1) on at most 31.7%, the
    per-component test of grad H on at most 4.55% (Bonferroni)."""
    product = drift_product(initial=(0.5, 0.5))
    controller = last_observations_controller(product.observations, product.actions, 1)
    theta = np.random.default_rng(0).normal(size=controller.parameter_shape)
    exact = evaluate(product, controller, theta, 2)
    n, failures = 1000, collections.Counter()
    checks = {
        "normal": lambda sampled: assert_estimate_matches(
            sampled.entropy_nats, sampled.entropy_nats_se, exact.entropy_nats, z=2.0
        ),
        "bounded": lambda sampled: assert_estimate_matches(
            sampled.entropy_nats,
            sampled.entropy_nats_se,
            exact.entropy_nats,
            z=1.0,
            samples=400,
            value_range=math.log(2),
        ),
        "gradient": lambda sampled: assert_gradient_matches(
            sampled.entropy_gradient_nats, sampled.entropy_gradient_nats_se, exact.entropy_gradient_nats, z=2.0
        ),
    }
    for seed in range(n):
        sampled = estimate(product, controller, theta, 2, samples=400, rng=seed)
        for name, check in checks.items():
            try:
                check(sampled)
            except AssertionError:
                failures[name] += 1
    alpha, loose = false_alarm_rate(2.0), false_alarm_rate(1.0)
    assert abs(failures["normal"] - n * alpha) <= binomial_band(n, alpha), failures
    assert failures["bounded"] <= n * loose + binomial_band(n, loose), failures
    assert failures["gradient"] <= n * alpha + binomial_band(n, alpha), failures


def test_the_bound_for_bounded_terms_survives_rare_values():
    """Terms 0, or log 2 with probability q = 1e-4 (a rare sequence with an uncertain posterior), M = 2,000: the
    mean is q log 2. In (1 - q)^2000 = 81.9% of the runs no rare term is drawn, the sampled standard error is 0 and
    the normal test raises; the bound for bounded terms never does (its rate is at most 5.7e-7, whatever the
    distribution). Counted over 500 seeds."""
    rng = np.random.default_rng(4)
    q, M, n = 1e-4, 2000, 500
    normal = bounded = 0
    for _ in range(n):
        terms = np.where(rng.random(M) < q, math.log(2), 0.0)
        mean, se = terms.mean(), terms.std(ddof=1) / math.sqrt(M)
        try:
            assert_estimate_matches(mean, se, q * math.log(2))
        except AssertionError:
            normal += 1
        try:
            assert_estimate_matches(mean, se, q * math.log(2), samples=M, value_range=math.log(2))
        except AssertionError:
            bounded += 1
    p = (1 - q) ** M
    assert abs(normal - n * p) <= binomial_band(n, p) and bounded == 0, (normal, bounded)


def test_the_false_alarm_rates_of_assert_gradient_matches():
    """Synthetic unbiased estimates, 4,000 seeded trials each: per component (k = 6 independent components) the
    rate is 1 - (1 - alpha / k)^k; by chi-square on a correlated, singular covariance (rank 3 of 4, as a softmax
    row's gradient) it is alpha; both at z = 2. A gap outside the covariance's range is refused."""
    rng = np.random.default_rng(0)
    n, alpha, k = 4000, false_alarm_rate(2.0), 6
    se = rng.uniform(0.5, 2.0, size=k)
    failures = 0
    for _ in range(n):
        try:
            assert_gradient_matches(se * rng.standard_normal(k), se, np.zeros(k), z=2.0)
        except AssertionError:
            failures += 1
    rate = 1 - (1 - alpha / k) ** k
    assert abs(failures - n * rate) <= binomial_band(n, rate), failures

    mix = rng.standard_normal((4, 3))
    mix -= mix.mean(axis=0)  # every column sums to 0: the gap lies in a 3-d subspace
    covariance = mix @ mix.T
    failures = 0
    for _ in range(n):
        gap = mix @ rng.standard_normal(3)
        try:
            assert_gradient_matches(gap, None, np.zeros(4), z=2.0, method="chi-square", covariance=covariance)
        except AssertionError:
            failures += 1
    assert abs(failures - n * alpha) <= binomial_band(n, alpha), failures
    with pytest.raises(AssertionError, match="no variance"):
        assert_gradient_matches(np.full(4, 0.1), None, np.zeros(4), method="chi-square", covariance=covariance)


def test_assert_gradient_matches_on_the_package_estimator():
    """The package's gradient estimate of the example (T = 2, K = 1, a random theta) passes against the exact
    gradient per component; shifted by 10 standard errors in its noisiest component, it fails naming it."""
    problem = load_example("uav-ground-robot")
    controller = problem.controller(1)
    theta = np.random.default_rng(3).normal(size=controller.parameter_shape)
    exact = evaluate(problem.product, controller, theta, 2)
    sampled = estimate(problem.product, controller, theta, 2, samples=4000, rng=1)
    assert_gradient_matches(
        sampled.entropy_gradient_nats, sampled.entropy_gradient_nats_se, exact.entropy_gradient_nats
    )
    worst = np.unravel_index(int(np.argmax(sampled.entropy_gradient_nats_se)), controller.parameter_shape)
    shifted = sampled.entropy_gradient_nats.copy()
    shifted[worst] += 10 * sampled.entropy_gradient_nats_se[worst]
    with pytest.raises(AssertionError, match=rf"component \({worst[0]}, {worst[1]}\)"):
        assert_gradient_matches(shifted, sampled.entropy_gradient_nats_se, exact.entropy_gradient_nats)


def test_problems_cover_what_they_say():
    """A seeded draw of 300 problems: every secret kind, both conventions, 1..3 model states, K in 0..1 and
    horizons from the least up to 3 occur, and every problem stays within its bounds; the simplest example is the
    one-state problem of the first kind at the least horizon."""
    seen = collections.defaultdict(collections.Counter)

    @settings(max_examples=300, derandomize=True, database=None, deadline=None)
    @given(strategies.problems())
    def draw(problem):
        kind = problem.name.removeprefix("random-")
        seen["kind"][kind] += 1
        seen["convention"][problem.convention.value] += 1
        seen["model states"][problem.model.n_states] += 1
        seen["memory"][problem.memory] += 1
        seen["horizon"][problem.horizon] += 1
        assert problem.model.n_states <= 3 and problem.model.n_actions <= 2 and problem.model.n_observations <= 2
        assert problem.convention.least_horizon <= problem.horizon <= 3
        if kind != "final":
            assert 2 <= problem.product.secret_classes.k <= 3
        if kind == "initial":
            assert problem.product.states[0].split(":")[0] in problem.product.secret_classes.names

    draw()
    assert set(seen["kind"]) == set(strategies.SECRET_KINDS)
    assert set(seen["convention"]) == {"observe-last", "transition-last"}
    assert set(seen["model states"]) == {1, 2, 3} and set(seen["memory"]) == {0, 1}
    assert set(seen["horizon"]) == {0, 1, 2, 3}
    assert min(seen["kind"].values()) >= 20, dict(seen["kind"])
    simplest = find(strategies.problems(), lambda p: True, settings=settings(database=None))
    assert (simplest.name, simplest.model.n_states, simplest.horizon) == ("random-final", 1, 0)


def _model_file(transition, emission, initial, final, secret, *, initial_secret=False, convention="observe-last"):
    """The arrays (package order) as a model file written by hand: propositions f (final) and z (secret), a DFA
    whose state is the (f, z) label of the current state."""
    n_actions, n_states, n_observations = emission.shape
    states, actions, observations = (
        [f"s{i}" for i in range(n_states)],
        [f"a{i}" for i in range(n_actions)],
        [f"o{i}" for i in range(n_observations)],
    )

    def row(values, names):
        return {n: float(p) for n, p in zip(names, values, strict=True) if p > 0}

    dfa_states = ["q00", "q01", "q10", "q11"]
    edges = [{"guard": f"{'' if f else '!'}f & {'' if z else '!'}z", "to": f"q{f}{z}"} for f in (0, 1) for z in (0, 1)]
    data = {
        "format": "exact-perception/1",
        "states": states,
        "actions": actions,
        "observations": observations,
        "propositions": ["f", "z"],
        "initial": row(initial, states),
        "labels": {
            s: [p for p, on in (("f", final[i]), ("z", secret[i] and not initial_secret)) if on]
            for i, s in enumerate(states)
        },
        "transitions": {
            a: {s: row(transition[k, i], states) for i, s in enumerate(states)} for k, a in enumerate(actions)
        },
        "emissions": {
            a: {s: row(emission[k, i], observations) for i, s in enumerate(states)} for k, a in enumerate(actions)
        },
        "automaton": {
            "states": dfa_states,
            "initial": "q00",
            "final": ["q10", "q11"],
            "secret": [] if initial_secret else ["q01", "q11"],
            "transitions": {q: edges for q in dfa_states},
        },
        "convention": convention,
    }
    if initial_secret:
        data["secret"] = {
            "initial": {
                "Z=1": [s for s, z in zip(states, secret, strict=True) if z],
                "Z=0": [s for s, z in zip(states, secret, strict=True) if not z],
            }
        }
    return data


@pytest.mark.parametrize("axes", ["a,s,o", "a,o,s"])
def test_from_arrays_equals_the_example_and_its_model_file(axes):
    """The example's product as arrays (its product states as the model's): from_arrays evaluates to the example's
    own values, and to those of the same arrays as a model file, to 1e-12 (value and both gradients), with the
    emission in either axis order and the transition as (s, a, s')."""
    problem = load_example("uav-ground-robot")
    arrays = product_arrays(problem.product)
    emission = arrays.emission if axes == "a,s,o" else np.transpose(arrays.emission, (0, 2, 1))
    theta = np.random.default_rng(5).normal(size=problem.controller(1).parameter_shape)
    ours = from_arrays(
        np.transpose(arrays.transition, (1, 0, 2)),
        emission,
        arrays.initial,
        horizon=3,
        transition_axes="s,a,s'",
        emission_axes=axes,
        final=arrays.final,
        secret=arrays.class_of == 0,
        memory=1,
        theta=theta,
    ).evaluate()
    want = evaluate(problem.product, problem.controller(1), theta, 3)
    from_file = problem_from_dict(
        _model_file(arrays.transition, arrays.emission, arrays.initial, arrays.final, arrays.class_of == 0)
    )
    by_file = evaluate(from_file.product, from_file.controller(1), theta, 3)
    for other in (want, by_file):
        for name in ("entropy_nats", "success_probability", "secret_probability"):
            assert getattr(ours, name) == pytest.approx(getattr(other, name), abs=1e-12)
        np.testing.assert_allclose(ours.entropy_gradient_nats, other.entropy_gradient_nats, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ours.success_gradient, other.success_gradient, rtol=0, atol=1e-12)


@settings(max_examples=25)
@given(st.data())
def test_from_arrays_equals_the_model_file_on_random_models(data):
    """Random arrays, both emission axis orders, both conventions, the secret at the end or at the start: the
    exact values of from_arrays equal those of the hand-written model file to 1e-12."""
    arrays = data.draw(strategies.pomdp_arrays(max_states=3, max_actions=2, max_observations=2))
    transition = np.stack([m for m in arrays["transition"]])
    emission, initial = arrays["emission"], arrays["initial"]
    S = len(initial)
    final = np.array(data.draw(st.lists(st.booleans(), min_size=S, max_size=S)))
    secret = np.array(data.draw(st.lists(st.booleans(), min_size=S, max_size=S)))
    initial_secret = data.draw(st.booleans()) and secret.any() and not secret.all()  # a file's classes are non-empty
    convention = data.draw(st.sampled_from(["observe-last", "transition-last"]))
    axes = data.draw(st.sampled_from(["a,s,o", "a,o,s"]))
    given_emission = emission if axes == "a,s,o" else np.transpose(emission, (0, 2, 1))
    horizon = data.draw(st.integers(1, 3))
    ours = from_arrays(
        transition,
        given_emission,
        initial,
        horizon=horizon,
        emission_axes=axes,
        final=final,
        secret=secret,
        secret_at="initial" if initial_secret else "final",
        convention=convention,
        memory=1,
    )
    theta = data.draw(strategies.thetas(ours.controller))
    got = ours._replace(theta=theta).evaluate()
    file_problem = problem_from_dict(
        _model_file(transition, emission, initial, final, secret, initial_secret=initial_secret, convention=convention)
    )
    want = evaluate(file_problem.product, file_problem.controller(1), theta, horizon)
    for name in ("entropy_nats", "success_probability", "secret_probability"):
        assert getattr(got, name) == pytest.approx(getattr(want, name), abs=1e-12)
    np.testing.assert_allclose(got.entropy_gradient_nats, want.entropy_gradient_nats, rtol=0, atol=1e-12)


def test_from_arrays_refuses_bad_input_by_name():
    from exact.errors import InvalidArgument, InvalidModel

    eye = np.eye(2)[None]
    with pytest.raises(InvalidArgument, match="emission_axes must name the axes a, s, o"):
        from_arrays(eye, [[[1.0], [1.0]]], [0.5, 0.5], horizon=1, emission_axes="a,s,x")
    with pytest.raises(InvalidArgument, match="policy .* or theta .*, not both"):
        from_arrays(eye, [[[1.0], [1.0]]], [0.5, 0.5], horizon=1, policy=[[1.0]], theta=[[0.0]])
    with pytest.raises(InvalidModel, match="sums to"):
        from_arrays(eye, [[[0.5], [1.0]]], [0.5, 0.5], horizon=1)


def test_assert_storm_agrees_on_problems_from_arrays():
    """Storm's probabilities on the induced chain equal the engine's: the hidden coin with a fixed rational
    policy would be exact; a random float model with a task and a softmax theta, in floats."""
    coin = from_arrays(
        np.eye(2)[None],
        [[[0.75, 0.25], [0.25, 0.75]]],
        [0.25, 0.75],
        horizon=2,
        secret=[True, False],
        final=[True, False],
    )
    check = assert_storm_agrees(coin.problem, coin.controller, coin.theta)
    assert check.exact and check.success_probability == pytest.approx(0.25, abs=1e-15)  # F = heads, never moves
    rng = np.random.default_rng(2)
    transition, emission = rng.dirichlet(np.ones(3), size=(2, 3)), rng.dirichlet(np.ones(2), size=(2, 3))
    noisy = from_arrays(
        transition,
        emission,
        [0.2, 0.3, 0.5],
        horizon=2,
        secret=np.array([0, 1, 2]),
        final=np.array([False, True, False]),
        memory=1,
        theta=rng.normal(size=(3, 2)),
    )
    assert ExactOracle().assert_storm_agrees(noisy.problem, noisy.controller, noisy.theta).agrees


def test_the_plugin_is_an_installed_entry_point_that_imports_nothing_heavy(tmp_path):
    """The installed distribution declares exact_pytest in the group pytest11; loading it imports neither the
    package nor hypothesis; in a fresh directory its marker sets a hypothesis test's settings (with the marker's
    keyword) and its fixtures reach a test; and the suite's own collection is the same with and without it."""
    (point,) = [e for e in entry_points(group="pytest11") if e.value == "exact_pytest"]
    assert point.dist.name == "exact-perception" and point.name == "exact-perception"
    loaded = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys, exact_pytest; print(sorted(m for m in ('exact', 'hypothesis', 'numpy') if m in sys.modules))",
        ],
        capture_output=True,
        text=True,
        check=True,
        cwd=tmp_path,
    )
    assert loaded.stdout.strip() == "[]"
    (tmp_path / "test_plugin.py").write_text(
        "import pytest\n"
        "from hypothesis import given, strategies as st\n"
        "calls = []\n"
        "@pytest.mark.exact_estimator(max_examples=7)\n"
        "@given(st.integers())\n"
        "def test_marked(x):\n"
        "    calls.append(x)\n"
        "def test_fixtures(exact_oracle, exact_estimator_settings):\n"
        "    from exact import load_example\n"
        "    assert len(calls) == 7  # the marker's settings, with its keyword\n"
        "    assert exact_estimator_settings.max_examples == 100 and exact_estimator_settings.derandomize\n"
        "    value = exact_oracle.evaluate(load_example('type-inference'), horizon=0).entropy_bits\n"
        "    assert round(value, 6) == 0.727536  # the example's docstring, by hand\n"
    )
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "test_plugin.py"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    collected = []
    for extra in ([], ["-p", "no:exact-perception"]):
        out = subprocess.run(
            [
                sys.executable,
                "-m",
                "pytest",
                "--collect-only",
                "-q",
                "-p",
                "no:cacheprovider",
                *extra,
                "tests/test_structure.py",
            ],
            capture_output=True,
            text=True,
            cwd=ROOT,
        )
        collected.append([line for line in out.stdout.splitlines() if "::" in line])
    assert collected[0] == collected[1] and len(collected[0]) >= 4


def test_a_users_test_file_finds_the_uniform_start_bias(tmp_path):
    """tests/data/estimator_property_tests.py (documented names only) in a fresh directory, run by pytest with the
    installed plugin: the estimator with the uniform-initial-state mistake fails with hypothesis's shrunk
    counterexample, the corrected one passes its 100 examples."""
    shutil.copy(USER_TESTS, tmp_path / "test_my_estimator.py")
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rf", "test_my_estimator.py"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    out = run.stdout
    assert run.returncode == 1, out + run.stderr
    assert "1 failed, 1 passed" in out
    assert "FAILED test_my_estimator.py::test_uniform_start" in out
    assert ("Failing test case" in out or "Falsifying example" in out) and "empirical Bernstein bound" in out


def test_the_notebook_finds_fixes_and_checks_on_the_grid():
    """notebooks/testing-your-estimator.ipynb runs top to bottom: the mistake is found with a small shrunk
    counterexample, the fix passes, the corrected estimator agrees with the exact value on the grid at T = 7 and
    its band overlaps the certified interval at T = 9."""
    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOK.parent)}}
    ).execute()
    summary = json.loads("".join(o.get("text", "") for o in nb.cells[-1].outputs if o.get("name") == "stdout"))
    assert summary["biased_found"] and summary["counterexample"]["model_states"] <= 3
    assert summary["counterexample"]["gap_in_standard_errors"] > 5
    assert summary["fixed_passed"] and summary["fixed_examples"] == 100
    assert summary["grid_T7"]["corrected"]["verdict"] == "agrees"
    lower, upper = summary["grid_T9_interval"]
    assert lower <= upper and summary["grid_T9_overlaps"]


@pytest.mark.parametrize("module", ["arrays", "assertions", "oracle", "storm"])
def test_the_docstring_examples_run(module):
    found = importlib.import_module(f"exact.testing.{module}")
    failed, attempted = doctest.testmod(found, optionflags=doctest.ELLIPSIS)
    assert failed == 0 and attempted > 0
