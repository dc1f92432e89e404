"""Tests of the sampled estimators :mod:`exact.engines.sampled` against the exact engine.

Where each expected number comes from:

- the exact engine ``exact.evaluate(..., engine="tree")`` (itself checked against a brute-force oracle and finite
  differences in tests/engines/test_enumeration.py) gives every value and gradient the estimators estimate,
  including the exact expectation of the authors' biased estimator (``gradient="biased"``);
- the variance of the indicator of W_T is p (1 - p) with p = P(W_T = 1) from the engine;
- an unbiased mean of M draws has mean squared error Var / M exactly, so the error ratio between M and 16 M is 4.

The "within 4 standard errors" rule. For a normal deviation, P(|estimate - exact| > 4 SE) = erfc(4 / sqrt(2)) =
6.3e-5 (:data:`TAIL`); each test counts its comparisons and bounds its false-alarm rate by the union bound,
comparisons x 6.3e-5 (docs/estimators.md lists them). Outcomes too rare to appear among M draws do not show in the
standard error: one of probability p and value of size at most B shifts the mean by p B and stays unseen with
probability (1 - p)^M, and p (1 - p)^M <= 1 / (e M), so each tolerance adds B / M (:func:`unseen`), B = the largest
per-sample term: log 2 or 1 for H and P, times the number of decisions (plus one for the biased term) for a
gradient entry, whose score entries lie in [-1, 1] per decision. Every random draw is seeded.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings, target

from exact import evaluate
from exact.engines.result import LN2
from exact.engines.sampled import (
    SampledEvaluation,
    Sampler,
    estimate,
    mean_estimate,
    sample_sequences,
    score_function_estimate,
)
from exact.errors import ExactError, InvalidArgument
from exact.examples import load_example
from exact.model.product import ProductPOMDP
from exact.model.time import TimeConvention
from exact.testing.strategies import EvaluationCase, evaluation_cases

OBSERVE_LAST, TRANSITION_LAST = TimeConvention.OBSERVE_LAST, TimeConvention.TRANSITION_LAST
Z = 4.0
TAIL = math.erfc(Z / math.sqrt(2.0))  # 6.3e-5: two-sided normal tail beyond 4 standard errors
VARIANTS = [(None, "posterior"), (None, "indicator"), ("leave-one-out", "posterior"), ("leave-one-out", "indicator")]


def unseen(bound: float, samples: int) -> float:
    """The tolerance added for outcomes too rare to be drawn (module docstring): B / M."""
    return bound / samples


class Comparisons:
    """Counts the Z-SE comparisons of a test (for its false-alarm bound) and the powerful ones, where the exact
    value is more than 2 Z SE from 0 (so an estimator that returned 0 would fail).

    With ``family`` (a family-wise false-alarm rate), the comparisons are only recorded, and :meth:`finish` checks
    them all at the Bonferroni threshold ``z = max(Z, Phi^-1(1 - family / (2 N)))`` for the N comparisons made, so
    the test's false-alarm rate is at most ``family`` whatever number of comparisons hypothesis's draws give."""

    def __init__(self, family: float | None = None) -> None:
        self.count = Counter()
        self.family = family
        self.pending: list[tuple] = []
        self.z = Z

    def check(self, label: str, got, se, exact, slack: float) -> None:
        got, se, exact = (np.asarray(a, dtype=float) for a in (got, se, exact))
        self.count["comparisons"] += got.size
        if self.family is not None:
            self.pending.append((label, got, se, exact, slack))
            return
        self._assert_within(label, got, se, exact, slack)

    def _assert_within(self, label: str, got, se, exact, slack: float) -> None:
        excess = np.abs(got - exact) - (self.z * se + slack)
        worst = int(np.argmax(excess))
        assert excess.flat[worst] <= 0, (
            f"{label}: entry {np.unravel_index(worst, got.shape) if got.ndim else ''} estimate {got.flat[worst]!r} "
            f"vs exact {exact.flat[worst]!r}: more than {self.z:.3g} SE ({se.flat[worst]:.3g}) + {slack:.3g} apart"
        )
        self.count[f"powerful {label}"] += int(np.count_nonzero(np.abs(exact) > 2 * self.z * se + slack))

    def finish(self) -> None:
        """Check the recorded comparisons at the Bonferroni threshold of ``family``."""
        from scipy.stats import norm

        self.z = max(Z, float(norm.isf(self.family / (2 * max(1, self.count["comparisons"])))))
        for pending in self.pending:
            self._assert_within(*pending)
        self.pending = []

    @property
    def false_alarm_bound(self) -> float:
        return self.count["comparisons"] * math.erfc(self.z / math.sqrt(2.0))


def check_against_engine(comparisons: Comparisons, sampled: SampledEvaluation, exact, decisions: int) -> None:
    """H, P, P(Z) and both gradients of ``sampled`` within 4 SE + B/M of the engine's ``exact``."""
    M = sampled.samples
    extra = 1 if sampled.gradient == "biased" else 0
    comparisons.check("H", sampled.entropy_nats, sampled.entropy_nats_se, exact.entropy_nats, unseen(LN2, M))
    comparisons.check(
        "P", sampled.success_probability, sampled.success_probability_se, exact.success_probability, unseen(1.0, M)
    )
    comparisons.check(
        "P(Z)", sampled.secret_probability, sampled.secret_probability_se, exact.secret_probability, unseen(1.0, M)
    )
    comparisons.check(
        "grad H",
        sampled.entropy_gradient_nats,
        sampled.entropy_gradient_nats_se,
        exact.entropy_gradient_nats,
        unseen(LN2 * (decisions + extra), M),
    )
    comparisons.check(
        "grad P",
        sampled.success_gradient,
        sampled.success_gradient_se,
        exact.success_gradient,
        unseen(decisions + extra, M),
    )


