"""The two worked examples of categorical secrets (docs/secrets.md, "Worked examples"), every number derived by hand
there: type-inference (an initial-state secret among three types) and opacity (a state policy, an observer without
actions, secret = the DFA state at T). h is the binary entropy in bits; log2 the base-2 logarithm.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from exact import EngineOptions, evaluate
from exact.errors import InvalidArgument
from exact.examples import load_example
from exact.model.tabular import TabularController
from exact.testing.oracles import assert_same_values, brute_force


def h(x: float) -> float:
    return 0.0 if x in (0.0, 1.0) else -x * math.log2(x) - (1 - x) * math.log2(1 - x)


#: H after one sensing action at T = 0: 'ab' (a: 7/12, posterior (6/7, 0, 1/7); b: 5/12, (0, 4/5, 1/5)) and 'c'
#: (c: 1/6, posterior C surely; n: 5/6, (3/5, 2/5, 0)).
H_AB = 7 / 12 * h(1 / 7) + 5 / 12 * h(1 / 5)
H_C = 5 / 6 * h(2 / 5)


def test_type_inference_uniform_policy_at_T0_by_hand():
    """theta = 0 at T = 0: one action, 'ab' or 'c' with probability 1/2: H = (H_AB + H_C) / 2 = 0.727536 bits;
    P(C = c) is the prior (1/2, 1/3, 1/6). The gradient in the row of the empty memory: with p = psi(ab),
    H = p H_AB + (1 - p) H_C and dp/dtheta_ab = -dp/dtheta_c = p (1 - p) = 1/4."""
    problem = load_example("type-inference")
    controller = problem.controller(1)
    theta = controller.zero_parameters()
    want = brute_force(problem.product, controller, theta, 0)
    for engine in ("tree", "merged", "per-call", "per-call-tree"):
        ev = evaluate(problem.product, controller, theta, 0, engine=engine)
        assert ev.entropy_bits == pytest.approx((H_AB + H_C) / 2, abs=1e-14)
        assert ev.class_probabilities == pytest.approx((1 / 2, 1 / 3, 1 / 6), abs=1e-15)
        expected = np.zeros(controller.parameter_shape)
        expected[0] = [(H_AB - H_C) / 4, (H_C - H_AB) / 4]
        np.testing.assert_allclose(ev.entropy_gradient_bits, expected, rtol=0, atol=1e-14)
        assert_same_values(ev, want)
    assert (H_AB + H_C) / 2 == pytest.approx(0.727536, abs=1e-6)


@pytest.mark.parametrize("first, expected", [("ab", H_AB), ("c", H_C)])
def test_type_inference_deterministic_first_action(first, expected):
    problem = load_example("type-inference")
    memory = problem.controller(1)
    table = TabularController(memory, [(1, 0) if first == "ab" else (0, 1)] * memory.n_memory)
    ev = evaluate(problem.product, table, table.zero_parameters(), 0)
    assert ev.entropy_bits == pytest.approx(expected, abs=1e-14)


def test_type_inference_sense_c_then_ab_reveals_the_type():
    """T = 1: 'c' first; after n (A or B, posterior (3/5, 2/5, 0)) 'ab' tells A from B, after c the type is C:
    H = 0. Sensing 'ab' twice leaves the C/A or C/B doubt after a second identical reading: H > 0."""
    problem = load_example("type-inference")
    memory = problem.controller(1)
    rows = {(): (0, 1), ("n",): (1, 0)}
    table = TabularController(memory, [rows.get(name, (1, 0)) for name in memory.memory_names])
    assert evaluate(problem.product, table, table.zero_parameters(), 1).entropy_bits == pytest.approx(0, abs=1e-15)
    twice = TabularController(memory, [(1, 0)] * memory.n_memory)
    # ab twice: C shows a or b at random, so only a disagreement (a then b, or b then a) reveals C
    assert evaluate(problem.product, twice, twice.zero_parameters(), 1).entropy_bits > 0.3


def test_type_inference_carries_its_fractions_and_storm_agrees_exactly():
    """The example's numbers are exact (mu_0 = 1/2, 1/3, 1/6; the sensor's 1/2): carried into the product, so the
    cross-check runs its exact comparisons too: Storm's exact P(Z_T = 1) = P(C = A) = 1/2, and Storm's P(C = c)
    (float and exact, PRISM and DRN; the exact one equal to the exact forward pass) is the prior at theta = 0, by
    hand (the type never changes). The rational engine is not among the judges:
    its entropy is the bit's (exact.engines.rational refuses a categorical secret, naming it)."""
    from fractions import Fraction

    from model_export import crosscheck

    problem = load_example("type-inference")
    assert problem.model.exact is not None and problem.product.exact is not None
    assert dict(problem.model.exact.initial) == {0: Fraction(1, 2), 1: Fraction(1, 3), 2: Fraction(1, 6)}
    result = crosscheck(problem.product, problem.controller(1), None, 1, arithmetic="exact", bounds=False)
    assert result.exact and result.agrees, [c for c in result.comparisons if not c.agrees]
    secret = {
        c.judge for c in result.comparisons if c.quantity == "P(Z_T=1)" and c.judge_source.startswith("Storm exact")
    }
    assert secret == {Fraction(1, 2)}
    assert not any(c.judge_source == "rational engine" for c in result.comparisons)
    storm = [c for c in result.comparisons if c.quantity.startswith("P(C=")]
    prior = {"P(C=A)": Fraction(1, 2), "P(C=B)": Fraction(1, 3), "P(C=C)": Fraction(1, 6)}
    assert len(storm) == 6 + 3 + 6  # Storm float (PRISM, DRN); exact pass vs engine; Storm exact (PRISM, DRN)
    assert all(c.judge == pytest.approx(float(prior[c.quantity]), abs=1e-15) for c in storm)
    exact = [c for c in storm if c.judge_source.startswith("Storm exact")]
    assert len(exact) == 6 and all(c.judge == c.ours == prior[c.quantity] for c in exact)


