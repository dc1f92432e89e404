"""Tests of the tree-enumeration engine :func:`exact.engines.tree.evaluate_tree`, called as
``exact.evaluate(..., engine="tree")``.

Where each expected number comes from:

- the brute-force oracle over state paths (:func:`exact.testing.oracles.sequence_masses`, through :func:`oracle`
  here): it walks every state path v_0..v_T with every action and observation sequence, multiplies mu_0 and the
  closed-loop steps psi E Delta entry by entry (no observable operators, no matrix products), groups the paths by
  y = (observations, actions), and sums the score function explicitly; psi and its score are the softmax computed
  here by hand;
- central finite differences of the engine's own values (:func:`exact.testing.check_gradient`);
- a hidden-coin model whose values are derived by hand in the docstrings of its tests.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import replace
from functools import cache, partial

import numpy as np
import pytest
from hypothesis import given, settings, target
from hypothesis import strategies as st

from exact import EngineOptions, evaluate
from exact.engines import tree
from exact.engines.result import LN2, Evaluation
from exact.engines.tree import estimate_sequences
from exact.errors import EnumerationTooLarge
from exact.examples import load_example
from exact.logic.dfa import DFA
from exact.model.controllers import SoftmaxController, last_observations_controller
from exact.model.pomdp import LabeledPOMDP
from exact.model.product import ProductPOMDP, build_product
from exact.model.time import TimeConvention
from exact.testing import check_gradient
from exact.testing.oracles import evaluation_of, memory_after, sequence_masses, softmax_score
from exact.testing.strategies import evaluation_cases

OBSERVE_LAST, TRANSITION_LAST = TimeConvention.OBSERVE_LAST, TimeConvention.TRANSITION_LAST


# ----------------------------------------------------------------------------------------------------------------
# The oracle
# ----------------------------------------------------------------------------------------------------------------


def plogp(p: float) -> float:
    return p * math.log(p) if p > 0 else 0.0


def oracle(
    product: ProductPOMDP,
    controller: SoftmaxController,
    theta: np.ndarray,
    horizon: int,
    convention: TimeConvention,
    *,
    biased: bool = False,
) -> Evaluation:
    """The one brute force over state paths (:mod:`exact.testing.oracles`) under ``convention``, with the softmax
    psi and its score function computed here by hand (not by the controller), as an :class:`Evaluation`.

    ``biased``: add to each sequence's score the authors' spurious term -psi(.|x_T) in the row of the memory x_T
    after the last observation (spec DIFF 8): grad H gains sum_y [-sum_c P(y, c) log P(c | y)] (-psi(.|x_T)) and
    grad P gains sum_y P(y, W) (-psi(.|x_T)), from the oracle's per-sequence sums.
    """
    expo = np.exp(np.asarray(theta, dtype=float))
    psi = expo / expo.sum(axis=1, keepdims=True)
    product = product.with_convention(convention)
    masses = sequence_masses(product, controller, psi, horizon)
    want = evaluation_of(masses, partial(softmax_score, psi), shape=psi.shape, horizon=horizon, convention=convention)
    if not biased:
        return want
    spurious_h, spurious_w = np.zeros(psi.shape), np.zeros(psi.shape)
    for (observations, _), mass in masses.items():
        x = memory_after(controller, observations)
        spurious_h[x] += psi[x] * sum(plogp(p / mass.probability) for p in mass.classes) * mass.probability
        spurious_w[x] -= psi[x] * mass.success
    return replace(
        want,
        entropy_gradient_nats=want.entropy_gradient_nats + spurious_h,
        success_gradient=want.success_gradient + spurious_w,
    )


def leaf_count(product: ProductPOMDP, controller: SoftmaxController, horizon: int, convention: TimeConvention) -> int:
    """How many (path, actions, observations) leaves :func:`oracle` visits (its cost); counted on supports."""
    decisions = convention.decisions(horizon)
    acts = [product.actions.index(name) for name in controller.actions]
    branching = (product.emission[acts] > 0).sum(axis=2)  # (acts, N): observations per (action, state)
    moves = (product.dense_transition()[acts] > 0).astype(float)  # (acts, N, N)
    count = (product.initial > 0).astype(float)
    for t in range(decisions):
        if convention.moves(t, decisions):
            count = np.einsum("av,avw->w", branching * count, moves)
        else:
            count = (branching * count).sum(axis=0)
    return int(count.sum())


@st.composite
def cases(draw, *, budget: int = 20_000, max_horizon: int = 3):
    """(product, controller, theta, horizon, convention, alpha): a library :func:`evaluation_cases` case whose
    horizon is lowered further until the oracle visits <= ``budget`` leaves, and a weight alpha."""
    product, controller, theta, horizon, convention = draw(
        evaluation_cases(max_horizon=max_horizon, max_sequences=budget)
    )
    lowest = 0 if convention is OBSERVE_LAST else 1
    while horizon > lowest and leaf_count(product, controller, horizon, convention) > budget:
        horizon -= 1
    alpha = draw(st.floats(-2.0, 2.0))
    return product, controller, theta, horizon, convention, alpha


def run_on_random_cases(check, *, examples: int, budget: int = 20_000) -> Counter:
    """Run ``check(*case)`` (which returns the engine's result) on ``examples`` random cases; count, in the returned
    Counter, the cases where H, grad H and grad P are non-zero, steering hypothesis towards them."""
    seen: Counter = Counter()

    @settings(max_examples=examples)
    @given(cases(budget=budget))
    def run(case) -> None:
        steer(check(*case), seen)

    run()
    return seen


def steer(result, seen: Counter) -> None:
    """Count the cases where H, grad H and grad P are non-zero, and steer hypothesis towards large gradients (not
    towards large H: uniform, uninformative rows maximise H and have zero gradients)."""
    gradients = {
        "entropy gradient": float(np.abs(result.entropy_gradient_nats).sum()),
        "success gradient": float(np.abs(result.success_gradient).sum()),
    }
    for label, size in gradients.items():
        target(size, label=label)
        seen[label] += size > 1e-9
    seen["entropy"] += result.entropy_nats > 1e-9
    seen["cases"] += 1


# ----------------------------------------------------------------------------------------------------------------
# Engine = oracle on random models
# ----------------------------------------------------------------------------------------------------------------


def assert_matches_oracle(product, controller, theta, horizon, convention, alpha=1.0):
    """Every value of the engine equals the oracle's to 1e-12 (abs); bounds and normalisation hold. Returns the
    engine's result."""
    got = evaluate(product.with_convention(convention), controller, theta, horizon, alpha=alpha, engine="tree")
    want = oracle(product, controller, theta, horizon, convention)
    tol = dict(rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(got.entropy_nats, want.entropy_nats, **tol)
    np.testing.assert_allclose(got.success_probability, want.success_probability, **tol)
    np.testing.assert_allclose(got.secret_probability, want.secret_probability, **tol)
    np.testing.assert_allclose(got.total_probability, want.total_probability, **tol)
    np.testing.assert_allclose(got.entropy_gradient_nats, want.entropy_gradient_nats, **tol)
    np.testing.assert_allclose(got.success_gradient, want.success_gradient, **tol)
    np.testing.assert_allclose(got.objective, want.entropy_nats / LN2 - alpha * want.success_probability, **tol)
    np.testing.assert_allclose(
        got.objective_gradient, want.entropy_gradient_nats / LN2 - alpha * want.success_gradient, **tol
    )
    assert got.sequences == want.sequences
    count, exact = estimate_sequences(product, controller, theta, horizon, convention)
    assert count == want.sequences or not exact
    assert abs(want.total_probability - 1.0) <= 1e-12
    assert abs(got.total_probability - 1.0) <= 1e-12
    assert -1e-15 <= got.entropy_nats <= LN2 + 1e-12
    for p in (got.success_probability, got.secret_probability):
        assert -1e-15 <= p <= 1.0 + 1e-12
    assert got.horizon == horizon and got.convention is convention
    return got


def test_engine_equals_brute_force_on_random_models() -> None:
    seen = run_on_random_cases(assert_matches_oracle, examples=400)
    # floors against vacuous draws (measured 39-70% of cases; hypothesis's draws vary with the modules loaded before)
    assert min(seen[label] for label in ("entropy", "entropy gradient", "success gradient")) >= 0.25 * seen["cases"]


def test_biased_gradient_equals_brute_force_with_the_spurious_term() -> None:
    """gradient='biased' (transition-last) = the oracle's score-function sums with -psi(.|x_T) added per sequence;
    the values are those of the true engine."""
    seen: Counter = Counter()

    def check(product, controller, theta, horizon, convention, alpha):
        got = evaluate(
            product.with_convention(TRANSITION_LAST), controller, theta, horizon, gradient="biased", engine="tree"
        )
        want = oracle(product, controller, theta, max(horizon, 1), TRANSITION_LAST, biased=True)
        np.testing.assert_allclose(got.entropy_gradient_nats, want.entropy_gradient_nats, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.success_gradient, want.success_gradient, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.entropy_nats, want.entropy_nats, rtol=0, atol=1e-12)
        true = evaluate(product.with_convention(TRANSITION_LAST), controller, theta, horizon, engine="tree")
        seen["spurious"] += bool(np.abs(got.success_gradient - true.success_gradient).max() > 1e-9)
        return got

    @settings(max_examples=80)
    @given(cases(budget=5_000))
    def run(case) -> None:
        product, controller, theta, horizon, convention, alpha = case
        steer(check(product, controller, theta, max(horizon, 1), convention, alpha), seen)

    run()
    assert seen["spurious"] >= 0.2 * seen["cases"]  # a floor against vacuous draws


def test_biased_gradient_is_refused_under_observe_last() -> None:
    problem = load_example("uav-ground-robot", semantics="paper")
    c = problem.controller(0)
    with pytest.raises(ValueError, match="transition-last"):
        evaluate(
            problem.product.with_convention(OBSERVE_LAST), c, c.zero_parameters(), 2, gradient="biased", engine="tree"
        )


def test_engine_in_one_node_batches_equals_brute_force(monkeypatch) -> None:
    """With a batch budget of one float the engine expands every node in a batch of its own; nothing changes."""
    monkeypatch.setattr(tree, "BATCH_FLOATS", 1)
    seen = run_on_random_cases(assert_matches_oracle, examples=60, budget=2_000)
    assert seen["entropy gradient"] >= 0.1 * seen["cases"]  # a floor against vacuous draws


@pytest.mark.parametrize("goals", ["overlapping", "disjoint"])
@pytest.mark.parametrize("semantics, horizon", [("paper", 3), ("authors-code", 4)])
def test_engine_equals_brute_force_on_paper_example(goals: str, semantics: str, horizon: int) -> None:
    """The paper's example (horizons where H, P and both gradients are non-zero), K = 1, a seeded random theta."""
    problem = load_example("uav-ground-robot", goals=goals, semantics=semantics)
    controller = problem.controller(memory=1)
    theta = np.random.default_rng(7).uniform(-1.0, 1.0, controller.parameter_shape)
    got = assert_matches_oracle(problem.product, controller, theta, horizon, problem.convention, alpha=0.5)
    assert got.entropy_nats > 0.1 and got.success_probability > 0.1
    assert np.count_nonzero(got.entropy_gradient_nats) >= 4 and np.count_nonzero(got.success_gradient) >= 4


# ----------------------------------------------------------------------------------------------------------------
# Gradients = central finite differences
# ----------------------------------------------------------------------------------------------------------------

FD_STEP = 1e-5
FD_RTOL = 1e-6


def assert_gradients_match_differences(product, controller, theta, horizon, convention, alpha, indices=None):
    """grad H (nats), grad P and grad of the objective H_bits - alpha P agree with central differences; returns the
    engine's result at theta."""

    @cache
    def at(key: bytes):
        point = np.frombuffer(key).reshape(controller.parameter_shape)
        return evaluate(product.with_convention(convention), controller, point, horizon, alpha=alpha, engine="tree")

    here = at(np.asarray(theta, dtype=float).tobytes())
    for value, gradient in [
        (lambda e: e.entropy_nats, here.entropy_gradient_nats),
        (lambda e: e.success_probability, here.success_gradient),
        (lambda e: e.objective, here.objective_gradient),
    ]:
        error, fd = check_gradient(
            lambda th, value=value: value(at(th.tobytes())), gradient, theta, step=FD_STEP, indices=indices
        )
        assert error <= FD_RTOL, f"max relative error {error:.3g}; engine {gradient} vs differences {fd}"
    return here


def test_gradients_equal_finite_differences_on_random_models() -> None:
    seen = run_on_random_cases(assert_gradients_match_differences, examples=150)
    # floors against vacuous draws
    assert seen["entropy gradient"] >= 0.25 * seen["cases"] and seen["success gradient"] >= 0.1 * seen["cases"]


@pytest.mark.parametrize("theta_kind", ["zero", "random"])
@pytest.mark.parametrize("goals", ["overlapping", "disjoint"])
@pytest.mark.parametrize("semantics", ["paper", "authors-code"])
def test_gradients_equal_finite_differences_on_paper_example(semantics: str, goals: str, theta_kind: str) -> None:
    """Horizon 4, K = 2: all 171 entries, at theta = 0 and at a seeded random theta."""
    problem = load_example("uav-ground-robot", goals=goals, semantics=semantics)
    controller = problem.controller(memory=2)
    shape = controller.parameter_shape
    theta = np.zeros(shape) if theta_kind == "zero" else np.random.default_rng(11).uniform(-1, 1, shape)
    here = assert_gradients_match_differences(problem.product, controller, theta, 4, problem.convention, 1.0)
    assert np.count_nonzero(here.entropy_gradient_nats) >= 4 and np.count_nonzero(here.success_gradient) >= 4


def test_check_gradient_reports_a_wrong_gradient() -> None:
    """check_gradient itself: exact on a quadratic (central differences are exact up to rounding), and a wrong
    gradient gives a relative error of order 1."""
    theta = np.array([[0.5, -1.0], [2.0, 0.25]])
    weights = np.array([[1.0, 2.0], [-3.0, 0.5]])

    def f(th: np.ndarray) -> float:
        return float((weights * th**2).sum())

    error, fd = check_gradient(f, 2 * weights * theta, theta)
    assert error <= 1e-8
    np.testing.assert_allclose(fd, 2 * weights * theta, rtol=1e-8)
    wrong = 2 * weights * theta
    wrong[1, 0] *= 1.5
    error, fd = check_gradient(f, wrong, theta, indices=[(1, 0)])
    assert error == pytest.approx(1 / 3, rel=1e-6)
    assert np.isnan(fd[0, 0]) and not np.isnan(fd[1, 0])


# ----------------------------------------------------------------------------------------------------------------
# A hand-derived case: the hidden coin
# ----------------------------------------------------------------------------------------------------------------

P_HEADS = 0.3


def coin_problem() -> tuple[ProductPOMDP, SoftmaxController]:
    """A coin, heads (label {c}) with probability 0.3. ``look`` keeps the coin and reads it correctly with
    probability 0.8 (observations h / t); ``toss`` re-tosses it fairly and shows n. The DFA remembers the first face
    and the current one (states "start", "HH", "HT", "TH", "TT": first, current): Z = "the coin was heads at the
    start" (F_sec = {HH, HT}), W = "the coin is heads now" (F = {HH, TH}). Memoryless softmax controller over
    (look, toss)."""
    model = LabeledPOMDP(
        states=("heads", "tails"),
        actions=("look", "toss"),
        observations=("h", "t", "n"),
        transition=[np.eye(2), np.full((2, 2), 0.5)],
        emission=[[[0.8, 0.2, 0.0], [0.2, 0.8, 0.0]], [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]],
        initial=[P_HEADS, 1 - P_HEADS],
        propositions=("c",),
        labels=({"c"}, set()),
    )
    edges = {"start": [([["c"]], "HH"), ([[]], "TT")]}
    for first in "HT":
        for now in "HT":
            edges[first + now] = [([["c"]], first + "H"), ([[]], first + "T")]
    dfa = DFA(
        states=("start", "HH", "HT", "TH", "TT"),
        initial="start",
        transitions=edges,
        final={"HH", "TH"},
        secret={"HH", "HT"},
        propositions=("c",),
    )
    return build_product(model, dfa), last_observations_controller(model.observations, model.actions, 0)


def h2(z: float) -> float:
    """Binary entropy in nats."""
    return -plogp(z) - plogp(1 - z)


#: Prior entropy of the first face, and its expected posterior entropy after one and after two looks.
H_PRIOR = h2(0.3)
H_ONE_LOOK = 0.38 * h2(12 / 19) + 0.62 * h2(3 / 31)
H_TWO_LOOKS = 0.22 * h2(48 / 55) + 0.32 * h2(0.3) + 0.46 * h2(3 / 115)

COIN_THETAS = [np.zeros((1, 2)), np.array([[math.log(3.0), 0.0]]), np.array([[-0.4, 1.1]])]


def look_probability(theta: np.ndarray) -> float:
    return 1.0 / (1.0 + math.exp(theta[0, 1] - theta[0, 0]))


def assert_coin(product, controller, theta, horizon, convention, *, entropy, d_entropy, success, d_success, count):
    """Engine and oracle both equal the hand-derived numbers; d_* are the derivatives in theta[0, look], and the
    derivatives in theta[0, toss] are their negatives (the softmax depends on theta_look - theta_toss only)."""
    for got in (
        evaluate(product.with_convention(convention), controller, theta, horizon, engine="tree"),
        oracle(product, controller, theta, horizon, convention),
    ):
        assert got.entropy_nats == pytest.approx(entropy, abs=1e-14)
        assert got.success_probability == pytest.approx(success, abs=1e-14)
        assert got.secret_probability == pytest.approx(P_HEADS, abs=1e-14)
        np.testing.assert_allclose(got.entropy_gradient_nats, [[d_entropy, -d_entropy]], rtol=0, atol=1e-14)
        np.testing.assert_allclose(got.success_gradient, [[d_success, -d_success]], rtol=0, atol=1e-14)
        assert got.sequences == count


@pytest.mark.parametrize("theta", COIN_THETAS)
def test_hidden_coin_one_decision(theta: np.ndarray) -> None:
    """One decision: observe-last with T = 0 and transition-last with T = 1. Let l = psi(look) =
    1 / (1 + exp(theta_toss - theta_look)), so dl/dtheta_look = l (1 - l), and h(z) = -z ln z - (1-z) ln(1-z).

    y = (look, h): P = l (0.3 * 0.8 + 0.7 * 0.2) = 0.38 l, P(Z=1|y) = 0.24 / 0.38 = 12/19;
    y = (look, t): P = l (0.3 * 0.2 + 0.7 * 0.8) = 0.62 l, P(Z=1|y) = 0.06 / 0.62 = 3/31;
    y = (toss, n): P = 1 - l, P(Z=1|y) = 0.3 (n says nothing).
    Three sequences; H = l I1 + (1 - l) h(0.3), I1 = 0.38 h(12/19) + 0.62 h(3/31);
    dH/dtheta_look = l (1 - l) (I1 - h(0.3)). P(Z=1) = 0.3.

    W: observe-last reads v_0, where the current face is the first, so P(W=1) = 0.3 and its gradient is 0.
    transition-last reads v_1: look keeps the coin (heads w.p. 0.3), toss re-tosses it (heads w.p. 1/2), so
    P(W=1) = 0.3 l + 0.5 (1 - l) = 0.5 - 0.2 l and dP/dtheta_look = -0.2 l (1 - l).
    """
    product, controller = coin_problem()
    lam = look_probability(theta)
    entropy = lam * H_ONE_LOOK + (1 - lam) * H_PRIOR
    d_entropy = lam * (1 - lam) * (H_ONE_LOOK - H_PRIOR)
    common = dict(entropy=entropy, d_entropy=d_entropy, count=3)
    assert_coin(product, controller, theta, 0, OBSERVE_LAST, success=P_HEADS, d_success=0.0, **common)
    assert_coin(
        product,
        controller,
        theta,
        1,
        TRANSITION_LAST,
        success=0.5 - 0.2 * lam,
        d_success=-0.2 * lam * (1 - lam),
        **common,
    )


@pytest.mark.parametrize("theta", COIN_THETAS)
def test_hidden_coin_two_decisions_observe_last(theta: np.ndarray) -> None:
    """Observe-last, T = 1: a_0, o_0 from v_0, move, a_1, o_1 from v_1 (no move); Z and W on v_1; l as above.

    (look, look), weight l^2: two readings of the same coin. P(hh) = 0.3 * 0.64 + 0.7 * 0.04 = 0.22, posterior
    0.192 / 0.22 = 48/55; P(ht) = P(th) = 0.3 * 0.16 + 0.7 * 0.16 = 0.16, posterior 0.3; P(tt) = 0.012 + 0.448 =
    0.46, posterior 0.012 / 0.46 = 3/115: I2 = 0.22 h(48/55) + 0.32 h(0.3) + 0.46 h(3/115). Four sequences.
    (look, toss), weight l (1 - l): one reading, then n: I1 (above). Two sequences.
    (toss, look), weight (1 - l) l: n, then a reading of the re-tossed coin, independent of the first face: h(0.3).
    Two sequences. (toss, toss), weight (1 - l)^2: h(0.3). One sequence. Nine in all.
    H = l^2 I2 + l (1 - l) I1 + (1 - l) h(0.3); dH/dl = 2 l I2 + (1 - 2 l) I1 - h(0.3), times l (1 - l).
    W on v_1: the current face is the first after look, fresh after toss: P(W=1) = 0.5 - 0.2 l, as above.
    """
    product, controller = coin_problem()
    lam = look_probability(theta)
    assert_coin(
        product,
        controller,
        theta,
        1,
        OBSERVE_LAST,
        entropy=lam**2 * H_TWO_LOOKS + lam * (1 - lam) * H_ONE_LOOK + (1 - lam) * H_PRIOR,
        d_entropy=lam * (1 - lam) * (2 * lam * H_TWO_LOOKS + (1 - 2 * lam) * H_ONE_LOOK - H_PRIOR),
        success=0.5 - 0.2 * lam,
        d_success=-0.2 * lam * (1 - lam),
        count=9,
    )


def test_hidden_coin_bits_and_objective() -> None:
    """The same numbers in bits, and the objective H - alpha P (eq. 3) in bits and in nats, at theta = 0 (l = 1/2),
    T = 0: H = (I1 + h(0.3)) / 2 nats, P = 0.3 (constant), dH/dtheta_look = (I1 - h(0.3)) / 4."""
    product, controller = coin_problem()
    got = evaluate(product.with_convention(OBSERVE_LAST), controller, np.zeros((1, 2)), 0, alpha=0.75, engine="tree")
    entropy_bits = (H_ONE_LOOK + H_PRIOR) / 2 / math.log(2)
    assert got.entropy_bits == pytest.approx(entropy_bits, abs=1e-14)
    assert got.objective == pytest.approx(entropy_bits - 0.75 * P_HEADS, abs=1e-14)
    d_bits = (H_ONE_LOOK - H_PRIOR) / 4 / math.log(2)
    np.testing.assert_allclose(got.objective_gradient, [[d_bits, -d_bits]], rtol=0, atol=1e-14)
    nats = evaluate(
        product.with_convention(OBSERVE_LAST),
        controller,
        np.zeros((1, 2)),
        0,
        alpha=0.75,
        entropy_unit="nats",
        engine="tree",
    )
    assert nats.objective == pytest.approx((H_ONE_LOOK + H_PRIOR) / 2 - 0.75 * P_HEADS, abs=1e-14)


# ----------------------------------------------------------------------------------------------------------------
# The refusal
# ----------------------------------------------------------------------------------------------------------------


def forbid_expansion(monkeypatch) -> None:
    """Make any tree expansion fail, so a refusal is seen to happen before the enumeration runs."""

    def expand(*args, **kwargs):
        raise AssertionError("the enumeration started")

    monkeypatch.setattr(tree._Tree, "expand", expand)


def test_refuses_over_budget_before_running_with_the_exact_count(monkeypatch) -> None:
    """Paper example, T = 4, K = 2: the oracle's sequence count is the exact estimate; a budget one below it refuses
    before expanding the tree, the count itself is allowed."""
    problem = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
    controller = problem.controller(memory=2)
    theta = np.zeros(controller.parameter_shape)
    count = oracle(problem.product, controller, theta, 4, problem.convention).sequences
    allowed = evaluate(problem.product, controller, theta, 4, engine=EngineOptions(engine="tree", max_sequences=count))
    assert allowed.sequences == count
    forbid_expansion(monkeypatch)
    with pytest.raises(EnumerationTooLarge) as refused:
        evaluate(problem.product, controller, theta, 4, engine=EngineOptions(engine="tree", max_sequences=count - 1))
    assert refused.value.estimate == count and refused.value.budget == count - 1
    assert f"exactly {count:,} sequences" in str(refused.value)
    assert f"{count - 1:,}" in str(refused.value)


def test_refuses_a_huge_enumeration_with_an_estimate(monkeypatch) -> None:
    """T = 40: far too many sequences to count layer by layer; the extrapolated estimate is in the message."""
    problem = load_example("uav-ground-robot", goals="disjoint", semantics="paper")
    controller = problem.controller(memory=2)
    forbid_expansion(monkeypatch)
    with pytest.raises(EnumerationTooLarge) as refused:
        evaluate(
            problem.product,
            controller,
            np.zeros(controller.parameter_shape),
            40,
            engine=EngineOptions(engine="tree", max_sequences=1000),
        )
    estimate = refused.value.estimate
    assert estimate > 1e6 and refused.value.budget == 1000
    assert f"about {estimate:.3g} sequences" in str(refused.value)