# ----------------------------------------------------------------------------------------------------------------
# Unbiasedness on random models
# ----------------------------------------------------------------------------------------------------------------

RANDOM_SAMPLES = 4000


def test_every_estimator_is_unbiased_on_random_models() -> None:
    """Each variant (plain / leave-one-out baseline, posterior / indicator P; one per model, in turn), and under
    transition-last the authors' biased estimator (no baseline: its score's mean is not 0) against the engine's
    biased expectation, within z SE of the engine on 60 random models, z the Bonferroni threshold of a 5 %
    family-wise false-alarm rate for the comparisons made (measured: 583 to 1,381 comparisons, z 4.2 to 4.4:
    hypothesis's draws depend on the modules loaded before, since it mines their constants, so the count varies with
    the test order and the package's modules, and a fixed 4 SE gave a union bound of 0.037 to 0.087)."""
    comparisons = Comparisons(family=0.05)
    cases = Counter()

    @settings(max_examples=60)
    @given(evaluation_cases(max_horizon=3, max_sequences=2000))
    def run(case: EvaluationCase) -> None:
        product, controller, theta, horizon, convention = case
        # the variants in turn, so that each is checked on a fixed share of the models whatever hypothesis draws
        variant = VARIANTS[sum(cases[v] for v in VARIANTS) % len(VARIANTS)]
        baseline, success_estimator = variant
        sampler = Sampler(product, controller, horizon, convention)
        decisions = convention.decisions(horizon)
        exact = evaluate(product.with_convention(convention), controller, theta, horizon, engine="tree")
        sampled = sampler.estimate(theta, RANDOM_SAMPLES, 2024, baseline=baseline, success_estimator=success_estimator)
        check_against_engine(comparisons, sampled, exact, decisions)
        if convention is TRANSITION_LAST:
            biased = evaluate(
                product.with_convention(convention), controller, theta, horizon, gradient="biased", engine="tree"
            )
            sampled = sampler.estimate(
                theta, RANDOM_SAMPLES, 2025, gradient="biased", success_estimator=success_estimator
            )
            check_against_engine(comparisons, sampled, biased, decisions)
            cases["biased"] += 1
        target(float(np.abs(exact.success_gradient).sum() + np.abs(exact.entropy_gradient_nats).sum()))
        cases[variant] += 1

    run()
    comparisons.finish()
    counts = comparisons.count
    assert cases["biased"] >= 10 and all(cases[variant] >= 5 for variant in VARIANTS), cases
    assert min(counts["powerful grad H"], counts["powerful grad P"]) >= 25, counts  # measured 45..117
    assert counts["powerful H"] >= 25 and counts["powerful P"] >= 25, counts  # measured 55..72
    assert comparisons.false_alarm_bound <= 0.05 + 1e-12, counts