def opacity_theta(p_left: float, controller) -> np.ndarray:
    theta = np.zeros(controller.parameter_shape)
    theta[controller.state_names.index("home|q0")] = [math.log(p_left / (1 - p_left)), 0.0]
    return theta


@pytest.mark.parametrize("p", [0.5, 0.75, 0.1])
def test_opacity_by_hand(p):
    """p = psi(L | home). C = q_T is qL with probability p (the side is entered at the first move); the observer
    sees h, then o_1 with error 1/4 on either side: H(C | O) = H(C) + H(O | C) - H(O) = h(p) + h(1/4) -
    h(1/4 + p/2). dH/dp = log2((1-p)/p) - 1/2 log2((3/4 - p/2)/(1/4 + p/2)) and dp/dtheta[home, L] =
    -dp/dtheta[home, R] = p (1 - p); every other row of theta has gradient 0 (the last decision does not move and
    the emission ignores the action). P(W_T = 1) = P(qL) = p. An observer who sees the actions knows the side:
    H = 0."""
    problem = load_example("opacity")
    controller = problem.controller()
    theta = opacity_theta(p, controller)
    value = h(p) + h(0.25) - h(0.25 + p / 2)
    slope = math.log2((1 - p) / p) - 0.5 * math.log2((0.75 - p / 2) / (0.25 + p / 2))
    home = controller.state_names.index("home|q0")
    want = brute_force(problem.product, controller, theta, 1, observer="observations")
    for engine in ("per-call", "per-call-tree"):
        ev = evaluate(
            problem.product, controller, theta, 1, engine=EngineOptions(engine=engine, observer="observations")
        )
        assert ev.entropy_bits == pytest.approx(value, abs=1e-14)
        assert ev.success_probability == pytest.approx(p, abs=1e-15)
        expected = np.zeros(controller.parameter_shape)
        expected[home] = [p * (1 - p) * slope, -p * (1 - p) * slope]
        np.testing.assert_allclose(ev.entropy_gradient_bits, expected, rtol=0, atol=1e-13)
        assert_same_values(ev, want)
        seen = evaluate(
            problem.product, controller, theta, 1, engine=EngineOptions(engine=engine, observer="observations+actions")
        )
        assert seen.entropy_bits == pytest.approx(0.0, abs=1e-15)
    with pytest.raises(InvalidArgument, match="per-call"):
        evaluate(problem.product, controller, theta, 1, engine=EngineOptions(observer="observations"))


def test_the_figures_of_docs_secrets_md():
    """The decimals written in docs/secrets.md, from the closed forms above."""
    text = (__import__("pathlib").Path(__file__).parents[2] / "docs" / "secrets.md").read_text()
    for figure in (
        f"{H_AB:.6f}",
        f"{H_C:.6f}",
        f"{(H_AB + H_C) / 2:.6f}",
        f"{(H_AB - H_C) / 4:.6f}",
        f"{h(0.25):.6f}",
        f"{h(0.75) + h(0.25) - h(5 / 8):.6f}",
    ):
        assert figure in text, figure


def test_categorical_problems_round_trip_through_a_model_file():
    """problem_to_dict writes a categorical secret (on DFA states, or of the initial state), the observer and the
    controller kind; read back, the problem evaluates to the same numbers (every class probability, H(C | Y), both
    gradients) at a seeded theta, and its fractions stay exact."""
    from exact.io.model_file import problem_from_dict, problem_to_dict

    cases = [
        ("type-inference", dict(initial_classes={t: [t] for t in ("A", "B", "C")})),
        (
            "opacity",
            dict(
                secret_classes={"q0": ["q0"], "qL": ["qL"], "qR": ["qR"]},
                observer="observations",
                controller_reads="state",
            ),
        ),
    ]
    for name, options in cases:
        problem = load_example(name)
        data = problem_to_dict(problem.model, problem.dfa, name=name, convention=problem.convention, **options)
        back = problem_from_dict(data)
        assert (back.observer, back.controller_reads) == (problem.observer, problem.controller_reads)
        assert back.product.secret_classes.names == problem.product.secret_classes.names
        assert back.product.exact is not None
        controller, again = problem.controller(1), back.controller(1)
        theta = np.random.default_rng(2).normal(size=controller.parameter_shape)
        engine = "per-call" if problem.observer != "observations+actions" else "merged"
        assert_same_values(
            evaluate(back.product, again, theta, 1, engine=EngineOptions(engine=engine, observer=back.observer)),
            evaluate(
                problem.product, controller, theta, 1, engine=EngineOptions(engine=engine, observer=problem.observer)
            ),
        )
    with pytest.raises(InvalidArgument, match="not both"):
        problem_to_dict(problem.model, problem.dfa, name="x", secret_classes={}, initial_classes={})