# ----------------------------------------------------------------------------------------------------------------
# Invariants of every generated model
# ----------------------------------------------------------------------------------------------------------------


def with_masks(product: ProductPOMDP, *, final: bool, secret: bool) -> ProductPOMDP:
    """The same product with F and F_sec replaced by all states (True) or none (False)."""
    return dataclasses.replace(
        product, final=np.full(product.n_states, final), secret=np.full(product.n_states, secret)
    )


@settings(max_examples=40)
@given(evaluation_cases(max_horizon=3, max_sequences=300))
def test_invariants_of_the_samples_on_random_models(case: EvaluationCase) -> None:
    """Bounds 0 <= h(z_k) <= log 2 and 0 <= w_k, z_k <= 1; the sampled paths are paths of the model and the memory
    follows T(x, o); the sampler's P_theta(y) sum to 1 over the support once every sequence of the engine has been
    drawn, and the frequency of each sequence is within 5 SE + 1/M of its probability."""
    product, controller, theta, horizon, convention = case
    M = 6000
    batch = sample_sequences(product, controller, theta, horizon, M, convention=convention, rng=7)
    D = convention.decisions(horizon)
    assert batch.states.shape == (M, horizon + 1) and batch.actions.shape == (M, D)
    assert batch.memory.shape == (M, D + 1) and batch.observations.shape == (M, D)
    h = batch.entropy_nats
    assert np.all((h >= 0) & (h <= LN2 + 1e-12))
    for posterior in (batch.secret_posterior, batch.success_posterior):
        assert np.all((posterior >= -1e-15) & (posterior <= 1 + 1e-12))
    act = np.array([product.actions.index(a) for a in controller.actions])
    assert np.all(batch.memory[:, 0] == controller.initial_memory)
    np.testing.assert_array_equal(
        batch.memory[:, 1:], controller.memory_update[batch.memory[:, :-1], batch.observations]
    )
    a = act[batch.actions]
    assert np.all(product.initial[batch.states[:, 0]] > 0)
    emitters = batch.states[:, :D]
    assert np.all(product.emission[a, emitters, batch.observations] > 0)
    delta = product.dense_transition()  # both conventions move T times
    assert np.all(delta[a[:, :horizon], batch.states[:, :horizon], batch.states[:, 1:]] > 0)
    # sum_y P(y) = 1 and frequencies, over the distinct sampled sequences
    keys = np.concatenate([batch.observations, batch.actions], axis=1)
    distinct, first, counts = np.unique(keys, axis=0, return_index=True, return_counts=True)
    probability = np.exp(batch.log_probability[first])
    exact = evaluate(product.with_convention(convention), controller, theta, horizon, engine="tree")
    assert probability.sum() <= 1 + 1e-9
    if len(distinct) == exact.sequences:
        assert probability.sum() == pytest.approx(1.0, abs=1e-9)
    frequency = counts / M  # 5 SE here: up to 300 sequences x 40 examples x 5.7e-7 = 0.007 false-alarm bound
    assert np.all(np.abs(frequency - probability) <= 5 * np.sqrt(probability * (1 - probability) / M) + 1 / M)


@settings(max_examples=30)
@given(evaluation_cases(max_horizon=3, max_sequences=2000))
def test_bounds_and_constant_objectives_on_random_models(case: EvaluationCase) -> None:
    """0 <= H <= 1 bit and 0 <= P <= 1 for every estimate. A constant objective has gradient 0: with no secret state
    h(z_k) = 0, so the estimates of H and grad H are exactly 0; with every state final, w_k = 1 and the baseline
    version of grad P is exactly 0, the plain one (the mean score, zero in expectation) within 4 SE of 0; the engine
    agrees."""
    product, controller, theta, horizon, convention = case
    sampler = Sampler(product, controller, horizon, convention)
    for baseline, success_estimator in VARIANTS:
        got = sampler.estimate(theta, 500, 3, baseline=baseline, success_estimator=success_estimator)
        assert 0 <= got.entropy_bits <= 1 + 1e-12
        assert 0 <= got.success_probability <= 1 and 0 <= got.secret_probability <= 1
    constant = with_masks(product, final=True, secret=False)
    exact = evaluate(constant.with_convention(convention), controller, theta, horizon, engine="tree")
    assert exact.entropy_nats == 0 and exact.success_probability == pytest.approx(1, abs=1e-12)
    assert np.all(exact.entropy_gradient_nats == 0)
    np.testing.assert_allclose(exact.success_gradient, 0, atol=1e-12)
    sampler = Sampler(constant, controller, horizon, convention)
    for baseline, success_estimator in VARIANTS:
        got = sampler.estimate(theta, 500, 3, baseline=baseline, success_estimator=success_estimator)
        assert got.entropy_nats == 0 and np.all(got.entropy_gradient_nats == 0)
        assert got.success_probability == 1 and got.success_probability_se == 0
        if baseline is not None:
            assert np.all(got.success_gradient == 0)
        else:
            assert np.all(np.abs(got.success_gradient) <= Z * got.success_gradient_se + 1e-12)


# ----------------------------------------------------------------------------------------------------------------
# The paper's example: both conventions, the biased estimator, variance reduction, consistency
# ----------------------------------------------------------------------------------------------------------------


def example_at_seeded_theta(semantics: str, seed: int):
    """(problem, K = 2 controller, theta ~ U[-1, 1) seeded) for the paper's example, overlapping goals."""
    problem = load_example("uav-ground-robot", semantics=semantics)
    controller = problem.controller()
    return problem, controller, np.random.default_rng(seed).uniform(-1.0, 1.0, controller.parameter_shape)


@pytest.fixture(scope="module")
def paper():
    return example_at_seeded_theta("paper", 5)


@pytest.fixture(scope="module")
def authors():
    return example_at_seeded_theta("authors-code", 6)


EXAMPLE_SAMPLES = 40_000


@pytest.mark.parametrize("example", ["paper", "authors"])
def test_true_estimators_are_unbiased_on_the_example(request, example: str) -> None:
    """T = 5, K = 2 (171 parameters), a seeded theta, every variant: observe-last (paper) and transition-last with
    the controller choosing among a, b, c of the product's a, b, c, e (authors-code). 4 variants x 345 comparisons:
    false-alarm bound 1380 x 6.3e-5 = 0.09."""
    problem, controller, theta = request.getfixturevalue(example)
    exact = evaluate(problem.product, controller, theta, 5, engine="tree")
    sampler = Sampler(problem.product, controller, 5, problem.convention)
    comparisons = Comparisons()
    for baseline, success_estimator in VARIANTS:
        sampled = sampler.estimate(theta, EXAMPLE_SAMPLES, 11, baseline=baseline, success_estimator=success_estimator)
        check_against_engine(comparisons, sampled, exact, problem.convention.decisions(5))
    assert comparisons.count["powerful grad H"] >= 20 and comparisons.count["powerful grad P"] >= 20
    assert comparisons.false_alarm_bound <= 0.1


def test_biased_estimator_matches_the_engines_biased_expectation(authors) -> None:
    """The authors' estimator (their score adds -psi(.|x_T) in row x_T) has the mean evaluate(gradient='biased')
    predicts, within 4 SE in all 342 gradient entries; and it is far (over 8 SE) from the true gradient in many
    entries, which the true estimator matches: the test tells the two apart."""
    problem, controller, theta = authors
    sampler = Sampler(problem.product, controller, 5, problem.convention)
    true = evaluate(problem.product, controller, theta, 5, engine="tree")
    biased = evaluate(problem.product, controller, theta, 5, gradient="biased", engine="tree")
    comparisons = Comparisons()
    sampled_biased = sampler.estimate(theta, EXAMPLE_SAMPLES, 12, gradient="biased")
    check_against_engine(comparisons, sampled_biased, biased, 5)
    sampled_true = sampler.estimate(theta, EXAMPLE_SAMPLES, 12)
    check_against_engine(comparisons, sampled_true, true, 5)
    assert sampled_true.entropy_nats == sampled_biased.entropy_nats  # same draws: values unchanged by the term
    far = np.abs(sampled_biased.success_gradient - true.success_gradient) > 2 * Z * sampled_biased.success_gradient_se
    far_h = (
        np.abs(sampled_biased.entropy_gradient_nats - true.entropy_gradient_nats)
        > 2 * Z * sampled_biased.entropy_gradient_nats_se
    )
    assert far.sum() >= 6 and far_h.sum() >= 6  # measured: 15 and 9 entries


def test_biased_estimator_is_refused_under_observe_last(paper) -> None:
    problem, controller, theta = paper
    with pytest.raises(InvalidArgument, match="transition-last"):
        estimate(
            problem.product.with_convention(OBSERVE_LAST), controller, theta, 3, samples=10, rng=0, gradient="biased"
        )


@pytest.mark.parametrize("example", ["paper", "authors"])
def test_baseline_lowers_the_variance_on_the_example(request, example: str) -> None:
    """Same draws, with and without the leave-one-out baseline: the summed variance (sum of SE^2 over the 171
    entries) of grad H and of grad P is lower with it (measured ratios in docs/estimators.md)."""
    problem, controller, theta = request.getfixturevalue(example)
    sampler = Sampler(problem.product, controller, 5, problem.convention)
    plain = sampler.estimate(theta, 20_000, 13)
    based = sampler.estimate(theta, 20_000, 13, baseline="leave-one-out")
    for field in ("entropy_gradient_nats_se", "success_gradient_se"):
        assert (getattr(based, field) ** 2).sum() < 0.9 * (getattr(plain, field) ** 2).sum()


@pytest.mark.parametrize("example", ["paper", "authors"])
def test_rao_blackwellised_success_has_no_larger_variance(request, example: str) -> None:
    """Var(w_k) = Var(E[1[W_T=1] | y]) <= Var(1[W_T=1]) = p (1 - p) (law of total variance), with p from the engine;
    the sample variances of the two estimates and the summed variance of their gradients (same draws) agree."""
    problem, controller, theta = request.getfixturevalue(example)
    p = evaluate(problem.product, controller, theta, 5, engine="tree").success_probability
    sampler = Sampler(problem.product, controller, 5, problem.convention)
    M = 20_000
    posterior = sampler.estimate(theta, M, 14)
    indicator = sampler.estimate(theta, M, 14, success_estimator="indicator")
    assert posterior.success_probability_se**2 * M <= p * (1 - p)
    assert indicator.success_probability_se**2 * M == pytest.approx(p * (1 - p), rel=0.05)
    assert posterior.success_probability_se < indicator.success_probability_se
    assert (posterior.success_gradient_se**2).sum() < (indicator.success_gradient_se**2).sum()


def test_error_shrinks_like_one_over_root_samples(paper) -> None:
    """Root-mean-square errors against the engine over 150 seeded replicates at M = 100 and at 16 M: each
    estimator is an unbiased mean, so its mean squared error is Var / M and the ratio of the two RMS errors is 4.
    The RMS of 150 replicates has a relative spread of about 6% (normal case), so the ratio is held to 4 +- 20%; the
    gradients' errors are summed over the 171 entries (a spread of a few % at most)."""
    problem, controller, theta = paper
    horizon = 3
    exact = evaluate(problem.product, controller, theta, horizon, engine="tree")
    sampler = Sampler(problem.product, controller, horizon, problem.convention)
    draws = np.random.default_rng(15)
    squared = {M: Counter() for M in (100, 1600)}
    for M in squared:
        for _ in range(150):
            got = sampler.estimate(theta, M, draws, baseline="leave-one-out")
            squared[M]["H"] += (got.entropy_nats - exact.entropy_nats) ** 2
            squared[M]["P"] += (got.success_probability - exact.success_probability) ** 2
            squared[M]["grad H"] += ((got.entropy_gradient_nats - exact.entropy_gradient_nats) ** 2).sum()
            squared[M]["grad P"] += ((got.success_gradient - exact.success_gradient) ** 2).sum()
    for label in ("H", "P", "grad H", "grad P"):
        ratio = math.sqrt(squared[100][label] / squared[1600][label])
        assert 3.2 <= ratio <= 4.8, f"{label}: RMS error ratio {ratio:.3f} between M = 100 and M = 1600"


# ----------------------------------------------------------------------------------------------------------------
# The pieces, and errors
# ----------------------------------------------------------------------------------------------------------------


def test_public_pieces_compose_to_the_estimate(authors) -> None:
    """estimate() = Sampler.estimate; mean_estimate and score_function_estimate on the same draws (dense scores)
    give its numbers, and the leave-one-out estimate equals its terms (f_k - b_k) s_k averaged by hand; the same
    seed gives the same draws; the biased scores are the true ones plus -psi(.|x_T) in row x_T."""
    problem, controller, theta = authors
    sampler = Sampler(problem.product, controller, 4, problem.convention)
    got = estimate(problem.product, controller, theta, 4, samples=300, rng=21, baseline="leave-one-out")
    batch = sampler.draw(theta, 300, 21)
    scores = sampler.scores(theta, batch).toarray()
    h = batch.entropy_nats
    assert mean_estimate(h).value == got.entropy_nats
    grad = score_function_estimate(scores, h, baseline="leave-one-out")
    shape = controller.parameter_shape
    np.testing.assert_allclose(grad.value.reshape(shape), got.entropy_gradient_nats, rtol=0, atol=1e-15)
    np.testing.assert_allclose(grad.standard_error.reshape(shape), got.entropy_gradient_nats_se, rtol=0, atol=1e-15)
    M = len(h)
    terms = (h - (h.sum() - h) / (M - 1))[:, None] * scores
    np.testing.assert_allclose(grad.value, terms.mean(axis=0), rtol=0, atol=1e-15)
    np.testing.assert_allclose(grad.standard_error, terms.std(axis=0, ddof=1) / math.sqrt(M), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(sampler.draw(theta, 300, 21).actions, batch.actions)
    psi = controller.action_probabilities(theta)
    spurious = np.zeros((M,) + shape)
    spurious[np.arange(M), batch.memory[:, -1]] = -psi[batch.memory[:, -1]]
    np.testing.assert_allclose(
        sampler.scores(theta, batch, "biased").toarray() - scores, spurious.reshape(M, -1), rtol=0, atol=1e-15
    )
    assert got.to_dict()["samples"] == 300 and got.to_dict()["baseline"] == "leave-one-out"


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda s, th: s.draw(th, 1), "samples must be a whole number >= 2"),
        (lambda s, th: s.draw(th, 10, rng="seed"), "rng must be a numpy.random.Generator"),
        (lambda s, th: s.estimate(th, 10, baseline="mean"), "baseline must be one of"),
        (lambda s, th: s.estimate(th, 10, success_estimator="both"), "success_estimator must be one of"),
        (lambda s, th: s.estimate(th, 10, gradient="wrong"), "gradient must be one of"),
        (lambda s, th: s.estimate(th, 10, gradient="biased", baseline="leave-one-out"), "non-zero mean"),
        (lambda s, th: s.draw(th[:3], 10), "theta has shape"),
    ],
)
def test_bad_input_is_named(paper, call, message) -> None:
    problem, controller, theta = paper
    sampler = Sampler(problem.product, controller, 2, problem.convention)
    with pytest.raises(ExactError, match=message):
        call(sampler, theta)
    with pytest.raises(InvalidArgument, match="horizon must be a whole number >= 1"):
        Sampler(problem.product.with_convention(TRANSITION_LAST), controller, 0)
    with pytest.raises(InvalidArgument, match="contradicts the product's own convention 'observe-last'"):
        Sampler(problem.product, controller, 2, TRANSITION_LAST)
